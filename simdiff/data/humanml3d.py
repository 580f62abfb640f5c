"""``HumanML3D(root, split)``: a torch Dataset over a HumanML3D-layout folder, with MDM's loader semantics.

Semantics (MDM's ``Text2MotionDatasetV2`` for HumanML3D, FACTS.md section 1):

- a clip is kept when ``min_frames <= len < 200`` (``len`` = rows of ``new_joint_vecs``);
- a caption with a span (``start#end`` not ``0.0#0.0``) becomes its own sub-clip ``motion[int(20 s):int(20 e)]``,
  kept under the same length rule; whole-clip captions share one entry and one is drawn per access;
- per access the length is rounded down to a multiple of ``unit_length`` (4) and, with probability 1/3, one more
  unit is dropped; a random window of that length is cropped, normalised with Mean/Std, and zero-padded to 196;
- items are ``(motion [263,1,196] float32, mask [1,1,196] bool, caption, length, phi)`` where ``phi`` is
  ``(g_z, w_x, w_y)`` float32 from ``phi/<id>.json`` for simulator-augmented data, else None.

Randomness goes through torch's generator, so ``torch.manual_seed`` and DataLoader worker seeding apply.
A corrupt clip (unreadable, misshapen, NaN, missing caption or phi file) is skipped, logged with its file and
counted in ``report``; a malformed caption line or a missing folder/stats/split file raises DatasetError.
"""
from __future__ import annotations

import dataclasses
import logging
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
from torch.utils.data import Dataset

from simdiff.data import folder
from simdiff.data.folder import MIN_FRAMES, Caption
from simdiff.errors import DatasetError
from simdiff.skeleton import FPS, MAX_FRAMES

log = logging.getLogger(__name__)

#: The exclusive upper bound MDM filters clip lengths with.
MAX_SOURCE_FRAMES = 200
UNIT_LENGTH = 4

Item = tuple[torch.Tensor, torch.Tensor, str, int, "torch.Tensor | None"]


@dataclasses.dataclass
class LoadReport:
    """What loading a split kept and why the rest was left out."""

    ids: int = 0
    clips: int = 0  # whole-clip entries kept
    subclips: int = 0  # caption-span entries kept
    too_short: int = 0
    too_long: int = 0
    skipped: dict[str, str] = dataclasses.field(default_factory=dict)  # id -> reason (corrupt clips)


@dataclasses.dataclass(frozen=True)
class _Entry:
    name: str
    motion: np.ndarray  # (T, 263) raw features
    captions: tuple[Caption, ...]
    phi: np.ndarray | None


class HumanML3D(Dataset):
    """A HumanML3D-layout dataset split (the real dataset, the built-in library, or augmented data).

    Args:
        root: the dataset folder.
        split: ``train``, ``val``, ``test`` (or any ``<name>.txt`` list of ids in ``root``).
        stats_dir: folder with the Mean.npy/Std.npy to normalise with (default ``root``; an augmented dataset
            carries its source's stats so the frozen backbone sees the statistics it was trained with).
        max_frames: padded length (196).
        min_frames: shortest clip kept (40).
        unit_length: crop lengths are multiples of it (4).
    """

    def __init__(
        self,
        root: str | Path,
        split: str = "train",
        *,
        stats_dir: str | Path | None = None,
        max_frames: int = MAX_FRAMES,
        min_frames: int = MIN_FRAMES,
        unit_length: int = UNIT_LENGTH,
        use_phi: bool = True,
    ) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise DatasetError(f"root: {self.root} is a file, expected a dataset folder" if self.root.exists()
                               else f"root: dataset folder {self.root} does not exist")
        for sub in (folder.FEATURES_DIR, folder.TEXTS_DIR):
            if not (self.root / sub).is_dir():
                raise DatasetError(f"{self.root / sub}: missing (a HumanML3D folder has {sub}/)")
        if unit_length < 1 or max_frames < unit_length or min_frames < unit_length:
            raise DatasetError(
                f"unit_length/min_frames/max_frames: expected 1 <= unit_length <= min_frames, max_frames; "
                f"got {unit_length}/{min_frames}/{max_frames}"
            )
        self.split = split
        self.max_frames = max_frames
        self.min_frames = min_frames
        self.unit_length = unit_length
        mean, std = folder.load_stats_files(Path(stats_dir) if stats_dir is not None else self.root)
        self.mean, self.std = mean, std
        # use_phi=False (backbone training): physics parameters are neither read nor required
        self.has_phi = use_phi and (self.root / folder.PHI_DIR).is_dir()
        self.report = LoadReport()
        self._entries: list[_Entry] = []
        self._load(folder.read_split(self.root, split))

    # ----------------------------------------------------------------------------------------------- loading
    def _load(self, ids: Sequence[str]) -> None:
        self.report.ids = len(ids)
        for clip_id in ids:
            try:
                motion, captions, phi = self._read_clip(clip_id)
            except _CorruptClip as exc:
                self.report.skipped[clip_id] = str(exc)
                log.warning("skipping clip %s: %s", clip_id, exc)
                continue
            if not self._length_ok(len(motion)):
                continue
            whole = tuple(c for c in captions if c.whole_clip)
            for k, cap in enumerate(c for c in captions if not c.whole_clip):
                sub = motion[int(cap.start * FPS) : int(cap.end * FPS)]
                if self._length_ok(len(sub)):
                    self._entries.append(_Entry(f"{clip_id}#{k}", sub, (cap,), phi))
                    self.report.subclips += 1
            if whole:
                self._entries.append(_Entry(clip_id, motion, whole, phi))
                self.report.clips += 1
        if self.report.skipped:
            log.warning(
                "%s/%s: skipped %d corrupt clip(s) of %d", self.root, self.split, len(self.report.skipped), len(ids)
            )
        if not self._entries:
            raise DatasetError(
                f"{self.root / (self.split + '.txt')}: no usable clips ({len(ids)} ids, "
                f"{self.report.too_short} shorter than {self.min_frames} frames, {self.report.too_long} of "
                f"{MAX_SOURCE_FRAMES}+ frames, {len(self.report.skipped)} corrupt)"
            )

    def _length_ok(self, frames: int) -> bool:
        if frames < self.min_frames:
            self.report.too_short += 1
            return False
        if frames >= MAX_SOURCE_FRAMES:
            self.report.too_long += 1
            return False
        return True

    def _read_clip(self, clip_id: str) -> tuple[np.ndarray, list[Caption], np.ndarray | None]:
        feat_path = self.root / folder.FEATURES_DIR / f"{clip_id}.npy"
        text_path = self.root / folder.TEXTS_DIR / f"{clip_id}.txt"
        if not feat_path.is_file():
            raise _CorruptClip(f"{feat_path}: missing")
        if not text_path.is_file():
            raise _CorruptClip(f"{text_path}: missing")
        try:
            motion = folder.load_features(feat_path)
        except DatasetError as exc:
            raise _CorruptClip(str(exc)) from exc
        captions = folder.read_captions(text_path)  # a malformed caption file is an error, not a skip
        phi = None
        if self.has_phi:
            phi_path = self.root / folder.PHI_DIR / f"{clip_id}.json"
            if not phi_path.is_file():
                raise _CorruptClip(f"{phi_path}: missing (this dataset has phi/, so every clip needs one)")
            try:
                phi = folder.read_phi(phi_path)
            except DatasetError as exc:
                raise _CorruptClip(str(exc)) from exc
        return motion, captions, phi

    # ----------------------------------------------------------------------------------------------- access
    def __len__(self) -> int:
        return len(self._entries)

    @property
    def names(self) -> list[str]:
        """Entry names: clip ids, and ``<id>#<k>`` for caption-span sub-clips."""
        return [e.name for e in self._entries]

    def __getitem__(self, index: int) -> Item:
        entry = self._entries[index]
        caption = entry.captions[int(torch.randint(len(entry.captions), ()))]
        frames = len(entry.motion)
        units = frames // self.unit_length
        if self.unit_length < 10 and int(torch.randint(3, ())) == 2:  # MDM: coin in (single, single, double)
            units -= 1
        length = min(units * self.unit_length, self.max_frames)
        start = int(torch.randint(frames - length + 1, ()))
        window = (entry.motion[start : start + length] - self.mean) / self.std
        motion = torch.zeros(self.max_frames, window.shape[1], dtype=torch.float32)
        motion[:length] = torch.from_numpy(window.astype(np.float32))
        mask = torch.zeros(1, 1, self.max_frames, dtype=torch.bool)
        mask[..., :length] = True
        phi = None if entry.phi is None else torch.from_numpy(entry.phi.copy())
        # [T, 263] -> [263, 1, T]: MDM's layout (features as channels, one "joint", frames last).
        return motion.T.unsqueeze(1).contiguous(), mask, caption.text, length, phi

    def normalize(self, features: np.ndarray) -> np.ndarray:
        return (features - self.mean) / self.std

    def denormalize(self, features: np.ndarray) -> np.ndarray:
        return features * self.std + self.mean


class _CorruptClip(Exception):
    """Internal: one clip cannot be read; the loader skips and counts it."""


def collate(items: Sequence[Item]) -> dict[str, Any]:
    """Batch items: ``motion`` [bs,263,1,196], ``mask`` [bs,1,1,196] bool, ``text`` list, ``lengths`` int64,
    ``phi`` [bs,3] float32 (None when the dataset has no physics parameters)."""
    if not items:
        raise DatasetError("collate: got an empty batch")
    phis = [it[4] for it in items]
    if any(p is None for p in phis) and not all(p is None for p in phis):
        raise DatasetError("collate: a batch mixes items with and without phi (physics parameters)")
    return {
        "motion": torch.stack([it[0] for it in items]),
        "mask": torch.stack([it[1] for it in items]),
        "text": [it[2] for it in items],
        "lengths": torch.tensor([it[3] for it in items], dtype=torch.int64),
        "phi": None if phis[0] is None else torch.stack(phis),
    }
