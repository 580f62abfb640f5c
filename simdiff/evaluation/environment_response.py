"""How a generated motion responds to its environment: jump apex, flight time, wind drift, rank correlation.

numpy only (scipy for the rank correlation). Motions are (T, 22, 3) joints in the HumanML3D frame (Y up, metres,
20 fps) as :func:`simdiff.generate` returns them: frame 0's root at the origin, facing +Z, so wind w_x pushes
along +X and w_y along +Z (the project's physics frame).

- :func:`pelvis_apex`: highest pelvis height above the clip's own floor (its lowest joint over all frames), so a
  clip that sinks or floats as a whole is measured against itself.
- :func:`flight_time`: the longest span (seconds) with every foot joint above ``clearance`` over that floor.
- :func:`horizontal_drift`: the pelvis's horizontal displacement from the first to the last frame, (dx, dz);
  the wind's effect is ``horizontal_drift(with_wind) - horizontal_drift(same seed, no wind)``.
- :func:`spearman_rho`: Spearman's rank correlation (ties get average ranks); NaN when either side is constant
  (no ranking to correlate: a model that does not respond at all).
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from scipy import stats

from simdiff.errors import InvalidMotionError
from simdiff.skeleton import FOOT_JOINTS, FPS, NUM_JOINTS

PELVIS = 0
#: Feet higher than this above the clip's floor count as off the ground (m); joint centres sit ~2-8 cm above
#: the sole when standing, so the threshold is above the ankle's standing height.
FLIGHT_CLEARANCE = 0.12
#: The issue's environment-response targets: apex against |g| ranks with Spearman rho at most this ...
RHO_TARGET = -0.9
#: ... and the wind's added drift has the wind's sign in at least this share of same-seed pairs at |w| = 10 N.
WIND_SIGN_TARGET = 0.95
#: The gravities the apex target is measured over: Moon, Mars, Earth, and two stronger ones (m/s^2).
GRAVITIES: tuple[float, ...] = (-1.62, -3.71, -9.81, -15.0, -20.0)


def _joints(joints: np.ndarray) -> np.ndarray:
    arr = np.asarray(joints, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[1:] != (NUM_JOINTS, 3) or len(arr) < 2:
        raise InvalidMotionError(f"joints: expected shape (T >= 2, {NUM_JOINTS}, 3), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise InvalidMotionError("joints: non-finite values (NaN or inf)")
    return arr


def pelvis_apex(joints: np.ndarray) -> float:
    """max_t pelvis_y(t) - min over all joints and frames of y (m)."""
    arr = _joints(joints)
    return float(arr[:, PELVIS, 1].max() - arr[:, :, 1].min())


def flight_time(joints: np.ndarray, clearance: float = FLIGHT_CLEARANCE, fps: float = FPS) -> float:
    """Longest run of frames with every foot joint above ``clearance`` over the clip's floor, in seconds."""
    arr = _joints(joints)
    floor = arr[:, :, 1].min()
    airborne = (arr[:, list(FOOT_JOINTS), 1] - floor > clearance).all(axis=1)
    longest = run = 0
    for flag in airborne:
        run = run + 1 if flag else 0
        longest = max(longest, run)
    return longest / fps


def horizontal_drift(joints: np.ndarray) -> np.ndarray:
    """Pelvis displacement (dx, dz) from the first to the last frame (m)."""
    arr = _joints(joints)
    return arr[-1, PELVIS, [0, 2]] - arr[0, PELVIS, [0, 2]]


def wind_drift(with_wind: np.ndarray, without_wind: np.ndarray, wind: Sequence[float]) -> float:
    """The drift the wind added, projected on the wind's direction (m; positive = along the wind).

    ``wind`` is (w_x, w_y) in the physics frame, i.e. along +X and +Z of the motion. The two motions must come
    from the same seed (same initial noise) so that the difference isolates the wind's effect.
    """
    w = np.asarray(wind, dtype=np.float64)
    norm = float(np.linalg.norm(w))
    if w.shape != (2,) or not math.isfinite(norm) or norm == 0.0:
        raise InvalidMotionError(f"wind: expected a non-zero finite (w_x, w_y), got {wind!r}")
    delta = horizontal_drift(with_wind) - horizontal_drift(without_wind)
    return float(delta @ (w / norm))


def spearman_rho(x: Sequence[float], y: Sequence[float]) -> float:
    """Spearman's rho of paired samples (average ranks for ties); NaN if either side is constant.

    Rounded to 12 decimals: rho of few samples takes exact values (one swapped pair of five gives -0.9), which
    scipy's floating point returns as -0.8999999999999998 and a ``<= RHO_TARGET`` test would then fail.
    """
    a, b = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1 or len(a) < 2:
        raise InvalidMotionError(f"spearman_rho: expected two equal-length 1-d sequences (>= 2), got {a.shape}, {b.shape}")
    if np.ptp(a) == 0 or np.ptp(b) == 0:
        return float("nan")
    return round(float(stats.spearmanr(a, b).statistic), 12)


def sign_agreement(drifts: Sequence[float]) -> float:
    """Share of drifts (already projected on the wind direction) that are strictly positive."""
    d = np.asarray(drifts, dtype=np.float64)
    if d.size == 0:
        return float("nan")
    return float((d > 0).mean())
