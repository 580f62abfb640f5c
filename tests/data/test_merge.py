"""simdiff-dataset merge: the union of folders, read back by the real loader; refusals leave nothing behind."""
from __future__ import annotations

import json
import os

import numpy as np
import pytest

from simdiff.data.humanml3d import HumanML3D
from simdiff.data.merge import MERGE_RECORD, merge_datasets
from simdiff.errors import ConfigError, DatasetError

from tests.data.conftest import ramp_clip, write_official_folder

EARTH = {"gravity": -9.81, "wind": [0.0, 0.0]}
MOON = {"gravity": -1.62, "wind": [3.0, 0.0]}


def _two_sources(tmp_path):
    a = write_official_folder(tmp_path / "a", {"a1": ramp_clip(48), "a2": ramp_clip(52, 100.0)},
                              splits={"train": ["a1"], "val": ["a2"], "test": []},
                              phi={"a1": EARTH, "a2": MOON})
    b = write_official_folder(tmp_path / "b", {"b1": ramp_clip(60, 200.0)},
                              splits={"train": ["b1"], "val": [], "test": []}, phi={"b1": MOON})
    return a, b


def test_merge_is_the_union_of_clips_and_splits(tmp_path):
    a, b = _two_sources(tmp_path)
    out = tmp_path / "all"
    record = merge_datasets([a, b], out)

    assert record["clips"] == {"train": 2, "val": 1, "test": 0}
    assert record["per_source"] == {str(a): {"train": 1, "val": 1, "test": 0},
                                    str(b): {"train": 1, "val": 0, "test": 0}}
    assert json.loads((out / MERGE_RECORD).read_text()) == record
    assert (out / "train.txt").read_text().split() == ["a1", "b1"]
    assert (out / "val.txt").read_text().split() == ["a2"]
    np.testing.assert_array_equal(np.load(out / "Std.npy"), np.load(a / "Std.npy"))
    train = HumanML3D(out, "train", min_frames=40)
    assert sorted(train.names) == ["a1", "b1"]
    assert train.has_phi
    np.testing.assert_array_equal(np.load(out / "new_joint_vecs" / "b1.npy"), ramp_clip(60, 200.0))
    assert json.loads((out / "phi" / "a2.json").read_text()) == MOON
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".merging")]


def test_files_are_links_by_default_and_copies_on_request(tmp_path):
    a, b = _two_sources(tmp_path)
    linked, copied = tmp_path / "linked", tmp_path / "copied"
    merge_datasets([a, b], linked)
    merge_datasets([a, b], copied, copy=True)
    src = a / "new_joint_vecs" / "a1.npy"
    assert os.path.samefile(src, linked / "new_joint_vecs" / "a1.npy")
    assert not os.path.samefile(src, copied / "new_joint_vecs" / "a1.npy")
    assert (copied / "texts" / "a1.txt").read_text() == (src.parent.parent / "texts" / "a1.txt").read_text()


def test_an_id_in_two_sources_is_refused_and_nothing_is_written(tmp_path):
    a, _ = _two_sources(tmp_path)
    clash = write_official_folder(tmp_path / "c", {"a1": ramp_clip(48)}, phi={"a1": EARTH})
    with pytest.raises(DatasetError, match="'a1' is also in"):
        merge_datasets([a, clash], tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_different_statistics_are_refused(tmp_path):
    a, _ = _two_sources(tmp_path)
    other = write_official_folder(tmp_path / "o", {"o1": ramp_clip(48)}, std=np.full(263, 2.0))
    with pytest.raises(DatasetError, match="Mean.npy/Std.npy differ"):
        merge_datasets([a, other], tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_plain_and_augmented_folders_are_not_merged(tmp_path):
    a, _ = _two_sources(tmp_path)
    plain = write_official_folder(tmp_path / "p", {"p1": ramp_clip(48)})
    with pytest.raises(DatasetError, match=f"{plain} has no phi/ while the others are simulator-augmented"):
        merge_datasets([a, plain], tmp_path / "out")
    assert not (tmp_path / "out").exists()
    # Backbone training reads such a folder's clips without their physics parameters.
    assert len(HumanML3D(a, "train", min_frames=24, use_phi=False)) == 1
    assert HumanML3D(a, "train", min_frames=24, use_phi=False)[0][4] is None


def test_a_listed_clip_without_features_is_named(tmp_path):
    a, b = _two_sources(tmp_path)
    (b / "new_joint_vecs" / "b1.npy").unlink()
    with pytest.raises(DatasetError, match="lists 'b1'"):
        merge_datasets([a, b], tmp_path / "out")
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".merging")]


def test_an_existing_folder_is_never_overwritten(tmp_path):
    a, b = _two_sources(tmp_path)
    out = tmp_path / "taken"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    with pytest.raises(DatasetError, match="not empty"):
        merge_datasets([a, b], out)
    assert (out / "keep.txt").read_text() == "mine"
    (tmp_path / "empty").mkdir()
    assert merge_datasets([a, b], tmp_path / "empty")["clips"]["train"] == 2


@pytest.mark.parametrize("sources, message", [([], "at least two"), (["a"], "at least two"),
                                              (["a", "a"], "named twice"), (["a", "missing"], "does not exist")])
def test_bad_source_lists(tmp_path, sources, message):
    _two_sources(tmp_path)
    with pytest.raises((ConfigError, DatasetError), match=message):
        merge_datasets([tmp_path / s for s in sources], tmp_path / "out")


def test_cli(tmp_path, capsys):
    from simdiff.cli.dataset import main

    a, b = _two_sources(tmp_path)
    assert main(["merge", str(a), str(b), "--out", str(tmp_path / "all")]) == 0
    assert json.loads(capsys.readouterr().out)["clips"]["train"] == 2
    assert main(["merge", str(a), str(b), "--out", str(tmp_path / "all")]) == 2
    assert "not empty" in capsys.readouterr().err
