"""simdiff-dataset mirror: mirror images of real clips with their wind reflected, read back by the real loader."""
from __future__ import annotations

import json

import numpy as np
import pytest

from simdiff.cli.dataset import main as dataset_main
from simdiff.data.folder import Caption
from simdiff.data.humanml3d import HumanML3D
from simdiff.data.merge import merge_datasets
from simdiff.data.mirror import MIRROR_RECORD, mirror_caption, mirror_dataset, mirror_text, mirror_wind
from simdiff.errors import DatasetError
from simdiff.motion import features_to_joints, mirror_features, mirror_joints
from tests.conftest import shared_path
from tests.data.conftest import write_official_folder

WALK = np.load(shared_path("mocap", "feats263", "cmu_02_01_feats263.npy"))
HOP = np.load(shared_path("mocap", "feats263", "cmu_131_03_feats263.npy"))
HOP_CAPTION = "a person hops on the left foot and turns clockwise.#a/DET person/NOUN hop/VERB on/ADP the/DET " \
              "left/ADJ foot/NOUN and/CCONJ turn/VERB clockwise/ADV#0.0#2.5"


def _source(tmp_path):
    return write_official_folder(
        tmp_path / "aug", {"walk_w": WALK, "hop_g": HOP},
        captions={"hop_g": [HOP_CAPTION]},
        splits={"train": ["walk_w"], "val": ["hop_g"], "test": []},
        phi={"walk_w": {"gravity": -9.81, "wind": [7.5, -2.0], "d_l2": 3.1},
             "hop_g": {"gravity": -3.71, "wind": [0.0, 0.0]}})


def test_captions_swap_sides_and_turning_senses():
    assert mirror_text("Turns LEFT, then right; circles counterclockwise.") == \
        "Turns RIGHT, then left; circles clockwise."
    assert mirror_text("a person walks forward upright.") == "a person walks forward upright."
    assert mirror_text("a left-hand wave by the left-handed man, counter-clockwise") == \
        "a right-hand wave by the right-handed man, clockwise"
    caption = mirror_caption(Caption("steps to the right", ("step/VERB", "to/ADP", "the/DET", "right/NOUN"), 1.0, 2.0))
    assert caption == Caption("steps to the left", ("step/VERB", "to/ADP", "the/DET", "left/NOUN"), 1.0, 2.0)
    assert mirror_wind((7.5, -2.0)) == (-7.5, -2.0)
    assert str(mirror_wind((0.0, 3.0))[0]) == "0.0"  # never -0.0 in a written file


def test_mirror_dataset_writes_mirror_images_the_loader_reads(tmp_path):
    src = _source(tmp_path)
    out = tmp_path / "mirrored"
    record = mirror_dataset(src, out)

    assert record["clips"] == {"train": 1, "val": 1, "test": 0}
    assert json.loads((out / MIRROR_RECORD).read_text()) == record
    assert (out / "train.txt").read_text().split() == ["Mwalk_w"]
    np.testing.assert_array_equal(np.load(out / "new_joint_vecs" / "Mwalk_w.npy"), mirror_features(WALK))
    np.testing.assert_allclose(np.load(out / "new_joints" / "Mhop_g.npy"), mirror_joints(features_to_joints(HOP)),
                               atol=1e-6)
    phi = json.loads((out / "phi" / "Mwalk_w.json").read_text())
    assert phi["wind"] == [-7.5, -2.0] and phi["gravity"] == -9.81 and phi["mirrored_from"] == "walk_w"
    assert phi["d_l2"] == 3.1  # the rollout's own records travel with it
    assert (out / "texts" / "Mhop_g.txt").read_text().startswith(
        "a person hops on the right foot and turns counterclockwise.#a/DET person/NOUN hop/VERB on/ADP the/DET "
        "right/ADJ foot/NOUN and/CCONJ turn/VERB counterclockwise/ADV#0.0#2.5")

    merged = tmp_path / "both"
    merge_datasets([src, out], merged)
    train = HumanML3D(merged, "train", min_frames=40)
    assert sorted(train.names) == ["Mwalk_w", "walk_w"]
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".mirroring")]


def test_refusals_name_the_problem_and_write_nothing(tmp_path):
    src = _source(tmp_path)
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "keep.txt").write_text("mine")
    with pytest.raises(DatasetError, match="not empty"):
        mirror_dataset(src, busy)
    assert [p.name for p in busy.iterdir()] == ["keep.txt"]
    with pytest.raises(DatasetError, match="does not exist"):
        mirror_dataset(tmp_path / "nowhere", tmp_path / "m")

    mirrored = tmp_path / "m"
    mirror_dataset(src, mirrored)
    both = tmp_path / "both"
    merge_datasets([src, mirrored], both)
    with pytest.raises(DatasetError, match="already holds mirror images"):
        mirror_dataset(both, tmp_path / "again")
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".mirroring")]


def test_a_corrupt_clip_is_skipped_and_recorded_as_the_loader_would(tmp_path, caplog):
    src = _source(tmp_path)
    (src / "new_joint_vecs" / "hop_g.npy").write_bytes(b"not an npy file")
    with caplog.at_level("WARNING", logger="simdiff.data.mirror"):
        record = mirror_dataset(src, tmp_path / "m")
    assert record["clips"] == {"train": 1, "val": 0, "test": 0}
    assert list(record["skipped"]) == ["hop_g"] and "hop_g.npy" in record["skipped"]["hop_g"]
    assert "skipped hop_g" in caplog.text
    assert (tmp_path / "m" / "train.txt").read_text().split() == ["Mwalk_w"]


def test_cli_mirror(tmp_path, capsys):
    src = _source(tmp_path)
    assert dataset_main(["mirror", str(src), "--out", str(tmp_path / "m")]) == 0
    assert json.loads(capsys.readouterr().out)["clips"]["val"] == 1
    assert dataset_main(["mirror", str(src), "--out", str(tmp_path / "m")]) == 2
    assert "not empty" in capsys.readouterr().err
