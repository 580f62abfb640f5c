"""Frame-rate conversion for export: native 20 fps, or 24/25/30/60 fps for film, PAL, video and games.

Positions are interpolated linearly and rotations by slerp (a linear blend of quaternions would shorten them and
bend the path). The clip keeps its duration: frame k of the result is at time k / fps, the last one at or before
the source's last frame.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from exporters.motion_input import check_choice
from exporters.rig import Rig, canonical
from simdiff import Motion
from simdiff.skeleton import FPS

#: Frame rates the exporters accept (None means "the motion's own").
EXPORT_FPS: tuple[int, ...] = (FPS, 24, 25, 30, 60)


def sample_times(num_frames: int, source_fps: float, fps: float) -> np.ndarray:
    """Fractional source-frame indices of the output frames."""
    duration = (num_frames - 1) / source_fps
    count = int(np.floor(duration * fps + 1e-9)) + 1
    return np.minimum(np.arange(count) * (source_fps / fps), num_frames - 1)


def lerp(values: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``values`` (T, ...) at fractional frame indices ``times``."""
    i0 = np.floor(times).astype(int)
    i1 = np.minimum(i0 + 1, len(values) - 1)
    w = (times - i0).reshape((-1,) + (1,) * (values.ndim - 1))
    return (1.0 - w) * values[i0] + w * values[i1]


def slerp(quats: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Spherical interpolation of unit quaternions ``quats`` (T, J, 4) at fractional frame indices ``times``."""
    i0 = np.floor(times).astype(int)
    i1 = np.minimum(i0 + 1, len(quats) - 1)
    w = (times - i0)[:, None, None]
    a, b = quats[i0], quats[i1]
    dot = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(dot < 0, -b, b)  # the short way round
    dot = np.abs(dot).clip(max=1.0)
    angle = np.arccos(dot)
    sin = np.sin(angle)
    near = sin < 1e-6  # nearly equal: slerp's weights tend to the linear ones
    safe = np.where(near, 1.0, sin)
    wa = np.where(near, 1.0 - w, np.sin((1.0 - w) * angle) / safe)
    wb = np.where(near, w, np.sin(w * angle) / safe)
    out = wa * a + wb * b
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def _target(fps: float | None, source_fps: float) -> float | None:
    if fps is None:
        return None
    check_choice("fps", fps, (None,) + EXPORT_FPS)
    return None if float(fps) == float(source_fps) else float(fps)


def resample_rig(rig: Rig, fps: float | None) -> Rig:
    """``rig`` at ``fps`` (None or the rig's own rate: unchanged)."""
    target = _target(fps, rig.fps)
    if target is None:
        return rig
    times = sample_times(rig.num_frames, rig.fps, target)
    return dataclasses.replace(
        rig, rotations=canonical(slerp(rig.rotations, times)), root=lerp(rig.root, times),
        positions=lerp(rig.positions, times), fps=target,
    )


def resample_motion(motion: Motion, fps: float | None) -> Motion:
    """``motion`` at ``fps``: joints and root linearly, rotations by slerp; features are dropped (20 fps only)."""
    target = _target(fps, motion.fps)
    if target is None:
        return motion
    times = sample_times(motion.num_frames, motion.fps, target)
    rotations = None if motion.rotations is None else slerp(np.asarray(motion.rotations, np.float64), times)
    root = None if motion.root is None else lerp(np.asarray(motion.root, np.float64), times)
    return motion.replace(joints=lerp(np.asarray(motion.joints, np.float64), times), fps=target,
                          rotations=rotations, root=root, features=None)
