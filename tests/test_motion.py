"""simdiff.motion: the 263-d representation against the official HumanML3D outputs in ../shared."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from simdiff.errors import InvalidMotionError
from simdiff.motion import (
    FOOT_CONTACT,
    LOCAL_VEL,
    RIC,
    ROOT_ROT_VEL,
    ROT6D,
    canonicalize,
    features_to_joints,
    joints_to_features,
    mirror_features,
    mirror_joints,
)
from simdiff.skeleton import FACE_JOINTS, TEMPLATE_JOINTS
from tests.conftest import shared_path

CLIPS = ["cmu_02_01", "cmu_12_01", "cmu_131_03", "deepmimic_cartwheel", "deepmimic_dance_a", "deepmimic_jump",
         "deepmimic_spinkick"]


def golden_pair(name: str) -> tuple[np.ndarray, np.ndarray]:
    joints = np.load(shared_path("mocap", "joints22", f"{name}_joints22.npy"))
    feats = np.load(shared_path("mocap", "feats263", f"{name}_feats263.npy"))
    return joints, feats


def spinning_clip(turns: float = 1.5, frames: int = 80, shoulder_scale: float = 1.0) -> np.ndarray:
    """The template pose turning about Y at a constant rate while drifting along +X."""
    base = TEMPLATE_JOINTS - TEMPLATE_JOINTS[0] * [1, 0, 1]
    base = base.copy()
    for j in (13, 14, 16, 17, 18, 19, 20, 21):  # arms and collars: move towards the spine
        base[j, [0, 2]] = base[9, [0, 2]] + shoulder_scale * (base[j, [0, 2]] - base[9, [0, 2]])
    angle = np.linspace(0, turns * 2 * np.pi, frames)
    c, s = np.cos(angle), np.sin(angle)
    rot = np.zeros((frames, 3, 3))
    rot[:, 0, 0], rot[:, 0, 2], rot[:, 1, 1], rot[:, 2, 0], rot[:, 2, 2] = c, s, 1, -s, c
    drift = np.stack([np.linspace(0, 2, frames), np.zeros(frames), np.zeros(frames)], -1)
    return (np.einsum("tij,kj->tki", rot, base) + drift[:, None]).astype(np.float32)


def test_features_to_joints_reproduces_official_new_joints():
    feats = np.load(shared_path("humanml3d", "new_joint_vecs", "012314.npy"))
    joints = np.load(shared_path("humanml3d", "new_joints", "012314.npy"))
    np.testing.assert_allclose(features_to_joints(feats), joints, atol=1e-5, rtol=0)


@pytest.mark.parametrize("name", CLIPS)
def test_joints_to_features_matches_official_process_file(name):
    joints, golden = golden_pair(name)
    feats = joints_to_features(joints)
    assert feats.shape == golden.shape and feats.dtype == np.float32
    outside = np.ones(263, bool)
    outside[ROT6D] = False
    assert np.abs(feats[:, outside] - golden[:, outside]).max() <= 1e-3
    assert np.abs(feats[:, ROT6D] - golden[:, ROT6D]).max() <= 2e-2
    np.testing.assert_array_equal(feats[:, FOOT_CONTACT], golden[:, FOOT_CONTACT])


@pytest.mark.parametrize("official", [True, False])
@pytest.mark.parametrize("name", CLIPS)
def test_round_trip_equals_canonical_joints(name, official):
    joints, _ = golden_pair(name)
    canonical = canonicalize(joints, official=official)
    recovered = features_to_joints(joints_to_features(joints, official=official))
    np.testing.assert_allclose(recovered, canonical[:-1], atol=1e-4, rtol=0)


def test_canonical_frame_floor_origin_facing_and_template_lengths():
    joints, _ = golden_pair("cmu_02_01")
    c = canonicalize(joints)
    assert abs(c[..., 1].min()) < 1e-6  # floor at the lowest joint of the clip
    np.testing.assert_allclose(c[0, 0, [0, 2]], 0, atol=1e-6)
    r_hip, l_hip, r_sdr, l_sdr = FACE_JOINTS
    across = c[0, r_hip] - c[0, l_hip] + c[0, r_sdr] - c[0, l_sdr]
    forward = np.cross([0, 1, 0], across)
    np.testing.assert_allclose(forward / np.linalg.norm(forward), [0, 0, 1], atol=1e-6)
    from simdiff.skeleton import TEMPLATE_BONE_LENGTHS, bone_lengths

    np.testing.assert_allclose(bone_lengths(c), np.broadcast_to(TEMPLATE_BONE_LENGTHS, (len(c), 22)), atol=1e-5)


def test_features_are_invariant_to_where_the_clip_starts_and_faces():
    joints, _ = golden_pair("cmu_12_01")
    yaw = 1.1
    rot = np.array([[np.cos(yaw), 0, np.sin(yaw)], [0, 1, 0], [-np.sin(yaw), 0, np.cos(yaw)]])
    moved = joints @ rot.T + np.array([3.0, 0.7, -2.0])
    np.testing.assert_allclose(joints_to_features(moved), joints_to_features(joints), atol=2e-4)


def test_torch_batch_matches_numpy_and_is_differentiable():
    feats = np.stack([joints_to_features(golden_pair(n)[0])[:24] for n in ("cmu_02_01", "deepmimic_jump")])
    expected = features_to_joints(feats)
    t = torch.tensor(feats, requires_grad=True)
    out = features_to_joints(t)
    assert isinstance(out, torch.Tensor) and out.shape == (2, 24, 22, 3)
    np.testing.assert_allclose(out.detach().numpy(), expected, atol=1e-5)
    out[:, -1, 0].sum().backward()  # the last root position depends on every earlier velocity
    assert t.grad[:, :-1, 1:3].abs().sum() > 0 and torch.isfinite(t.grad).all()


def test_official_yaw_velocity_breaks_through_a_half_turn_and_corrected_mode_does_not():
    clip = spinning_clip(turns=1.5)
    for official, should_match in ((False, True), (True, False)):
        err = np.abs(features_to_joints(joints_to_features(clip, official=official))
                     - canonicalize(clip, official=official)[:-1]).max()
        assert (err < 1e-4) == should_match, (official, err)


def test_official_frame0_quirk_and_corrected_mode():
    # A slow steady turn: the yaw velocity changes smoothly from frame to frame. Official mode forces the frame-0
    # root rotation to identity while frame 1 uses the smoothed forward, so frame 0 jumps.
    clip = spinning_clip(turns=0.05, frames=30)
    official = joints_to_features(clip, official=True)[:, 0]
    corrected = joints_to_features(clip, official=False)[:, 0]
    assert abs(corrected[0] - corrected[1]) < 0.1 * abs(corrected[1])
    assert abs(official[0] - official[1]) > 3 * abs(corrected[1])
    np.testing.assert_allclose(official[1:], corrected[1:], atol=1e-6)


def test_official_hip_quirk_faces_backwards_when_hips_are_wider_than_shoulders():
    # Official IK uses (l_hip - r_hip) + (r_sdr - l_sdr): it points the right way only while the shoulders are
    # wider than the hips. Pull the shoulders onto the spine and the official root rotation turns round.
    clip = spinning_clip(turns=0.05, frames=30, shoulder_scale=0.0)
    official = joints_to_features(clip, official=True)
    corrected = joints_to_features(clip, official=False)
    assert abs(official[0, ROOT_ROT_VEL]).max() > 1.5  # a half turn (pi/2 stored) between frames 0 and 1
    assert abs(corrected[:, ROOT_ROT_VEL]).max() < 0.01
    assert np.isfinite(official).all() and corrected[:, RIC].shape == (29, 63) and corrected[:, LOCAL_VEL].shape == (29, 66)


@pytest.mark.parametrize(
    "bad, message",
    [
        (np.zeros((10, 21, 3)), "expected shape"),
        (np.zeros((1, 22, 3)), "at least 2 frames"),
        (np.full((5, 22, 3), np.nan), "NaN"),
    ],
)
def test_joints_to_features_rejects_bad_input(bad, message):
    with pytest.raises(InvalidMotionError, match=message):
        joints_to_features(bad)
    with pytest.raises(InvalidMotionError, match=message):
        canonicalize(bad)


def test_features_to_joints_rejects_bad_input():
    with pytest.raises(InvalidMotionError, match="expected shape"):
        features_to_joints(np.zeros((10, 262)))
    bad = np.zeros((4, 263))
    bad[2, 5] = np.inf
    with pytest.raises(InvalidMotionError, match="NaN or inf"):
        features_to_joints(bad)


@pytest.mark.parametrize("name", CLIPS)
def test_mirror_features_is_the_mirror_image_of_a_real_clip(name):
    joints, golden = golden_pair(name)
    mirrored = mirror_features(golden)
    assert mirrored.shape == golden.shape and mirrored.dtype == np.float32
    np.testing.assert_array_equal(mirror_features(mirrored), golden)  # an involution
    # decoding commutes with the mirror, exactly
    np.testing.assert_allclose(features_to_joints(mirrored), mirror_joints(features_to_joints(golden)),
                               atol=1e-6, rtol=0)
    # and it agrees with HumanML3D's own route, re-encoding the mirrored mocap, up to its retargeting to a template
    # whose left and right bones differ (a wrong sign on a rot6d column would differ by ~1)
    encoded = joints_to_features(mirror_joints(joints))
    for block, median, worst in ((ROT6D, 0.003, 0.1), (RIC, 0.01, 0.05), (LOCAL_VEL, 0.005, 0.03)):
        diff = np.abs(mirrored[:, block] - encoded[:, block])
        assert np.median(diff) <= median and diff.max() <= worst, (block, np.median(diff), diff.max())


def test_mirror_swaps_sides_and_turns():
    turning = spinning_clip(turns=0.5)
    feats = joints_to_features(turning)
    mirrored = mirror_features(feats)
    np.testing.assert_array_equal(mirrored[:, ROOT_ROT_VEL], -feats[:, ROOT_ROT_VEL])
    np.testing.assert_array_equal(mirrored[:, FOOT_CONTACT], feats[:, FOOT_CONTACT][:, [2, 3, 0, 1]])
    joints = features_to_joints(feats)
    left_hand = joints[:, 20]
    np.testing.assert_allclose(features_to_joints(mirrored)[:, 21], left_hand * [-1, 1, 1], atol=1e-6)


def test_mirror_torch_matches_numpy_and_rejects_bad_shapes():
    _, golden = golden_pair("cmu_02_01")
    batch = torch.from_numpy(np.stack([golden[:28], golden[28:56]]))
    np.testing.assert_array_equal(mirror_features(batch).numpy(), mirror_features(batch.numpy()))
    joints = features_to_joints(golden[:10])
    np.testing.assert_array_equal(mirror_joints(torch.from_numpy(joints)).numpy(), mirror_joints(joints))
    with pytest.raises(InvalidMotionError, match="263"):
        mirror_features(np.zeros((5, 262)))
    with pytest.raises(InvalidMotionError, match="22, 3"):
        mirror_joints(np.zeros((5, 21, 3)))
