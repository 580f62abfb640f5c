"""examples/recipes: the default-alpha rule of the bundling stage, and the recipe's stage markers."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

RECIPES = Path(__file__).resolve().parents[1] / "examples" / "recipes"


def _bundle_module():
    spec = importlib.util.spec_from_file_location("bundle_model", RECIPES / "bundle_model.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def row(alpha, fid, rprec, pen, slide):
    return {"alpha": alpha, "text": {"fid": {"mean": fid}, "r_precision_top3": {"mean": rprec}},
            "physics": {"penetration": pen, "sliding": slide}}


def test_choose_alpha_takes_the_best_physics_within_the_quality_bounds():
    choose = _bundle_module().choose_alpha
    rows = [row(0.0, 1.0, 0.80, 1.0, 1.0),
            row(0.1, 1.1, 0.79, 0.6, 0.6),    # keeps quality, score 1.2
            row(0.5, 1.19, 0.775, 0.3, 0.4),  # keeps quality (FID x1.19, R-prec -0.025), score 0.7: chosen
            row(1.0, 1.5, 0.70, 0.1, 0.1)]    # best physics but FID x1.5: excluded
    alpha, lines = choose({"table2": rows})
    assert alpha == 0.5
    assert any("0.5 **(chosen)**" in line for line in lines)
    assert lines[-1] == "Rule: lowest physics score among those keeping quality."


def test_choose_alpha_falls_back_to_the_lowest_fid():
    choose = _bundle_module().choose_alpha
    rows = [row(0.0, 1.0, 0.80, 1.0, 1.0), row(0.1, 1.3, 0.8, 0.5, 0.5), row(1.0, 2.0, 0.8, 0.1, 0.1)]
    alpha, lines = choose({"table2": rows})
    assert alpha == pytest.approx(0.1) and "none keeps quality" in lines[-1]


def test_recipe_runs_every_stage_through_the_projects_commands():
    script = (RECIPES / "simdiff_small.sh").read_text()
    for stage, command in (("library", "simdiff.cli.dataset library"), ("backbone", "simdiff.cli.train"),
                           ("augment", "simdiff.cli.dataset augment"), ("adapters", "--mode adapters"),
                           ("alpha", "simdiff.cli.eval"), ("bundle", "bundle_model.py")):
        assert f"stage {stage} " in script and command in script
    train_calls = [line for line in script.splitlines() if "-m simdiff.cli.train" in line]
    assert len(train_calls) == 2 and all("--resume" in line for line in train_calls)
    assert script.count('--checkpoint-minutes "$CHECKPOINT_MINUTES"') == 2
