"""The motion-family registry and the helpers every family builds on (standing pose, keyframed limbs)."""
from __future__ import annotations

import dataclasses
from typing import Any, Callable

import numpy as np

from simdiff.data.folder import MIN_FRAMES, Caption
from simdiff.data.library.body import FOOT_PITCH, SIDES, STAND_HEIGHT, TOE_OUT, TOE_REST_XZ, Tracks, foot_direction
from simdiff.data.library.curves import frame_times, hermite
from simdiff.skeleton import FPS, MAX_FRAMES



@dataclasses.dataclass
class FamilyClip:
    """What a family generator returns: the pose tracks, its parameters, and its captions."""

    tracks: Tracks
    params: dict[str, Any]
    captions: list[Caption]


Generator = Callable[[np.random.Generator], FamilyClip]
FAMILIES: dict[str, Generator] = {}


def family(name: str) -> Callable[[Generator], Generator]:
    def register(fn: Generator) -> Generator:
        FAMILIES[name] = fn
        return fn

    return register


def frames_for(seconds: float) -> int:
    return int(np.clip(round(seconds * FPS), MIN_FRAMES, MAX_FRAMES))


def other(side: str) -> str:
    return "right" if side == "left" else "left"


def stance_plants(width: float = 0.0, heading: float = 0.0, center: tuple[float, float] = (0.0, 0.0),
                  ahead: float = 0.08) -> dict[str, tuple[float, float, float]]:
    """Toe (x, z, yaw) of both feet standing side by side; ``width`` widens the stance."""
    out = {}
    c, s = np.cos(heading), np.sin(heading)
    for side, sign in (("left", 1.0), ("right", -1.0)):
        lx, lz = sign * (TOE_REST_XZ[0] + width), ahead
        out[side] = (center[0] + c * lx + s * lz, center[1] - s * lx + c * lz, heading + sign * TOE_OUT)
    return out


def standing(frames: int, rng: np.random.Generator, width: float = 0.0, height: float = STAND_HEIGHT,
             sway: float = 0.01) -> Tracks:
    """Both feet planted, a slow natural sway of the pelvis, arms relaxed."""
    t = frame_times(frames)
    plants = stance_plants(width)
    ph = rng.uniform(0, 2 * np.pi, 3)
    root = np.stack(
        [sway * np.sin(0.7 * t + ph[0]), height + 0.004 * np.sin(1.6 * t + ph[1]), 0.5 * sway * np.sin(0.5 * t + ph[2])], -1
    )
    toe = {s: np.tile([plants[s][0], 0.0, plants[s][1]], (frames, 1)) for s in SIDES}
    fdir = {s: foot_direction(np.full(frames, plants[s][2]), np.full(frames, FOOT_PITCH)) for s in SIDES}
    tr = Tracks(root=root, yaw=np.zeros(frames), toe=toe, foot_dir=fdir)
    for s in SIDES:
        tr.shoulder[s][:, 1] = 0.1
    tr.spine[:, 0] = 0.02
    return tr


def keys(t: np.ndarray, points: list[tuple[float, Any]]) -> np.ndarray:
    """Ease-in/ease-out curve through (time, value) keys (zero velocity at every key)."""
    pts = sorted(points, key=lambda p: p[0])
    knots = [(pts[0][0] - 100.0, np.asarray(pts[0][1], float), np.zeros_like(np.asarray(pts[0][1], float)))]
    knots += [(tk, np.asarray(v, float), np.zeros_like(np.asarray(v, float))) for tk, v in pts]
    knots.append((pts[-1][0] + 100.0, np.asarray(pts[-1][1], float), np.zeros_like(np.asarray(pts[-1][1], float))))
    return hermite(t, knots)


def lift_foot(tr: Tracks, side: str, t: np.ndarray, points: list[tuple[float, Any, float]]) -> None:
    """Animate one foot by keys (time, toe offset from its plant in the heading frame or None = planted, pitch).

    Offsets are (lateral towards the foot's side, up, forward). Planted keys hold the foot exactly on its plant.
    """
    plant = tr.toe[side][0].copy()
    sign = 1.0 if side == "left" else -1.0
    yaw0 = float(tr.yaw[0])
    c, s = np.cos(yaw0), np.sin(yaw0)
    world = []
    for tk, off, pitch in points:
        if off is None:
            world.append((tk, np.array([*plant, FOOT_PITCH])))
        else:
            lx, up, fw = sign * off[0], off[1], off[2]
            world.append((tk, np.array([plant[0] + c * lx + s * fw, plant[1] + up, plant[2] - s * lx + c * fw, pitch])))
    curve = keys(t, world)
    tr.toe[side] = curve[:, :3]
    base_yaw = np.arctan2(tr.foot_dir[side][:, 0], tr.foot_dir[side][:, 2])
    tr.foot_dir[side] = foot_direction(base_yaw, curve[:, 3])
