"""Feature normalisation: HumanML3D's Mean/Std (load, or compute for a new dataset) and the T2M evaluators' stats.

The diffusion model sees ``(features - Mean) / Std``. HumanML3D's Std is one value per feature block (the mean
of the per-dimension stds inside the block), so no single dimension of a block dominates the loss. The T2M
evaluators were trained with their own stats (``t2m_mean.npy``, ``t2m_std.npy``: root and foot-contact stds
divided by 25), so generated motions are de-normalised with Mean/Std and re-normalised with those before scoring.
"""
from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from simdiff import rotations as rot
from simdiff.errors import DatasetError, MissingAssetError
from simdiff.motion import FEATURE_BLOCKS, FOOT_CONTACT, ROOT_LIN_VEL, ROOT_ROT_VEL, ROOT_Y
from simdiff.motion_value import FEATURE_DIM

log = logging.getLogger(__name__)

MEAN_FILE, STD_FILE = "Mean.npy", "Std.npy"
EVALUATOR_MEAN_FILE, EVALUATOR_STD_FILE = "t2m_mean.npy", "t2m_std.npy"
#: T2M's ``feat_bias``: the evaluators' stds for root and foot-contact blocks are the dataset's divided by this.
EVALUATOR_FEAT_BIAS = 25.0
_BIASED_BLOCKS = (ROOT_ROT_VEL, ROOT_LIN_VEL, ROOT_Y, FOOT_CONTACT)


def _load_pair(folder: Path, mean_name: str, std_name: str) -> tuple[np.ndarray, np.ndarray]:
    folder = Path(folder)
    out = []
    for name in (mean_name, std_name):
        path = folder / name
        if not path.is_file():
            raise MissingAssetError(f"normalisation stats: {path} not found (expected {mean_name} and {std_name} "
                                    f"in {folder})")
        try:
            arr = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise DatasetError(f"normalisation stats: cannot read {path}: {exc}") from exc
        if arr.shape != (FEATURE_DIM,) or not np.isfinite(arr).all():
            raise DatasetError(f"normalisation stats: {path} must hold {FEATURE_DIM} finite numbers, got shape "
                               f"{arr.shape}" + ("" if np.isfinite(arr).all() else " with NaN/inf"))
        out.append(arr.astype(np.float32))
    mean, std = out
    if (std <= 0).any():
        raise DatasetError(f"normalisation stats: {folder / std_name} has non-positive entries at "
                           f"{np.flatnonzero(std <= 0)[:10].tolist()}")
    return mean, std


def load_stats(path_dir: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(mean, std), each (263,) float32, from ``Mean.npy`` and ``Std.npy`` in ``path_dir``."""
    return _load_pair(Path(path_dir), MEAN_FILE, STD_FILE)


def load_evaluator_stats(path_dir: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(mean, std) of the T2M evaluators, from ``t2m_mean.npy`` and ``t2m_std.npy`` in ``path_dir``."""
    return _load_pair(Path(path_dir), EVALUATOR_MEAN_FILE, EVALUATOR_STD_FILE)


def compute_stats(features: Iterable[Any]) -> tuple[np.ndarray, np.ndarray]:
    """HumanML3D's ``mean_variance``: per-dimension mean over every frame of every clip, and the std with one
    value per feature block (the block's mean per-dimension std). ``features``: arrays of shape (T_i, 263)."""
    arrays = []
    for i, f in enumerate(features):
        f = np.asarray(f, dtype=np.float64)
        if f.ndim != 2 or f.shape[1] != FEATURE_DIM or len(f) == 0:
            raise DatasetError(f"compute_stats: features[{i}] must have shape (T, {FEATURE_DIM}), got {f.shape}")
        if not np.isfinite(f).all():
            raise DatasetError(f"compute_stats: features[{i}] contains NaN or inf")
        arrays.append(f)
    if not arrays:
        raise DatasetError("compute_stats: no feature arrays given")
    data = np.concatenate(arrays, 0)
    mean, std = data.mean(0), data.std(0)
    for block in FEATURE_BLOCKS:
        std[block] = std[block].mean()
    if (std <= 0).any():
        raise DatasetError(f"compute_stats: a feature block is constant over all {len(data)} frames "
                           f"(dims {np.flatnonzero(std <= 0)[:10].tolist()}); cannot normalise")
    log.info("computed feature stats over %d clips, %d frames", len(arrays), len(data))
    return mean.astype(np.float32), std.astype(np.float32)


def evaluator_stats(mean: np.ndarray, std: np.ndarray,
                    feat_bias: float = EVALUATOR_FEAT_BIAS) -> tuple[np.ndarray, np.ndarray]:
    """T2M's evaluator convention from dataset stats: root and foot-contact stds divided by ``feat_bias``."""
    std = np.array(std, dtype=np.float32, copy=True)
    for block in _BIASED_BLOCKS:
        std[block] /= feat_bias
    return np.array(mean, dtype=np.float32, copy=True), std


def _like(stat: np.ndarray, x: Any) -> Any:
    xp = rot.array_module(x)
    if xp is np:
        return stat
    return xp.as_tensor(np.array(stat), dtype=x.dtype, device=x.device)


def normalize(features: Any, mean: np.ndarray, std: np.ndarray) -> Any:
    """(features - mean) / std over the last axis (numpy or torch)."""
    return (features - _like(mean, features)) / _like(std, features)


def denormalize(x: Any, mean: np.ndarray, std: np.ndarray) -> Any:
    """x * std + mean over the last axis (numpy or torch)."""
    return x * _like(std, x) + _like(mean, x)


def to_evaluator(x: Any, stats: tuple[np.ndarray, np.ndarray],
                 evaluator: tuple[np.ndarray, np.ndarray]) -> Any:
    """Features normalised with the dataset ``stats`` -> normalised with the evaluator's stats."""
    return normalize(denormalize(x, *stats), *evaluator)
