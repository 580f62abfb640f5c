"""Timestep respacing: sample with a subset of the T trained timesteps (MDM / improved-DDPM's ``respace.py``).

``space_timesteps`` reproduces the official accumulated floating-point loop exactly, because the closed form
round(i (S-1)/(c-1)) picks different steps (100 and 300 instead of 99 and 299 for "15,15,8,6,6"), and a sampler that
keeps other timesteps is not the paper's sampler. The kept steps get betas recomputed from their alpha-bar values,
and the network is still called with the ORIGINAL timestep of each kept step.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from simdiff.errors import ConfigError
from simdiff.diffusion.schedule import GaussianDiffusion

SPEC_FORMS = '"c1,c2,...,cn" (steps per equal section, e.g. "15,15,8,6,6" or "50") or "ddimN" (integer stride, N steps)'


def space_timesteps(num_timesteps: int, spec: str | Sequence[int]) -> list[int]:
    """The original timesteps kept by ``spec``, ascending.

    ``spec`` is either "ddimN" (the smallest integer stride i >= 1 with len(range(0, T, i)) == N) or section counts
    (a comma string or a sequence of ints): the T steps are cut into n = len(counts) sections of T // n steps, the
    first T % n one step longer; a section of size S starting at ``start`` with count c keeps start + round(cur)
    for cur = 0, (S-1)/(c-1), 2 (S-1)/(c-1), ... accumulated in floating point (c = 1 keeps the section start).
    """
    if isinstance(spec, str) and spec.startswith("ddim"):
        try:
            desired = int(spec[len("ddim"):])
        except ValueError:
            raise ConfigError(f"space_timesteps spec: expected {SPEC_FORMS}, got {spec!r}") from None
        for stride in range(1, num_timesteps):
            if len(range(0, num_timesteps, stride)) == desired:
                return list(range(0, num_timesteps, stride))
        raise ConfigError(
            f"space_timesteps spec {spec!r}: no integer stride gives exactly {desired} of {num_timesteps} steps")
    counts = _parse_counts(spec)
    size_per, extra = divmod(num_timesteps, len(counts))
    start, kept = 0, []
    for i, count in enumerate(counts):
        size = size_per + (1 if i < extra else 0)
        if size < count:
            raise ConfigError(
                f"space_timesteps spec {spec!r}: section {i} has {size} steps, cannot keep {count} of them")
        stride = 1 if count <= 1 else (size - 1) / (count - 1)
        cur = 0.0
        for _ in range(count):
            kept.append(start + round(cur))
            cur += stride
        start += size
    if not kept:
        raise ConfigError(f"space_timesteps spec {spec!r}: keeps no timestep")
    return sorted(set(kept))


def _parse_counts(spec: str | Sequence[int]) -> list[int]:
    try:
        counts = [int(c) for c in spec.split(",")] if isinstance(spec, str) else [int(c) for c in spec]
    except (TypeError, ValueError):
        raise ConfigError(f"space_timesteps spec: expected {SPEC_FORMS}, got {spec!r}") from None
    if not counts or any(c < 0 for c in counts):
        raise ConfigError(f"space_timesteps spec: expected {SPEC_FORMS} with counts >= 0, got {spec!r}")
    return counts


def respace(base: GaussianDiffusion, timesteps: Sequence[int]) -> tuple[GaussianDiffusion, np.ndarray]:
    """The schedule over the kept ``timesteps`` (ascending original indices) and its index -> original map.

    beta'_k = 1 - abar[t_k] / abar[t_{k-1}] (abar[t_{-1}] = 1), so the respaced chain has exactly the kept steps'
    alpha-bar values.
    """
    kept = np.asarray(sorted(set(int(t) for t in timesteps)), dtype=np.int64)
    if kept.size == 0 or kept[0] < 0 or kept[-1] >= base.num_timesteps:
        raise ConfigError(f"respace timesteps: expected values in [0, {base.num_timesteps}), got {list(timesteps)!r}")
    abar = base.alphas_cumprod[kept]
    prev = np.append(1.0, abar[:-1])
    return GaussianDiffusion(1.0 - abar / prev), kept
