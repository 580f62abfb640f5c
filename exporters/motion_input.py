"""What every exporter does first: check its Motion and option values, and gather the request metadata.

``simdiff.Motion`` validates itself on construction; the checks here repeat the cheap ones because a caller can
hand over something that is not a Motion, or one whose arrays were swapped after construction.
"""
from __future__ import annotations

import json
from typing import Any, Iterable

import numpy as np

import simdiff
from simdiff import Motion
from simdiff.errors import ExportError
from simdiff.skeleton import NUM_JOINTS


def check_motion(motion: Any) -> Motion:
    """Return ``motion`` if it is a usable Motion, else raise ExportError saying what is wrong."""
    if not isinstance(motion, Motion):
        raise ExportError(
            f"motion: expected a simdiff.Motion, got {type(motion).__name__} "
            "(wrap joint arrays as simdiff.Motion(joints=..., fps=...))"
        )
    joints = np.asarray(motion.joints)
    if joints.ndim != 3 or joints.shape[1:] != (NUM_JOINTS, 3) or joints.shape[0] < 2:
        raise ExportError(f"motion.joints: expected shape (T>=2, {NUM_JOINTS}, 3), got {joints.shape}")
    if not np.isfinite(joints).all():
        raise ExportError("motion.joints: contains NaN or inf")
    if not np.isfinite(motion.fps) or motion.fps <= 0:
        raise ExportError(f"motion.fps: expected a positive number, got {motion.fps!r}")
    return motion


def check_choice(name: str, value: Any, allowed: Iterable[Any]) -> Any:
    allowed = tuple(allowed)
    if value not in allowed:
        raise ExportError(f"{name}: expected one of {', '.join(repr(a) for a in allowed)}, got {value!r}")
    return value


def physics_json(motion: Motion) -> str:
    """The physics parameters as compact JSON text; unknown ones are left out (``{}`` when none is known)."""
    params: dict[str, Any] = {}
    if motion.gravity is not None:
        params["gravity"] = motion.gravity
    if motion.wind is not None:
        params["wind"] = list(motion.wind)
    if motion.alpha is not None:
        params["alpha"] = motion.alpha
    return json.dumps(params, sort_keys=True)


def generator_version() -> str:
    return f"simdiff {simdiff.__version__}"


def sample_of(motion: Motion) -> tuple[int, int] | None:
    """(index, count) of a motion sampled with others in one request (they share its seed, so the index is what
    tells them apart and reproduces one), from ``meta``; None for a lone or unknown one."""
    index, count = motion.meta.get("sample_index"), motion.meta.get("num_samples")
    if isinstance(index, int) and isinstance(count, int) and count > 1:
        return index, count
    return None


def describe(motion: Motion) -> dict[str, str]:
    """Plain-string metadata written beside the motion in every format ("" where unknown)."""
    sample = sample_of(motion)
    return {
        "text": motion.text,
        "physics": physics_json(motion),
        "seed": "" if motion.seed is None else str(motion.seed),
        "sample": "" if sample is None else f"{sample[0]} of {sample[1]}",
        "generator": generator_version(),
    }
