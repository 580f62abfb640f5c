"""Capture-like artifacts at the levels HumanML3D shows, applied to a share of library clips.

Real motion capture is not clean, and SimDiff's point is that the simulator removes what is not physical. Each
artifact acts on the pose tracks (before the rig), so bone lengths stay exact:

- ``jitter``: white noise on the pelvis position (2-4 mm) and on the arm and spine angles.
- ``sliding``: every planted foot creeps along the ground at 0.3-1.0 mm per frame while it is down.
- ``penetration``: for 0.3-0.8 s the whole body sinks 10-25 mm into the floor. HumanML3D's floor rule (lowest
  joint of the clip at height 0) then lifts the clip, so the rest of it floats by that much: the ~20 mm
  floating CLoSD measures on HumanML3D has exactly this origin.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from simdiff.data.library.body import SIDES, Tracks
from simdiff.data.library.curves import frame_times, smoothstep, window

KINDS = ("jitter", "sliding", "penetration")


def _planted_runs(toe: np.ndarray) -> list[tuple[int, int]]:
    down = toe[:, 1] < 1e-6
    still = np.concatenate([[False], np.linalg.norm(np.diff(toe, axis=0), axis=1) < 1e-6])
    mask = down & (still | np.roll(still, -1))
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2])]


def apply_artifacts(tr: Tracks, rng: np.random.Generator, kinds: tuple[str, ...]) -> dict[str, Any]:
    """Apply ``kinds`` to ``tr`` in place; returns what was done (for ``meta/<id>.json``)."""
    done: dict[str, Any] = {}
    frames = tr.frames
    if "jitter" in kinds:
        sigma = float(rng.uniform(0.002, 0.004))
        tr.root += rng.normal(0.0, sigma, tr.root.shape)
        ang = float(rng.uniform(0.005, 0.015))
        tr.spine += rng.normal(0.0, ang, tr.spine.shape)
        for s in SIDES:
            tr.shoulder[s] += rng.normal(0.0, ang, tr.shoulder[s].shape)
            tr.elbow[s] += rng.normal(0.0, ang, frames)
        done["jitter"] = {"root_sigma_mm": round(sigma * 1000, 2), "angle_sigma_rad": round(ang, 4)}
    if "sliding" in kinds:
        speed = float(rng.uniform(0.0003, 0.001))
        for s in SIDES:
            for a, b in _planted_runs(tr.toe[s]):
                heading = rng.uniform(0, 2 * np.pi)
                step = speed * np.array([np.sin(heading), 0.0, np.cos(heading)])
                creep = np.arange(b - a)[:, None] * step
                tr.toe[s][a:b] += creep
                tail = min(8, frames - b)  # the lifted foot blends back onto its planned swing
                if tail > 0 and b > a:
                    tr.toe[s][b : b + tail] += creep[-1] * (1.0 - smoothstep(np.linspace(0.0, 1.0, tail)))[:, None]
        done["sliding"] = {"mm_per_frame": round(speed * 1000, 3)}
    if "penetration" in kinds:
        depth = float(rng.uniform(0.010, 0.025))
        seconds = float(rng.uniform(0.3, 0.8))
        t = frame_times(frames)
        start = float(rng.uniform(0.0, max(t[-1] - seconds, 0.0)))
        sink = depth * window(t, start, start + seconds, 0.1)
        tr.root[:, 1] -= sink
        for s in SIDES:
            tr.toe[s][:, 1] -= sink
        done["penetration"] = {"depth_mm": round(depth * 1000, 1), "start_s": round(start, 2), "seconds": round(seconds, 2),
                               "floating_after_floor_rule_mm": round(depth * 1000, 1)}
    return done
