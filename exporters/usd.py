"""USD export: a UsdSkel character (SkelRoot > Skeleton + SkelAnimation + a skinned body) that DCCs play as is.

Layout (FACTS.md section 7 lists what each DCC needs; several failures are silent)::

    /Motion             SkelRoot, the stage's defaultPrim, no transform
      Skeleton          Skeleton, SkelBindingAPI, skel:animationSource -> Animation
      Animation         SkelAnimation: translations, rotations AND scales at every frame (Blender silently
                        drops an animation that lacks any of them); frame i at time code start_time_code + i
      Body              Mesh, SkelBindingAPI: skel:skeleton, jointIndices/jointWeights, geomBindTransform

Joints are path tokens in depth-first order (``pelvis/left_hip/left_knee/...``). Translations are the exact
per-frame local translations, so the file reproduces the motion's joints to float precision (bones may change
length slightly where the source motion's do). At the defaults (Y up, metres) skeleton space is the motion's
frame; the Z-up and centimetre options are baked into the root joint, the bind pose and the mesh, never into a
prim transform, so every importer sees the same thing.
"""
from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Literal

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, UsdUtils, Vt

from exporters.atomic import atomic_path, check_output_path
from exporters.mannequin import SkinnedMesh, build_mannequin
from exporters.motion_input import check_choice, check_motion, describe
from exporters.resample import resample_rig
from exporters.rig import Naming, Rig, build_rig, dfs_order, qmul, quat_to_matrix
from simdiff import Motion
from simdiff.errors import ExportError
from simdiff.skeleton import NUM_JOINTS, PARENTS

SUFFIXES = (".usda", ".usdc", ".usd", ".usdz")
ROOT_PATH = Sdf.Path("/Motion")
SKELETON_PATH = ROOT_PATH.AppendChild("Skeleton")
ANIMATION_PATH = ROOT_PATH.AppendChild("Animation")
BODY_PATH = ROOT_PATH.AppendChild("Body")
UNITS = {"m": 1.0, "cm": 0.01}  # metersPerUnit
_UP = {  # rotation from the motion's Y-up frame to the stage's frame, as a quaternion (w, x, y, z)
    "Y": np.array([1.0, 0.0, 0.0, 0.0]),
    "Z": np.array([np.sqrt(0.5), np.sqrt(0.5), 0.0, 0.0]),  # +90 deg about X: (x, y, z) -> (x, -z, y)
}


def joint_paths(names: tuple[str, ...]) -> list[str]:
    """UsdSkel joint tokens in ``dfs_order()``: each is the path of names from the root."""
    paths = {0: names[0]}
    for j in range(1, NUM_JOINTS):  # parents come before children in simdiff's order
        paths[j] = f"{paths[PARENTS[j]]}/{names[j]}"
    return [paths[j] for j in dfs_order()]


def _gf_matrices(rotation: np.ndarray, translations: np.ndarray) -> Vt.Matrix4dArray:
    """Row-vector 4x4 matrices (Gf's convention) from one rotation matrix and (N, 3) translations."""
    mats = np.tile(np.eye(4), (len(translations), 1, 1))
    mats[:, :3, :3] = rotation.T
    mats[:, 3, :3] = translations
    return Vt.Matrix4dArray.FromNumpy(mats)


def _xyzw(q: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.roll(q, -1, axis=-1), dtype=np.float32)  # Vt's quatf memory order


def write(
    motion: Motion,
    path: str | Path,
    *,
    up_axis: Literal["Y", "Z"] = "Y",
    units: Literal["m", "cm"] = "m",
    fps: float | None = None,
    start_time_code: float = 0.0,
    names: Naming = "smpl",
    body: Literal["mannequin", "smpl", "none"] = "mannequin",
    smpl_model: str | Path | None = None,
) -> Path:
    """Write ``motion`` as a UsdSkel character; the format follows the suffix (.usda, .usdc, .usd, .usdz).

    Args:
        up_axis: "Y" (the motion's own frame) or "Z" (rotated +90 deg about X: (x, y, z) -> (x, -z, y)).
        units: "m" (metersPerUnit 1) or "cm" (metersPerUnit 0.01, every length times 100).
        fps: None for the motion's rate, or one of ``exporters.resample.EXPORT_FPS``.
        start_time_code: time code of the first frame.
        names: "smpl" (``simdiff.skeleton.JOINT_NAMES``) or "mixamo".
        body: "mannequin" (capsules, no files needed), "smpl" (needs ``smpl_model``) or "none" (bones only).
        smpl_model: an SMPL model file (.pkl/.npz) or folder, for ``body="smpl"``.

    Returns the path written. Raises ExportError (bad option, motion or path) or MissingAssetError (SMPL files).
    """
    motion = check_motion(motion)
    check_choice("up_axis", up_axis, _UP)
    check_choice("units", units, UNITS)
    check_choice("body", body, ("mannequin", "smpl", "none"))
    if not np.isfinite(start_time_code):
        raise ExportError(f"start_time_code: expected a finite number, got {start_time_code!r}")
    if body == "smpl" and smpl_model is None:
        raise ExportError("smpl_model: body='smpl' needs the path of an SMPL model file")
    path = check_output_path(path, SUFFIXES)
    rig = resample_rig(build_rig(motion, names=names), fps)
    mesh = None
    if body == "mannequin":
        mesh = build_mannequin(rig)
    elif body == "smpl":
        from exporters.smpl_body import build_smpl_body  # lazy: smplx imports torch

        mesh = build_smpl_body(rig, smpl_model)
    stage = build_stage(rig, motion, mesh=mesh, up_axis=up_axis, units=units, start_time_code=start_time_code)
    with atomic_path(path) as tmp:
        if path.suffix.lower() == ".usdz":
            with tempfile.TemporaryDirectory(prefix="simdiff-usdz-") as folder:
                inner = Path(folder) / f"{path.stem}.usdc"
                stage.GetRootLayer().Export(str(inner))
                if not UsdUtils.CreateNewUsdzPackage(Sdf.AssetPath(str(inner)), str(tmp)):
                    raise ExportError(f"path {str(path)!r}: pxr could not package the .usdz")
        elif not stage.GetRootLayer().Export(str(tmp)):
            raise ExportError(f"path {str(path)!r}: pxr could not write the layer")
    return path


def build_stage(rig: Rig, motion: Motion, *, mesh: SkinnedMesh | None, up_axis: str = "Y", units: str = "m",
                start_time_code: float = 0.0) -> Usd.Stage:
    """The in-memory stage ``write`` saves (exposed for tests and for callers that add their own prims)."""
    scale = 1.0 / UNITS[units]
    up_q = _UP[up_axis]
    up_m = quat_to_matrix(up_q)
    frames = rig.num_frames
    order = dfs_order()

    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y if up_axis == "Y" else UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, UNITS[units])
    stage.SetTimeCodesPerSecond(rig.fps)  # Maya reads the rate from the root layer only
    stage.SetFramesPerSecond(rig.fps)
    stage.SetStartTimeCode(start_time_code)
    stage.SetEndTimeCode(start_time_code + frames - 1)
    stage.GetRootLayer().customLayerData = {"simdiff": describe(motion)}

    skel_root = UsdSkel.Root.Define(stage, ROOT_PATH)
    stage.SetDefaultPrim(skel_root.GetPrim())
    skeleton = UsdSkel.Skeleton.Define(stage, SKELETON_PATH)
    skeleton.CreateJointsAttr(joint_paths(rig.names))
    skeleton.CreateJointNamesAttr([rig.names[j] for j in order])

    rest_local = rig.offsets[order] * scale
    rest_local[0] = up_m @ rig.offsets[0] * scale
    rest = np.tile(np.eye(4), (NUM_JOINTS, 1, 1))
    rest[:, 3, :3] = rest_local
    rest[0, :3, :3] = up_m.T
    skeleton.CreateRestTransformsAttr(Vt.Matrix4dArray.FromNumpy(rest))
    if mesh is not None:
        bind_world = mesh.bind_world[order].copy()
    else:
        bind_world = np.tile(np.eye(4), (NUM_JOINTS, 1, 1))
        bind_world[:, 3, :3] = rig.rest_world()[order]
    to_stage = np.eye(4)
    to_stage[:3, :3] = up_m.T
    bind_world = bind_world @ to_stage  # row vectors: apply the bind pose, then the up-axis rotation
    bind_world[:, 3, :3] *= scale
    skeleton.CreateBindTransformsAttr(Vt.Matrix4dArray.FromNumpy(bind_world))

    anim = UsdSkel.Animation.Define(stage, ANIMATION_PATH)
    anim.CreateJointsAttr(joint_paths(rig.names))
    translations = rig.local_translations()[:, order] * scale
    translations[:, 0] = rig.root @ up_m.T * scale
    rotations = rig.rotations[:, order].copy()
    rotations[:, 0] = qmul(np.broadcast_to(up_q, rotations[:, 0].shape), rotations[:, 0])
    t_attr, r_attr, s_attr = anim.CreateTranslationsAttr(), anim.CreateRotationsAttr(), anim.CreateScalesAttr()
    ones = Vt.Vec3hArray.FromNumpy(np.ones((NUM_JOINTS, 3), dtype=np.float16))
    for i in range(frames):
        time = Usd.TimeCode(start_time_code + i)
        t_attr.Set(Vt.Vec3fArray.FromNumpy(translations[i].astype(np.float32)), time)
        r_attr.Set(Vt.QuatfArray.FromNumpy(_xyzw(rotations[i])), time)
        s_attr.Set(ones, time)
    binding = UsdSkel.BindingAPI.Apply(skeleton.GetPrim())
    binding.CreateAnimationSourceRel().SetTargets([ANIMATION_PATH])

    if mesh is not None:
        _define_body(stage, mesh, order, up_m, scale)
    return stage


def _define_body(stage: Usd.Stage, mesh: SkinnedMesh, order: list[int], up_m: np.ndarray, scale: float) -> None:
    body = UsdGeom.Mesh.Define(stage, BODY_PATH)
    points = (mesh.points @ up_m.T * scale).astype(np.float32)
    body.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(points))
    body.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(mesh.faces), 3, dtype=np.int32)))
    body.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(mesh.faces.reshape(-1).astype(np.int32)))
    body.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)  # capsules are already smooth enough
    body.CreateExtentAttr(Vt.Vec3fArray.FromNumpy(np.stack([points.min(axis=0), points.max(axis=0)])))
    body.CreateDisplayColorPrimvar().Set(Vt.Vec3fArray([Gf.Vec3f(0.62, 0.64, 0.68)]))
    binding = UsdSkel.BindingAPI.Apply(body.GetPrim())
    binding.CreateSkeletonRel().SetTargets([SKELETON_PATH])
    to_dfs = np.empty(NUM_JOINTS, dtype=np.int32)
    to_dfs[order] = np.arange(NUM_JOINTS, dtype=np.int32)
    influences = mesh.joint_indices.shape[1]
    binding.CreateJointIndicesPrimvar(False, influences).Set(
        Vt.IntArray.FromNumpy(to_dfs[mesh.joint_indices].reshape(-1).astype(np.int32)))
    binding.CreateJointWeightsPrimvar(False, influences).Set(
        Vt.FloatArray.FromNumpy(mesh.joint_weights.reshape(-1).astype(np.float32)))
    binding.CreateGeomBindTransformAttr(Gf.Matrix4d(1.0))
