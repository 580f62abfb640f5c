"""``project(joints, env, mode, seed) -> Projection``: the physics operator P_phi(tau) the project rests on.

A kinematic motion (22 joints, 20 fps, Y up) is retargeted onto a humanoid built for it, tracked in MuJoCo under
the environment by the sampling-MPC controller, and returned as the simulated joints in the input's frame with
a verdict. Bad input (NaN, wrong shape, < 2 frames, teleporting root, impossible bone lengths, wrong fps, bad
environment) raises; for any well-formed motion ``project`` never raises: a fall, divergence, NaN state or a
failure inside the simulator returns ``success = tracked = False`` with a ``reason``.

With ``retime_flights=True`` and a gravity weaker than Earth's, the controller tracks the recording with its
flights retimed (as long as the same take-off flies there, ``simdiff.physics.retime``).

Judgement (PHC / humenv): ``success`` = no fall and the global mean joint error against the input <= 0.5 m at
every frame; ``tracked`` = no fall and the root-relative mean joint error <= 0.5 m at every frame against the
reference the controller tracked (the input, or its retimed flights), for changed environments and dataset
filtering, since lower gravity or wind *should* move the body away from the recording. ``mpjpe_rootrel_mm`` and
``d_l2`` compare with that reference too; ``mpjpe_mm`` with the input. Frames
dropped as capture glitches (a leading or trailing frame that jumps, see ``retarget.valid_span``) are excluded
from the errors and repeat their nearest simulated frame in ``joints``.

Contacts in MuJoCo are soft: a foot that lands fast sinks into the floor for a frame or two before the contact
pushes it out (about impact speed x the contact's 0.02 s time constant: 2-6 cm for a stamp at 1-3 m/s, while a
standing foot sinks under 1 mm). ``joints`` lift any joint below the floor back onto it
(:func:`settle_on_floor`), and ``contact_depth_mm`` reports the deepest such point. Without it one frame's dip
would become the clip's floor under HumanML3D's lowest-joint rule (``simdiff.motion.joints_to_features``), and
every other frame of a simulated clip would hover by that much in training data and PhysDiff's projected samples.

``d_l2`` is the SimDiff paper's filter distance (mean over frames of the L2 norm of the 263-d feature
difference), on features normalised with ``stats`` = (mean, std) or a folder holding Mean.npy/Std.npy (the
paper's threshold 7.0 applies to HumanML3D's Mean/Std). Without stats it is computed on raw features and
``d_l2_stats`` says "raw".
"""
from __future__ import annotations

import dataclasses
import logging
import os
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from simdiff.errors import ConfigError, InvalidEnvironmentError, InvalidMotionError
from simdiff.physics.controller import MODES, ControllerConfig, track
from simdiff.physics.environment import EARTH_GRAVITY, Environment
from simdiff.physics.frames import from_mujoco
from simdiff.physics.humanoid import BodyMeasure, build_humanoid
from simdiff.physics.retarget import STANCE_HEIGHT, fit_floor, retarget, stance_flags, valid_span
from simdiff.physics.retime import retime_flights as _retime_flights
from simdiff.physics.wind import wind_vector
from simdiff.seeds import check_seed
from simdiff.skeleton import FPS, JOINT_NAMES, NUM_JOINTS, TEMPLATE_BONE_LENGTHS, bone_lengths

log = logging.getLogger(__name__)

ERROR_LIMIT = 0.5  # m, per-frame mean joint error allowed by success/tracked
FALL_RATIO = 0.5  # fell when the pelvis is below this fraction of the reference's pelvis height (above its feet)
TELEPORT_SPEED = 12.0  # m/s of the root between two frames: faster than any sprint
BONE_RATIO = (0.25, 3.0)  # median bone length relative to the template's
BONE_WOBBLE = 0.5  # a bone whose length strays this far (relative) from its median in >10% of frames is broken


@dataclasses.dataclass(frozen=True, eq=False)
class Projection:
    """Result of :func:`project`. ``joints`` (T, 22, 3) float32 in the input's frame at 20 fps."""

    joints: np.ndarray
    success: bool
    tracked: bool
    fell: bool
    reason: str
    mpjpe_mm: float
    mpjpe_rootrel_mm: float
    d_l2: float | None
    d_l2_stats: str
    assist_impulse: float
    wall_s: float
    mode: str = "quality"
    seed: int = 0
    environment: Environment = Environment()
    realtime_factor: float = 0.0
    ik_error_mm: float = 0.0
    max_error_mm: float = 0.0
    max_error_rootrel_mm: float = 0.0
    floor_slope: float = 0.0
    simulated_frames: tuple[int, int] = (0, 0)
    mass_kg: float = 0.0
    windows: int = 1  # > 1: simulated as overlapping windows restarted from the reference (dataset use only)
    retimed_flights: int = 0  # flights stretched for a gravity weaker than Earth's (simdiff.physics.retime)
    retimed_s: float = 0.0  # the time they gained in all
    contact_depth_mm: float = 0.0  # deepest joint below the floor in the simulator (soft contact), lifted in joints

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (everything but the joints)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "joints"}
        out["environment"] = self.environment.to_dict()
        out["simulated_frames"] = list(self.simulated_frames)
        out["num_frames"] = int(self.joints.shape[0])
        return {k: (float(v) if isinstance(v, np.floating) else bool(v) if isinstance(v, np.bool_) else v)
                for k, v in out.items()}


def check_motion(joints: Any, fps: float = FPS) -> np.ndarray:
    """Validate a (T, 22, 3) motion for simulation; returns it as float64 or raises InvalidMotionError."""
    try:
        arr = np.asarray(joints, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidMotionError(f"joints: expected a numeric (T, 22, 3) array, got {type(joints).__name__}") from exc
    if arr.ndim != 3 or arr.shape[1:] != (NUM_JOINTS, 3):
        raise InvalidMotionError(f"joints: expected shape (T, 22, 3), got {arr.shape}")
    if arr.shape[0] < 2:
        raise InvalidMotionError(f"joints: need at least 2 frames to simulate, got {arr.shape[0]}")
    if not np.isfinite(arr).all():
        frame = int(np.argwhere(~np.isfinite(arr))[0, 0])
        raise InvalidMotionError(f"joints: non-finite value (NaN or inf) at frame {frame}")
    if abs(float(fps) - FPS) > 1e-6:
        raise InvalidMotionError(f"fps: the simulator takes {FPS} fps motions, got {fps} (resample first)")
    lengths = bone_lengths(arr)[:, 1:]
    median = np.median(lengths, axis=0)
    ratio = median / TEMPLATE_BONE_LENGTHS[1:]
    bad = np.flatnonzero((ratio < BONE_RATIO[0]) | (ratio > BONE_RATIO[1]))
    if bad.size:
        i = int(bad[0]) + 1
        overall = float(np.median(ratio))
        units = next((f" (the whole skeleton is {overall:.0f}x the template's: joints are taken in metres; were these "
                      f"{name}?)" for name, scale in (("centimetres", 100.0), ("millimetres", 1000.0), ("inches", 39.37))
                      if 0.6 < overall / scale < 1.6), "")
        raise InvalidMotionError(f"joints: impossible bone length for joint {JOINT_NAMES[i]} ({i}): median "
                                 f"{median[i - 1]:.3f} m is {ratio[i - 1]:.2f}x the template's (expected "
                                 f"{BONE_RATIO[0]}-{BONE_RATIO[1]}x){units}")
    wobble = (np.abs(lengths / np.maximum(median, 1e-9) - 1.0) > BONE_WOBBLE).mean(axis=0)
    if (wobble > 0.1).any():
        i = int(np.argmax(wobble)) + 1
        raise InvalidMotionError(f"joints: bone ending at joint {i} changes length by more than "
                                 f"{BONE_WOBBLE:.0%} in {wobble[i - 1]:.0%} of frames (not a rigid skeleton)")
    start, stop = valid_span(arr, fps)
    root_speed = np.linalg.norm(np.diff(arr[start:stop, 0], axis=0), axis=-1) * fps
    if root_speed.size and root_speed.max() > TELEPORT_SPEED:
        frame = int(np.argmax(root_speed)) + start
        raise InvalidMotionError(f"joints: the root teleports between frames {frame} and {frame + 1} "
                                 f"({root_speed.max():.2f} m/s; at most {TELEPORT_SPEED:g} m/s is accepted)")
    return arr


def _load_stats(stats: Any) -> tuple[np.ndarray, np.ndarray] | None:
    if stats is None:
        return None
    if isinstance(stats, (str, os.PathLike)):
        from simdiff.data.folder import load_stats_files

        return load_stats_files(Path(stats))
    mean, std = (np.asarray(s, dtype=np.float64) for s in stats)
    if mean.shape != (263,) or std.shape != (263,) or not (std > 0).all():
        raise ConfigError(f"stats: expected (mean, std) of shape (263,) with std > 0, got {mean.shape}, {std.shape}")
    return mean, std


def feature_distance(reference: np.ndarray, simulated: np.ndarray,
                     stats: tuple[np.ndarray, np.ndarray] | None) -> float:
    """The paper's d_L2 between two joint motions: mean over frames of ||f_ref - f_sim||_2 on 263-d features."""
    from simdiff.motion import joints_to_features

    a, b = joints_to_features(reference), joints_to_features(simulated)
    if stats is not None:
        a, b = (a - stats[0]) / stats[1], (b - stats[0]) / stats[1]
    return float(np.linalg.norm(a - b, axis=-1).mean())


def settle_on_floor(flat: np.ndarray) -> tuple[np.ndarray, float]:
    """(joints with every point below the floor y = 0 lifted onto it, the deepest point's depth in m).

    For joints in the floor-flattened, Y-up frame. The dips are the soft contact's transient penetration, not
    motion (module docstring); they last a frame or two, so lifting the points is a small change of shape there.
    """
    out = np.array(flat, dtype=np.float64)
    depth = max(0.0, -float(out[..., 1].min()))
    np.maximum(out[..., 1], 0.0, out=out[..., 1])
    return out, depth


def _failed(joints: np.ndarray, reason: str, env: Environment, mode: str, seed: int, start: float) -> Projection:
    return Projection(joints=joints.astype(np.float32), success=False, tracked=False, fell=False, reason=reason,
                      mpjpe_mm=float("nan"), mpjpe_rootrel_mm=float("nan"), d_l2=None, d_l2_stats="none",
                      assist_impulse=0.0, wall_s=time.perf_counter() - start, mode=mode, seed=seed, environment=env)


def window_spans(frames: int, window: float | None, overlap: float, fps: float = FPS) -> list[tuple[int, int]]:
    """[start, stop) frame spans of overlapping windows covering ``frames`` (one span when ``window`` is None)."""
    if window is None or (frames - 1) / fps <= window:
        return [(0, frames)]
    size = max(2, int(round(window * fps)) + 1)
    step = max(1, size - 1 - int(round(overlap * fps)))
    spans, start = [], 0
    while True:
        stop = min(frames, start + size)
        spans.append((start, stop))
        if stop == frames:
            return spans
        start += step


class _Interrupted(BaseException):
    """Carries an exception raised by ``project``'s ``progress`` past its catch-all (which turns a simulator error
    into a failed report), so the caller gets its own exception back."""

    def __init__(self, error: Exception) -> None:
        super().__init__(error)
        self.error = error


def _frame_progress(progress: Callable[[int, int], Any] | None, frames: int, span: tuple[int, int]):
    """``track``'s (steps done, steps) in the window ``span`` as ``progress(frames done, frames)`` of the clip."""
    if progress is None:
        return None

    def report(done: int, total: int) -> None:
        try:
            progress(span[0] + round(done / max(total, 1) * (span[1] - 1 - span[0])), frames - 1)
        except Exception as exc:
            raise _Interrupted(exc) from exc

    return report


def _track_windows(humanoid, ref, env, wind, cfg, seed: int, spans: list[tuple[int, int]], progress=None):
    """Track each span from the reference state at its start; cross-fade the overlaps (dataset use only)."""
    frames = spans[-1][1]
    parts = [track(humanoid, ref.window(a, b), env, wind, cfg, seed * 1009 + i,
                   _frame_progress(progress, frames, (a, b))) for i, (a, b) in enumerate(spans)]
    if len(parts) == 1:
        return parts[0]
    joints = np.zeros((spans[-1][1], 22, 3))
    weight = np.zeros(spans[-1][1])
    for i, ((a, b), part) in enumerate(zip(spans, parts)):
        ramp = np.ones(b - a)
        if i > 0:  # fade in over the overlap with the previous window
            n = spans[i - 1][1] - a
            ramp[:n] = np.linspace(0.0, 1.0, n + 2)[1:-1]
        if i < len(spans) - 1:  # fade out over the overlap with the next one
            n = b - spans[i + 1][0]
            ramp[len(ramp) - n:] = np.linspace(1.0, 0.0, n + 2)[1:-1]
        joints[a:b] += part.joints * ramp[:, None, None]
        weight[a:b] += ramp
    joints /= weight[:, None, None]
    diverged = [spans[i][0] / FPS + p.diverged_at for i, p in enumerate(parts) if p.diverged]
    return dataclasses.replace(
        parts[0], joints=joints, pelvis_height=joints[:, 0, 2].copy(), diverged=bool(diverged),
        diverged_at=diverged[0] if diverged else None,
        assist_impulse=sum(p.assist_impulse for p in parts), replans=sum(p.replans for p in parts))


def project(joints: Any, env: Environment | None = None, mode: str = "quality", seed: int = 0, *,
            stats: Any = None, config: ControllerConfig | None = None, fps: float = FPS,
            window: float | None = None, overlap: float = 0.5, retime_flights: bool = False,
            progress: Callable[[int, int], Any] | None = None) -> Projection:
    """Simulate ``joints`` (T, 22, 3), 20 fps, Y up, under ``env`` and return the physically plausible rollout.

    ``mode``: "quality" (24 samples replanned at 30 Hz) or "fast" (16 samples); ``config``
    overrides it.
    ``window`` (seconds, dataset use only): simulate overlapping windows of that length, each started from the
    reference state at its start, cross-faded over ``overlap`` seconds. Each window is physical, the seams are not
    (the body is put back on the reference); use it to keep long clips for training data, never for verification.
    ``retime_flights``: under a gravity weaker than Earth's, track the recording with each flight as long as the
    same take-off flies there (``simdiff.physics.retime``) instead of its recorded timing; off by default (see
    docs/physics.md for what it changes).
    ``progress(frames simulated, frames to simulate)``: called as the rollout advances (30 times a simulated
    second); an exception it raises (a daemon shutting down) stops the projection and is raised again here, the one
    exception to "never raises".
    Deterministic in (joints, env, mode/config, seed, window, retime_flights).
    """
    try:
        return _project(joints, env, mode, seed, stats, config, fps, window, overlap, retime_flights, progress)
    except _Interrupted as interrupted:
        raise interrupted.error


def _project(joints, env, mode, seed, stats, config, fps, window, overlap, retime_flights, progress) -> Projection:
    start = time.perf_counter()
    seed = check_seed(seed)
    env = Environment() if env is None else env
    if not isinstance(env, Environment):
        raise InvalidEnvironmentError(f"env: expected a simdiff.physics.Environment, got {type(env).__name__}")
    if config is None and mode not in MODES:
        raise ConfigError(f"mode: expected one of {sorted(MODES)}, got {mode!r}")
    cfg = config or MODES[mode]
    if window is not None and not (window > 0 and 0 <= overlap < window / 2):
        raise ConfigError(f"window/overlap: expected window > 0 and 0 <= overlap < window / 2 seconds, got "
                          f"window={window!r}, overlap={overlap!r}")
    arr = check_motion(getattr(joints, "joints", joints), fps)
    first, stop = valid_span(arr, fps)
    clip = arr[first:stop]
    try:
        floor = fit_floor(clip, fps)
        flat = floor.flatten(clip)
        stance = stance_flags(flat, fps)
        humanoid = build_humanoid(BodyMeasure.from_joints(flat, stance), env)
        flights = []
        if retime_flights:
            flat, flights = _retime_flights(flat, stance, env.gravity, fps)
        target = floor.unflatten(flat) if flights else clip  # what the environment makes of the performance
        ref = retarget(humanoid, target, floor, env.steps_per_frame, fps,
                       flight_gravity=env.gravity if flights else EARTH_GRAVITY)
        spans = window_spans(len(clip), window, overlap, fps)
        rollout = _track_windows(humanoid, ref, env, wind_vector(clip, env.wind), cfg, seed, spans, progress)
    except Exception as exc:  # the contract: a well-formed motion gets a report, never a crash
        log.exception("physics projection failed inside the simulator")
        return _failed(arr, f"simulation error: {type(exc).__name__}: {exc}", env, mode, seed, start)
    settled, depth = settle_on_floor(from_mujoco(rollout.joints))
    sim = floor.unflatten(settled)
    if not np.isfinite(sim).all():
        return _failed(arr, "simulation produced non-finite joint positions", env, mode, seed, start)
    err = np.linalg.norm(sim - clip, axis=-1).mean(axis=-1)
    err_rel = np.linalg.norm((sim - sim[:, :1]) - (target - target[:, :1]), axis=-1).mean(axis=-1)
    # The reference's pelvis height above the floor, or in flight (its lowest joint above stance height) above that
    # joint: the standing height of its posture, so a body that lands before the reference does is not falling.
    lowest = ref.targets[..., 2].min(axis=1)
    posture = ref.targets[:, 0, 2] - np.where(lowest > STANCE_HEIGHT, lowest, 0.0)
    fell_at = np.flatnonzero(rollout.pelvis_height < FALL_RATIO * posture)
    fell = bool(fell_at.size)
    reasons = []
    if rollout.diverged:
        reasons.append(f"simulation diverged (NaN or reset) at {rollout.diverged_at:.2f} s")
    if fell:
        reasons.append(f"fell at {fell_at[0] / fps:.2f} s (pelvis below {FALL_RATIO:.0%} of the reference's)")
    if (err > ERROR_LIMIT).any():
        reasons.append(f"global joint error above {ERROR_LIMIT} m from {np.argmax(err > ERROR_LIMIT) / fps:.2f} s")
    if (err_rel > ERROR_LIMIT).any():
        reasons.append(f"root-relative joint error above {ERROR_LIMIT} m from "
                       f"{np.argmax(err_rel > ERROR_LIMIT) / fps:.2f} s")
    ok = not fell and not rollout.diverged
    success = ok and not (err > ERROR_LIMIT).any()
    tracked = ok and not (err_rel > ERROR_LIMIT).any()
    full = np.concatenate([np.repeat(sim[:1], first, axis=0), sim, np.repeat(sim[-1:], len(arr) - stop, axis=0)])
    stats_arr = _load_stats(stats)
    d_l2 = None
    try:
        d_l2 = feature_distance(target, sim, stats_arr)
    except ImportError:  # the representation module is optional for physics alone
        log.warning("simdiff.motion unavailable: d_l2 not computed")
    wall = time.perf_counter() - start
    return Projection(
        joints=full.astype(np.float32), success=success, tracked=tracked, fell=fell,
        reason="; ".join(reasons) or "ok", mpjpe_mm=float(err.mean() * 1000), mpjpe_rootrel_mm=float(err_rel.mean() * 1000),
        d_l2=d_l2, d_l2_stats="raw" if stats_arr is None else "normalised", assist_impulse=rollout.assist_impulse,
        wall_s=wall, mode=mode if config is None else "custom", seed=seed, environment=env,
        realtime_factor=(len(clip) - 1) / fps / wall, ik_error_mm=float(ref.ik_error.mean() * 1000),
        max_error_mm=float(err.max() * 1000), max_error_rootrel_mm=float(err_rel.max() * 1000),
        floor_slope=floor.slope, simulated_frames=(first, stop), mass_kg=humanoid.mass, windows=len(spans),
        retimed_flights=len(flights), retimed_s=float(sum(f.retimed_s - f.recorded_s for f in flights)),
        contact_depth_mm=depth * 1000,
    )
