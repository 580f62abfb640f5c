"""examples/train_small_model.py: a HumanML3D-format folder from real clips and captions, each clip beside its
mirror image (features mirrored channel by channel, sides swapped in the captions)."""
from __future__ import annotations

import numpy as np
from tests.conftest import load_example

from simdiff.data import folder
from simdiff.motion import features_to_joints, joints_to_features, mirror_features, mirror_joints


def test_build_dataset_writes_each_clip_and_its_exact_mirror(mocap_joints_dir, tmp_path):
    script = load_example("examples/train_small_model.py")
    captions = {"cmu_131_03": ["a person hops on the left foot", "someone hops, turning clockwise"],
                "deepmimic_jump": ["a person jumps forward"]}
    out = script.build_dataset(mocap_joints_dir, captions, tmp_path / "data", stats_dir=None)

    assert sorted(folder.read_split(out, "train")) == ["Mcmu_131_03", "Mdeepmimic_jump", "cmu_131_03",
                                                        "deepmimic_jump"]
    joints = np.load(next(mocap_joints_dir.glob("cmu_131_03*.npy"))).astype(np.float32)
    features = np.load(out / folder.FEATURES_DIR / "cmu_131_03.npy")
    np.testing.assert_allclose(features, joints_to_features(joints), atol=1e-6)
    mirrored = np.load(out / folder.FEATURES_DIR / "Mcmu_131_03.npy")
    np.testing.assert_array_equal(mirrored, mirror_features(features))
    # the mirror's features decode to the mirror of the clip's decoded joints
    np.testing.assert_allclose(features_to_joints(mirrored), mirror_joints(features_to_joints(features)), atol=1e-5)
    np.testing.assert_array_equal(np.load(out / folder.JOINTS_DIR / "Mcmu_131_03.npy"), mirror_joints(joints))

    texts = [c.text for c in folder.read_captions(out / folder.TEXTS_DIR / "Mcmu_131_03.txt")]
    assert texts == ["a person hops on the right foot", "someone hops, turning counterclockwise"]
    mean, std = np.load(out / "Mean.npy"), np.load(out / "Std.npy")
    assert mean.shape == std.shape == (263,) and (std > 0).all()
