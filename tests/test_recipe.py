"""examples/recipes: the default-alpha rule of the bundling stage, and the recipe's stage markers."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from tests.conftest import load_example

RECIPES = Path(__file__).resolve().parents[1] / "examples" / "recipes"


def _bundle_module():
    return load_example("examples/recipes/bundle_model.py")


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
    assert lines[-1] == "Rule: lowest physics score among those keeping quality, among all scales."


def test_choose_alpha_keeps_only_the_scales_that_meet_the_response_targets():
    choose = _bundle_module().choose_alpha
    rows = [row(0.0, 1.0, 0.80, 1.0, 1.0), row(0.2, 1.0, 0.80, 0.3, 0.3), row(1.0, 1.1, 0.79, 0.8, 0.8)]
    probe = {"alphas": {"0.2": {"rho_mean": -0.65, "wind_sign": 0.75},   # best physics, but no response
                        "1.0": {"rho_mean": -1.0, "wind_sign": 1.0}}}
    alpha, lines = choose({"table2": rows}, probe)
    assert alpha == 1.0 and "among the scales meeting the response targets" in lines[-1]
    assert any(line.startswith("| 0.2 |") and line.endswith("| -0.65 | 75% | - | - | False |") for line in lines)
    assert {line.count("|") for line in lines if line.startswith("| ")} == {13}  # every row fills every column
    none = {"alphas": {"0.2": {"rho_mean": -0.5, "wind_sign": 0.5}, "1.0": {"rho_mean": -0.8, "wind_sign": 0.9}}}
    alpha, lines = choose({"table2": rows}, none)  # nobody meets them: the nearest (0.1 + 0.05 short, not 0.85)
    assert alpha == 1.0 and "nearest to the response targets (none meets them; shortfall 0.15" in lines[-1]
    alpha, lines = choose({"table2": rows})  # no probe at all: the quality rule over every scale
    assert alpha == 0.2 and "among all scales" in lines[-1]


def test_a_scale_whose_moon_flight_is_not_longer_than_earths_misses_the_response_targets():
    """The target's second half, "flight lasts longer in low gravity": probe flights are listed per gravity of
    environment_response.GRAVITIES (Moon first, Earth third); rho alone only orders the apexes."""
    bundle = _bundle_module()
    longer, same = [0.9, 0.8, 0.5, 0.4, 0.3], [0.5, 0.5, 0.5, 0.4, 0.3]
    good = {"rho_mean": -1.0, "wind_sign": 1.0, "flight": {"in place": longer, "forward": longer}}
    flat = {"rho_mean": -1.0, "wind_sign": 1.0, "flight": {"in place": longer, "forward": same}}
    assert bundle.meets_response(good) and bundle.flight_shortfall(good) == 0.0
    assert not bundle.meets_response(flat) and bundle.flight_shortfall(flat) == 0.5
    rows = [row(0.0, 1.0, 0.80, 1.0, 1.0), row(0.3, 1.0, 0.80, 0.3, 0.3), row(0.7, 1.1, 0.79, 0.5, 0.5)]
    alpha, _ = bundle.choose_alpha({"table2": rows}, {"alphas": {"0.3": flat, "0.7": good}})
    assert alpha == 0.7  # 0.3 has the better physics, but one jump prompt's Moon flight is no longer than Earth's


def test_choose_alpha_never_takes_a_scale_that_breaks_skeletons_and_refuses_a_model_where_all_do():
    """A scale whose probed jump samples the simulator's input check refuses more than 5% of the time is not a
    candidate however good its response (v5 of 2026-12-18: 16-24% at every scale); if every probed scale is
    like that, no alpha is chosen and bundling stops with the shares."""
    from simdiff.errors import ConfigError

    bundle = _bundle_module()
    rows = [row(0.0, 1.0, 0.80, 1.0, 1.0), row(0.5, 1.0, 0.80, 0.1, 0.1), row(1.0, 1.1, 0.79, 0.8, 0.8)]
    probe = {"alphas": {"0.5": {"rho_mean": -1.0, "wind_sign": 1.0, "refused": 17, "samples": 108},
                        "1.0": {"rho_mean": -0.95, "wind_sign": 0.96, "refused": 4, "samples": 108}}}
    alpha, lines = bundle.choose_alpha({"table2": rows}, probe)
    assert alpha == 1.0  # 0.5 meets the targets with better physics, but breaks 16% of its skeletons
    assert any(line.startswith("| 0.5 |") and "| 17/108 |" in line for line in lines)
    assert lines[-1].endswith("Not candidates, for breaking skeletons (more than 5% of jump samples refused): 0.5.")
    probe["alphas"]["1.0"]["refused"] = 6  # 5.6%
    with pytest.raises(ConfigError, match=r"every probed scale breaks skeletons.*0\.5: 16%, 1: 6%"):
        bundle.choose_alpha({"table2": rows}, probe)
    assert bundle.refused_share({"rho_mean": -1.0}) == 0.0  # probes older than the refusal count pass


def test_choose_alpha_falls_back_to_the_lowest_fid():
    choose = _bundle_module().choose_alpha
    rows = [row(0.0, 1.0, 0.80, 1.0, 1.0), row(0.1, 1.3, 0.8, 0.5, 0.5), row(1.0, 2.0, 0.8, 0.1, 0.1)]
    alpha, lines = choose({"table2": rows})
    assert alpha == pytest.approx(0.1) and "none keeps quality" in lines[-1]


def test_recipe_runs_every_stage_through_the_projects_commands():
    script = (RECIPES / "simdiff_small.sh").read_text()
    for stage, command in (("library", "simdiff.cli.dataset library"), ("backbone", "simdiff.cli.train"),
                           ("augment", "simdiff.cli.dataset augment"), ("adapters", "--mode adapters"),
                           ("alpha", "simdiff.cli.eval"), ("response", "probe_alpha.py"),
                           ("bundle", "bundle_model.py"), ("binary_augment", "--setting binary"),
                           ("binary_adapters", "--sim-encoder categorical"), ("binary_bundle", "--binary-backbone")):
        assert f"stage {stage} " in script and command in script
    train_calls = [line for line in script.splitlines() if "-m simdiff.cli.train" in line]
    assert len(train_calls) == 3 and all("--resume" in call.split("\nstage ")[0] for call in script.split("-m simdiff.cli.train")[1:])
    assert script.count('--checkpoint-minutes "$CHECKPOINT_MINUTES"') == 3


@pytest.mark.slow  # ~40 generate calls: 20-60 s on 2 cores
def test_probe_alpha_writes_what_the_bundling_rule_reads(tmp_path):
    probe = load_example("examples/recipes/probe_alpha.py")
    out = tmp_path / "response.json"
    assert probe.main(["simdiff-small", "--alphas", "0,1", "--seeds", "2", "--seconds", "1", "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    calm, full = data["alphas"]["0.0"], data["alphas"]["1.0"]
    assert len(full["rho"]) == 2 * len(probe.JUMPS) and full["samples"] == 2 * len(probe.JUMPS) * 9
    assert calm["wind_mean"] == 0.0 and calm["wind_sign"] == 0.0  # the backbone ignores the wind exactly
    assert len(full["wind"]) == (len(probe.JUMPS) + 1) * len(probe.WINDS)  # the jumps' and a walk's
    assert set(full["wind_sign_by_prompt"]) == {*probe.JUMPS, probe.WALK}
    assert all(np.isfinite(v) for v in full["everyday_metrics"].values())
    assert 0.0 <= full["jitter_ratio"] <= 1.0 and full["acceleration"] > 0.0
    bundle = _bundle_module()
    assert bundle.meets_response(calm) is False
    assert isinstance(bundle.meets_response(full), bool)


def test_penetration_breakdown_reports_per_joint_shares_that_add_up(tmp_path, capsys):
    from tests.evaluation.conftest import write_library

    recipe = load_example("examples/recipes/penetration_breakdown.py")
    data = write_library(tmp_path / "library", {"test": 3})
    out = tmp_path / "pen.json"
    assert recipe.main(["simdiff-small", "--data", str(data), "--samples", "2", "--alphas", "0,1",
                        "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["samples"] == 2 and set(result["alphas"]) == {"0.0", "1.0"}
    for row in result["alphas"].values():
        assert sum(v["penetration"] for v in row["by_joint"].values()) == pytest.approx(row["penetration"])
        assert all(w["penetration"] > 0 for w in row["worst"])
    assert "| lowest joint | frames | penetration mm |" in capsys.readouterr().out
    assert recipe.main(["simdiff-small", "--data", str(data), "--alphas", "one"]) == 2
    assert recipe.main(["simdiff-small", "--data", str(tmp_path / "missing")]) == 2
    assert "penetration_breakdown:" in capsys.readouterr().err


def test_bundle_binary_writes_an_adapter_only_model_on_the_named_backbone(tmp_path):
    from simdiff.generation import load_model
    from simdiff.model import save_checkpoint
    from tests.model.conftest import randomize_adapters, tiny_model

    stats = (np.zeros(263, np.float32), np.ones(263, np.float32))
    backbone = save_checkpoint(tmp_path / "default" / "model.pt", tiny_model(), stats=stats)
    trained = randomize_adapters(tiny_model(sim_encoder="categorical", num_classes=1, default_alpha=1.0))
    save_checkpoint(tmp_path / "run" / "binary_adapters" / "model.pt", trained, stats=stats, meta={"steps": 3})
    path = _bundle_module().bundle_binary(tmp_path / "run", tmp_path / "default-binary", backbone)
    loaded = load_model(path)
    assert loaded.checkpoint.kind == "adapters" and loaded.checkpoint.config.adapters.sim_encoder == "categorical"
    assert json.loads((path.parent / "model.json").read_text())["backbone"]["path"] == "../default/model.pt"
    assert "steps, final loss | 3," in (path.parent / "MODEL_CARD.md").read_text()

    assert _bundle_module().main(["--run", str(tmp_path / "none"), "--dest", str(tmp_path / "x"),
                                  "--binary-backbone", str(backbone)]) == 2  # a missing stage output: rc 2


def test_promote_swaps_the_adapters_and_keeps_the_binary_variant_loadable(tmp_path):
    import torch

    from simdiff.errors import CheckpointError
    from simdiff.generation import load_model
    from simdiff.model import save_checkpoint
    from tests.model.conftest import randomize_adapters, tiny_model

    bundle = _bundle_module()
    stats = (np.zeros(263, np.float32), np.ones(263, np.float32))
    dest, binary = tmp_path / "default", tmp_path / "default-binary"
    save_checkpoint(dest / "model.pt", tiny_model(), stats=stats,
                    meta={"data": "old", "version": "1", "backbone": "trained 9 min", "backbone_steps": 99})
    variant = randomize_adapters(tiny_model(sim_encoder="categorical", num_classes=1), seed=3)
    save_checkpoint(binary / "model.pt", variant, kind="adapters", stats=stats, backbone_path=dest / "model.pt")
    retrain = randomize_adapters(tiny_model(), seed=1)  # same backbone (same seed), new adapters
    save_checkpoint(tmp_path / "run" / "model.pt", retrain, stats=stats, meta={"steps": 7, "velocity_weight": 1.0},
                    default_guidance=1.5)
    (tmp_path / "run" / "loss.csv").write_text("step,loss\n1,0.5\n")

    assert bundle.main(["--promote", str(tmp_path / "run" / "model.pt"), "--dest", str(dest),
                        "--binary", str(binary), "--note", "new data", "--version", "2"]) == 0
    promoted = load_model(dest / "model.pt")
    up = next(iter(promoted.checkpoint.model.adapters.layers[0].values())).up.weight
    assert torch.equal(up, next(iter(retrain.adapters.layers[0].values())).up.weight)
    meta = promoted.checkpoint.meta
    assert meta["data"] == "new data" and meta["velocity_weight"] == 1.0 and meta["version"] == "2"
    assert meta["backbone"] == "trained 9 min" and meta["backbone_steps"] == 99  # the same backbone, still described
    assert (dest / "loss.csv").is_file()
    assert promoted.default_guidance == 1.5  # the retrain's own, not reset to MDM's by the re-save
    reloaded = load_model(binary / "model.pt")  # its SHA-256 reference now names the new file
    assert reloaded.checkpoint.config.adapters.sim_encoder == "categorical" and reloaded.default_guidance == 2.5

    val = tmp_path / "alpha_val"  # with the validation figures, the default alpha is chosen by the bundling rule
    val.mkdir()
    (val / "results.json").write_text(json.dumps({"table2": [row(0.0, 1.0, 0.8, 1.0, 1.0), row(0.7, 1.0, 0.8, 0.5, 0.5),
                                                             row(1.0, 1.0, 0.8, 0.9, 0.9)]}))
    (val / "response.json").write_text(json.dumps({"alphas": {"0.7": {"rho_mean": -0.92, "wind_sign": 0.96},
                                                              "1.0": {"rho_mean": -0.95, "wind_sign": 0.96}}}))
    bundle.promote(tmp_path / "run" / "model.pt", dest, binary, alpha_val=val)
    assert load_model(dest / "model.pt").checkpoint.config.adapters.default_alpha == 0.7
    assert load_model(binary / "model.pt").checkpoint.kind == "adapters"

    with pytest.raises(SystemExit):  # the promote-only flags without --promote are refused, not ignored
        bundle.main(["--run", str(tmp_path / "run"), "--dest", str(dest), "--alpha-val", str(tmp_path)])
    assert bundle.main(["--promote", str(tmp_path / "missing.pt"), "--dest", str(dest)]) == 2  # named, rc 2

    other = tiny_model(seed=5)  # another backbone: refused, and nothing is written
    save_checkpoint(tmp_path / "other" / "model.pt", other, stats=stats)
    before = (dest / "model.pt").read_bytes()
    with pytest.raises(CheckpointError, match="backbone tensor"):
        bundle.promote(tmp_path / "other" / "model.pt", dest, binary)
    assert (dest / "model.pt").read_bytes() == before


def test_bundle_chooses_the_alpha_and_describes_a_merged_adapter_dataset(tmp_path):
    from simdiff.generation import load_model
    from simdiff.model import save_checkpoint
    from tests.model.conftest import randomize_adapters, tiny_model

    run, data = tmp_path / "run", tmp_path / "aug_all"
    stats = (np.zeros(263, np.float32), np.ones(263, np.float32))
    save_checkpoint(run / "adapters" / "model.pt", randomize_adapters(tiny_model()), stats=stats,
                    meta={"steps": 5, "dataset": str(data)})
    (run / "alpha_val").mkdir(parents=True)
    (run / "alpha_val" / "results.json").write_text(json.dumps({"table2": [
        row(0.0, 1.0, 0.8, 1.0, 1.0), row(0.5, 1.0, 0.8, 0.2, 0.2), row(1.0, 1.0, 0.8, 0.5, 0.5)]}))
    data.mkdir()  # no augment.json in the run: the adapters' dataset is a `simdiff-dataset merge`
    (data / "merge.json").write_text(json.dumps({"clips": {"train": 12, "val": 0, "test": 0},
                                                 "sources": ["datasets/a", "datasets/b"]}))
    path = _bundle_module().bundle(run, tmp_path / "dest")
    loaded = load_model(path)
    assert loaded.default_alpha == 0.5 and loaded.checkpoint.meta["augmented_pairs"] == 12
    card = (path.parent / "MODEL_CARD.md").read_text()
    assert f"| adapter data | `{data}`: 12 train clips, merged from `datasets/a`, `datasets/b` |" in card
