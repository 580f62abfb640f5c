"""The quick evaluation protocol end to end on a tiny model and the tiny captioned library: the report, its
tables and plots, finite numbers; the generator's pairing and ordering; the CLI's refusals."""
from __future__ import annotations

import copy
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from simdiff.errors import ConfigError
from simdiff.evaluation.parallel import usable_cores
from simdiff.evaluation.protocol import EvalConfig, EvalResults, Generator, measure_response, run_evaluation
from simdiff.evaluation.report import REPORT_FILE, RESULTS_FILE, write_report

ALPHAS = (0.1, 1.0)
pytestmark = pytest.mark.usefixtures("one_thread")


CONFIG = EvalConfig.quick(physdiff_samples=1, tracked_samples=1, alphas=ALPHAS, response_seeds=2, chunk=32,
                          first_sample=False)


@pytest.fixture(scope="module")
def report(tiny_model, tiny_library, tmp_path_factory):
    results = run_evaluation(tiny_model, tiny_library, CONFIG)
    out = tmp_path_factory.mktemp("report")
    return results, write_report(results, out, command="simdiff-eval --quick (test)")


def _finite(x) -> bool:
    return x is not None and math.isfinite(x)


def test_report_has_every_section_and_plot(report):
    results, path = report
    assert path.name == REPORT_FILE and path.is_file()
    text = path.read_text()
    for heading in ("## Targets", "## Table 1 analogue", "## Table 2 analogue: adapter scale",
                    "## Environment response", "## Inference time per sample (batch 1)"):
        assert heading in text
    assert results.machine["cpu"] in text.splitlines()[2]  # the CPU, beside the wall time: timings depend on it
    pngs = sorted(p.name for p in path.parent.glob("*.png"))
    assert pngs == ["alpha_sweep.png", "apex_vs_gravity.png", "drift_vs_wind.png", "inference_time.png",
                    "unseen_combination.png"]
    for name in pngs:
        assert f"]({name})" in text  # linked from the page
        with Image.open(path.parent / name) as img:
            assert img.format == "PNG" and img.size[0] >= 500
    data = json.loads((path.parent / RESULTS_FILE).read_text())
    assert [r["method"] for r in data["table1"]] == ["ground truth", "backbone", "physdiff", "simdiff"]


def test_table1_rows_carry_finite_numbers_and_the_papers_rows(report):
    results, path = report
    rows = {(r.method, r.sampler): r for r in results.table1}
    assert set(rows) == {("ground truth", None), ("backbone", "ddim50"), ("physdiff", "ddim50"),
                         ("simdiff", "ddim50")}
    for key, row in rows.items():
        assert all(_finite(v) for v in row.physics.values()), key
        assert row.tracked is not None and row.tracked_n == 1
        if key[0] == "physdiff":  # one sample: no R-precision batch of 32, said so in the row
            assert row.text is None and "need 32" in row.note
        else:
            assert set(row.text) == {"r_precision_top3", "mm_dist", "fid", "diversity"}
            assert all(_finite(e.mean) for e in row.text.values()), key
            assert 0.0 <= row.text["r_precision_top3"].mean <= 1.0
    assert rows[("simdiff", "ddim50")].alpha == pytest.approx(0.1)  # the checkpoint's default alpha
    table = path.read_text().split("## Table 1 analogue")[1].split("## Table 2")[0]
    ours = [line for line in table.splitlines() if line.startswith("| ") and not line.startswith("| *")]
    quoted = [line for line in table.splitlines() if line.startswith("| *paper")]
    assert [line.split(" | ")[0] for line in ours[1:]] == ["| Ground truth", "| Backbone (alpha 0)", "| PhysDiff",
                                                           "| SimDiff"]
    assert len(quoted) == 4 and "*0.7386*" in table  # SimDiff w/ DDIM, the paper's R-precision top-3


def test_table2_sweeps_alpha_with_the_backbone_first(report):
    results, path = report
    assert [r.alpha for r in results.table2] == [0.0, *ALPHAS]
    assert all(_finite(r.text["fid"].mean) and _finite(r.physics["sliding"]) for r in results.table2)
    # alpha 0 is the backbone: the same samples as Table 1's backbone row (same draws, same noise)
    assert results.table2[0].physics == pytest.approx(results.table1[1].physics)
    assert "*paper alpha 0.1*" in path.read_text()


def test_environment_response_and_timing_are_complete_and_finite(report):
    results, _ = report
    resp = results.response
    [grav] = resp["gravity"].values()
    assert np.asarray(grav["apex"]).shape == (5, 2)  # gravities x seeds
    assert np.isfinite(grav["apex"]).all() and np.isfinite(grav["flight"]).all()
    [wind] = resp["wind"].values()
    assert np.asarray(wind["x"]["drift"]).shape == (2, 2) and wind["samples_at_strongest"] == 8
    assert 0.0 <= wind["sign_agreement"] <= 1.0
    assert len(resp["unseen"]["apex_gain"]) == 2
    timing = results.timing
    for sampler in ("ddim50", "ddpm1000"):
        t = timing["per_sample_s"][sampler]
        assert all(_finite(t[m]) and t[m] > 0 for m in ("backbone", "simdiff", "physdiff"))
        assert _finite(timing["ratios"][sampler]["physdiff/simdiff"])
    # every method timed on the same cores, all of them, and the caller's torch threads given back afterwards
    assert timing["torch_threads"] == timing["physics_threads"] == usable_cores()
    assert torch.get_num_threads() == 1
    # ddpm1000 is extrapolated from the steps timed (quick: 5), and PhysDiff there adds the measured projections;
    # exact arithmetic, not a timing (one repeat on a loaded machine may time 5 steps faster or slower than 50)
    k, per = timing["ddpm_steps_timed"], timing["per_sample_s"]["ddpm1000"]
    assert per["backbone"] == pytest.approx(float(np.median(timing["raw_s"][f"backbone ddpm:{k}"])) * 1000 / k)
    assert per["physdiff"] == pytest.approx(per["backbone"] + timing["projection_s_per_sample"])


def test_the_response_alone_equals_the_reports_section(report, tiny_model, tiny_library):
    """measure_response (compare_response.py's minute) gives the numbers the full report prints, seed for seed."""
    results, _ = report
    assert measure_response(tiny_model, tiny_library, CONFIG) == results.response
    with pytest.raises(ConfigError, match="workers"):
        measure_response(tiny_model, tiny_library, CONFIG, workers=0)


def test_results_json_round_trips_to_the_same_page(report, tmp_path):
    from simdiff.evaluation.protocol import EvalResults

    results, path = report
    again = EvalResults.from_dict(json.loads((path.parent / RESULTS_FILE).read_text()))
    assert again.config == results.config
    page = write_report(again, tmp_path, command="simdiff-eval --quick (test)").read_text()
    assert page == path.read_text()


def test_the_page_names_its_evaluator_and_warns_of_a_split_smaller_than_a_draw(report, tmp_path):
    import dataclasses

    results, path = report
    page = path.read_text()
    assert "the bundled text-motion evaluator" in page and results.data["evaluator"] == "bundled"
    assert "entries repeat" not in page  # the tiny library's test split holds a full draw
    small = dataclasses.replace(results, data={**results.data, "entries": 2, "evaluator": "/t2m/finest.tar"})
    page = write_report(small, tmp_path).read_text()
    assert "(2 captioned entries); **fewer than the 32 samples a replication draws, so entries repeat" in page
    assert "the evaluator `/t2m/finest.tar`" in page and "the bundled text-motion evaluator" not in page


def test_a_timing_where_simdiff_beats_its_own_backbone_proves_no_speed_target(report):
    """SimDiff runs the backbone's network plus adapters: timed faster than the backbone, the machine was busier
    while the backbone ran, and neither a met nor a missed verdict may come of it."""
    from simdiff.evaluation.report import targets

    results, _ = report
    disturbed = copy.deepcopy(results)
    per = disturbed.timing["per_sample_s"]
    per["ddpm1000"]["backbone"] = per["ddpm1000"]["simdiff"] * 1.3
    per["ddim50"]["simdiff"] = per["ddim50"]["backbone"] * 1.2
    verdicts = {name: (ok, cause) for name, _, ok, cause in targets(disturbed)}
    ok, cause = verdicts["PhysDiff / SimDiff sampling time >= 2 at ddpm1000"]
    assert ok is None and cause.startswith("timing disturbed") and "0.77x" in cause
    assert verdicts["PhysDiff / SimDiff sampling time >= 10 at ddim50"][0] is not None  # its own timing is sound


def test_a_quality_miss_names_each_bound_it_misses_and_one_sample_of_r_precision_as_resolution(report):
    """The gap column says which bound failed with both values; with 32 samples one sample weighs 0.031 in
    R-precision, more than the 0.03 bound, and the gap says the row cannot resolve it."""
    from simdiff.evaluation.protocol import Row
    from simdiff.evaluation.report import targets

    results, _ = report
    case = copy.deepcopy(results)
    base = next(r for r in case.table1 if r.method == "backbone")
    sim = next(i for i, r in enumerate(case.table1) if r.method == "simdiff")
    one_down = dataclasses.replace(base.text["r_precision_top3"], mean=base.text["r_precision_top3"].mean - 1 / 32)
    case.table1[sim] = dataclasses.replace(
        case.table1[sim], physics={**base.physics, "sliding": base.physics["sliding"] * 0.1},
        text={**base.text, "r_precision_top3": one_down}, samples=32, replications=1)
    (name, measured, ok, cause), = [t for t in targets(case) if t[0].startswith("SimDiff vs backbone")]
    assert ok is False and "R-prec -0.031" in measured
    assert cause.startswith("penetration ") and "vs the backbone's" in cause  # penetration x1 misses 1/3
    assert "(1 of 32 samples): one sample weighs 0.031, more than the 0.03 bound" in cause
    assert "sliding" not in cause and "FID" not in cause  # met bounds are not named
    wide = dataclasses.replace(case.table1[sim], samples=64, replications=3)
    case.table1[sim] = wide  # 1/192 per sample: the same shortfall is now a measured one
    cause = [t for t in targets(case) if t[0].startswith("SimDiff vs backbone")][0][3]
    assert "R-precision -0.031" in cause and "cannot resolve" not in cause
    assert isinstance(wide, Row)


def test_a_fid_miss_under_the_ground_truths_own_fid_is_said_to_be_unresolved(report):
    """Two draws of real motions differ by the ground-truth row's FID at that size: a SimDiff FID above 1.2x the
    backbone's but no higher than that, from no more samples, cannot resolve the bound, and the gap says so."""
    from simdiff.evaluation.report import targets
    from simdiff.evaluation.text_motion import Estimate

    results, _ = report
    case = copy.deepcopy(results)
    rows = {r.method: i for i, r in enumerate(case.table1)}
    base, truth = case.table1[rows["backbone"]], case.table1[rows["ground truth"]]
    fid = lambda mean, conf=0.0, n=1: Estimate(mean, conf, n)
    case.table1[rows["ground truth"]] = dataclasses.replace(truth, text={**truth.text, "fid": fid(14.0, 9.0, 3)},
                                                            samples=64, replications=3)
    case.table1[rows["backbone"]] = dataclasses.replace(base, text={**base.text, "fid": fid(6.0)})

    def gap(sim_fid: float, samples: int) -> str:
        clean = {**base.physics, "sliding": 0.0, "penetration": 0.0}  # the floor bounds met: only FID can miss
        case.table1[rows["simdiff"]] = dataclasses.replace(case.table1[rows["simdiff"]], physics=clean,
                                                           samples=samples, replications=1,
                                                           text={**base.text, "fid": fid(sim_fid)})
        return [t for t in targets(case) if t[0].startswith("SimDiff vs backbone")][0][3]

    assert gap(13.0, 32) == ("FID 13.0 vs the backbone's 6.0 (32 x 1 samples), both under the ground truth's own "
                             "14.0 ± 9.0 (64 x 3): at this size FID cannot resolve the bound")
    assert gap(15.0, 32) == "FID 15.0 vs the backbone's 6.0"  # above the floor: a measured miss
    assert gap(13.0, 256) == "FID 13.0 vs the backbone's 6.0"  # more samples than the floor's: not comparable


def test_a_wind_miss_names_the_settings_that_miss_and_tells_a_wrong_sign_from_outliers(report):
    """The cause of a wind miss is read from the drifts: the settings with samples against the wind, and whether
    most of a setting's seeds are (a wrong-signed response) or a few (outliers beside a right-signed median)."""
    from simdiff.evaluation.report import targets

    results, _ = report
    case = copy.deepcopy(results)
    [(prompt, wind)] = case.response["wind"].items()
    s = wind["strongest"]
    wind["x"] = {"winds": [-s, s], "drift": [[-0.3, -0.2, -0.4], [0.2, -1.5, 0.3]]}  # +x: one outlier
    wind["y"] = {"winds": [-s, s], "drift": [[0.4, 0.6, -0.1], [0.5, 0.4, 0.6]]}  # -y: two of three wrong
    wind["samples_at_strongest"], wind["sign_agreement"] = 12, 9 / 12
    (name, measured, ok, cause), = [t for t in targets(case) if t[0].startswith("drift follows")]
    assert ok is False and measured == "75% of 12 samples"
    assert f"w_x -{s:g} N" not in cause and f"w_y +{s:g} N" not in cause  # settings with no miss are not named
    assert f"w_x +{s:g} N: 1 of 3 drift against the wind (down to -1.50 m; outliers: the median is +0.20 m" in cause
    assert (f"w_y -{s:g} N (against the first frame's facing): 2 of 3 drift against the wind (down to -0.60 m; "
            "the response has the wrong sign there)") in cause


def test_a_backbone_without_floor_artefacts_is_not_divided_by(report):
    """A backbone with no penetration (below the tables' 0.001 mm) gives no ratio: SimDiff meets that bound only
    with none either, and a miss says the adapters added it."""
    from simdiff.evaluation.report import targets

    results, _ = report
    case = copy.deepcopy(results)
    base = next(i for i, r in enumerate(case.table1) if r.method == "backbone")
    sim = next(i for i, r in enumerate(case.table1) if r.method == "simdiff")
    case.table1[base] = dataclasses.replace(case.table1[base], physics={**case.table1[base].physics,
                                                                        "penetration": 0.0, "sliding": 1.0})
    clean = {**case.table1[base].physics, "penetration": 0.0, "sliding": 0.1}
    case.table1[sim] = dataclasses.replace(case.table1[sim], physics=clean, text=case.table1[base].text)
    verdict = lambda: [t for t in targets(case) if t[0].startswith("SimDiff vs backbone")][0]
    _, measured, ok, _ = verdict()
    assert ok is True and "penetration 0.000 mm (the backbone's 0.000: none to remove)" in measured
    assert "sliding x0.10" in measured
    case.table1[sim] = dataclasses.replace(case.table1[sim], physics={**clean, "penetration": 0.007})
    _, measured, ok, cause = verdict()
    assert ok is False and "x" not in measured.split(",")[0]  # "penetration 0.007 mm (...)", never "x7e9"
    assert cause == ("penetration 0.007 mm vs the backbone's 0.000 mm: the adapters add floor contact artefacts "
                     f"the backbone does not have at this alpha ({case.table1[sim].alpha:g}); see Table 2 for other "
                     "scales")


def test_generator_pairs_noise_and_keeps_input_order(tiny_model):
    gen = Generator(tiny_model, chunk=2)
    prompts = ["a person walks forward.", "a person jumps up high.", "a person squats twice."]
    lengths = [48, 20, 36]
    a, _ = gen.run_set(prompts, lengths, "ddim:5", 0.0, seed=3)
    b, _ = gen.run_set(prompts, lengths, "ddim:5", 0.0, seed=3)
    c, _ = gen.run_set(prompts, lengths, "ddim:5", 1.0, seed=3)
    assert [f.shape for f in a] == [(48, 263), (20, 263), (36, 263)]
    for x, y, z in zip(a, b, c):
        np.testing.assert_array_equal(x, y)  # same seed, same samples
        assert not np.allclose(x, z)  # alpha 1 with non-zero adapters changes them
    # alpha 0 with a physics condition is the backbone alone: gravity cannot matter
    d, _, _ = gen.run_chunk(prompts[:1], [20], "ddim:5", 0.0, seed=1, gravity=-1.62)
    e, _, _ = gen.run_chunk(prompts[:1], [20], "ddim:5", 0.0, seed=1, gravity=-20.0)
    np.testing.assert_array_equal(d[0], e[0])


def test_a_physdiff_set_goes_on_from_the_plain_chain_of_the_same_draws_with_the_same_result(tiny_model):
    prompts, lengths = ["a person jumps up high."], [20]
    alone = Generator(tiny_model, chunk=1)
    whole, _ = alone.run_set(prompts, lengths, "ddim:6", 0.0, seed=2, physdiff="fast")
    gen = Generator(tiny_model, chunk=1)
    plain, _ = gen.set_chunks(prompts, lengths, "ddim:6", 0.0, seed=2)
    projected, _ = gen.set_chunks(prompts, lengths, "ddim:6", 0.0, seed=2, physdiff="fast")
    other, _ = gen.set_chunks(prompts, lengths, "ddim:6", 0.0, seed=3, physdiff="fast")
    (kept,), (resumed,), (whole_other,) = gen.sample_sets([plain, projected, other])
    assert resumed.shared_steps == 2 and kept.kept is None  # End4/Space1 of ddim:6 starts at index 3
    np.testing.assert_array_equal(resumed.features[0], whole[0])
    assert resumed.wall_s > resumed.projection_s  # the shared steps' seconds still count
    assert gen.projections == 2 * alone.projections == 8
    # another seed has no plain chain of its draws here and runs whole
    assert whole_other.shared_steps == 0 and not np.array_equal(whole_other.features[0], whole[0])


def test_config_refuses_bad_sizes():
    with pytest.raises(ConfigError, match="multiples of 32"):
        EvalConfig(samples=40)
    with pytest.raises(ConfigError, match="samplers"):
        EvalConfig(samplers=("ddim25",))
    with pytest.raises(ConfigError, match="timing_threads"):
        EvalConfig(timing_threads=-1)
    with pytest.raises(ConfigError, match="guidance: expected a finite number or None"):
        EvalConfig(guidance=float("nan"))
    assert EvalConfig().guidance is None and EvalConfig(guidance=1.5).guidance == 1.5


def test_cli_help_and_usage_errors(capsys, tmp_path):
    from simdiff.cli.eval import main

    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0 and "simdiff-eval --quick" in capsys.readouterr().out
    assert main(["--quick", "--samples", "40", "--out", "unused"]) == 2
    assert "multiples of 32" in capsys.readouterr().err
    for flag, value in (("--workers", "0"), ("--threads", "two")):
        with pytest.raises(SystemExit) as exc:
            main(["--quick", flag, value, "--out", "unused"])
        assert exc.value.code == 2 and f"{flag}: expected an integer >= 1, got '{value}'" in capsys.readouterr().err
    # The bundled default is continuous: refused as the variant, in one line, before anything is measured.
    assert main(["--quick", "--categorical", "simdiff-small", "--out", str(tmp_path / "eval")]) == 2
    assert ("simdiff-small has continuous adapters; expected a categorical (binary-setting) model such as "
            "simdiff-small-binary") in capsys.readouterr().err
    assert not (tmp_path / "eval").exists()


def test_the_bundled_default_is_evaluated_beside_its_binary_variant_unless_told_otherwise():
    from simdiff.cli.eval import categorical_model
    from simdiff.model_registry import DEFAULT_CATEGORICAL, available_models

    assert DEFAULT_CATEGORICAL in available_models()  # bundled beside the default
    assert categorical_model(None, None) == DEFAULT_CATEGORICAL
    assert categorical_model("runs/adapters/model.pt", None) is None  # another model: its own variant, if any
    assert categorical_model(None, "none") is None and categorical_model(None, "NONE") is None
    assert categorical_model("simdiff-small", "runs/binary/model.pt") == "runs/binary/model.pt"


def test_full_and_quick_configs_are_plain_data():
    """Every field is data: a field named like a classmethod once took the method as its default, and the full
    report then failed to serialise its configuration after an hour of measuring."""
    from simdiff.evaluation.report import _jsonable

    for cfg, quick in ((EvalConfig.full(), False), (EvalConfig.quick(), True), (EvalConfig(), False)):
        assert cfg.quick_mode is quick
        assert not any(callable(v) for v in dataclasses.asdict(cfg).values())
        assert json.loads(json.dumps(_jsonable(cfg)))["quick_mode"] is quick


def test_results_json_is_written_before_the_page_and_reads_the_old_key(report, tmp_path, monkeypatch):
    from simdiff.evaluation import report as report_module
    from simdiff.evaluation.protocol import EvalResults

    results, _ = report
    def broken(*args, **kwargs):
        raise RuntimeError("plotting failed")
    monkeypatch.setattr(report_module, "plot_timing", broken)
    with pytest.raises(RuntimeError, match="plotting failed"):
        write_report(results, tmp_path, command="simdiff-eval --quick (test)")
    data = json.loads((tmp_path / RESULTS_FILE).read_text())
    assert EvalResults.from_dict(data).config == results.config
    data["config"]["quick"] = data["config"].pop("quick_mode")  # a results.json from before the rename
    assert EvalResults.from_dict(data).config.quick_mode is True


def test_an_interrupted_run_resumes_from_its_parts(tiny_model, tiny_library, tmp_path):
    """Every finished row and section is kept as it completes; --resume measures only what is missing, and
    gives the same results; parts of another evaluation are refused."""
    config = EvalConfig.quick(physdiff_samples=1, tracked_samples=0, alphas=(0.5,), response_seeds=2, chunk=32,
                              first_sample=False)
    parts = tmp_path / ".partial"
    first = run_evaluation(tiny_model, tiny_library, config, parts=parts)
    kept = sorted(p.name for p in parts.glob("*.pkl"))
    assert any(n.startswith("row_simdiff") for n in kept) and "section_timing.pkl" in kept
    # as if stopped during Table 2: its last row and everything after are missing
    for name in ("section_table2.pkl", "section_response.pkl", "section_timing.pkl"):
        (parts / name).unlink()
    (parts / "row_simdiff_ddim50_0.5_32x1_untracked.pkl").unlink()
    (parts / "row_simdiff_ddim50_0.5_32x1_untracked_sampled.pkl").unlink()
    messages: list[str] = []
    again = run_evaluation(tiny_model, tiny_library, config, progress=messages.append, parts=parts, resume=True)
    measured = [m for m in messages if m.startswith("table:") and m.endswith(": done")]
    assert measured == ["table: simdiff ddim50 alpha=0.5: done"]
    assert again.to_dict()["table1"] == first.to_dict()["table1"]
    assert [r.physics for r in again.table2] == [r.physics for r in first.table2]  # same noise, same motions
    with pytest.raises(ConfigError, match="another evaluation"):
        run_evaluation(tiny_model, tiny_library, dataclasses.replace(config, seed=1), parts=parts, resume=True)


def test_a_row_sampled_before_an_interruption_runs_only_its_tracked_rate_on_resume(tiny_model, tiny_library,
                                                                                  tmp_path):
    config = EvalConfig.quick(physdiff_samples=1, tracked_samples=1, alphas=(0.5,), response_seeds=2, chunk=32,
                              first_sample=False)
    parts = tmp_path / ".partial"
    first = run_evaluation(tiny_model, tiny_library, config, parts=parts)
    done, = parts.glob("row_simdiff_ddim50_*_32x1.pkl")  # Table 1's SimDiff row (tracked)
    for name in ("section_table1.pkl", "section_table2.pkl", "section_response.pkl", "section_timing.pkl"):
        (parts / name).unlink()
    done.unlink()  # as if stopped while its tracked-rate projection ran: its samples are kept
    messages: list[str] = []
    again = run_evaluation(tiny_model, tiny_library, config, progress=messages.append, parts=parts, resume=True)
    label = f"table: simdiff ddim50 alpha={first.table1[-1].alpha}"
    assert f"{label}: sampled earlier, kept" in messages and f"{label}: done" in messages
    assert f"{label}: sampled" not in messages and first.table1[-1].tracked_n == 1
    assert again.to_dict()["table1"] == first.to_dict()["table1"]


def test_a_categorical_model_gets_no_environment_response(tiny_library, tmp_path):
    """The binary setting's one class means "tracked under Earth": gravity and wind reach no input, so the
    response section says so instead of plotting samples that cannot differ."""
    import torch

    from simdiff.generation import load_model
    from simdiff.model import AdapterConfig, BackboneConfig, SimDiffModel, save_checkpoint

    cfg = BackboneConfig(latent_dim=32, ff_size=64, num_layers=1, num_heads=2, text_encoder="all-minilm-l6-v2",
                         text_dim=384, pos_embed_max_len=1001)
    torch.manual_seed(0)
    model = SimDiffModel(cfg, AdapterConfig(sim_encoder="categorical", num_classes=1, default_alpha=1.0)).eval()
    stats = (np.load(tiny_library / "Mean.npy"), np.load(tiny_library / "Std.npy"))
    loaded = load_model(save_checkpoint(tmp_path / "binary" / "model.pt", model, stats=stats))
    assert measure_response(loaded, tiny_library, EvalConfig.quick(response_seeds=1)) == {
        "skipped": "a categorical (binary setting) model: its one class is 'tracked under Earth', gravity and wind "
                   "are not inputs"}


# ------------------------------------------------------------------------------------------- the categorical rows

@pytest.fixture(scope="module")
def with_categorical(tiny_model, tiny_categorical, tiny_library, tmp_path_factory):
    config = EvalConfig.quick(physdiff_samples=1, tracked_samples=1, alphas=ALPHAS, response_seeds=2,
                              chunk=32, first_sample=False)
    results = run_evaluation(tiny_model, tiny_library, config, categorical=tiny_categorical)
    return results, write_report(results, tmp_path_factory.mktemp("report"), command="simdiff-eval (test)")


def test_the_categorical_variant_joins_table1_on_the_same_draws(report, with_categorical):
    """Its rows come after the model's, at its own default alpha; every other row is the one-model run's, bit
    for bit (adding a variant changes no draw, crop or noise), and so are Table 2 and the response."""
    alone, _ = report
    results, _ = with_categorical
    assert [(r.method, r.variant) for r in results.table1] == [
        ("ground truth", None), ("backbone", None), ("physdiff", None), ("simdiff", None),
        ("simdiff", "categorical")]
    variant = results.table1[-1]
    assert variant.alpha == 1.0 and variant.tracked_n == 1 and set(variant.text) == set(alone.table1[-1].text)
    assert variant.physics != results.table1[-2].physics  # its own adapters, not the continuous model's
    strip = lambda rows: [dataclasses.replace(r, wall_s=0.0) for r in rows]  # noqa: E731
    assert strip(results.table1[:-1]) == strip(alone.table1)
    assert strip(results.table2) == strip(alone.table2) and results.response == alone.response
    assert results.categorical["name"] == "tiny-binary" and results.categorical["adapters"]["sim_encoder"] == \
        "categorical"


def test_a_variant_chunk_samples_as_that_model_would_on_its_own(tiny_model, tiny_categorical):
    prompts, lengths = ["a person walks forward.", "a person jumps up high."], [30, 24]
    alone, _ = Generator(tiny_categorical, chunk=1).run_set(prompts, lengths, "ddim:5", 1.0, seed=4)
    gen = Generator(tiny_model, chunk=1, variants={"categorical": tiny_categorical})
    chunks, where = gen.set_chunks(prompts, lengths, "ddim:5", 1.0, seed=4, variant="categorical")
    beside = gen.in_input_order(where, gen.run_chunks(chunks))
    for a, b in zip(alone, beside):
        np.testing.assert_array_equal(a, b)
    main, _ = gen.run_set(prompts, lengths, "ddim:5", 1.0, seed=4)
    assert not np.array_equal(main[0], beside[0])
    with pytest.raises(ConfigError, match="variant 'other'"):
        gen.model("other")


def test_the_report_names_the_variant_and_judges_it_against_the_backbone(with_categorical, tmp_path):
    results, path = with_categorical
    text = path.read_text()
    table = text.split("## Table 1 analogue")[1].split("## Table 2")[0]
    assert "`tiny-binary`, the binary setting's variant" in table
    ours = [line for line in table.splitlines() if line.startswith("| SimDiff")]
    assert [line.split(" | ")[0] for line in ours] == ["| SimDiff", "| SimDiff (categorical)"]
    assert table.count("*paper (HumanML3D, binary setting)*") == 2  # the paper's Table 1 SimDiff, beside both
    verdicts = [line for line in text.split("## Targets")[1].split("## Table 1")[0].splitlines()
                if line.startswith("| SimDiff categorical (tiny-binary) vs backbone (ddim50)")]
    assert len(verdicts) == 1 and "penetration x" in verdicts[0]
    again = EvalResults.from_dict(json.loads((path.parent / RESULTS_FILE).read_text()))
    assert again.categorical == json.loads(json.dumps(results.categorical))  # JSON's lists for tuples
    assert again.table1[-1].variant == "categorical"
    assert write_report(again, tmp_path).read_text().split("## Targets")[1] == text.split("## Targets")[1]


def test_only_a_categorical_model_can_be_the_variant(tiny_model, tiny_categorical, tiny_library):
    with pytest.raises(ConfigError, match="tiny has continuous adapters; expected a categorical"):
        run_evaluation(tiny_categorical, tiny_library, EvalConfig.quick(), categorical=tiny_model)
    with pytest.raises(ConfigError, match="tiny-binary is itself categorical"):
        run_evaluation(tiny_categorical, tiny_library, EvalConfig.quick(), categorical=tiny_categorical)


def test_cli_model_without_stats_takes_them_from_the_option_or_the_data(tmp_path):
    import argparse
    import logging

    from simdiff.cli.eval import _model
    from tests.model.conftest import write_official

    path, _ = write_official(tmp_path)
    data, given = tmp_path / "data", tmp_path / "given"
    for folder, std in ((data, 3.0), (given, 4.0)):
        folder.mkdir()
        np.save(folder / "Mean.npy", np.zeros(263, np.float32))
        np.save(folder / "Std.npy", np.full(263, std, np.float32))
    log = logging.getLogger("test")
    args = argparse.Namespace(model=str(path), stats_dir=None, data=str(data))
    assert float(_model(args, log).checkpoint.std[0]) == 3.0  # MDM normalises with the dataset's stats
    args.stats_dir = str(given)
    assert float(_model(args, log).checkpoint.std[0]) == 4.0
    from simdiff.errors import MissingAssetError

    with pytest.raises(MissingAssetError, match="normalisation stats"):
        _model(argparse.Namespace(model=str(path), stats_dir=None, data=str(tmp_path / "none")), log)


def test_a_missing_timing_ratio_reads_n_a():
    from simdiff.evaluation.report import _timing_md

    timing = {"per_sample_s": {"ddim50": {"backbone": 1.0, "simdiff": None, "physdiff": 12.0}},
              "ratios": {"ddim50": {"physdiff/simdiff": None, "simdiff/backbone": None}}}
    row = _timing_md(timing)[-1]
    assert "**n/a** | n/a |" in row and "n/ax" not in row


def test_cli_says_how_to_make_the_default_data(tmp_path, capsys):
    from simdiff.cli.eval import main

    assert main(["--quick", "--data", str(tmp_path / "datasets" / "library"), "--out", str(tmp_path / "r")]) == 2
    assert "simdiff-dataset library --out" in capsys.readouterr().err
