"""Text-motion metrics of the T2M protocol (Guo et al. 2022, as run by MDM), on evaluator embeddings. numpy only.

Inputs are co-embeddings from the evaluator (:mod:`simdiff.evaluation.evaluator`): ``text`` and ``motion``
(N, D) with row i of each describing the same sample.

- R-precision top-1/2/3: in consecutive batches of exactly 32 (a short last batch is dropped, as the official
  loader's ``drop_last``), the fraction of texts whose own motion is among the k nearest of the 32 by Euclidean
  distance. Shuffle before calling, as the protocol does.
- MM-Dist: mean distance between each text and its own motion (over the same batches).
- FID: Frechet distance between Gaussians fitted to two motion-embedding sets.
- Diversity: mean distance between 300 random pairs of motion embeddings.
- MultiModality: per caption, mean distance between 10 random pairs of its generations.
- Replications are summarised as mean +- 1.96 std / sqrt(n).
"""
from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np
from scipy import linalg

from simdiff.errors import ConfigError

R_PRECISION_BATCH = 32
TOP_K = 3
DIVERSITY_TIMES = 300
MULTIMODALITY_TIMES = 10


def _embeddings(name: str, x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or not np.isfinite(x).all():
        raise ConfigError(f"{name}: expected a finite (N, D) embedding array, got shape {x.shape}")
    return x


def euclidean_distance_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, M) Euclidean distances between rows of ``a`` (N, D) and ``b`` (M, D)."""
    sq = (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * a @ b.T
    return np.sqrt(np.maximum(sq, 0.0))  # rounding can make a zero distance slightly negative


@dataclasses.dataclass(frozen=True)
class Matching:
    """R-precision top-1..k and MM-Dist of one pass over the data."""

    r_precision: tuple[float, ...]
    mm_dist: float
    samples: int  # texts scored (a multiple of the batch size)


def matching_scores(
    text: np.ndarray, motion: np.ndarray, batch_size: int = R_PRECISION_BATCH, top_k: int = TOP_K
) -> Matching:
    """R-precision top-1..``top_k`` and MM-Dist over consecutive batches of exactly ``batch_size``."""
    text, motion = _embeddings("text", text), _embeddings("motion", motion)
    if text.shape != motion.shape:
        raise ConfigError(f"text/motion: expected equal shapes (paired rows), got {text.shape} and {motion.shape}")
    batches = len(text) // batch_size
    if batches == 0:
        raise ConfigError(f"text: R-precision needs at least one full batch of {batch_size}, got {len(text)} rows")
    hits = np.zeros(top_k)
    mm_total = 0.0
    for b in range(batches):
        sl = slice(b * batch_size, (b + 1) * batch_size)
        dist = euclidean_distance_matrix(text[sl], motion[sl])
        mm_total += float(np.trace(dist))
        # Rank of each text's own motion among the batch (0 = nearest); stable sort, as the official argsort.
        order = np.argsort(dist, axis=1, kind="stable")
        rank = np.argmax(order == np.arange(batch_size)[:, None], axis=1)
        hits += (rank[:, None] < np.arange(1, top_k + 1)[None, :]).sum(0)
    n = batches * batch_size
    return Matching(tuple(float(h) / n for h in hits), mm_total / n, n)


def gaussian_stats(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and covariance (rows are samples, unbiased) of an embedding set."""
    x = _embeddings("embeddings", x)
    if len(x) < 2:
        raise ConfigError(f"embeddings: a covariance needs at least 2 rows, got {len(x)}")
    return x.mean(axis=0), np.cov(x, rowvar=False)


def frechet_distance(mu1: np.ndarray, sigma1: np.ndarray, mu2: np.ndarray, sigma2: np.ndarray,
                     eps: float = 1e-6) -> float:
    """||mu1 - mu2||^2 + Tr(S1 + S2 - 2 (S1 S2)^1/2), as in the official FID code (same eps fallback)."""
    mu1, mu2 = np.atleast_1d(mu1), np.atleast_1d(mu2)
    sigma1, sigma2 = np.atleast_2d(sigma1), np.atleast_2d(sigma2)
    if mu1.shape != mu2.shape or sigma1.shape != sigma2.shape:
        raise ConfigError(f"FID: mean/covariance shapes differ: {mu1.shape}/{mu2.shape}, {sigma1.shape}/{sigma2.shape}")
    diff = mu1 - mu2
    covmean = linalg.sqrtm(sigma1 @ sigma2)
    if not np.isfinite(covmean).all():
        # Near-singular product: regularise both covariances a little, as the official implementation does.
        offset = np.eye(sigma1.shape[0]) * eps
        covmean = linalg.sqrtm((sigma1 + offset) @ (sigma2 + offset))
    covmean = np.real(covmean)  # sqrtm returns tiny imaginary parts from rounding
    return float(diff @ diff + np.trace(sigma1) + np.trace(sigma2) - 2.0 * np.trace(covmean))


def fid(real: np.ndarray, generated: np.ndarray) -> float:
    """FID between the Gaussians of two motion-embedding sets."""
    return frechet_distance(*gaussian_stats(real), *gaussian_stats(generated))


def diversity(motion: np.ndarray, times: int = DIVERSITY_TIMES, rng: np.random.Generator | None = None) -> float:
    """Mean distance between ``times`` random pairs (two draws without replacement, paired in order)."""
    motion = _embeddings("motion", motion)
    if len(motion) < times:
        raise ConfigError(f"motion: Diversity over {times} pairs needs at least {times} rows, got {len(motion)}")
    rng = rng if rng is not None else np.random.default_rng()
    first = rng.choice(len(motion), times, replace=False)
    second = rng.choice(len(motion), times, replace=False)
    return float(np.linalg.norm(motion[first] - motion[second], axis=1).mean())


def multimodality(motion: np.ndarray, times: int = MULTIMODALITY_TIMES, rng: np.random.Generator | None = None) -> float:
    """``motion`` (captions, generations per caption, D): mean distance of ``times`` random pairs per caption."""
    motion = np.asarray(motion, dtype=np.float64)
    if motion.ndim != 3 or motion.shape[1] < times:
        raise ConfigError(
            f"motion: MultiModality expects (captions, generations >= {times}, D) embeddings, got {motion.shape}"
        )
    rng = rng if rng is not None else np.random.default_rng()
    first = rng.choice(motion.shape[1], times, replace=False)
    second = rng.choice(motion.shape[1], times, replace=False)
    return float(np.linalg.norm(motion[:, first] - motion[:, second], axis=2).mean())


@dataclasses.dataclass(frozen=True)
class Estimate:
    """A metric over replications: mean and 95% half-width 1.96 std / sqrt(n) (population std, as official)."""

    mean: float
    conf: float
    n: int

    def __str__(self) -> str:
        return f"{self.mean:.3f} ± {self.conf:.3f}"


def summarize(values: Sequence[float]) -> Estimate:
    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 1 or len(values) == 0:
        raise ConfigError(f"values: expected a non-empty list of replication results, got shape {values.shape}")
    return Estimate(float(values.mean()), float(1.96 * values.std() / np.sqrt(len(values))), len(values))
