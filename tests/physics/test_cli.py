"""simdiff-project end to end on a real clip: files written, report readable, exit codes."""
from __future__ import annotations

import json

import numpy as np
import pytest

from simdiff.cli.project import main
from tests.conftest import shared_path


@pytest.fixture
def short_clip(tmp_path):
    joints = np.load(shared_path("mocap", "joints22", "cmu_131_03_joints22.npy"))[:12]
    path = tmp_path / "stand_joints22.npy"
    np.save(path, joints)
    return path


def test_writes_motion_report_and_filmstrip(short_clip, tmp_path):
    out = tmp_path / "out"
    code = main([str(short_clip), "--gravity", "-3.71", "--wind", "2,0", "--mode", "fast", "--formats", "npz,bvh",
                 "--out", str(out), "--allow-failure"])
    assert code == 0
    report = json.loads((out / "report.json").read_text())
    assert report["environment"]["gravity"] == -3.71 and report["environment"]["wind"] == [2.0, 0.0]
    assert report["mode"] == "fast" and report["num_frames"] == 12
    assert set(report["outputs"]) == {"simulated.npz", "simulated.bvh", "filmstrip.png"}
    assert (out / "filmstrip.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with np.load(out / "simulated.npz") as npz:
        assert len(npz.files) > 0
    assert (out / "simulated.bvh").read_text().startswith("HIERARCHY")


def test_bad_arguments_exit_2(short_clip, tmp_path, capsys):
    assert main([str(short_clip), "--gravity", "50", "--out", str(tmp_path / "x")]) == 2
    assert "gravity" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main([str(short_clip), "--wind", "3", "--out", str(tmp_path / "x")])


def test_retime_flights_reaches_the_report(tmp_path):
    out = tmp_path / "moon"
    jump = shared_path("mocap", "joints22", "deepmimic_jump_joints22.npy")
    code = main([str(jump), "--gravity", "-1.62", "--mode", "fast", "--formats", "npz", "--no-filmstrip",
                 "--retime-flights", "--out", str(out), "--allow-failure"])
    assert code == 0
    report = json.loads((out / "report.json").read_text())
    assert report["retimed_flights"] == 1 and report["retimed_s"] > 1.5


def test_a_changed_environment_is_judged_by_tracked(short_clip, tmp_path):
    # Under Moon gravity the global path is meant to leave the recording's: "tracked" is the verdict, exit 0.
    out = tmp_path / "moon"
    code = main([str(short_clip), "--gravity", "-1.62", "--mode", "fast", "--formats", "npz", "--no-filmstrip",
                 "--out", str(out)])
    report = json.loads((out / "report.json").read_text())
    assert report["tracked"] and report["performed"] and code == 0


def test_a_simulator_error_writes_the_report_and_no_motion(short_clip, tmp_path, monkeypatch):
    import simdiff.physics.projection as projection

    def broken(*args, **kwargs):
        raise RuntimeError("the simulator broke")

    monkeypatch.setattr(projection, "track", broken)
    out = tmp_path / "out"
    assert main([str(short_clip), "--mode", "fast", "--out", str(out)]) == 1
    assert sorted(p.name for p in out.iterdir()) == ["report.json"]  # no unsimulated input passed off as simulated

    def no_nan(token):
        raise AssertionError(f"report.json is not strict JSON: {token}")

    report = json.loads((out / "report.json").read_text(), parse_constant=no_nan)
    assert report["outputs"] == [] and report["mpjpe_mm"] is None and not report["performed"]
    assert "the simulator broke" in report["reason"]


def test_the_out_folder_is_checked_before_simulating(short_clip, tmp_path, capsys, monkeypatch):
    out = tmp_path / "out"
    args = [str(short_clip), "--mode", "fast", "--no-filmstrip", "--allow-failure", "--out", str(out)]
    assert main(args + ["--formats", "npz,bvh"]) == 0
    import simdiff.physics.projection as projection

    monkeypatch.setattr(projection, "track", None)  # would fail loudly if a refused run got as far as simulating
    assert main(args + ["--formats", "npz"]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert (out / "simulated.bvh").exists()  # refused runs touch nothing
    monkeypatch.undo()
    assert main(args + ["--formats", "npz", "--overwrite"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["report.json", "simulated.npz"]  # the old BVH is gone
    a_file = tmp_path / "a_file"
    a_file.write_text("mine")
    assert main([str(short_clip), "--out", str(a_file)]) == 2 and a_file.read_text() == "mine"
    assert "is a file" in capsys.readouterr().err
    with pytest.raises(SystemExit) as empty:
        main([str(short_clip), "--out", ""])
    assert empty.value.code == 2


@pytest.mark.parametrize("seed", ["-1", "4294967296", "7.5"])
def test_seeds_out_of_range_are_refused_before_anything_runs(short_clip, tmp_path, capsys, seed):
    with pytest.raises(SystemExit) as exit_:
        main([str(short_clip), "--seed", seed, "--out", str(tmp_path / "out")])
    assert exit_.value.code == 2 and "4294967295" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_frame_rate_and_up_axis_of_a_joint_array(tmp_path, capsys):
    # The short clip at 60 fps, Z-up: refused as it is, read correctly with --fps 60 --up-axis z.
    joints = np.load(shared_path("mocap", "joints22", "cmu_131_03_joints22.npy"))[:12].astype(np.float64)
    t = np.arange(34) / 60.0
    fine = np.stack([np.stack([np.interp(t, np.arange(12) / 20.0, joints[:, j, k]) for k in range(3)], -1)
                     for j in range(22)], 1)
    path = tmp_path / "take_zup_60fps.npy"
    np.save(path, np.stack([fine[..., 0], -fine[..., 2], fine[..., 1]], -1))
    args = [str(path), "--mode", "fast", "--formats", "npz", "--no-filmstrip", "--allow-failure"]
    assert main(args + ["--out", str(tmp_path / "a")]) == 2
    assert "--up-axis z" in capsys.readouterr().err
    assert main(args + ["--fps", "60", "--up-axis", "z", "--out", str(tmp_path / "b")]) == 0
    report = json.loads((tmp_path / "b" / "report.json").read_text())
    assert report["input"]["source_fps"] == 60.0 and report["input"]["up_axis"] == "z"
    with np.load(tmp_path / "b" / "simulated.npz") as npz:
        simulated = npz["joints"]
    assert len(simulated) == 12  # 34 frames at 60 fps are 0.55 s: 12 frames at 20 fps
    assert np.abs(simulated[0] - joints[0]).max() < 0.15  # upright again, where it started


def test_a_bvh_take_keeps_its_own_place_with_source_frame(tmp_path):
    from simdiff.mocap import load_motion

    take = shared_path("mocap", "bvh", "cmu_02_01.bvh")
    args = [str(take), "--mode", "fast", "--formats", "npz", "--no-filmstrip", "--allow-failure"]
    assert main(args + ["--out", str(tmp_path / "placed")]) == 0
    assert main(args + ["--source-frame", "--out", str(tmp_path / "own")]) == 0
    placed = json.loads((tmp_path / "placed" / "report.json").read_text())["input"]
    own = json.loads((tmp_path / "own" / "report.json").read_text())["input"]
    assert placed["placed"].startswith("at the origin") and own["placed"] == "as in the file"
    assert own["format"] == "bvh" and own["units"] and own["up_axis"] in ("y", "z") and own["source_fps"] == 120.0
    raw = load_motion(take, canonical=False).joints
    with np.load(tmp_path / "own" / "simulated.npz") as npz:
        simulated = npz["joints"]
    assert np.linalg.norm(simulated[1, 0, [0, 2]] - raw[1, 0, [0, 2]]) < 0.1  # where the take starts, not the origin
    assert np.linalg.norm(raw[1, 0, [0, 2]]) > 0.5


def test_the_files_take_a_requests_export_settings(short_clip, tmp_path):
    out = tmp_path / "cm30"
    assert main([str(short_clip), "--mode", "fast", "--formats", "npz,bvh,usd", "--no-filmstrip", "--allow-failure",
                 "--out-fps", "30", "--out-units", "cm", "--out-up-axis", "Z", "--out", str(out)]) == 0
    bvh = (out / "simulated.bvh").read_text()
    assert "Frame Time: 0.0333333" in bvh
    with np.load(out / "simulated.npz") as npz:
        assert float(npz["fps"]) == 30.0 and np.abs(npz["joints"][..., 1]).max() < 3.0  # NPZ stays in metres
    first_frame = [float(v) for v in bvh.split("Frame Time:", 1)[1].splitlines()[1].split()]
    assert 50.0 < first_frame[1] < 150.0  # the root's Y position in centimetres: a pelvis about 90 cm up
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(out / "simulated.usda"))
    assert UsdGeom.GetStageUpAxis(stage) == "Z" and UsdGeom.GetStageMetersPerUnit(stage) == 0.01
    assert "30 fps" in json.loads((out / "report.json").read_text())["output_frame"]
    with pytest.raises(SystemExit):
        main([str(short_clip), "--out-fps", "29", "--out", str(tmp_path / "x")])
