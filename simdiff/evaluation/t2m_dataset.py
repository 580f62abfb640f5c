"""A dataset split as the T2M evaluator sees it: raw (T,263) motions with their ``word/POS`` captions.

Same entry rules as the training loader (:mod:`simdiff.data.humanml3d`, MDM's ``Text2MotionDatasetV2``): keep
``40 <= len < 200``; a caption with a span is its own sub-clip; whole-clip captions share one entry. A draw picks
one caption and a random window whose length is a multiple of 4 (one unit shorter with probability 1/3).
Unlike the training loader this keeps the tokens (the evaluator's text encoder needs the POS tags) and leaves
features un-normalised: the evaluator normalises with its own statistics.
"""
from __future__ import annotations

import dataclasses
import logging
from pathlib import Path
from typing import Sequence

import numpy as np

from simdiff.data import folder
from simdiff.data.folder import Caption
from simdiff.data.humanml3d import MAX_SOURCE_FRAMES, MIN_FRAMES, UNIT_LENGTH
from simdiff.errors import DatasetError
from simdiff.skeleton import FPS, MAX_FRAMES

log = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class Entry:
    name: str  # clip id, or ``<id>#<k>`` for a caption-span sub-clip
    motion: np.ndarray  # (T, 263) raw features
    captions: tuple[Caption, ...]


@dataclasses.dataclass(frozen=True)
class Draw:
    """One evaluation sample: a caption's tokens and a motion window (raw features, ``length`` rows)."""

    name: str
    caption: Caption
    motion: np.ndarray
    length: int


class CaptionedMotions:
    """The clips of one split of a HumanML3D-layout folder, with their captions (tokens kept)."""

    def __init__(self, root: str | Path, split: str, *, min_frames: int = MIN_FRAMES,
                 unit_length: int = UNIT_LENGTH, max_frames: int = MAX_FRAMES) -> None:
        self.root = Path(root)
        self.split = split
        self.unit_length = unit_length
        self.max_frames = max_frames
        self.entries: list[Entry] = []
        skipped = 0
        for clip_id in folder.read_split(self.root, split):
            feat_path = self.root / folder.FEATURES_DIR / f"{clip_id}.npy"
            text_path = self.root / folder.TEXTS_DIR / f"{clip_id}.txt"
            if not feat_path.is_file() or not text_path.is_file():
                skipped += 1
                log.warning("skipping clip %s: %s or %s missing", clip_id, feat_path.name, text_path.name)
                continue
            motion = folder.load_features(feat_path)
            captions = folder.read_captions(text_path)
            if not min_frames <= len(motion) < MAX_SOURCE_FRAMES:
                continue
            for k, cap in enumerate(c for c in captions if not c.whole_clip):
                sub = motion[int(cap.start * FPS): int(cap.end * FPS)]
                if min_frames <= len(sub) < MAX_SOURCE_FRAMES:
                    self.entries.append(Entry(f"{clip_id}#{k}", sub, (cap,)))
            whole = tuple(c for c in captions if c.whole_clip)
            if whole:
                self.entries.append(Entry(clip_id, motion, whole))
        if not self.entries:
            raise DatasetError(f"{self.root / (split + '.txt')}: no clip of {min_frames} to {MAX_SOURCE_FRAMES - 1} "
                               f"frames with captions ({skipped} missing)")

    def __len__(self) -> int:
        return len(self.entries)

    def token_lists(self) -> list[tuple[str, ...]]:
        """Every caption's tokens (for building a vocabulary)."""
        return [c.tokens for e in self.entries for c in e.captions]

    def draw(self, index: int, rng: np.random.Generator) -> Draw:
        """One random caption and crop of entry ``index`` (the official evaluation loader's sampling)."""
        entry = self.entries[index]
        caption = entry.captions[int(rng.integers(len(entry.captions)))]
        units = len(entry.motion) // self.unit_length
        if rng.integers(3) == 2:  # the official coin over (single, single, double)
            units -= 1
        length = min(units * self.unit_length, self.max_frames)
        start = int(rng.integers(len(entry.motion) - length + 1))
        return Draw(entry.name, caption, entry.motion[start: start + length], length)

    def draws(self, rng: np.random.Generator, indices: Sequence[int] | None = None) -> list[Draw]:
        """One draw per entry (or per ``indices``), in that order."""
        indices = range(len(self.entries)) if indices is None else indices
        return [self.draw(int(i), rng) for i in indices]
