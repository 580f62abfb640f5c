"""The assembled text-motion evaluator: T2M encoders + word vectors + the evaluator's feature statistics.

Two sets of files fit it (:class:`EvaluatorFiles`):

- ours, bundled under ``simdiff/assets/evaluator/`` (``finest.tar``, ``glove/our_vab_*``, ``t2m_mean.npy``,
  ``t2m_std.npy``, ``config.json``), trained on the built-in library by :mod:`simdiff.evaluation.train_evaluator`;
- the official HumanML3D one: ``t2m/text_mot_match/model/finest.tar``, the ``glove/`` folder and MDM's
  ``dataset/t2m_mean.npy``/``t2m_std.npy``, named explicitly by the user.

Motions are given as raw (un-normalised) 263-d features; a model's output is first de-normalised with its
dataset's Mean/Std, then normalised here with the evaluator's own statistics (the official convention).
"""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from simdiff import normalization
from simdiff.errors import DatasetError, InvalidMotionError, MissingAssetError
from simdiff.evaluation.t2m import EvaluatorConfig, T2MEncoders, load_encoders
from simdiff.evaluation.word_vectors import WordVectorizer
from simdiff.motion_value import FEATURE_DIM

#: Where the evaluator trained on the built-in library ships.
BUNDLED_DIR = Path(__file__).resolve().parents[1] / "assets" / "evaluator"


@dataclasses.dataclass(frozen=True)
class EvaluatorFiles:
    """The four things an evaluator is made of."""

    checkpoint: Path
    glove_dir: Path
    mean: Path
    std: Path

    @classmethod
    def in_folder(cls, folder: str | Path) -> "EvaluatorFiles":
        """Our layout: ``finest.tar``, ``glove/``, ``t2m_mean.npy``, ``t2m_std.npy`` in one folder."""
        folder = Path(folder)
        return cls(folder / "finest.tar", folder / "glove", folder / normalization.EVALUATOR_MEAN_FILE,
                   folder / normalization.EVALUATOR_STD_FILE)


def _load_stats(path: Path, name: str) -> np.ndarray:
    if not path.is_file():
        raise MissingAssetError(f"evaluator {name}: {path} not found (the official file is MDM's dataset/t2m_{name}.npy)")
    arr = np.load(path).astype(np.float32)
    if arr.shape != (FEATURE_DIM,) or not np.isfinite(arr).all():
        raise DatasetError(f"evaluator {name}: {path} must hold {FEATURE_DIM} finite values, got shape {arr.shape}")
    return arr


class TextMotionEvaluator:
    """Embeds captions and motions into the evaluator's shared space (numpy in, numpy out)."""

    def __init__(self, encoders: T2MEncoders, words: WordVectorizer, mean: np.ndarray, std: np.ndarray,
                 device: str | torch.device = "cpu") -> None:
        if words.dim != encoders.config.dim_word:
            raise DatasetError(f"word vectors: {words.dim}-d, but the text encoder takes {encoders.config.dim_word}-d")
        if (np.asarray(std) <= 0).any():
            raise DatasetError("evaluator std: every entry must be > 0")
        self.source = "given"  # what it was loaded from: "bundled" or the checkpoint's path (load_evaluator)
        self.encoders = encoders.to(device).eval()
        self.words = words
        self.mean = np.asarray(mean, dtype=np.float32)
        self.std = np.asarray(std, dtype=np.float32)
        self.device = torch.device(device)

    @property
    def config(self) -> EvaluatorConfig:
        return self.encoders.config

    # ------------------------------------------------------------------------------------ batch building
    def text_batch(self, token_lists: Sequence[Sequence[str]]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Word vectors (B, L, 300), POS one-hots (B, L, 15) and token counts for ``word/POS`` token lists."""
        encoded = [self.words.encode(t, self.config.max_text_len) for t in token_lists]
        return (torch.from_numpy(np.stack([e[0] for e in encoded])).to(self.device),
                torch.from_numpy(np.stack([e[1] for e in encoded])).to(self.device),
                torch.tensor([e[2] for e in encoded], dtype=torch.int64))

    def motion_batch(self, motions: Sequence[np.ndarray]) -> tuple[torch.Tensor, torch.Tensor]:
        """Raw (T_i, 263) features -> normalised, zero-padded (B, 196, 263) and lengths (cropped to 196)."""
        cap = self.config.max_motion_length
        batch = np.zeros((len(motions), cap, FEATURE_DIM), dtype=np.float32)
        lengths = []
        for i, m in enumerate(motions):
            m = np.asarray(m, dtype=np.float32)
            if m.ndim != 2 or m.shape[1] != FEATURE_DIM or len(m) < self.config.unit_length:
                raise InvalidMotionError(f"motions[{i}]: expected (T >= {self.config.unit_length}, {FEATURE_DIM}) "
                                         f"features, got shape {m.shape}")
            n = min(len(m), cap)
            batch[i, :n] = (m[:n] - self.mean) / self.std
            lengths.append(n)
        return torch.from_numpy(batch).to(self.device), torch.tensor(lengths, dtype=torch.int64)

    # ------------------------------------------------------------------------------------ embeddings
    @torch.no_grad()
    def text_embeddings(self, token_lists: Sequence[Sequence[str]], batch_size: int = 256) -> np.ndarray:
        out = [self.encoders.encode_text(*self.text_batch(token_lists[i: i + batch_size])).cpu().numpy()
               for i in range(0, len(token_lists), batch_size)]
        return np.concatenate(out) if out else np.zeros((0, self.config.dim_coemb_hidden), np.float32)

    @torch.no_grad()
    def motion_embeddings(self, motions: Sequence[np.ndarray], batch_size: int = 256) -> np.ndarray:
        out = [self.encoders.encode_motion(*self.motion_batch(motions[i: i + batch_size])).cpu().numpy()
               for i in range(0, len(motions), batch_size)]
        return np.concatenate(out) if out else np.zeros((0, self.config.dim_coemb_hidden), np.float32)


def load_evaluator(files: EvaluatorFiles | None = None, device: str | torch.device = "cpu") -> TextMotionEvaluator:
    """The bundled evaluator (``files=None``) or one from explicit files, e.g. the official T2M release."""
    if files is None:
        files = EvaluatorFiles.in_folder(BUNDLED_DIR)
        if not files.checkpoint.is_file():
            raise MissingAssetError(
                f"bundled text-motion evaluator not found at {BUNDLED_DIR} (train one with "
                f"`python -m simdiff.evaluation.train_evaluator --dataset datasets/library --out {BUNDLED_DIR}`)"
            )
    encoders = load_encoders(files.checkpoint)
    words = WordVectorizer.from_glove_dir(files.glove_dir)
    evaluator = TextMotionEvaluator(encoders, words, _load_stats(files.mean, "mean"), _load_stats(files.std, "std"),
                                    device)
    evaluator.source = "bundled" if files.checkpoint.parent == BUNDLED_DIR else str(files.checkpoint)
    return evaluator
