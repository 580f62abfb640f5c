"""Jumps, hops and skips: a sequence of ground contacts separated by ballistic flights.

Between contacts the pelvis flies on an exact Earth-gravity parabola from its take-off point to its landing
point; within a contact it follows a C1 Hermite curve from the landing state (position and velocity of the
incoming flight) down to a crouch and up to the take-off state of the next flight. Feet in contact stay planted
(the heel lifts before take-off and settles after landing); a foot off the ground moves in the pelvis' heading
frame from where it left to where it lands, tucked up in between, so its world velocity at take-off is the
body's and it stops dead on landing.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from simdiff.data.library.body import FOOT_PITCH, SIDES, STAND_HEIGHT, Tracks, foot_direction
from simdiff.data.library.curves import GRAVITY, ballistic, ballistic_velocity, bump, frame_times, hermite, ramp, smoothstep

TAKEOFF_HEIGHT = STAND_HEIGHT + 0.03  # on the toes, legs straight


@dataclasses.dataclass(frozen=True)
class Contact:
    """Feet on the ground from ``start`` to ``end`` s; ``plants`` side -> (toe x, toe z, foot yaw)."""

    start: float
    end: float
    plants: dict[str, tuple[float, float, float]]
    pelvis_xz: tuple[float, float]  # pelvis over the ground at the bottom of the crouch
    depth: float = 0.12  # how far the pelvis sinks below standing height at the crouch
    heading: float = 0.0
    lean: float = 0.0  # pelvis ahead of pelvis_xz at take-off and behind it at landing, along the heading


@dataclasses.dataclass(frozen=True)
class JumpPlan:
    contacts: tuple[Contact, ...]
    tuck: float = 0.15  # how high a foot in the air is pulled up (m)
    #: pose a foot holds when it stays off the ground for long (hop): toe relative to the pelvis (x, y, z)
    hold: dict[str, tuple[float, float, float]] = dataclasses.field(default_factory=dict)


def _rot_yaw(v: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * v[..., 0] + s * v[..., 2], v[..., 1], -s * v[..., 0] + c * v[..., 2]], -1)


def _pelvis_at(c: Contact, sign: float, height: float) -> np.ndarray:
    fx, fz = np.sin(c.heading), np.cos(c.heading)
    return np.array([c.pelvis_xz[0] + sign * c.lean * fx, height, c.pelvis_xz[1] + sign * c.lean * fz])


def plan_root(t: np.ndarray, plan: JumpPlan) -> tuple[np.ndarray, np.ndarray]:
    """Pelvis positions (T,3) and the flight mask (T,) for a plan."""
    cs = plan.contacts
    knots: list[tuple[float, np.ndarray, np.ndarray]] = []
    flights = []
    for i, c in enumerate(cs):
        mid = 0.5 * (c.start + c.end)
        crouch = _pelvis_at(c, 0.0, STAND_HEIGHT - c.depth)
        if i == 0:
            stand = _pelvis_at(c, 0.0, STAND_HEIGHT)
            knots += [(min(t[0], c.start) - 1.0, stand, np.zeros(3)), (c.start, stand, np.zeros(3))]
        elif c.start - cs[i - 1].end > 1e-3:  # arrived by a flight
            knots.append((c.start, flights[-1][3], flights[-1][4]))
        if i + 1 < len(cs) and cs[i + 1].start - c.end <= 1e-3:
            # the next contact follows without a flight (a foot is put down): shift over the new support
            knots += [(mid, crouch, np.zeros(3)), (c.end, _pelvis_at(cs[i + 1], 0.0, STAND_HEIGHT - 0.5 * cs[i + 1].depth), np.zeros(3))]
        elif i + 1 < len(cs):
            nxt = cs[i + 1]
            p_to, p_ld = _pelvis_at(c, 1.0, TAKEOFF_HEIGHT), _pelvis_at(nxt, -1.0, TAKEOFF_HEIGHT)
            v_to = ballistic_velocity(p_to, p_ld, nxt.start - c.end)
            v_ld = v_to - np.array([0.0, GRAVITY * (nxt.start - c.end), 0.0])
            horiz = (p_to - knots[-1][1]) / max(c.end - c.start, 1e-3)
            knots += [(mid, crouch, np.array([horiz[0], 0.0, horiz[2]])), (c.end, p_to, v_to)]
            flights.append((c.end, nxt.start, p_to, p_ld, v_ld, v_to))
        else:
            settle = min(c.start + 0.35, 0.5 * (c.start + c.end))
            stand = _pelvis_at(c, 0.0, STAND_HEIGHT)
            knots += [(settle, crouch, np.zeros(3)), (max(c.end, settle + 0.4), stand, np.zeros(3)), (t[-1] + 10, stand, np.zeros(3))]
    root = hermite(t, knots)
    flight = np.zeros(len(t), dtype=bool)
    for t0, t1, p_to, _, _, v_to in flights:
        inside = (t > t0) & (t < t1)
        root[inside] = ballistic(t[inside], t0, p_to, v_to)
        flight |= inside
    return root, flight


def jump_tracks(frames: int, plan: JumpPlan, heading: float = 0.0) -> Tracks:
    """Pose tracks for a contact plan (arms swing back in each crouch and forward-up into each flight)."""
    t = frame_times(frames)
    root, flight = plan_root(t, plan)
    yaw = np.full(frames, heading)
    toe, fdir = {}, {}
    for side in SIDES:
        own = [c for c in plan.contacts if side in c.plants]
        assert own, f"the {side} foot never touches the ground"
        planted = np.zeros(frames, dtype=bool)
        pos = np.zeros((frames, 3))
        pitch = np.full(frames, FOOT_PITCH)
        fyaw = np.full(frames, heading)
        for c in own:
            first, last = c is plan.contacts[0], c is plan.contacts[-1]
            on = (t >= (-np.inf if first else c.start)) & (t <= (np.inf if last else c.end))
            x, z, a_yaw = c.plants[side]
            pos[on] = [x, 0.0, z]
            fyaw[on] = a_yaw
            lift = 0.0 if last else 0.6 * ramp(t, c.end - 0.15, c.end)
            settle = 0.0 if first else 0.6 * (1.0 - ramp(t, c.start, c.start + 0.12))
            pitch[on] = (FOOT_PITCH + np.maximum(lift, settle))[on] if not (first and last) else FOOT_PITCH
            planted |= on
        # feet off the ground: move in the heading frame between where they left and where they land
        free = ~planted
        edges = np.flatnonzero(np.diff(np.concatenate([[0], free.astype(int), [0]])))
        for a, b in zip(edges[::2], edges[1::2]):
            i0, i1 = max(a - 1, 0), min(b, frames - 1)
            rel0 = _rot_yaw(pos[i0] - root[i0], -yaw[i0])
            rel1 = _rot_yaw(pos[i1] - root[i1], -yaw[i1]) if b < frames else rel0
            span = t[i1] - t[i0]
            s = (t[a:b] - t[i0]) / max(span, 1e-6)
            if side in plan.hold and span > 1.0:
                hold = np.array(plan.hold[side])
                w_in = smoothstep((t[a:b] - t[i0]) / 0.4)
                w_out = smoothstep((t[i1] - t[a:b]) / 0.4)
                rel = rel0 + (hold - rel0) * w_in[:, None]
                rel = rel1 + (rel - rel1) * w_out[:, None]
            else:
                rel = rel0 + (rel1 - rel0) * smoothstep(s)[:, None]
                rel[:, 1] += plan.tuck * np.sin(np.pi * s)
                rel[:, 2] += 0.3 * plan.tuck * np.sin(np.pi * s)
            pos[a:b] = root[a:b] + _rot_yaw(rel, yaw[a:b])
            pitch[a:b] = FOOT_PITCH + 0.6 * (1 - smoothstep(s)) + 0.3 * np.sin(np.pi * s)
            fyaw[a:b] = fyaw[i0] + (fyaw[i1] - fyaw[i0]) * smoothstep(s)
        toe[side] = pos
        fdir[side] = foot_direction(fyaw, pitch)
    tr = Tracks(root=root, yaw=yaw, toe=toe, foot_dir=fdir, flight=flight)
    # arms: back in the crouch, forward and up through take-off, settling on landing
    swing = np.zeros(frames)
    for i, c in enumerate(plan.contacts):
        if i + 1 < len(plan.contacts):
            gain = min(1.0, (c.end - c.start) / 0.5)  # quick bounces (skips, jacks) swing the arms less
            swing -= 0.7 * gain * bump(t, c.start, c.end)
            swing += 1.3 * gain * bump(t, c.end - 0.12, plan.contacts[i + 1].start + 0.05)
    tr.spine[:, 0] = 0.15 * np.maximum(-swing, 0) + 0.08 * (STAND_HEIGHT - root[:, 1]).clip(0) / 0.1
    tr.pelvis[:, 0] = 0.5 * tr.spine[:, 0]
    for side in SIDES:
        tr.shoulder[side][:, 0] = swing
        tr.shoulder[side][:, 1] = 0.15
        tr.elbow[side][:] = 0.3 + 0.2 * np.abs(swing)
    return tr
