"""BVH: golden text, an independent reader (bvhio) and our FK against the rig, header rules, options."""
from __future__ import annotations

import bvhio
import numpy as np
import pytest
from golden_text import assert_matches_golden

from exporters import bvh, write_bvh
from exporters.resample import resample_rig
from exporters.rig import MIXAMO_NAMES, build_rig, dfs_order
from exporters.verify import verify_bvh
from simdiff.errors import ExportError, MocapFormatError
from simdiff.skeleton import JOINT_NAMES


def bvhio_joints(path) -> np.ndarray:
    """(T, 22, 3) world positions read by bvhio, in simdiff joint order."""
    root = bvhio.readAsHierarchy(str(path))
    layout = root.layout()
    names = [joint.Name for joint, _, _ in layout]
    frames = len(root.Keyframes)
    out = np.zeros((frames, 22, 3))
    index = [names.index(n) for n in (JOINT_NAMES if names[0] == "pelvis" else MIXAMO_NAMES)]
    for f in range(frames):
        root.loadPose(f)
        world = [joint.PositionWorld for joint, _, _ in layout]
        out[f] = [[world[i].x, world[i].y, world[i].z] for i in index]
    return out


def test_golden_bvh(short_walk, tmp_path):
    path = write_bvh(short_walk, tmp_path / "short_walk.bvh")
    assert_matches_golden(path.read_text(), "short_walk.bvh", tolerance=2e-6)


def test_header_rules(walk, tmp_path):
    text = write_bvh(walk, tmp_path / "walk.bvh").read_text()
    lines = [line.strip() for line in text.splitlines()]
    assert lines[1] == "ROOT pelvis"
    channels = [line for line in lines if line.startswith("CHANNELS")]
    assert channels[0] == "CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation"
    assert len(channels) == 22 and all(c == "CHANNELS 3 Zrotation Yrotation Xrotation" for c in channels[1:])
    joints = [line.split()[1] for line in lines if line.startswith(("ROOT", "JOINT"))]
    assert joints == [JOINT_NAMES[j] for j in dfs_order()]
    end_offsets = [lines[i + 2] for i, line in enumerate(lines) if line == "End Site"]
    assert len(end_offsets) == 5
    assert all(np.linalg.norm([float(v) for v in o.split()[1:]]) > 0.04 for o in end_offsets)
    assert "Frames: 40" in lines and "Frame Time: 0.05000000" in lines
    first = lines[lines.index("Frame Time: 0.05000000") + 1].split()
    assert len(first) == 6 + 21 * 3 and all(len(v.split(".")[1]) == 6 for v in first)


@pytest.mark.parametrize("options", [{}, {"scale": 100.0}, {"fps": 30}, {"names": "mixamo"}])
def test_bvhio_and_our_reader_match_the_rig(walk, tmp_path, options):
    path = write_bvh(walk, tmp_path / "walk.bvh", **options)
    rig = resample_rig(build_rig(walk), options.get("fps"))
    expected = rig.joints() * options.get("scale", 1.0)
    np.testing.assert_allclose(bvhio_joints(path), expected, atol=2e-5 * options.get("scale", 1.0))
    clip = bvh.read(path)
    ours = np.zeros_like(expected)
    ours[:, dfs_order()] = clip.joints()
    np.testing.assert_allclose(ours, expected, atol=2e-5 * options.get("scale", 1.0))
    if "fps" not in options:  # the rigid walk is carried exactly, not just the rig
        np.testing.assert_allclose(ours / options.get("scale", 1.0), walk.joints, atol=2e-5)
    assert verify_bvh(path, walk, scale=options.get("scale", 1.0), fps=options.get("fps")).ok


def test_real_mocap_fidelity(mocap_joints_dir, tmp_path):
    """BVH bones are rigid: the file carries the fitted rig exactly and the mocap clip to within millimetres."""
    from tests.exporters.conftest import make_motion

    for name in ("cmu_02_01", "cmu_131_03", "deepmimic_cartwheel"):
        motion = make_motion(np.load(mocap_joints_dir / f"{name}_joints22.npy"))
        result = verify_bvh(write_bvh(motion, tmp_path / f"{name}.bvh"), motion)
        assert result.ok, result.problems
        assert result.source_error_m < 0.03, (name, result.source_error_m)


def test_bad_options_and_files(walk, tmp_path):
    with pytest.raises(ExportError, match="scale"):
        write_bvh(walk, tmp_path / "x.bvh", scale=0)
    with pytest.raises(ExportError, match="names"):
        write_bvh(walk, tmp_path / "x.bvh", names="maya")
    with pytest.raises(TypeError):
        write_bvh(walk, tmp_path / "x.bvh", rotation_order="XYZ")
    assert not list(tmp_path.iterdir())
    (tmp_path / "broken.bvh").write_text("HIERARCHY\nROOT a\n{\n OFFSET 0 0\n")
    with pytest.raises(MocapFormatError):
        bvh.read(tmp_path / "broken.bvh")
