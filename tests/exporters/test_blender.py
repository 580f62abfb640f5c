"""Blender tier: import our USD and BVH into a real Blender 4.5 LTS and check every bone at every frame.

Blender runs in a subprocess with the bpy venv's Python (``.ci/blender.sh`` builds it and sets
SIMDIFF_BPY_PYTHON; by default ``~/.cache/simdiff/bpy-4.5``). Return codes and "FINISHED" are not trusted
(FACTS.md section 7: Blender drops a broken UsdSkel animation and still reports success): every check reads
the imported scene back. Blender is Z up: our (x, y, z) must appear at (x, -z, y).
"""
from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

from exporters import write_bvh, write_usd
from simdiff.skeleton import FACE_JOINTS, JOINT_NAMES

pytestmark = pytest.mark.blender

PROBE = Path(__file__).with_name("blender_probe.py")
BPY_PYTHON = Path(os.environ.get("SIMDIFF_BPY_PYTHON", Path.home() / ".cache/simdiff/bpy-4.5/bin/python"))
TOLERANCE_M = 1e-3


def to_blender(joints: np.ndarray) -> np.ndarray:
    return np.stack([joints[..., 0], -joints[..., 2], joints[..., 1]], axis=-1)


def run_blender(mode: str, source: Path, tmp_path: Path, fps: float | None = None) -> dict:
    if not BPY_PYTHON.exists():
        pytest.skip(f"no bpy venv at {BPY_PYTHON}: run `bash .ci/blender.sh` (it builds it)")
    target = tmp_path / f"{source.name}.json"
    args = [str(BPY_PYTHON), str(PROBE), mode, str(source), str(target)] + ([str(fps)] if fps else [])
    done = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert target.exists(), f"Blender wrote no report (rc {done.returncode}):\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}"
    report = json.loads(target.read_text())
    assert report["result"] == ["FINISHED"], report["result"]
    return report


def bone_heads(report: dict) -> np.ndarray:
    """(T, 22, 3) heads in simdiff joint order (Blender lists bones in its own order)."""
    assert sorted(report["bones"]) == sorted(JOINT_NAMES), report["bones"]
    heads = np.array(report["heads"])
    return heads[:, [report["bones"].index(name) for name in JOINT_NAMES]]


def check_pose(heads: np.ndarray, joints: np.ndarray) -> None:
    expected = to_blender(np.asarray(joints, dtype=np.float64))
    assert heads.shape == expected.shape, f"Blender has {heads.shape[0]} frames, the motion {expected.shape[0]}"
    error = np.abs(heads - expected).max()
    assert error <= TOLERANCE_M, f"max bone-head error {error * 1000:.3f} mm"
    # Upright (Blender's Z up) and facing Blender's -Y (our +Z) at the first frame, walking towards -Y.
    assert np.all(heads[:, 15, 2] > heads[:, 0, 2]) and np.all(heads[:, 0, 2] > heads[:, [7, 8], 2].max(axis=1))
    r_hip, l_hip, r_sh, l_sh = FACE_JOINTS
    across = heads[0, r_hip] - heads[0, l_hip] + heads[0, r_sh] - heads[0, l_sh]
    forward = np.cross([0.0, 0.0, 1.0], across)
    forward /= np.linalg.norm(forward)
    assert forward @ [0.0, -1.0, 0.0] > 0.95, forward
    assert heads[-1, 0, 1] < heads[0, 0, 1] - 0.5


def test_usd_in_blender(walk, tmp_path):
    path = write_usd(walk, tmp_path / "walk.usda")
    report = run_blender("usd", path, tmp_path, fps=walk.fps)
    assert (report["frame_start"], report["frame_end"]) == (0, walk.num_frames - 1)  # set_frame_range=True
    assert report["fps"] == walk.fps
    assert report["actions"] == 1
    check_pose(bone_heads(report), walk.joints)
    # The skinned body is there and follows the skeleton (not left at the rest pose).
    assert report["mesh_vertices"] and report["mesh_vertices"][0] > 1000
    bounds = np.array(report["mesh_bounds"])[:, 0]  # (T, 2, 3)
    centre_y = bounds.mean(axis=1)[:, 1]
    assert centre_y[-1] < centre_y[0] - 0.5
    heads = bone_heads(report)
    assert np.all(bounds[:, 0, 2] < heads[:, [7, 8], 2].min(axis=1))  # mesh reaches below the ankles
    assert np.all(bounds[:, 1, 2] > heads[:, 15, 2])  # and above the head joint


def test_the_mannequin_stands_on_the_floor_in_blender(tmp_path):
    """A real HumanML3D clip in Blender: the deformed body's lowest point is where UsdSkel puts it (pxr's skinning
    of the same file, to 1 mm) and on the floor, the clip's lowest joint, in 9 of 10 frames to 1 cm (the round
    capsules about the foot bones sank it 45-53 mm below)."""
    from pxr import Usd

    from simdiff import Motion
    from tests.conftest import shared_path
    from tests.exporters.test_usd_export import skinned_points

    joints = np.load(shared_path("humanml3d", "new_joints", "012314.npy")).astype(np.float32)
    path = write_usd(Motion(joints), tmp_path / "clip.usdc")
    report = run_blender("usd", path, tmp_path, fps=20)
    heads = bone_heads(report)
    assert np.abs(heads - to_blender(joints.astype(np.float64))).max() <= TOLERANCE_M
    lowest_vertex = np.array(report["mesh_bounds"])[:, 0, 0, 2]  # Blender's Z is our Y
    stage = Usd.Stage.Open(str(path))
    by_pxr = np.array([skinned_points(stage, Usd.TimeCode(f))[:, 1].min() for f in range(len(joints))])
    assert np.abs(lowest_vertex - by_pxr).max() < 1e-3
    below_floor = heads[..., 2].min() - lowest_vertex  # the floor: the clip's lowest joint
    assert np.percentile(below_floor, 90) < 0.01 and np.median(below_floor) < 0.005, below_floor


@pytest.mark.parametrize("options", [{"units": "cm"}, {"up_axis": "Z"}, {"fps": 30, "format": ".usdc"}])
def test_usd_options_in_blender(walk, tmp_path, options):
    options = dict(options)
    suffix = options.pop("format", ".usda")
    path = write_usd(walk, tmp_path / f"walk{suffix}", **options)
    fps = options.get("fps", walk.fps)
    report = run_blender("usd", path, tmp_path, fps=fps)
    heads = bone_heads(report)
    if "fps" in options:
        from exporters.resample import resample_motion

        expected = resample_motion(walk, fps).joints
    else:
        expected = walk.joints
    check_pose(heads, expected)
    assert report["fps"] == fps


def test_bvh_in_blender(walk, tmp_path):
    path = write_bvh(walk, tmp_path / "walk.bvh")
    report = run_blender("bvh", path, tmp_path)
    assert report["fps"] == walk.fps  # update_scene_fps=True
    assert report["action_range"] == [1, walk.num_frames]  # frame_start=1
    check_pose(bone_heads(report), walk.joints)


def test_bvh_centimetres_and_mixamo_in_blender(walk, tmp_path):
    path = write_bvh(walk, tmp_path / "walk_cm.bvh", scale=100.0, names="mixamo")
    report = run_blender("bvh", path, tmp_path)
    from exporters.rig import MIXAMO_NAMES

    assert sorted(report["bones"]) == sorted(MIXAMO_NAMES)
    heads = np.array(report["heads"])[:, [report["bones"].index(n) for n in MIXAMO_NAMES]]
    error = np.abs(heads - to_blender(np.asarray(walk.joints, np.float64)) * 100.0).max()
    assert error <= TOLERANCE_M * 100.0, f"max bone-head error {error * 10:.3f} mm"
