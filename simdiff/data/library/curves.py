"""Smooth scalar curves of time used by the motion families (all C1 or better, vectorised over frames)."""
from __future__ import annotations

import numpy as np

from simdiff.skeleton import FPS

#: Earth gravity (m/s^2) that every flight phase of the library obeys.
GRAVITY = 9.81


def frame_times(frames: int) -> np.ndarray:
    return np.arange(frames, dtype=np.float64) / FPS


def smoothstep(x: np.ndarray) -> np.ndarray:
    """0 below 0, 1 above 1, C2 quintic in between."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (x * (6 * x - 15) + 10)


def ramp(t: np.ndarray, start: float, end: float) -> np.ndarray:
    """Smooth 0 -> 1 between ``start`` and ``end`` seconds."""
    return smoothstep((t - start) / max(end - start, 1e-6))


def window(t: np.ndarray, start: float, end: float, fade: float) -> np.ndarray:
    """Smooth 0 -> 1 -> 0: rises over ``fade`` s from ``start``, falls over ``fade`` s to ``end``."""
    fade = min(fade, 0.5 * (end - start))
    return ramp(t, start, start + fade) * (1.0 - ramp(t, end - fade, end))


def bump(t: np.ndarray, start: float, end: float) -> np.ndarray:
    """sin^2 pulse: 0 at ``start``, 1 in the middle, 0 at ``end`` (zero slope at both ends)."""
    x = np.clip((t - start) / max(end - start, 1e-6), 0.0, 1.0)
    return np.sin(np.pi * x) ** 2


def hermite(t: np.ndarray, knots: list[tuple[float, np.ndarray, np.ndarray]]) -> np.ndarray:
    """Cubic Hermite through ``(time, value, velocity)`` knots (values any shape); constant outside."""
    times = np.array([k[0] for k in knots])
    values = np.stack([np.asarray(k[1], dtype=np.float64) for k in knots])
    slopes = np.stack([np.asarray(k[2], dtype=np.float64) for k in knots])
    out = np.empty((len(t),) + values.shape[1:])
    idx = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(knots) - 2)
    h = times[idx + 1] - times[idx]
    s = np.clip((t - times[idx]) / h, 0.0, 1.0)
    shape = (-1,) + (1,) * (values.ndim - 1)
    s, h = s.reshape(shape), h.reshape(shape)
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    out[:] = h00 * values[idx] + h10 * h * slopes[idx] + h01 * values[idx + 1] + h11 * h * slopes[idx + 1]
    return out


def ballistic_velocity(p0: np.ndarray, p1: np.ndarray, duration: float) -> np.ndarray:
    """Take-off velocity that carries a body from ``p0`` to ``p1`` in ``duration`` s under Earth gravity (-Y)."""
    v = (np.asarray(p1, dtype=np.float64) - p0) / duration
    v[1] += 0.5 * GRAVITY * duration
    return v


def ballistic(t: np.ndarray, t0: float, p0: np.ndarray, v0: np.ndarray) -> np.ndarray:
    """Positions (len(t),3) of a point thrown from ``p0`` with ``v0`` at ``t0``."""
    tau = (t - t0)[:, None]
    out = p0 + v0 * tau
    out[:, 1] -= 0.5 * GRAVITY * tau[:, 0] ** 2
    return out
