"""The HumanML3D loader against MDM's semantics, on folders in the official layout that the tests write."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

from simdiff.data.humanml3d import HumanML3D, collate
from simdiff.errors import DatasetError
from tests.conftest import shared_path

WALK = "a person walks forward.#a/DET person/NOUN walk/VERB forward/ADV#0.0#0.0"


def ramp(frames: int, offset: float = 0.0) -> np.ndarray:
    """Row t holds offset + t in every column, so a crop tells where it came from."""
    return (offset + np.arange(frames, dtype=np.float32))[:, None].repeat(263, axis=1)


@pytest.fixture
def folder(tmp_path, official_folder):
    clips = {
        "short": ramp(39),  # below min_motion_len 40
        "c040": ramp(40, 1000.0),
        "c121": ramp(121, 2000.0),
        "c199": ramp(199, 3000.0),
        "long": ramp(200),  # MDM keeps len < 200 only
        "spans": ramp(150, 4000.0),
        "nan": np.full((80, 263), np.nan, np.float32),
    }
    captions = {
        "spans": [
            WALK,
            "a person jumps.#a/DET person/NOUN jump/VERB#1.0#4.0",  # 60 frames: a sub-clip
            "a person waves.#a/DET person/NOUN wave/VERB#0.0#1.5",  # 30 frames: too short
        ]
    }
    splits = {"train": list(clips) + ["absent"], "val": ["c040"], "test": ["c121"]}
    mean = np.linspace(-1, 1, 263)
    std = np.linspace(0.5, 2.0, 263)
    root = official_folder(tmp_path / "hml", clips, captions, splits, mean=mean, std=std)
    (root / "new_joint_vecs" / "broken.npy").write_bytes(b"not numpy")
    (root / "texts" / "broken.txt").write_text(WALK + "\n")
    with (root / "train.txt").open("a") as fh:
        fh.write("broken\n")
    return root


def test_length_filter_spans_and_corrupt_clips_are_counted(folder):
    ds = HumanML3D(folder, "train")
    assert sorted(ds.names) == ["c040", "c121", "c199", "spans", "spans#0"]
    assert ds.report.too_short == 2  # the 39-frame clip and the 30-frame caption span
    assert ds.report.too_long == 1
    assert set(ds.report.skipped) == {"nan", "absent", "broken"}
    assert "NaN" in ds.report.skipped["nan"] and "nan.npy" in ds.report.skipped["nan"]
    assert len(HumanML3D(folder, "val")) == 1


def test_items_are_normalised_random_crops_padded_with_a_mask(folder):
    ds = HumanML3D(folder, "train")
    torch.manual_seed(0)
    mean = np.linspace(-1, 1, 263, dtype=np.float32)
    std = np.linspace(0.5, 2.0, 263, dtype=np.float32)
    lengths = {"c121": set(), "c199": set(), "c040": set()}
    for _ in range(120):
        for name in lengths:
            motion, mask, caption, length, phi = ds[ds.names.index(name)]
            assert motion.shape == (263, 1, 196) and motion.dtype == torch.float32
            assert mask.shape == (1, 1, 196) and mask.dtype == torch.bool
            assert phi is None and caption == "a person walks forward."
            assert mask.sum() == length and mask[0, 0, :length].all()
            assert torch.all(motion[:, :, length:] == 0)
            raw = motion[:, 0, :length].numpy().T * std + mean  # undo the normalisation
            rows = raw[:, 0]
            offset = {"c121": 2000.0, "c199": 3000.0, "c040": 1000.0}[name]
            first = rows[0] - offset
            np.testing.assert_allclose(rows - offset, first + np.arange(length), atol=1e-2)  # contiguous
            np.testing.assert_allclose(raw, raw[:, :1].repeat(263, axis=1), atol=1e-2)  # all columns agree
            frames = int(name[1:])
            assert 0 <= first <= frames - length
            lengths[name].add(length)
    # multiple of 4; the "double" coin drops one more unit
    assert lengths["c121"] == {120, 116}
    assert lengths["c199"] == {196, 192}
    assert lengths["c040"] == {40, 36}


def test_one_unit_is_dropped_a_third_of_the_time(folder):
    ds = HumanML3D(folder, "train")
    torch.manual_seed(1)
    index = ds.names.index("c121")
    drops = sum(ds[index][3] == 116 for _ in range(3000))
    assert abs(drops / 3000 - 1 / 3) < 0.03


def test_span_subclip_uses_its_own_caption_and_frames(folder):
    ds = HumanML3D(folder, "train")
    motion, _, caption, length, _ = ds[ds.names.index("spans#0")]
    assert caption == "a person jumps."
    raw = motion[0, 0, :length].numpy() * 0.5 + (-1.0)
    assert 4020.0 <= raw[0] and raw[-1] < 4080.0  # inside frames 20..79 of the clip


def test_seeded_access_is_reproducible(folder):
    ds = HumanML3D(folder, "train")
    torch.manual_seed(5)
    a = [ds[i][0] for i in range(len(ds))]
    torch.manual_seed(5)
    b = [ds[i][0] for i in range(len(ds))]
    assert all(torch.equal(x, y) for x, y in zip(a, b))


def test_phi_and_collate(tmp_path, official_folder):
    clips = {"a": ramp(60), "b": ramp(80)}
    phi = {"a": {"gravity": -3.5, "wind": [0.0, 0.0]}, "b": {"gravity": -9.81, "wind": [4.0, -2.0]}}
    root = official_folder(tmp_path / "aug", clips, phi=phi)
    ds = HumanML3D(root, "train")
    batch = collate([ds[0], ds[1]])
    assert batch["motion"].shape == (2, 263, 1, 196) and batch["mask"].shape == (2, 1, 1, 196)
    assert batch["text"] == ["a person walks forward."] * 2
    assert batch["lengths"].dtype == torch.int64 and batch["lengths"].tolist() == [
        int(m.sum()) for m in batch["mask"]
    ]
    np.testing.assert_allclose(batch["phi"].numpy(), [[-3.5, 0, 0], [-9.81, 4.0, -2.0]], rtol=1e-6)
    assert batch["phi"].dtype == torch.float32
    loader = torch.utils.data.DataLoader(ds, batch_size=2, collate_fn=collate)
    assert next(iter(loader))["motion"].shape == (2, 263, 1, 196)


def test_missing_phi_file_skips_the_clip(tmp_path, official_folder):
    root = official_folder(tmp_path / "aug", {"a": ramp(60), "b": ramp(80)}, phi={"a": {"gravity": -1, "wind": [0, 0]}})
    ds = HumanML3D(root, "train")
    assert ds.names == ["a"] and "phi" in ds.report.skipped["b"]


@pytest.mark.parametrize(
    "damage, named",
    [
        (lambda r: shutil.rmtree(r / "new_joint_vecs"), "new_joint_vecs"),
        (lambda r: shutil.rmtree(r / "texts"), "texts"),
        (lambda r: (r / "Std.npy").unlink(), "Std.npy"),
        (lambda r: np.save(r / "Mean.npy", np.zeros(10)), "Mean.npy"),
        (lambda r: np.save(r / "Std.npy", np.zeros(263)), "Std.npy"),
        (lambda r: (r / "train.txt").unlink(), "train.txt"),
        (lambda r: (r / "texts" / "a.txt").write_text("a person walks forward.\n"), "a.txt:1"),
        (lambda r: (r / "texts" / "a.txt").write_text("walks#a/DET walk#0.0#0.0\n"), "word/POS"),
        (lambda r: (r / "texts" / "a.txt").write_text("walks#walk/VERB#zero#0.0\n"), "a.txt:1"),
        (lambda r: (r / "train.txt").write_text(""), "no usable clips"),
    ],
)
def test_bad_folders_raise_dataset_errors_naming_the_file(tmp_path, official_folder, damage, named):
    root = official_folder(tmp_path / "bad", {"a": ramp(60)})
    damage(root)
    with pytest.raises(DatasetError, match=named.replace(".", r"\.")):
        HumanML3D(root, "train")


def test_missing_root_and_unknown_split(tmp_path, official_folder):
    with pytest.raises(DatasetError, match="does not exist"):
        HumanML3D(tmp_path / "nowhere", "train")
    root = official_folder(tmp_path / "ok", {"a": ramp(60)})
    with pytest.raises(DatasetError, match="split"):
        HumanML3D(root, "training")


def test_collate_refuses_mixed_phi_and_empty_batches():
    item = (torch.zeros(263, 1, 196), torch.ones(1, 1, 196, dtype=torch.bool), "x", 196, None)
    with pytest.raises(DatasetError, match="mixes"):
        collate([item, item[:4] + (torch.zeros(3),)])
    with pytest.raises(DatasetError, match="empty"):
        collate([])


def test_real_humanml3d_clip_with_official_stats(tmp_path, official_folder):
    feats = np.load(shared_path("humanml3d", "new_joint_vecs", "012314.npy"))
    mean = np.load(shared_path("humanml3d", "Mean.npy"))
    std = np.load(shared_path("humanml3d", "Std.npy"))
    root = official_folder(tmp_path / "real", {"012314": feats}, mean=mean, std=std)
    ds = HumanML3D(root, "train")
    torch.manual_seed(0)
    motion, mask, _, length, _ = ds[0]
    assert length in (feats.shape[0] // 4 * 4, feats.shape[0] // 4 * 4 - 4)
    window = motion[:, 0, :length].numpy().T * std + mean
    starts = [s for s in range(feats.shape[0] - length + 1) if np.allclose(feats[s : s + length], window, atol=1e-4)]
    assert len(starts) == 1
    assert json.dumps(ds.report.skipped) == "{}"


def test_caption_files_with_a_byte_order_mark_or_crlf_read_as_plain_text(tmp_path):
    from simdiff.data.folder import read_captions

    path = tmp_path / "000001.txt"
    line = "\ufeffa person waves café.#a/DET person/NOUN wave/VERB café/NOUN#0.0#0.0\r\n\r\n"
    path.write_bytes(line.encode("utf-8"))
    [caption] = read_captions(path)
    assert caption.text == "a person waves café." and caption.tokens[0] == "a/DET"
