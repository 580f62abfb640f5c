"""examples/recipes/earth_jumps.py on a tiny configuration: its rows are the public API's numbers for the same
samples, 'backbone' is the default at alpha 0, and a model that does not exist is one line and rc 2."""
from __future__ import annotations

import json

import numpy as np
import pytest

import simdiff
from simdiff.evaluation.environment_response import flight_time, horizontal_drift, pelvis_apex
from tests.conftest import load_example

ARGS = ["--prompts", "a person jumps forward.", "--seeds", "2", "--seconds", "1", "--sampler", "ddim:5"]


@pytest.fixture(scope="module")
def script():
    return load_example("examples/recipes/earth_jumps.py")


def test_rows_are_the_public_apis_numbers(script, tmp_path, capsys):
    out = tmp_path / "jumps.json"
    assert script.main(ARGS + ["--models", "backbone", "simdiff-small-binary", "--out", str(out)]) == 0
    table = capsys.readouterr().out.splitlines()
    assert table[0].startswith("| prompt | model | apex m") and len(table) == 4
    rows = json.loads(out.read_text())["rows"]
    assert [r["model"] for r in rows] == ["backbone", "simdiff-small-binary"]
    for row, (model, alpha) in zip(rows, (("simdiff-small", 0.0), ("simdiff-small-binary", None))):
        joints = [m.joints for m in simdiff.generate("a person jumps forward.", alpha=alpha, seconds=1.0, seed=17,
                                                     num_samples=2, sampler="ddim:5", model=model)]
        assert row["apex_m"] == pytest.approx(np.mean([pelvis_apex(j) for j in joints]))
        assert row["flight_s"] == pytest.approx(np.mean([flight_time(j) for j in joints]))
        assert row["forward_m"] == pytest.approx(np.mean([horizontal_drift(j)[1] for j in joints]))
        assert row["flying"] == sum(flight_time(j) > 0 for j in joints) and row["samples"] == 2
        assert row["floating_mm"] >= 0.0 and row["penetration_mm"] >= 0.0


def test_an_unknown_model_is_one_line_and_rc_2(script, capsys):
    assert script.main(ARGS + ["--models", "no-such-model"]) == 2
    assert "earth_jumps: " in capsys.readouterr().err
