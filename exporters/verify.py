"""Re-read an exported file and compare what a consumer would see with the motion it was written from.

* USD: pxr's UsdSkel.Cache / SkeletonQuery joint transforms at every frame (skeleton space, brought back to the
  motion's Y-up metres), AnimQuery returning 22 local transforms at every frame, stage metadata, and
  ``pxr.UsdValidation`` (all registered validators) reporting no errors.
* BVH: our reader plus forward kinematics (``exporters.bvh.read``), hierarchy, frame count and frame time.
* NPZ: loads with ``allow_pickle=False``, every key with its dtype and shape, no object arrays.

``max_error_m`` compares with what the format is meant to carry (USD: the motion's joints; BVH: the rigid rig;
NPZ: the joints), ``source_error_m`` always with the motion's joints. ``ok`` needs no problems and
``max_error_m <= tolerance_m``.
"""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from exporters.motion_input import check_motion
from exporters.resample import resample_motion, resample_rig
from exporters.rig import MIXAMO_NAMES, build_rig, dfs_order
from simdiff import Motion
from simdiff.errors import ExportError
from simdiff.skeleton import JOINT_NAMES, NUM_JOINTS

DEFAULT_TOLERANCE_M = 1e-4  # 0.1 mm: float32 storage and 6-decimal text are ~1e-6 m


@dataclasses.dataclass(frozen=True)
class Verification:
    path: str
    format: str
    ok: bool
    frames: int
    fps: float
    max_error_m: float
    source_error_m: float
    problems: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self) | {"problems": list(self.problems)}


def _finish(path: Path, fmt: str, frames: int, fps: float, error: float, source: float, problems: list[str],
            tolerance_m: float) -> Verification:
    if not np.isfinite(error) or error > tolerance_m:
        problems.append(f"joint positions differ by {error * 1000:.4f} mm (tolerance {tolerance_m * 1000:.4f} mm)")
    return Verification(str(path), fmt, not problems, frames, fps, float(error), float(source), tuple(problems))


def _compare(read: np.ndarray, expected: np.ndarray, problems: list[str]) -> float:
    if read.shape != expected.shape:
        problems.append(f"read {read.shape[0]} frames of {read.shape[1]} joints, expected {expected.shape[:2]}")
        return float("inf")
    return float(np.abs(read - expected).max())


def verify_usd(path: str | Path, motion: Motion, *, fps: float | None = None,
               tolerance_m: float = DEFAULT_TOLERANCE_M) -> Verification:
    from pxr import Usd, UsdGeom, UsdSkel, UsdValidation

    path, motion = Path(path), resample_motion(check_motion(motion), fps)
    problems: list[str] = []
    stage = Usd.Stage.Open(str(path))
    layer_fps = stage.GetTimeCodesPerSecond()
    if not (layer_fps == stage.GetFramesPerSecond() == motion.fps):
        problems.append(f"timeCodesPerSecond {layer_fps} / framesPerSecond {stage.GetFramesPerSecond()}, expected {motion.fps}")
    start, end = stage.GetStartTimeCode(), stage.GetEndTimeCode()
    if end - start + 1 != motion.num_frames:
        problems.append(f"time codes {start}..{end} hold {end - start + 1} frames, expected {motion.num_frames}")
    root = UsdSkel.Root(stage.GetDefaultPrim())
    if not root:
        problems.append("the default prim is not a SkelRoot")
        return _finish(path, "usd", 0, layer_fps, float("inf"), float("inf"), problems, tolerance_m)
    cache = UsdSkel.Cache()
    cache.Populate(root, Usd.PrimDefaultPredicate)
    skeletons = [p for p in Usd.PrimRange(root.GetPrim()) if p.IsA(UsdSkel.Skeleton)]
    query = cache.GetSkelQuery(UsdSkel.Skeleton(skeletons[0])) if skeletons else None
    if not query or not query.GetAnimQuery():
        problems.append("no Skeleton with a bound SkelAnimation")
        return _finish(path, "usd", 0, layer_fps, float("inf"), float("inf"), problems, tolerance_m)
    up = UsdGeom.GetStageUpAxis(stage)
    scale = UsdGeom.GetStageMetersPerUnit(stage)
    order = dfs_order()
    read = np.zeros((motion.num_frames, NUM_JOINTS, 3))
    for i in range(motion.num_frames):
        time = Usd.TimeCode(start + i)
        if len(query.GetAnimQuery().ComputeJointLocalTransforms(time)) != NUM_JOINTS:
            problems.append(f"AnimQuery returned no {NUM_JOINTS} local transforms at time {start + i}")
            break
        xforms = np.array(query.ComputeJointSkelTransforms(time))  # (22, 4, 4), row vectors
        read[i, order] = xforms[:, 3, :3]
    read *= scale
    if up == UsdGeom.Tokens.z:
        read = np.stack([read[..., 0], read[..., 2], -read[..., 1]], axis=-1)  # back to Y up
    errors = UsdValidation.ValidationContext(UsdValidation.ValidationRegistry().GetOrLoadAllValidators()).Validate(stage)
    problems += [f"UsdValidation {e.GetName()}: {e.GetMessage()}" for e in errors
                 if e.GetType() == UsdValidation.ValidationErrorType.Error]
    error = _compare(read, np.asarray(motion.joints, np.float64), problems)
    return _finish(path, "usd", motion.num_frames, layer_fps, error, error, problems, tolerance_m)


def verify_bvh(path: str | Path, motion: Motion, *, scale: float = 1.0, fps: float | None = None,
               tolerance_m: float = DEFAULT_TOLERANCE_M) -> Verification:
    from exporters.bvh import read

    path, motion = Path(path), check_motion(motion)
    rig = resample_rig(build_rig(motion), fps)
    problems: list[str] = []
    clip = read(path)
    order = dfs_order()
    expected_names = [tuple(JOINT_NAMES[j] for j in order), tuple(MIXAMO_NAMES[j] for j in order)]
    if clip.names not in expected_names:
        problems.append(f"joints {clip.names} are not the 22 joints in depth-first order")
    if abs(clip.frame_time - 1.0 / rig.fps) > 1e-7:
        problems.append(f"Frame Time {clip.frame_time}, expected {1.0 / rig.fps}")
    read_joints = np.zeros((clip.values.shape[0], NUM_JOINTS, 3))
    fk = clip.joints() / scale
    if fk.shape[1] == NUM_JOINTS:
        read_joints[:, order] = fk
    error = _compare(read_joints, rig.joints(), problems)
    source = _compare(read_joints, rig.positions, []) if read_joints.shape == rig.positions.shape else float("inf")
    return _finish(path, "bvh", clip.values.shape[0], 1.0 / clip.frame_time, error, source, problems, tolerance_m)


#: key -> (dtype kind, shape with "T" for frames); kinds: f float, i int, U unicode.
NPZ_KEYS: dict[str, tuple[str, tuple[Any, ...]]] = {
    "joints": ("f", ("T", 22, 3)), "rotations": ("f", ("T", 22, 4)), "root": ("f", ("T", 3)),
    "parents": ("i", (22,)), "joint_names": ("U", (22,)), "fps": ("f", ()), "up_axis": ("U", ()),
    "text": ("U", ()), "physics": ("U", ()), "seed": ("i", None), "sample": ("i", None), "generator_version": ("U", ()),
    "poses": ("f", ("T", None)), "trans": ("f", ("T", 3)), "root_orient": ("f", ("T", 3)),
    "pose_body": ("f", ("T", 63)), "betas": ("f", (None,)), "gender": ("U", ()), "mocap_framerate": ("f", ()),
    "mocap_frame_rate": ("f", ()), "surface_model_type": ("U", ()),
}


def verify_npz(path: str | Path, motion: Motion, *, fps: float | None = None,
               tolerance_m: float = DEFAULT_TOLERANCE_M) -> Verification:
    path, motion = Path(path), resample_motion(check_motion(motion), fps)
    problems: list[str] = []
    try:
        data = dict(np.load(path, allow_pickle=False))
    except ValueError as exc:
        problems.append(f"does not load with allow_pickle=False ({exc})")
        return _finish(path, "npz", 0, 0.0, float("inf"), float("inf"), problems, tolerance_m)
    frames = data["joints"].shape[0] if "joints" in data else 0
    for key, (kind, shape) in NPZ_KEYS.items():
        if key not in data:
            problems.append(f"missing key {key!r}")
            continue
        arr = data[key]
        if arr.dtype.kind != kind:
            problems.append(f"{key}: dtype {arr.dtype}, expected kind {kind!r}")
        if shape is not None:
            want = tuple(frames if s == "T" else s for s in shape)
            if len(arr.shape) != len(want) or any(w is not None and a != w for a, w in zip(arr.shape, want)):
                problems.append(f"{key}: shape {arr.shape}, expected {want}")
    problems += [f"{key}: object array" for key, arr in data.items() if arr.dtype == object]
    if "physics" in data:
        try:
            json.loads(str(data["physics"]))
        except ValueError:
            problems.append("physics: not JSON text")
    fps_read = float(data.get("fps", 0.0))
    if fps_read != motion.fps:
        problems.append(f"fps {fps_read}, expected {motion.fps}")
    error = _compare(data["joints"].astype(np.float64), np.asarray(motion.joints, np.float64), problems) \
        if "joints" in data else float("inf")
    return _finish(path, "npz", frames, fps_read, error, error, problems, tolerance_m)


def verify(path: str | Path, motion: Motion, **options: Any) -> Verification:
    """Dispatch on the suffix: .usd/.usda/.usdc/.usdz, .bvh or .npz (options as for that format's check)."""
    suffix = Path(path).suffix.lower()
    if suffix in (".usd", ".usda", ".usdc", ".usdz"):
        return verify_usd(path, motion, **options)
    if suffix == ".bvh":
        return verify_bvh(path, motion, **options)
    if suffix == ".npz":
        return verify_npz(path, motion, **options)
    raise ExportError(f"path {str(path)!r}: cannot verify {suffix or 'files without a suffix'!r} files")
