"""The fitted rig and the mannequin: exact for rigid motions, exact translations for any motion."""
from __future__ import annotations

import numpy as np

from exporters.mannequin import build_mannequin
from exporters.rig import build_rig, dfs_order, forward_kinematics
from simdiff.skeleton import NUM_JOINTS, PARENTS


def test_rigid_motion_is_reproduced_by_rigid_fk(walk):
    rig = build_rig(walk)
    np.testing.assert_allclose(rig.joints(), walk.joints, atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(rig.rotations, axis=-1), 1.0, atol=1e-9)


def test_local_translations_put_every_joint_on_the_source(mocap_joints_dir):
    from tests.exporters.conftest import make_motion

    motion = make_motion(np.load(mocap_joints_dir / "deepmimic_spinkick_joints22.npy"))
    rig = build_rig(motion)
    world = rig.world_rotations()
    local = rig.local_translations()
    joints = np.zeros_like(local)
    joints[:, 0] = local[:, 0]
    from exporters.rig import qrot

    for j in range(1, NUM_JOINTS):
        joints[:, j] = joints[:, PARENTS[j]] + qrot(world[:, PARENTS[j]], local[:, j])
    np.testing.assert_allclose(joints, motion.joints, atol=1e-5)


def test_one_child_bones_point_at_their_child(walk):
    rig = build_rig(walk)
    world = rig.world_rotations()
    from exporters.rig import qrot

    for child in (4, 5, 7, 8, 16, 17, 18, 19, 20, 21):  # one-child parents: rest bone turned onto the real one
        bone = np.asarray(walk.joints[:, child] - walk.joints[:, PARENTS[child]], np.float64)
        pointed = qrot(world[:, PARENTS[child]], np.broadcast_to(rig.offsets[child], bone.shape))
        cos = np.sum(bone * pointed, -1) / np.linalg.norm(bone, axis=-1) / np.linalg.norm(pointed, axis=-1)
        assert cos.min() > 1 - 1e-9


def test_fk_of_identity_is_the_rest_pose(walk):
    rig = build_rig(walk)
    identity = np.zeros((1, NUM_JOINTS, 4))
    identity[..., 0] = 1.0
    rest = forward_kinematics(identity, rig.offsets[None, 0], rig.offsets)[0]
    np.testing.assert_allclose(rest, rig.rest_world(), atol=1e-12)
    assert abs(rest[:, 1].min()) < 1e-9  # stands on the floor
    assert sorted(dfs_order()) == list(range(NUM_JOINTS))


def test_mannequin_weights_and_coverage(walk):
    rig = build_rig(walk)
    mesh = build_mannequin(rig)
    np.testing.assert_allclose(mesh.joint_weights.sum(axis=1), 1.0, atol=1e-9)
    assert mesh.joint_weights.min() >= 0 and mesh.joint_indices.max() < NUM_JOINTS
    assert 1000 < len(mesh.points) < 5000 and mesh.faces.max() < len(mesh.points)
    rest = rig.rest_world()
    distance = np.linalg.norm(mesh.points[:, None] - rest[None], axis=-1)
    assert distance.min(axis=0).max() < 0.13  # every joint is inside or next to the body
