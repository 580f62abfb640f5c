"""simdiff.pipeline.run and simdiff-export: the one code path behind the daemon and the batch CLI, end to end
with the real generator (a tiny untrained checkpoint), the real exporters and files read back."""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from simdiff import pipeline
from simdiff.cli import export as export_cli
from simdiff.errors import ConfigError
from tests.conftest import shared_path
from tests.watcher.tiny_model import NAME, write_tiny_model
from watcher.schema import parse_request

FAST = {"model": NAME, "verify": False, "sampler": "ddim:5", "frames": 30}


@pytest.fixture(scope="module")
def models(tmp_path_factory) -> Path:
    return write_tiny_model(tmp_path_factory.mktemp("models"), shared_path("humanml3d"))


def request(job_id: str = "job", **fields):
    return parse_request(json.dumps({"prompt": "a person jumps forward", **FAST, **fields}).encode(), job_id)


def test_run_generates_exports_and_describes_every_file(models, tmp_path):
    req = request(formats=["usd", "bvh"], gravity=-1.62, wind=[3, 0], seed=4)
    calls = []
    result = pipeline.run(req, tmp_path, lambda *a: calls.append(a), models_dir=models)
    assert sorted(o["path"] for o in result["outputs"]) == ["job.bvh", "job.usda"]
    for o in result["outputs"]:
        data = (tmp_path / o["path"]).read_bytes()
        assert o["bytes"] == len(data) and o["sha256"] == hashlib.sha256(data).hexdigest()
    assert result["request"] == req.to_dict() and result["request"]["wind"] == [3.0, 0.0]
    assert result["samples"][0]["frames"] == 30 and result["samples"][0]["meta"]["model"] == NAME
    assert result["verification"] is None and result["metrics"] is None
    # an untrained model's bones change length wildly: the BVH says so, and nothing else warns
    assert [w.split(":")[0] for w in result["warnings"]] == ["job.bvh"]
    assert set(result["timings"]) == {"generate_s", "verify_s", "export_s", "total_s"}
    assert result["versions"]["numpy"] == np.__version__
    stages = [c[0] for c in calls]
    assert stages[0] == "generate" and stages[-1] == "export" and ("generate", 5, 5) in calls
    json.dumps(result, allow_nan=False)  # JSON-ready as it is

    from exporters.bvh import read
    from pxr import Usd

    clip = read(tmp_path / "job.bvh")
    assert clip.values.shape[0] == 30 and abs(clip.frame_time - 1 / 20) < 1e-6
    stage = Usd.Stage.Open(str(tmp_path / "job.usda"))
    assert stage.GetEndTimeCode() - stage.GetStartTimeCode() == 29


def test_run_is_the_generator_plus_the_exporter_and_nothing_else(models, tmp_path):
    """Oracle: the pipeline's BVH equals generate() + write_bvh() called by hand with the request's values."""
    import exporters
    from simdiff.generation import generate

    req = request(formats=["bvh"], gravity=-3.7, wind=[-2, 1.5], seed=11, alpha=0.5, guidance=3.0, units="cm")
    pipeline.run(req, tmp_path / "a", models_dir=models)
    [motion] = generate("a person jumps forward", gravity=-3.7, wind=(-2, 1.5), alpha=0.5, seconds=1.5, seed=11,
                        sampler="ddim:5", guidance=3.0, model=models / NAME / "model.pt")
    exporters.write_bvh(motion, tmp_path / "b.bvh", scale=100.0)
    assert (tmp_path / "a" / "job.bvh").read_bytes() == (tmp_path / "b.bvh").read_bytes()
    other = request(formats=["bvh"], gravity=-9.81, wind=[-2, 1.5], seed=11, alpha=0.5, guidance=3.0, units="cm")
    pipeline.run(other, tmp_path / "c", models_dir=models)
    assert (tmp_path / "c" / "job.bvh").read_bytes() != (tmp_path / "b.bvh").read_bytes()  # gravity reaches it


def test_several_samples_get_numbered_files_that_say_which_sample_they_are(models, tmp_path):
    from pxr import Usd

    result = pipeline.run(request(formats=["bvh", "npz", "usd"], num_samples=3, name="take"), tmp_path,
                          models_dir=models)
    assert sorted(o["path"] for o in result["outputs"] if o["format"] == "bvh") == ["take_0.bvh", "take_1.bvh",
                                                                                   "take_2.bvh"]
    assert len({o["sha256"] for o in result["outputs"]}) == 9
    for k in range(3):  # one seed for all three: the index is what reproduces each
        with np.load(tmp_path / f"take_{k}.npz") as npz:
            assert list(npz["seed"]) == [0] and list(npz["sample"]) == [k, 3]
        stage = Usd.Stage.Open(str(tmp_path / f"take_{k}.usda"))
        custom = stage.GetRootLayer().customLayerData["simdiff"]
        assert custom["seed"] == "0" and custom["sample"] == f"{k} of 3"
    single = pipeline.run(request(formats=["npz"], name="one"), tmp_path / "one", models_dir=models)
    with np.load(tmp_path / "one" / single["outputs"][0]["path"]) as npz:
        assert npz["sample"].shape == (0,)


def test_an_environment_past_the_trained_ranges_is_delivered_with_its_warnings(models, tmp_path):
    """The request is valid (the simulator accepts g -30 and 12 N), so the job is done, and result.json says once,
    for all its samples, where the model extrapolated."""
    result = pipeline.run(request(formats=["npz"], gravity=-30, wind=[12, 0], num_samples=2), tmp_path,
                          models_dir=models)
    assert result["status"] == "done" and len(result["outputs"]) == 2
    assert [w.split(" is outside")[0] for w in result["warnings"]] == ["gravity -30 m/s^2", "wind w_x 12 N"]
    assert all(s["meta"]["warnings"] == result["warnings"] for s in result["samples"])


def test_unknown_model_name_lists_what_exists(models, tmp_path):
    with pytest.raises(ConfigError, match=r"unknown model 'nope'.*tiny-test"):
        pipeline.run(request(model="nope"), tmp_path, models_dir=models)


def test_write_result_is_atomic_json(tmp_path):
    path = pipeline.write_result(tmp_path, {"a": np.float32(1.5), "b": (1, 2), "c": float("nan")})
    assert json.loads(path.read_text()) == {"a": 1.5, "b": [1, 2], "c": None}
    assert [p.name for p in tmp_path.iterdir()] == ["result.json"]


def test_export_cli_runs_files_folders_and_jsonl_and_reports_failures(models, tmp_path, capsys):
    reqs = tmp_path / "reqs"
    reqs.mkdir()
    (reqs / "one.json").write_text(json.dumps({"prompt": "a person walks", **FAST, "formats": ["bvh"]}))
    (reqs / ".hidden.json").write_text("{}")
    (reqs / "bad.json").write_text(json.dumps({"prompt": "walk", "gravity": 7}))
    batch = tmp_path / "batch.jsonl"
    batch.write_text(json.dumps({"prompt": "a person waves", **FAST, "formats": ["bvh"]}) + "\n\n"
                     + json.dumps({"prompt": "a person sits", **FAST, "formats": ["bvh"], "name": "sit"}) + "\n")
    out = tmp_path / "out"
    code = export_cli.main([str(reqs), str(batch), "--out", str(out), "--models", str(models), "--seed", "2"])
    text = capsys.readouterr().out
    assert code == 1  # one job failed
    assert sorted(p.name for p in out.iterdir()) == ["batch-1", "one", "sit"]
    assert "bad" in text and "$.gravity" in text and "3 done, 1 failed" in text
    for job in ("one", "batch-1", "sit"):
        assert str(out / job) in text
        result = json.loads((out / job / "result.json").read_text())
        assert result["request"]["seed"] == 2  # the flag overrode every request
    # the CLI and pipeline.run are one code path: same request, same bytes
    direct = pipeline.run(request("one", prompt="a person walks", formats=["bvh"], seed=2), tmp_path / "d",
                          models_dir=models)
    assert json.loads((out / "one" / "result.json").read_text())["outputs"][0]["sha256"] == \
        direct["outputs"][0]["sha256"]


def test_export_cli_from_flags_and_refusing_to_overwrite(models, tmp_path, capsys):
    args = ["--prompt", "a person jumps", "--gravity", "-1.62", "--wind", "1,0", "--seconds", "1", "--formats",
            "bvh", "--no-verify", "--sampler", "ddim:5", "--model", NAME, "--models", str(models), "--out",
            str(tmp_path)]
    assert export_cli.main(args) == 0
    result = json.loads((tmp_path / "a-person-jumps" / "result.json").read_text())
    assert result["request"]["gravity"] == -1.62 and result["request"]["wind"] == [1.0, 0.0]
    assert result["request"]["frames"] == 20 and result["request"]["verify"] is False
    assert export_cli.main(args) == 1 and "--overwrite" in capsys.readouterr().out
    assert export_cli.main([*args, "--overwrite"]) == 0
    assert export_cli.main([]) == 2


def test_export_cli_no_verify_also_drops_simulated_exports(models, tmp_path, caplog):
    # examples/requests/earth_verify_sim.json asks for export_simulated, which needs the replay --no-verify skips.
    req = tmp_path / "sim.json"
    req.write_text(json.dumps({"prompt": "a person walks", **FAST, "formats": ["bvh"], "verify": True,
                               "export_simulated": True}))
    with caplog.at_level("WARNING", logger="simdiff.export"):
        assert export_cli.main([str(req), "--no-verify", "--out", str(tmp_path / "out"), "--models", str(models),
                                "--model", NAME]) == 0
    assert "sim: --no-verify: no simulated exports" in caplog.text
    result = json.loads((tmp_path / "out" / "sim" / "result.json").read_text())
    assert result["request"]["verify"] is False and result["request"]["export_simulated"] is False


def test_export_cli_names_prompts_without_ascii_words_apart():
    assert export_cli._slug("A person jumps!") == "a-person-jumps"
    ids = {export_cli._slug(p) for p in ("人がジャンプする", "人が歩く", "человек прыгает")}
    assert len(ids) == 3 and all(i.startswith("request-") and len(i) == 16 for i in ids)


def test_every_format_is_written_and_reads_back(models, tmp_path):
    req = request(formats=["usd", "usdc", "usdz", "bvh", "npz", "preview"], name="all", fps=30, up_axis="Z")
    result = pipeline.run(req, tmp_path, models_dir=models)
    assert sorted(o["path"] for o in result["outputs"]) == ["all.bvh", "all.gif", "all.npz", "all.usda", "all.usdc",
                                                           "all.usdz"]
    with np.load(tmp_path / "all.npz", allow_pickle=False) as npz:
        # 30 frames at 20 fps span 1.45 s: 44 frames at 30 fps
        assert npz["joints"].shape == (44, 22, 3) and float(npz["fps"]) == 30.0
        assert str(npz["text"]) == "a person jumps forward"
    from pxr import Usd, UsdGeom

    for name in ("all.usda", "all.usdc", "all.usdz"):
        stage = Usd.Stage.Open(str(tmp_path / name))
        assert UsdGeom.GetStageUpAxis(stage) == "Z" and stage.GetTimeCodesPerSecond() == 30
    from PIL import Image

    with Image.open(tmp_path / "all.gif") as gif:
        assert gif.n_frames >= 2


def test_a_bvh_that_cannot_hold_the_joints_says_how_far_off_it_is(tmp_path):
    """Mocap keeps its bone lengths: its BVH is within the bound, no warning. Stretching a forearm by 30% on every
    other frame (as a generated skeleton's bones stretch) moves its hand that far off in the BVH: a warning names
    the file; the USD keeps the joints exactly."""
    from simdiff import Motion

    walk = np.load(shared_path("mocap", "joints22", "cmu_02_01_joints22.npy"))[:24]
    req = parse_request(json.dumps({"prompt": "a person walks", "frames": 24, "verify": False,
                                    "formats": ["bvh", "usd"]}).encode(), "walk")
    result = pipeline.deliver(req, [Motion(joints=walk, seed=0)], tmp_path / "rigid")
    bvh = result["outputs"][0]
    assert bvh["format"] == "bvh" and bvh["max_joint_error_mm"] < pipeline.BVH_WARN_MM
    assert "max_joint_error_mm" not in result["outputs"][1] and result["warnings"] == []
    stretched = walk.copy()
    elbow, wrist = 19, 21  # right elbow and wrist (simdiff.skeleton order)
    stretched[::2, wrist] += 0.3 * (walk[::2, wrist] - walk[::2, elbow])
    result = pipeline.deliver(req, [Motion(joints=stretched, seed=0)], tmp_path / "stretched")
    error = result["outputs"][0]["max_joint_error_mm"]
    forearm = np.linalg.norm(walk[:, wrist] - walk[:, elbow], axis=-1)
    assert 0.1 * forearm.min() * 1000 < error < 0.3 * forearm.max() * 1000
    assert [w.split(":")[0] for w in result["warnings"]] == ["walk.bvh"] and f"{error:.0f} mm" in result["warnings"][0]


def test_verification_replays_real_mocap_in_mujoco_and_exports_the_simulation(tmp_path):
    """deliver() is run() after generation: a real walk, real MuJoCo under lunar gravity, the replay exported."""
    from simdiff import Motion

    walk = np.load(shared_path("mocap", "joints22", "cmu_02_01_joints22.npy"))[:24]
    req = parse_request(json.dumps({"prompt": "a person walks", "frames": 24, "gravity": -1.62, "verify": True,
                                    "export_simulated": True, "formats": ["npz"]}).encode(), "walk")
    calls = []
    result = pipeline.deliver(req, [Motion(joints=walk, text="walk", seed=0)], tmp_path, lambda *a: calls.append(a))
    assert [o["path"] for o in result["outputs"]] == ["walk.npz", "walk_sim.npz"]
    assert [o["motion"] for o in result["outputs"]] == ["generated", "simulated"]
    report = result["samples"][0]["verification"]
    assert report["simulated"] and report["environment"]["gravity"] == -1.62 and "joints" not in report
    assert result["verification"]["success"] == report["success"] and isinstance(report["tracked"], bool)
    summary = result["verification"]["summary"]
    assert summary.startswith(f"{int(report['tracked'])} of 1 performed in MuJoCo without a fall")
    assert f"{int(report['success'])} of 1 also kept every joint within 0.5 m" in summary
    assert set(result["metrics"]) == {"penetration", "floating", "sliding", "skating_ratio"}
    assert result["samples"][0]["simulated_metrics"] is not None
    with np.load(tmp_path / "walk_sim.npz") as sim, np.load(tmp_path / "walk.npz") as ref:
        assert sim["joints"].shape == ref["joints"].shape == (24, 22, 3)
        assert not np.allclose(sim["joints"], ref["joints"])  # a simulation, not a copy
    np.testing.assert_allclose(np.load(tmp_path / "walk.npz")["joints"], walk, atol=1e-5)
    verify = [c[1:] for c in calls if c[0] == "verify"]  # simulated frames of all samples, as they advance
    assert verify[0] == (0, 24) and verify[-1] == (24, 24) and len(verify) > 3
    assert [step for step, _ in verify] == sorted(step for step, _ in verify)


def test_a_motion_the_simulator_refuses_is_reported_not_fatal(models, tmp_path):
    # The untrained tiny model's joints are not a rigid skeleton: the job still delivers, the report says why.
    result = pipeline.run(request(formats=["npz"], verify=True, export_simulated=True, frames=20), tmp_path,
                          models_dir=models)
    report = result["samples"][0]["verification"]
    assert report["simulated"] is False and "not simulated" in report["reason"]
    assert result["verification"]["success"] is False
    assert [o["path"] for o in result["outputs"]] == ["job.npz"]


@pytest.mark.slow
def test_bundled_model_through_the_production_daemon_with_verification(tmp_path):
    """The whole product: simdiff-watch (subprocess) + the bundled default model + MuJoCo verification."""
    import subprocess
    import sys
    import time

    from simdiff.generation import DEFAULT_MODEL, available_models

    if DEFAULT_MODEL not in available_models():
        pytest.skip(f"the bundled model {DEFAULT_MODEL} is not installed")
    root = tmp_path / "hot"
    proc = subprocess.Popen([sys.executable, "-m", "watcher.cli", "--dir", str(root)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while not (root / "incoming").is_dir() and time.monotonic() < deadline:
            time.sleep(0.1)
        body = {"prompt": "a person jumps forward", "gravity": -1.62, "wind": [2, 0], "seconds": 2, "seed": 3,
                "sampler": "ddim:10", "export_simulated": True, "formats": ["usd", "bvh", "npz"]}
        (root / "incoming" / ".moon.json.tmp").write_text(json.dumps(body))
        (root / "incoming" / ".moon.json.tmp").rename(root / "incoming" / "moon.json")
        result_path = root / "done" / "moon" / "result.json"
        deadline = time.monotonic() + 600
        while not result_path.exists() and time.monotonic() < deadline:
            assert not (root / "failed" / "moon.error.json").exists(), (root / "failed" / "moon.error.json").read_text()
            time.sleep(0.5)
        result = json.loads(result_path.read_text())
    finally:
        proc.terminate()
        proc.wait(60)
    assert result["samples"][0]["meta"]["model"] == DEFAULT_MODEL
    report = result["samples"][0]["verification"]
    assert report["environment"]["gravity"] == -1.62 and report["environment"]["wind"] == [2.0, 0.0]
    assert isinstance(report["success"], bool) and isinstance(report["tracked"], bool)
    names = sorted(o["path"] for o in result["outputs"])
    if report.get("simulated"):
        assert names == ["moon.bvh", "moon.npz", "moon.usda", "moon_sim.bvh", "moon_sim.npz", "moon_sim.usda"]
    else:
        assert names == ["moon.bvh", "moon.npz", "moon.usda"]
    with np.load(root / "done" / "moon" / "moon.npz") as npz:
        assert npz["joints"].shape == (40, 22, 3)
