"""simdiff.ik: exact positions, smooth twist, sensible body references, speed; numpy and torch FK."""
from __future__ import annotations


import numpy as np
import pytest
import torch

from simdiff import rotations as rot
from simdiff.errors import InvalidMotionError
from simdiff.ik import forward_kinematics, joints_to_rotations, rest_joints, rig_offsets
from simdiff.motion import canonicalize
from simdiff.skeleton import JOINT_NAMES, PARENTS, TEMPLATE_BONE_LENGTHS, TEMPLATE_OFFSETS, bone_lengths
from tests.conftest import shared_path

CLIPS = ["cmu_02_01", "cmu_12_01", "cmu_131_03", "deepmimic_cartwheel", "deepmimic_dance_a", "deepmimic_jump",
         "deepmimic_spinkick"]


def clip(name: str) -> np.ndarray:
    return np.load(shared_path("mocap", "joints22", f"{name}_joints22.npy"))


def yaw_matrix(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def per_frame_change_deg(quats: np.ndarray) -> np.ndarray:
    """Angle (degrees) between consecutive rotations of each joint, (T-1, 22)."""
    dots = np.clip(abs((quats[1:].astype(np.float64) * quats[:-1]).sum(-1)), 0, 1)
    return np.degrees(2 * np.arccos(dots))


def upsample(joints: np.ndarray, factor: int) -> np.ndarray:
    t = np.linspace(0, len(joints) - 1, (len(joints) - 1) * factor + 1)
    i = np.minimum(np.floor(t).astype(int), len(joints) - 2)
    a = (t - i)[:, None, None]
    return joints[i] * (1 - a) + joints[i + 1] * a


@pytest.mark.parametrize("name", CLIPS)
def test_fk_of_ik_reproduces_template_length_input_within_1mm(name):
    joints = canonicalize(clip(name))  # template bone lengths
    quats, root = joints_to_rotations(joints)
    assert quats.shape == (len(joints), 22, 4) and root.shape == (len(joints), 3) and quats.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(quats, axis=-1), 1, atol=1e-6)
    assert np.abs(forward_kinematics(quats, root) - joints).max() < 1e-3


@pytest.mark.parametrize("name", ["cmu_131_03", "deepmimic_cartwheel"])
def test_other_bone_lengths_err_by_the_length_mismatch_only(name):
    joints = clip(name).astype(np.float64)
    quats, root = joints_to_rotations(joints)
    # With the clip's own lengths the reconstruction is exact ...
    own = np.concatenate([np.zeros((len(joints), 1, 3)), joints[:, 1:] - joints[:, list(PARENTS[1:])]], 1)
    own_offsets = TEMPLATE_OFFSETS / np.maximum(TEMPLATE_BONE_LENGTHS[:, None], 1e-9) * np.linalg.norm(own, axis=-1)[..., None]
    assert np.abs(forward_kinematics(quats, root, own_offsets) - joints).max() < 1e-5
    # ... and with the template's, each joint is off by at most the summed mismatch along its chain.
    err = np.linalg.norm(forward_kinematics(quats, root) - joints, axis=-1)
    mismatch = np.abs(bone_lengths(joints) - TEMPLATE_BONE_LENGTHS)
    budget = np.zeros_like(mismatch)
    for k in range(1, 22):
        budget[:, k] = budget[:, PARENTS[k]] + mismatch[:, k]
    assert (err <= budget + 1e-5).all()


@pytest.mark.parametrize("name", CLIPS)
def test_twist_never_flips(name):
    # A flip is a half turn between two frames whatever the frame rate; real motion slows down when resampled
    # finer. At 8x the frame rate every joint must turn less than 20 degrees per frame.
    joints = clip(name)[1:]  # frame 0 of the CMU clips is the capture T-pose, a jump to frame 1
    coarse = per_frame_change_deg(joints_to_rotations(joints)[0])
    fine = per_frame_change_deg(joints_to_rotations(upsample(joints, 8))[0])
    assert coarse.max() < 90
    assert fine.max() < 20, (JOINT_NAMES[np.unravel_index(fine.argmax(), fine.shape)[1]], fine.max())


def test_straight_legs_with_jitter_keep_their_twist():
    # Near-straight knees have no hinge axis; their twist must come from the pelvis, not from the noise.
    rest = rest_joints()
    rng = np.random.default_rng(0)
    joints = rest + rng.normal(scale=0.002, size=(100, 22, 3))
    change = per_frame_change_deg(joints_to_rotations(joints)[0])
    legs = [4, 5, 7, 8, 10, 11]
    assert change[:, legs].max() < 12  # ~the direction noise of 2 mm on 10-40 cm bones; a flip is 180


def test_arms_raised_overhead_straight_turn_smoothly():
    # Jumping jack: straight arms swing from the sides to overhead, where shortest-arc IK from "down" breaks.
    frames = 60
    angle = np.linspace(0, np.radians(175), frames)
    joints = np.repeat(rest_joints()[None], frames, 0)
    for side, (collar, chain) in ((1, (13, (16, 18, 20))), (-1, (14, (17, 19, 21)))):
        lengths = TEMPLATE_BONE_LENGTHS[list(chain)]
        direction = np.stack([side * np.sin(angle), -np.cos(angle), np.zeros(frames)], -1)
        joints[:, chain[0]] = joints[:, collar] + [side * lengths[0], 0, 0]
        joints[:, chain[1]] = joints[:, chain[0]] + direction * lengths[1]
        joints[:, chain[2]] = joints[:, chain[1]] + direction * lengths[2]
    quats, root = joints_to_rotations(joints)
    assert per_frame_change_deg(quats).max() < 6
    assert np.abs(forward_kinematics(quats, root) - joints).max() < 1e-6


def test_rest_pose_is_the_identity():
    quats, root = joints_to_rotations(rest_joints()[None] + [0.5, 0.9, -0.2])
    np.testing.assert_allclose(abs(quats[..., 0]), 1, atol=1e-6)
    np.testing.assert_allclose(root[0], [0.5, 0.9, -0.2], atol=1e-6)
    rest = rest_joints()
    assert rest[20, 1] < rest[18, 1] < rest[16, 1]  # arms straight down
    assert rest[15, 2] > rest[12, 2]  # head bone points forward


def test_yaw_equivariance_local_rotations_unchanged_pelvis_turns():
    joints = clip("cmu_12_01")
    yaw = 0.8
    turned = joints @ yaw_matrix(yaw).T
    q, _ = joints_to_rotations(joints)
    q2, _ = joints_to_rotations(turned)
    assert np.minimum(abs(q2[:, 1:] - q[:, 1:]), abs(q2[:, 1:] + q[:, 1:])).max() < 1e-5
    expected_root = rot.quat_mul(np.array([np.cos(yaw / 2), 0, np.sin(yaw / 2), 0]), q[:, 0])
    assert np.minimum(abs(q2[:, 0] - expected_root), abs(q2[:, 0] + expected_root)).max() < 1e-5


def test_pelvis_faces_the_body_forward_and_spine_twist_is_shared():
    # A standing rest pose with the shoulders turned 40 degrees left of the hips (about the spine).
    joints = rest_joints().copy()
    pivot = joints[9].copy()
    for k in (12, 13, 14, 15, 16, 17, 18, 19, 20, 21):
        joints[k] = pivot + yaw_matrix(np.radians(40)) @ (joints[k] - pivot)
    quats, _ = joints_to_rotations(joints[None])
    np.testing.assert_allclose(abs(quats[0, 0, 0]), 1, atol=1e-6)  # pelvis follows the hips: unturned
    twist = np.degrees(2 * np.arctan2(quats[0, :, 2], quats[0, :, 0]))  # yaw of each local rotation
    twist = (twist + 180) % 360 - 180
    for k in (3, 6, 9, 12):  # spine1, spine2, spine3, neck share the 40 degrees
        assert 5 < twist[k] < 15, (JOINT_NAMES[k], twist[k])
    assert abs(twist[3] + twist[6] + twist[9] + twist[12] - 40) < 1
    assert abs(twist[15]) < 1  # the head keeps the neck's facing


def test_frames_are_solved_independently_in_one_vectorised_pass():
    """Each frame's rotations depend on that frame alone, so the whole clip is one array pass (its cost is in the
    exporters' stage of ``python -m bench watcher``, not timed here): any window gives the same frames."""
    joints = canonicalize(clip("cmu_131_03"))[:196]
    quats, root = joints_to_rotations(joints)
    window_quats, window_root = joints_to_rotations(joints[50:53])
    np.testing.assert_allclose(window_quats, quats[50:53], atol=1e-6)
    np.testing.assert_allclose(window_root, root[50:53], atol=1e-6)


def test_torch_fk_matches_numpy_batched_and_differentiable():
    joints = canonicalize(clip("deepmimic_jump"))
    quats, root = joints_to_rotations(joints)
    expected = forward_kinematics(quats, root)
    tq = torch.tensor(np.stack([quats, quats]), dtype=torch.float64, requires_grad=True)
    out = forward_kinematics(tq, torch.tensor(np.stack([root, root]), dtype=torch.float64))
    assert isinstance(out, torch.Tensor) and out.shape == (2,) + expected.shape
    np.testing.assert_allclose(out[1].detach().numpy(), expected, atol=1e-9)
    out[..., 21, :].sum().backward()
    assert tq.grad[..., 19, :].abs().sum() > 0 and torch.isfinite(tq.grad).all()


def test_rig_offsets_keep_a_clips_proportions():
    joints = clip("cmu_02_01")[1:].astype(np.float64)
    offsets = rig_offsets(joints)
    np.testing.assert_allclose(np.linalg.norm(offsets, axis=-1), np.median(bone_lengths(joints), 0), atol=1e-9)
    quats, root = joints_to_rotations(joints)
    assert np.abs(forward_kinematics(quats, root, offsets) - joints).max() < 0.01  # mocap bones stretch ~mm


@pytest.mark.parametrize(
    "bad, message",
    [(np.zeros((5, 21, 3)), "expected shape"), (np.full((5, 22, 3), np.inf), "finite"), (np.zeros((0, 22, 3)), "at least")],
)
def test_bad_input(bad, message):
    with pytest.raises(InvalidMotionError, match=message):
        joints_to_rotations(bad)


def test_fk_bad_shapes():
    with pytest.raises(InvalidMotionError, match="quats"):
        forward_kinematics(np.zeros((4, 22, 3)), np.zeros((4, 3)))
    with pytest.raises(InvalidMotionError, match="offsets"):
        forward_kinematics(np.tile([1.0, 0, 0, 0], (4, 22, 1)), np.zeros((4, 3)), np.zeros((21, 3)))
