"""Locomotion: footsteps planned along a ground path, then pose tracks for walking, running, turning.

Each foot follows a cycle of phase ``φ`` (one cycle = one stride = two steps): stance for the first ``duty`` of
the cycle, swing for the rest; the right foot runs half a cycle behind the left. A stance foot is planted where
the path is at mid-stance (plus the foot's lateral offset), so feet never slide; the swing foot travels between
consecutive plants on a lifted arc. With ``duty < 0.5`` both feet are off the ground between steps and the
pelvis follows an exact Earth-gravity parabola there (running); with ``duty > 0.5`` the pelvis bobs, lowest in
double support (walking). Walks can start from and stop at a standing pose with both feet down.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from simdiff.data.library.body import FOOT_PITCH, HIP_WIDTH, PELVIS_REACH, TOE_OUT, TOE_REST_XZ, Tracks, foot_direction
from simdiff.data.library.curves import GRAVITY, frame_times, smoothstep
from simdiff.skeleton import FPS

_DT = 0.005
_MARGIN = 3.0  # seconds of path extrapolated on each side, for plants before the clip starts / after it ends


@dataclasses.dataclass(frozen=True)
class Gait:
    cadence: float = 1.8  # steps per second
    duty: float = 0.62  # stance fraction of each foot's cycle (< 0.5: flight phases)
    width: float = HIP_WIDTH  # lateral distance of each foot from the path
    lift: float = 0.07  # toe clearance at mid-swing
    height: float = PELVIS_REACH - 0.01  # pelvis height (walk: top of the bob; run: at take-off)
    bob: float = 0.035
    heel_lift: float = 0.45  # extra foot pitch at push-off (rad)
    lean: float = 0.04  # forward torso pitch
    arm_swing: float = 0.3  # shoulder flexion amplitude
    elbow: float = 0.25
    sway: float = 0.015  # lateral pelvis shift over the stance foot
    twist: float = 0.06  # pelvis yaw oscillation
    first: str = "left"  # foot that leaves the ground first
    toe_ahead: float = 0.11  # toe ahead of the pelvis at mid-stance (puts the ankle under the hip)


@dataclasses.dataclass(frozen=True)
class GroundPath:
    """Pelvis ground position (T,2) as (x, z), heading yaw (T,), and whether the legs cycle (T,) in [0, 1]."""

    xz: np.ndarray
    yaw: np.ndarray
    active: np.ndarray


def _extend(values: np.ndarray, times: np.ndarray, fine: np.ndarray) -> np.ndarray:
    """Sample frame values at ``fine`` times, extrapolating linearly with the end velocities."""
    out = np.interp(fine, times, values)
    if len(values) > 1:
        v0 = (values[1] - values[0]) / (times[1] - times[0])
        v1 = (values[-1] - values[-2]) / (times[-1] - times[-2])
        out = np.where(fine < times[0], values[0] + v0 * (fine - times[0]), out)
        out = np.where(fine > times[-1], values[-1] + v1 * (fine - times[-1]), out)
    return out


def locomote(path: GroundPath, gait: Gait, *, stop: bool = False) -> Tracks:
    """Pose tracks for ``gait`` along ``path``; ``stop`` brings both feet down once the path comes to rest."""
    frames = len(path.yaw)
    t = frame_times(frames)
    fine = np.arange(-_MARGIN, t[-1] + _MARGIN, _DT)
    xz = np.stack([_extend(path.xz[:, k], t, fine) for k in range(2)], -1)
    yaw = _extend(np.unwrap(path.yaw), t, fine)
    running = gait.duty < 0.5
    active = np.interp(fine, t, path.active)
    # double-support midpoints of the left foot's cycle: (left late stance, right early) and the reverse
    ds_a, ds_b = (0.5 + gait.duty) / 2, (gait.duty - 0.5) / 2 % 1.0
    phi0 = ds_a if gait.first == "left" else ds_b
    # legs start cycling as the path starts moving; once moving they keep the cadence (a stop is handled below)
    started = np.nonzero(active > 0.02)[0]
    rate = np.zeros_like(active)
    if len(started):
        rate[started[0]:] = 1.0
    if running:
        rate[:] = 1.0
    phi = np.cumsum(rate * gait.cadence / 2) * _DT
    phi += phi0 - np.interp(0.0, fine, phi)
    k_final = {"left": np.inf, "right": np.inf}
    if stop and not running:
        clip = fine <= t[-1]
        moving_fine = active[clip] >= 0.5
        if moving_fine.any() and not moving_fine[-1]:
            after = np.nonzero(clip & (fine > fine[np.nonzero(moving_fine)[0][-1]]) & (active < 0.1))[0]
            base = np.interp(fine[after[0]] if len(after) else t[-1], fine, phi)
            cands = np.floor(base) + np.array([ds_a, ds_b, ds_a + 1, ds_b + 1, ds_a + 2])
            phi_end = cands[cands >= base].min()
            phi = np.minimum(phi, phi_end)
            # the last stance of each foot is planted where the path comes to rest
            k_final = {"left": np.floor(phi_end), "right": np.floor(phi_end + 0.5)}
    phi_mono = phi + 1e-9 * np.arange(len(phi))
    phi_frames = np.interp(t, fine, phi)

    tracks_toe, tracks_dir, stance = {}, {}, {}
    for side, offset, sign in (("left", 0.0, 1.0), ("right", 0.5, -1.0)):
        p = phi_frames + offset
        k = np.floor(p)
        frac = p - k
        in_stance = frac < gait.duty
        k_start = k[0]  # the stance each foot is in at frame 0
        from_rest = not running and path.active[0] < 0.5
        kk = k  # stance on plant k, or swing from plant k to plant k+1

        def plant(index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            t_mid = np.interp(index + gait.duty / 2 - offset, phi_mono, fine)
            if from_rest:  # both feet start under the standing body
                t_mid = np.where(index <= k_start, np.minimum(t_mid, 0.0), t_mid)
            t_mid = np.where(index >= k_final[side], t[-1], t_mid)
            pos = np.stack([np.interp(t_mid, fine, xz[:, 0]), np.interp(t_mid, fine, xz[:, 1])], -1)
            heading = np.interp(t_mid, fine, yaw)
            lateral = sign * (gait.width + TOE_REST_XZ[0] - HIP_WIDTH)
            ahead = gait.toe_ahead
            pos = pos + np.stack(
                [lateral * np.cos(heading) + ahead * np.sin(heading), -lateral * np.sin(heading) + ahead * np.cos(heading)],
                -1,
            )
            return pos, heading + sign * TOE_OUT

        pos0, yaw0 = plant(kk)
        pos1, yaw1 = plant(kk + 1)
        s = np.clip((frac - gait.duty) / (1 - gait.duty), 0, 1)
        blend = np.where(in_stance, 0.0, smoothstep(s))
        ground = pos0 + (pos1 - pos0) * blend[:, None]
        height = np.where(in_stance, 0.0, gait.lift * np.sin(np.pi * s) ** 1.5)
        push = smoothstep((frac - 0.6 * gait.duty) / (0.4 * gait.duty))
        pitch = FOOT_PITCH + gait.heel_lift * np.where(in_stance, push, 1.0 - smoothstep(s / 0.7))
        tracks_toe[side] = np.stack([ground[:, 0], height, ground[:, 1]], -1)
        tracks_dir[side] = foot_direction(yaw0 + (yaw1 - yaw0) * blend, pitch)
        stance[side] = in_stance

    root_xz = np.stack([np.interp(t, fine, xz[:, 0]), np.interp(t, fine, xz[:, 1])], -1)
    heading = np.interp(t, fine, yaw)
    moving = np.clip(np.interp(t, fine, active), 0, 1)
    cyc = 2 * np.pi * phi_frames
    # lateral shift over the stance foot (walks only: in a run's flight the pelvis must move ballistically)
    sway = 0.0 if running else gait.sway * moving * np.cos(cyc - np.pi * gait.duty)
    root = np.stack([root_xz[:, 0] + sway * np.cos(heading), np.zeros(frames), root_xz[:, 1] - sway * np.sin(heading)], -1)
    flight = ~(stance["left"] | stance["right"])
    if running:
        half = (2 * phi_frames) % 1.0  # 0 at each touch-down; stance [0, 2 duty), flight after
        t_stance, t_flight = 2 * gait.duty / gait.cadence, (1 - 2 * gait.duty) / gait.cadence
        v0 = GRAVITY * t_flight / 2
        s_st = half / (2 * gait.duty)
        tau = (half - 2 * gait.duty) / gait.cadence
        root[:, 1] = np.where(
            half < 2 * gait.duty,
            gait.height - v0 * t_stance * s_st * (1 - s_st),
            gait.height + v0 * tau - 0.5 * GRAVITY * tau**2,
        )
    else:
        dip = 0.5 - 0.5 * np.cos(2 * cyc - 2 * np.pi * gait.duty)  # 1 at double support
        root[:, 1] = gait.height - gait.bob * moving * dip
    tr = Tracks(root=root, yaw=heading, toe=tracks_toe, foot_dir=tracks_dir, flight=flight if running else None)
    swing = np.cos(cyc)  # +1 when the left foot touches down
    tr.pelvis[:, 0] = gait.lean * 0.5
    tr.pelvis[:, 2] = -gait.twist * moving * swing
    tr.spine[:, 0] = gait.lean
    tr.spine[:, 2] = 1.6 * gait.twist * moving * swing
    tr.head[:, 0] = -0.5 * gait.lean
    for side, sign in (("left", -1.0), ("right", 1.0)):
        tr.shoulder[side][:, 0] = sign * gait.arm_swing * moving * swing
        tr.shoulder[side][:, 1] = 0.12
        tr.elbow[side][:] = gait.elbow + 0.4 * gait.arm_swing * moving * (1 + sign * swing) / 2
    return tr


def straight_path(frames: int, speed: float, direction: float = 0.0, heading: float = 0.0,
                  start: float | None = None, stop_at: float | None = None, accel: float = 0.7) -> GroundPath:
    """Path at ``speed`` towards ``direction`` (radians from +Z, left positive) facing ``heading``.

    ``start``: seconds standing before accelerating (None: already moving at frame 0); ``stop_at``: when to
    start decelerating to a standstill (None: keep going).
    """
    t = frame_times(frames)
    go = np.ones(frames) if start is None else smoothstep((t - start) / accel)
    halt = np.ones(frames) if stop_at is None else 1.0 - smoothstep((t - stop_at) / accel)
    profile = go * halt
    dist = np.concatenate([[0.0], np.cumsum(profile[1:] + profile[:-1]) * 0.5 * speed / FPS])
    xz = np.stack([dist * np.sin(direction), dist * np.cos(direction)], -1)
    return GroundPath(xz=xz, yaw=np.full(frames, heading), active=profile)
