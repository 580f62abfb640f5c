"""``Motion``: the value that crosses every boundary (generator, physics, exporters, watcher).

Only ``joints`` and ``fps`` are required; consumers derive what is missing (rotations via ``simdiff.ik``,
features via ``simdiff.motion``). Arrays are validated and frozen on construction so a Motion can be shared
between threads and stages without copies.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Mapping

import numpy as np

from simdiff.errors import InvalidMotionError
from simdiff.skeleton import FPS, NUM_JOINTS

FEATURE_DIM = 263


def _frozen_array(name: str, value: Any, shape_tail: tuple[int, ...], frames: int | None) -> np.ndarray:
    try:
        arr = np.array(value, dtype=np.float32)  # always a private copy
    except (TypeError, ValueError) as exc:
        raise InvalidMotionError(f"Motion.{name}: expected a numeric array, got {type(value).__name__}") from exc
    expected = ("T",) + shape_tail
    if arr.ndim != len(expected) or arr.shape[1:] != shape_tail:
        raise InvalidMotionError(f"Motion.{name}: expected shape {expected}, got {arr.shape}")
    if frames is not None and arr.shape[0] != frames:
        raise InvalidMotionError(f"Motion.{name}: has {arr.shape[0]} frames but joints has {frames}")
    if not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise InvalidMotionError(f"Motion.{name}: non-finite value (NaN or inf) at index {tuple(int(i) for i in bad)}")
    arr.setflags(write=False)
    return arr


@dataclasses.dataclass(frozen=True, eq=False)
class Motion:
    """A 22-joint motion in the HumanML3D frame: metres, Y up, right-handed, facing +Z at frame 0 when canonical.

    Attributes:
        joints: (T, 22, 3) float32 world joint positions, T >= 2.
        fps: frames per second (HumanML3D and the generator use 20).
        features: optional (T or T-1, 263) HumanML3D features (not normalised).
        rotations: optional (T, 22, 4) local joint rotations, quaternion w first, HumanML3D rest pose.
        root: optional (T, 3) root translation matching ``rotations``.
        text: the prompt or caption ("" when unknown).
        gravity: g_z in m/s^2 (negative pulls along -Y), or None when unknown.
        wind: (w_x, w_y) in N along +X and +Z of the canonical frame, or None.
        alpha: adapter scale used to generate it, or None.
        seed: sampling seed, or None.
        meta: free-form JSON-serialisable extras (sampler, model name, timings...).
    """

    joints: np.ndarray
    fps: float = FPS
    features: np.ndarray | None = None
    rotations: np.ndarray | None = None
    root: np.ndarray | None = None
    text: str = ""
    gravity: float | None = None
    wind: tuple[float, float] | None = None
    alpha: float | None = None
    seed: int | None = None
    meta: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        joints = _frozen_array("joints", self.joints, (NUM_JOINTS, 3), None)
        frames = joints.shape[0]
        if frames < 2:
            raise InvalidMotionError(f"Motion.joints: need at least 2 frames, got {frames}")
        object.__setattr__(self, "joints", joints)
        try:
            fps = float(self.fps)
        except (TypeError, ValueError) as exc:
            raise InvalidMotionError(f"Motion.fps: expected a number, got {self.fps!r}") from exc
        if not np.isfinite(fps) or fps <= 0:
            raise InvalidMotionError(f"Motion.fps: expected a positive finite number, got {self.fps!r}")
        object.__setattr__(self, "fps", fps)
        if self.features is not None:
            feats = _frozen_array("features", self.features, (FEATURE_DIM,), None)
            if feats.shape[0] not in (frames, frames - 1):
                raise InvalidMotionError(
                    f"Motion.features: expected {frames - 1} or {frames} rows for {frames} frames, got {feats.shape[0]}"
                )
            object.__setattr__(self, "features", feats)
        if self.rotations is not None:
            rot = _frozen_array("rotations", self.rotations, (NUM_JOINTS, 4), frames)
            norms = np.linalg.norm(rot, axis=-1)
            if np.abs(norms - 1.0).max() > 1e-3:
                raise InvalidMotionError("Motion.rotations: quaternions must be unit length (w, x, y, z)")
            object.__setattr__(self, "rotations", rot)
        if self.root is not None:
            object.__setattr__(self, "root", _frozen_array("root", self.root, (3,), frames))
        if (self.rotations is None) != (self.root is None):
            raise InvalidMotionError("Motion.rotations and Motion.root must be given together")
        if not isinstance(self.text, str):
            raise InvalidMotionError(f"Motion.text: expected a string, got {type(self.text).__name__}")
        for name in ("gravity", "alpha"):
            value = getattr(self, name)
            if value is not None:
                if not isinstance(value, (int, float, np.floating, np.integer)) or not np.isfinite(value):
                    raise InvalidMotionError(f"Motion.{name}: expected a finite number or None, got {value!r}")
                object.__setattr__(self, name, float(value))
        if self.wind is not None:
            wind = tuple(float(w) for w in np.asarray(self.wind, dtype=np.float64).reshape(-1))
            if len(wind) != 2 or not all(np.isfinite(wind)):
                raise InvalidMotionError(f"Motion.wind: expected two finite numbers (w_x, w_y), got {self.wind!r}")
            object.__setattr__(self, "wind", wind)
        if self.seed is not None:
            if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)):
                raise InvalidMotionError(f"Motion.seed: expected an integer or None, got {self.seed!r}")
            object.__setattr__(self, "seed", int(self.seed))
        object.__setattr__(self, "meta", dict(self.meta))

    @property
    def num_frames(self) -> int:
        return int(self.joints.shape[0])

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return (self.num_frames - 1) / self.fps

    def replace(self, **changes: Any) -> "Motion":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)
