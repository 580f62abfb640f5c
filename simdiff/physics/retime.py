"""Flights retimed for a weaker gravity: what a recorded performance becomes when the same push-off flies longer.

A jump recorded on Earth is ballistic under Earth's gravity: the take-off velocity fixes how long and how high it
flies. Under the Moon's the same take-off flies about six times longer. Tracking the recording as it is makes the
controller aim at the recorded landing while the body is still climbing; it then meets the floor in whatever pose
the recording has reached by then (mid-way through the next jump, say) and falls. The projection therefore
tracks the recording *retimed* for the environment: each flight lasts as long as the centroid's arc under the
asked-for gravity takes to come back down to the recorded landing height, the limbs play their recorded flight
at its own speed and then hold the last airborne pose (ready to land) until the arc comes down, the body travels
on at its take-off velocity, and everything after the landing happens that much later and further along. The
clip keeps its length, so the tail of the recording that no longer fits is dropped (a Moon jumper fits fewer
jumps into the same seconds). Playing the limbs in slow motion over the whole flight instead made the planner
push off more weakly: library jumps rose 0.2-0.6 m less on the Moon than with the recorded timing.

Only weaker gravity is retimed. Under a stronger one the same take-off lands early, the body stands through the
rest of the recorded flight (``controller.flight_targets`` aims the planner at the shorter arc), and stretching
nothing leaves the recording's timing intact. Flights that start or end outside the clip are left as recorded.
Works on floor-flattened joints in the input's Y-up frame at frame rate; numpy only.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from simdiff.physics.environment import EARTH_GRAVITY
from simdiff.skeleton import FPS

MIN_FLIGHT_FRAMES = 2  # a single airborne frame is stance-detection noise, not a flight
_UP = 1  # the Y axis of the input frame
_ACROSS = (0, 2)  # its horizontal axes


@dataclasses.dataclass(frozen=True)
class Flight:
    """One flight of the recording: frames ``takeoff`` (last on the ground) to ``landing`` (first again)."""

    takeoff: int
    landing: int
    velocity: tuple[float, float, float]  # take-off velocity of the joint centroid (m/s, input frame)
    recorded_s: float  # take-off to landing in the recording
    retimed_s: float  # the same under the asked-for gravity


def find_flights(stance: np.ndarray, min_frames: int = MIN_FLIGHT_FRAMES) -> list[tuple[int, int]]:
    """[(takeoff, landing)] frame pairs around each run of >= ``min_frames`` airborne frames inside the clip."""
    air = ~np.asarray(stance, dtype=bool).any(axis=-1)
    edges = np.flatnonzero(np.diff(np.r_[0, air.astype(np.int8), 0]))
    return [(int(a) - 1, int(b)) for a, b in zip(edges[::2], edges[1::2])
            if a > 0 and b < len(air) and b - a >= min_frames]


def measure_flights(joints: np.ndarray, stance: np.ndarray, gravity: float, fps: float = FPS,
                    recorded_gravity: float = EARTH_GRAVITY) -> list[Flight]:
    """Each flight's take-off velocity (least squares over the airborne frames, under ``recorded_gravity``) and
    its duration under ``gravity``: the later root of ``y0 + v_y tau + g tau^2 / 2 = y_landing``, never shorter
    than the recording's."""
    centroid = np.asarray(joints, dtype=np.float64).mean(axis=1)  # (T, 3)
    flights = []
    for takeoff, landing in find_flights(stance):
        tau = (np.arange(takeoff + 1, landing) - takeoff) / fps
        rise = centroid[takeoff + 1: landing] - centroid[takeoff]
        rise[:, _UP] -= 0.5 * recorded_gravity * tau ** 2
        velocity = tau @ rise / (tau @ tau)  # (3,)
        recorded = (landing - takeoff) / fps
        drop = centroid[landing, _UP] - centroid[takeoff, _UP]
        disc = velocity[_UP] ** 2 + 2.0 * gravity * drop
        retimed = (velocity[_UP] + np.sqrt(disc)) / -gravity if disc > 0 else recorded
        flights.append(Flight(takeoff, landing, tuple(float(v) for v in velocity), recorded,
                              float(max(recorded, retimed))))
    return flights


def _interpolate(joints: np.ndarray, frame: float) -> np.ndarray:
    """The pose at a fractional frame, linear between neighbours, held beyond the ends."""
    frame = min(max(frame, 0.0), len(joints) - 1.0)
    lo = min(int(frame), len(joints) - 2)
    frac = frame - lo
    return joints[lo] * (1.0 - frac) + joints[lo + 1] * frac


def retime_flights(joints: np.ndarray, stance: np.ndarray, gravity: float, fps: float = FPS,
                   recorded_gravity: float = EARTH_GRAVITY) -> tuple[np.ndarray, list[Flight]]:
    """(T, 22, 3) the recording as it would play under ``gravity``, and the flights that were stretched.

    ``joints`` are floor-flattened (Y up, the floor at y = 0) and ``stance`` (T, 2) their feet's stance flags.
    Identity (a copy, and no flights) when ``gravity`` is at least as strong as ``recorded_gravity`` or the clip
    never leaves the ground.
    """
    joints = np.asarray(joints, dtype=np.float64)
    if abs(gravity) >= abs(recorded_gravity):
        return joints.copy(), []
    flights = [f for f in measure_flights(joints, stance, gravity, fps, recorded_gravity)
               if f.retimed_s > f.recorded_s + 0.5 / fps]
    if not flights:
        return joints.copy(), []
    across = list(_ACROSS)
    out = np.empty_like(joints)
    for k in range(len(joints)):
        t = k / fps
        delay, shift = 0.0, np.zeros(2)  # time and horizontal distance gained by the flights before t
        pose = None
        for f in flights:
            start = f.takeoff / fps + delay  # the take-off's time in the output
            if t < start:
                break
            if t < start + f.retimed_s:  # airborne: the recorded limbs about a ballistic centroid
                tau = t - start
                source = _interpolate(joints, f.takeoff + min(tau, f.recorded_s - 1.0 / fps) * fps)
                lift = joints[f.takeoff].mean(axis=0)
                lift[across] += shift + np.asarray(f.velocity)[across] * tau
                lift[_UP] += f.velocity[_UP] * tau + 0.5 * gravity * tau ** 2
                pose = source - source.mean(axis=0) + lift  # the recorded limbs, then the pose before landing
                break
            delay += f.retimed_s - f.recorded_s
            shift += np.asarray(f.velocity)[across] * (f.retimed_s - f.recorded_s)
        if pose is None:  # on the ground: the recording, later and further along
            pose = _interpolate(joints, (t - delay) * fps).copy()
            pose[:, across] += shift
        out[k] = pose
    return out, flights
