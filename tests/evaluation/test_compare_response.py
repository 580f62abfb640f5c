"""examples/recipes/compare_response.py on CI sizes, the tiny models and library: its summary reads the response
section it was given (sign counts per axis and sign, rho met, flight), a categorical model is a 'skipped' row, a
missing model is one line and rc 2."""
from __future__ import annotations

import json

import numpy as np
import pytest
from tests.conftest import load_example

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def script():
    return load_example("examples/recipes/compare_response.py")


@pytest.fixture(scope="module")
def compared(script, tmp_path_factory, tiny_library, tiny_model, tiny_categorical):
    out = tmp_path_factory.mktemp("compare") / "response.json"
    models = [str(m.checkpoint.path) for m in (tiny_model, tiny_categorical)]
    rc = script.main([*models, "--quick", "--seeds", "1", "--workers", "1",
                      "--data", str(tiny_library), "--out", str(out)])
    return rc, json.loads(out.read_text())


def test_the_summary_reads_the_response_it_was_given(compared):
    rc, data = compared
    assert rc == 0 and data["config"] == {"response_seeds": 1, "quick": True, "alpha": None}
    first = data["models"][0]
    response, summary = first["response"], first["summary"]
    [(prompt, wind)] = response["wind"].items()
    per_sign = summary["wind"][prompt]["per_sign"]
    assert list(per_sign) == ["+x", "-x", "+z", "-z"]
    along = []
    for label, axis, sign in (("+x", "x", 1), ("-x", "x", -1), ("+z", "y", 1), ("-z", "y", -1)):
        drifts = sign * np.asarray(wind[axis]["drift"][wind[axis]["winds"].index(sign * 10.0)])
        assert per_sign[label] == {"along": int((drifts > 0).sum()), "samples": 1,
                                   "mean_m": pytest.approx(float(drifts.mean()))}
        along += drifts.tolist()
    assert summary["wind"][prompt]["sign_agreement"] == pytest.approx(np.mean(np.asarray(along) > 0))
    [(prompt, grav)] = response["gravity"].items()
    g = summary["gravity"][prompt]
    assert g["seeds"] == 1 and g["rho_met"] == int(grav["rho_per_seed"][0] <= -0.9)
    assert g["flight_moon_s"] == pytest.approx(grav["flight"][0][0])  # gravities run -1.62 first
    assert g["flight_earth_s"] == pytest.approx(grav["flight"][2][0])
    assert summary["unseen"]["seeds"] == 1


def test_a_categorical_model_is_a_skipped_row(compared, script, capsys):
    _, data = compared
    binary = data["models"][1]
    assert "skipped" in binary["summary"]
    lines = script.table(["binary"], [binary["summary"]])
    assert lines[2].startswith("| binary | a categorical")


def test_a_missing_model_is_one_line_and_rc_2(script, tmp_path, capsys, tiny_library):
    assert script.main([str(tmp_path / "nope.pt"), "--quick", "--seeds", "1", "--data", str(tiny_library)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nope.pt" in err[0]


def test_alpha_overrides_the_scale_the_response_samples_at_without_touching_the_cached_model(script, tmp_path,
                                                                                             tiny_library, tiny_model,
                                                                                             capsys):
    """At --alpha 0 the adapters are off: the same seed with and without wind gives the same motion, so every
    drift is exactly zero; the model other callers load keeps its own default alpha."""
    from simdiff.generation import load_model

    path = str(tiny_model.checkpoint.path)
    own = load_model(path).default_alpha
    assert own != 0.0
    out = tmp_path / "response.json"
    rc = script.main([path, "--quick", "--seeds", "1", "--workers", "1", "--alpha", "0",
                      "--data", str(tiny_library), "--out", str(out)])
    data = json.loads(out.read_text())
    assert rc == 0 and data["config"]["alpha"] == 0.0 and data["models"][0]["response"]["alpha"] == 0.0
    [wind] = data["models"][0]["response"]["wind"].values()
    assert np.all(np.asarray(wind["x"]["drift"]) == 0.0) and np.all(np.asarray(wind["y"]["drift"]) == 0.0)
    assert f"| {path} at alpha 0 |" in capsys.readouterr().out
    assert load_model(path).default_alpha == own
