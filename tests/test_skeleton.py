import numpy as np

from simdiff import skeleton
from tests.conftest import shared_path


def test_template_constants_match_shared_file():
    tmpl = np.load(shared_path("humanml3d", "template_skeleton_000021_frame0.npy"))[:22]
    np.testing.assert_allclose(skeleton.TEMPLATE_JOINTS, tmpl, atol=1e-7)
    np.testing.assert_allclose(skeleton.TEMPLATE_BONE_LENGTHS, skeleton.bone_lengths(tmpl), atol=1e-7)


def test_tree_is_consistent():
    assert len(skeleton.JOINT_NAMES) == len(skeleton.PARENTS) == skeleton.NUM_JOINTS == 22
    assert skeleton.JOINT_NAMES[:3] == ("pelvis", "left_hip", "right_hip")
    assert all(p < i for i, p in enumerate(skeleton.PARENTS))
    for chain in skeleton.KINEMATIC_CHAINS:
        for parent, child in zip(chain, chain[1:]):
            assert skeleton.PARENTS[child] == parent
    norms = np.linalg.norm(skeleton.RAW_OFFSETS[1:], axis=1)
    np.testing.assert_array_equal(norms, 1.0)
    np.testing.assert_allclose(
        np.linalg.norm(skeleton.TEMPLATE_OFFSETS, axis=1), skeleton.TEMPLATE_BONE_LENGTHS, atol=1e-12
    )


def test_mirror_order_swaps_every_left_joint_with_its_right_one():
    names = skeleton.JOINT_NAMES
    for j, m in enumerate(skeleton.MIRROR_JOINTS):
        assert skeleton.MIRROR_JOINTS[m] == j
        assert names[m] == names[j].replace("left", "@").replace("right", "left").replace("@", "right")
