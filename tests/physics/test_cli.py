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
