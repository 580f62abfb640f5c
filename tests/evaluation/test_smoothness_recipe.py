"""examples/recipes/smoothness.py on the tiny model and library: one row per condition and pooled, the library's
clips as the reference row, the JSON equal to what it printed; a missing model is one line and rc 2."""
from __future__ import annotations

import json

import pytest
from tests.conftest import load_example

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def script():
    return load_example("examples/recipes/smoothness.py")


def test_rows_per_condition_and_the_library_reference(script, tiny_model, tiny_library, tmp_path, capsys):
    out = tmp_path / "smooth.json"
    model = str(tiny_model.checkpoint.path)
    assert script.main([model, "--seeds", "1", "--backbone", "--library", str(tiny_library), "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    assert list(data) == ["library test clips", model, f"{model} (alpha 0)"]
    assert set(data[model]) == {*script.CONDITIONS, "all"}
    for rows in data.values():
        for r in rows.values():
            assert 0.0 <= r["jitter_ratio"] <= 1.0 and r["acceleration"] > 0 and r["penetration"] >= 0
            assert 0.0 <= r["planted"] <= 1.0 and 0.0 <= r["planted_by_velocity"] <= 1.0
    printed = capsys.readouterr().out
    assert f"| {model} | moon | {data[model]['moon']['jitter_ratio']:.1%} |" in printed
    lib = data["library test clips"]["all"]  # recovered from its own features: both measures agree
    assert lib["planted"] == pytest.approx(lib["planted_by_velocity"], abs=0.02)


def test_prompts_can_be_chosen(script, tiny_model, tiny_library, tmp_path, capsys, monkeypatch):
    asked = []
    real = script.sample_model
    monkeypatch.setattr(script, "sample_model", lambda *a: asked.append(a[3]) or real(*a))
    model = str(tiny_model.checkpoint.path)
    assert script.main([model, "--seeds", "1", "--prompts", "a person walks forward", "--library",
                        str(tiny_library)]) == 0
    assert asked == [("a person walks forward",)]


def test_a_missing_model_is_one_line_and_rc_2(script, tmp_path, capsys, tiny_library):
    assert script.main([str(tmp_path / "nope.pt"), "--library", str(tiny_library)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("smoothness:") and len(err.strip().splitlines()) == 1
    with pytest.raises(SystemExit) as exc:
        script.main(["simdiff-small", "--seeds", "0"])
    assert exc.value.code == 2 and "--seeds: expected at least 1" in capsys.readouterr().err
