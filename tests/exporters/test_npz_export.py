"""NPZ: keys, dtypes, no object arrays, allow_pickle=False, AMASS round trip through FK on an SMPL-like tree."""
from __future__ import annotations

import json

import numpy as np
import pytest

from exporters import write_npz
from exporters.amass import HML_TO_AMASS, SMPL_NEUTRAL_REST, amass_parameters, smpl_forward_kinematics
from exporters.npz import write_mdm_results
from exporters.rig import build_rig
from exporters.verify import NPZ_KEYS, verify_npz
from simdiff import Motion
from simdiff.errors import ExportError
from simdiff.skeleton import JOINT_NAMES, PARENTS


def test_keys_dtypes_and_metadata(walk, tmp_path):
    path = write_npz(walk, tmp_path / "walk.npz")
    data = np.load(path, allow_pickle=False)
    assert set(data.files) == set(NPZ_KEYS)
    assert all(data[k].dtype != object for k in data.files)
    assert data["joints"].dtype == np.float32 and data["joints"].shape == (40, 22, 3)
    np.testing.assert_array_equal(data["joints"], walk.joints)
    assert data["rotations"].shape == (40, 22, 4) and data["poses"].shape == (40, 72)
    assert tuple(data["joint_names"]) == JOINT_NAMES and tuple(data["parents"]) == PARENTS
    assert float(data["fps"]) == float(data["mocap_framerate"]) == float(data["mocap_frame_rate"]) == 20.0
    assert str(data["gender"]) == "neutral" and str(data["surface_model_type"]) == "smpl"
    assert str(data["text"]) == "a person walks forward" and list(data["seed"]) == [7]
    assert json.loads(str(data["physics"])) == {"gravity": -9.81, "wind": [1.5, 0.0]}
    assert str(data["up_axis"]) == "Y" and str(data["generator_version"]).startswith("simdiff ")
    assert verify_npz(path, walk).ok


def test_missing_metadata_is_empty_not_object(short_walk, tmp_path):
    data = np.load(write_npz(short_walk, tmp_path / "x.npz"), allow_pickle=False)
    assert str(data["text"]) == "" and data["seed"].shape == (0,) and str(data["physics"]) == "{}"


def test_rotations_reproduce_the_joints(walk, tmp_path):
    """Our quaternions are simdiff.ik's: its FK with the motion's bone lengths gives the joints back."""
    ik = pytest.importorskip("simdiff.ik")
    data = np.load(write_npz(walk, tmp_path / "walk.npz"), allow_pickle=False)
    offsets = ik.rig_offsets(walk.joints)
    joints = ik.forward_kinematics(data["rotations"].astype(np.float64), data["root"], offsets)
    np.testing.assert_allclose(joints, walk.joints, atol=1e-4)


def t_pose_of(rig) -> np.ndarray:
    """An SMPL-like rest tree with our bone lengths and triads but SMPL's T-pose arms (out along +-X)."""
    rest = rig.rest_world().copy()
    for side, sign in ((13, 1.0), (14, -1.0)):
        chain = [side, side + 3, side + 5, side + 7]  # collar, shoulder, elbow, wrist
        for parent, child in zip(chain[:-1], chain[1:]):
            length = np.linalg.norm(rig.offsets[child])
            rest[child] = rest[parent] + [sign * length, 0.0, 0.0]
    return rest


def test_amass_round_trip_through_smpl_fk(walk):
    rig = build_rig(walk)
    tree = t_pose_of(rig)
    params = amass_parameters(rig, smpl_rest=tree)
    joints = smpl_forward_kinematics(params["poses"], params["trans"], tree)  # Z up
    np.testing.assert_allclose(joints @ HML_TO_AMASS, rig.joints(), atol=1e-6)  # HML_TO_AMASS is orthogonal
    assert np.all(joints[:, 15, 2] > joints[:, 0, 2])  # Z up in AMASS


def test_amass_with_the_neutral_rest_keeps_limb_directions(walk):
    rig = build_rig(walk)
    params = amass_parameters(rig)
    joints = smpl_forward_kinematics(params["poses"], params["trans"], SMPL_NEUTRAL_REST) @ HML_TO_AMASS
    ours = rig.joints()
    np.testing.assert_allclose(joints[:, 0], ours[:, 0], atol=1e-9)  # trans puts SMPL's pelvis on ours
    for child in (4, 5, 7, 8, 10, 11, 15, 18, 19, 20, 21):  # every bone below the two triads: same direction
        a = joints[:, child] - joints[:, PARENTS[child]]
        b = ours[:, child] - ours[:, PARENTS[child]]
        cos = np.sum(a * b, -1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
        assert cos.min() > 1 - 1e-9, (JOINT_NAMES[child], cos.min())


@pytest.mark.parametrize("layout, width, betas", [("smplx", 165, 10), ("smplh", 156, 16)])
def test_other_layouts(walk, tmp_path, layout, width, betas):
    data = np.load(write_npz(walk, tmp_path / "x.npz", layout=layout, fps=30), allow_pickle=False)
    assert data["poses"].shape == (59, width) and data["betas"].shape == (betas,)
    assert str(data["surface_model_type"]) == layout and float(data["mocap_framerate"]) == 30.0
    np.testing.assert_array_equal(data["poses"][:, 66:], 0.0)


def test_mdm_results_layout(walk, short_walk, tmp_path):
    path = write_mdm_results([walk, short_walk], tmp_path / "results.npy")
    results = np.load(path, allow_pickle=True).item()
    assert results["motion"].shape == (2, 22, 3, 40)
    np.testing.assert_array_equal(results["motion"][1, :, :, :6], np.transpose(short_walk.joints, (1, 2, 0)))
    assert list(results["lengths"]) == [40, 6] and results["text"] == [walk.text, ""]
    assert results["num_samples"] == 2 and results["num_repetitions"] == 1


def test_load_motion_reads_our_npz(walk, tmp_path):
    mocap = pytest.importorskip("simdiff.mocap", reason="simdiff.mocap (foundation) not landed yet")
    motion = mocap.load_motion(write_npz(walk, tmp_path / "walk.npz"))
    np.testing.assert_allclose(motion.joints, walk.joints, atol=1e-6)
    assert motion.fps == 20


def test_bad_options(walk, tmp_path):
    for options, match in (({"layout": "star"}, "layout"), ({"gender": "other"}, "gender"), ({"fps": 50}, "fps")):
        with pytest.raises(ExportError, match=match):
            write_npz(walk, tmp_path / "x.npz", **options)
    with pytest.raises(ExportError, match="motions"):
        write_mdm_results([], tmp_path / "results.npy")
    with pytest.raises(ExportError, match=".npz"):
        write_npz(walk, tmp_path / "x.npy")
    assert not list(tmp_path.iterdir())
    assert isinstance(walk, Motion)
