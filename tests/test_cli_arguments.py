"""simdiff.cli.arguments: negative values after an option reach it (``--wind -10,0``), through the real CLIs."""
from __future__ import annotations

import argparse
import json

import pytest

from simdiff.cli.arguments import attach_negative_values, wind_pair


def test_negative_values_are_attached_to_their_options_only():
    argv = ["--wind", "-10,0", "--gravity", "-1e1", "--alpha", "-.5", "--seed", "-inf", "--prompt", "-x",
            "--gravity", "-1.62", "--wind"]
    assert attach_negative_values(argv, ("--wind", "--gravity", "--alpha", "--seed")) == [
        "--wind=-10,0", "--gravity=-1e1", "--alpha=-.5", "--seed=-inf", "--prompt", "-x", "--gravity=-1.62",
        "--wind"]
    # an option after a value-taking option is left for argparse to report
    assert attach_negative_values(["--wind", "--verify"], ("--wind",)) == ["--wind", "--verify"]


def test_wind_pair_names_the_value():
    assert wind_pair("-10,2.5") == (-10.0, 2.5)
    for bad in ("3", "1,2,3", "a,b", ""):
        with pytest.raises(argparse.ArgumentTypeError, match="expected two numbers WX,WY"):
            wind_pair(bad)


def test_export_takes_a_negative_wind_and_refuses_a_file_as_out(tmp_path, capsys):
    from simdiff.cli import export as export_cli
    from tests.conftest import shared_path
    from tests.watcher.tiny_model import NAME, write_tiny_model

    models = write_tiny_model(tmp_path / "models", shared_path("humanml3d"))
    args = ["--prompt", "a person walks", "--wind", "-10,0", "--gravity", "-1e1", "--seconds", "1", "--formats",
            "npz", "--no-verify", "--sampler", "ddim:5", "--model", NAME, "--models", str(models)]
    assert export_cli.main([*args, "--out", str(tmp_path / "out")]) == 0
    result = json.loads((tmp_path / "out" / "a-person-walks" / "result.json").read_text())
    assert result["request"]["wind"] == [-10.0, 0.0] and result["request"]["gravity"] == -10.0
    afile = tmp_path / "afile"
    afile.write_text("keep me")
    assert export_cli.main([*args, "--out", str(afile)]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err and afile.read_text() == "keep me"


def test_project_takes_a_negative_wind(tmp_path):
    import numpy as np

    from simdiff.cli.project import main
    from tests.conftest import shared_path

    clip = tmp_path / "stand_joints22.npy"
    np.save(clip, np.load(shared_path("mocap", "joints22", "cmu_131_03_joints22.npy"))[:12])
    out = tmp_path / "out"
    assert main([str(clip), "--wind", "-2,0", "--gravity", "-3.71e0", "--mode", "fast", "--formats", "npz",
                 "--out", str(out), "--allow-failure"]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["environment"]["wind"] == [-2.0, 0.0] and report["environment"]["gravity"] == -3.71
