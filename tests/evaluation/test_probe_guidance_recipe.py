"""examples/recipes/probe_guidance.py on the tiny model and library: per guidance, the backbone and SimDiff rows on
the same validation draws, locomotion and the response probe, a table that prints what the JSON holds; the
guidance reaches the sampler (scale 1 and 2 differ, the ground-truth row does not depend on it)."""
from __future__ import annotations

import json

import pytest
from tests.conftest import load_example

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def script():
    return load_example("examples/recipes/probe_guidance.py")


def test_rows_per_guidance_on_the_same_draws(script, tiny_model, tiny_library, tmp_path, capsys):
    out = tmp_path / "guidance.json"
    model = str(tiny_model.checkpoint.path)
    assert script.main([model, "--guidances", "1,2", "--data", str(tiny_library), "--samples", "32", "--seeds", "1",
                        "--response-seeds", "1", "--workers", "1", "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    assert set(data["guidance"]) == {"1.0", "2.0"} and data["split"] == "val"
    for g in data["guidance"].values():
        for row in ("backbone", "simdiff"):
            r = g[row]
            assert 0.0 <= r["r_precision_top3"] <= 1.0 and r["fid"] >= 0.0 and 0.0 <= r["planted"] <= 1.0
            assert len(r["locomotion"]["speed"]) == len(script.LOCOMOTION)
        assert g["response"]["samples"] == len(script.JUMPS) * 9
    one, two = data["guidance"]["1.0"]["simdiff"], data["guidance"]["2.0"]["simdiff"]
    assert one["fid"] != two["fid"] and one["locomotion"]["speed"] != two["locomotion"]["speed"]
    printed = capsys.readouterr().out
    assert f"| 2.0 | simdiff | {two['r_precision_top3']:.3f} | {two['fid']:.2f} |" in printed
    assert "| guidance | apex rho (mean) |" in printed


def test_bad_arguments_are_one_line_errors(script, tmp_path, capsys, tiny_library):
    for argv, message in ((["m", "--samples", "40"], "multiple of 32"), (["m", "--guidances", "0.5"], ">= 1"),
                          (["m", "--seeds", "0"], "--seeds: expected at least 1")):
        with pytest.raises(SystemExit) as exc:
            script.main(argv)
        assert exc.value.code == 2 and message in capsys.readouterr().err
    assert script.main([str(tmp_path / "nope.pt"), "--data", str(tiny_library)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("probe_guidance:") and len(err.strip().splitlines()) == 1
