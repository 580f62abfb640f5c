"""Motion files -> ``Motion`` at 20 fps in the HumanML3D frame (metres, Y up, +X the body's left).

``load_motion(path)`` reads:
- BVH (any channel order, position channels on any joint), mapped to the 22 joints through a name map: SMPL,
  Mixamo, CMU (cgspeed) and CMU (3ds Max) are built in, ``register_name_map`` adds more, ``name_map=`` picks one.
  Units are detected from the skeleton's size (or given), Z-up files are turned Y-up, the clip is resampled to
  20 fps by slerp/lerp of the local transforms, then placed canonically (floor at the lowest joint, frame-0
  pelvis over the origin, facing +Z).
- joints ``.npy`` (T, 22, 3) (or (T, J >= 22, 3) SMPL-family joints, first 22 kept), already in the HumanML3D frame.
- our NPZ (keys ``joints`` (T, 22, 3) and ``fps``; optional ``text``, ``physics`` (JSON) or ``gravity`` / ``wind`` /
  ``alpha``, ``seed``, and ``rotations`` with ``root``).
- MDM's ``results.npy`` (a pickled dict: motion [N, 22, 3, T], text, lengths); ``sample=`` picks the clip, or
  ``load_mdm_results`` returns them all. It is a pickle: load only files you trust.

Every problem raises MocapFormatError naming the file.
"""
from __future__ import annotations

import json
import logging
import pickle
import re
import zipfile
from pathlib import Path
from typing import Any, Mapping, Union

import numpy as np

from simdiff import rotations as rot
from simdiff.bvh_reader import BvhClip, read_bvh
from simdiff.errors import InvalidMotionError, MocapFormatError
from simdiff.motion import canonicalize
from simdiff.motion_value import Motion
from simdiff.skeleton import FPS, JOINT_NAMES, NUM_JOINTS, TEMPLATE_JOINTS

log = logging.getLogger(__name__)

#: How to find one of our joints in a BVH: a joint name ("A|B" = the first present) or ("lerp", a, b, t) for the
#: point t of the way from joint a to joint b.
Spec = Union[str, tuple]

#: File units -> metres. cgspeed's CMU conversion: inches / 0.45.
UNIT_SCALES: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254, "foot": 0.3048,
                                 "cgspeed": 0.0254 / 0.45}
#: Joints the CMU skeleton lacks, placed by the rule of the shared joints22 conversion: spine1 halfway from the
#: pelvis to the first spine joint, collars this far from the BVH collar joint towards the shoulder.
COLLAR_FRACTION = 0.4
SPINE1_FRACTION = 0.5
RESAMPLE_METHODS = ("interpolate", "stride")


_SMPL_NAMES = ("Pelvis", "L_Hip", "R_Hip", "Spine1", "L_Knee", "R_Knee", "Spine2", "L_Ankle", "R_Ankle", "Spine3",
               "L_Foot", "R_Foot", "Neck", "L_Collar", "R_Collar", "Head", "L_Shoulder", "R_Shoulder", "L_Elbow",
               "R_Elbow", "L_Wrist", "R_Wrist")


def _limbs(hip: str, knee: str, ankle: str, foot: str, collar: Spec, shoulder: str, elbow: str, wrist: str
           ) -> dict[str, Spec]:
    """Left and right entries from names written with ``{s}`` for Left/Right."""
    out: dict[str, Spec] = {}
    for ours, side in (("left", "Left"), ("right", "Right")):
        def fill(name: str, side: str = side) -> str:
            return name.format(s=side)

        out.update({
            f"{ours}_hip": fill(hip), f"{ours}_knee": fill(knee), f"{ours}_ankle": fill(ankle),
            f"{ours}_foot": fill(foot), f"{ours}_shoulder": fill(shoulder), f"{ours}_elbow": fill(elbow),
            f"{ours}_wrist": fill(wrist),
            f"{ours}_collar": fill(collar) if isinstance(collar, str)
            else (collar[0], fill(collar[1]), fill(collar[2]), collar[3]),
        })
    return out


NAME_MAPS: dict[str, dict[str, Spec]] = {
    "smpl": {ours: f"{ours}|{smpl}" for ours, smpl in zip(JOINT_NAMES, _SMPL_NAMES)},
    "mixamo": {
        "pelvis": "Hips", "spine1": "Spine", "spine2": "Spine1", "spine3": "Spine2", "neck": "Neck", "head": "Head",
        **_limbs("{s}UpLeg", "{s}Leg", "{s}Foot", "{s}ToeBase", "{s}Shoulder", "{s}Arm", "{s}ForeArm", "{s}Hand"),
    },
    "cmu": {  # cgspeed's BVH conversion of the CMU database
        "pelvis": "Hips", "neck": "Neck1", "head": "Head",
        "spine1": ("lerp", "Hips", "Spine", SPINE1_FRACTION), "spine2": "Spine", "spine3": "Spine1",
        **_limbs("{s}UpLeg", "{s}Leg", "{s}Foot", "{s}ToeBase", ("lerp", "{s}Shoulder", "{s}Arm", COLLAR_FRACTION),
                 "{s}Arm", "{s}ForeArm", "{s}Hand"),
    },
    "cmu_3dsmax": {  # the CMU database's 3ds Max naming
        "pelvis": "Hips", "neck": "Neck", "head": "Head",
        "spine1": ("lerp", "Hips", "Chest", SPINE1_FRACTION), "spine2": "Chest", "spine3": "Chest2",
        **_limbs("{s}Hip", "{s}Knee", "{s}Ankle", "{s}Toe", ("lerp", "{s}Collar", "{s}Shoulder", COLLAR_FRACTION),
                 "{s}Shoulder", "{s}Elbow", "{s}Wrist"),
    },
}


def register_name_map(name: str, mapping: Mapping[str, Spec]) -> None:
    """Add a BVH naming convention: ``mapping`` gives a Spec for each of the 22 joint names."""
    missing = [j for j in JOINT_NAMES if j not in mapping]
    extra = [j for j in mapping if j not in JOINT_NAMES]
    if missing or extra:
        raise MocapFormatError(f"register_name_map({name!r}): needs exactly the 22 joints of simdiff.skeleton; "
                               f"missing {missing}, unknown {extra}")
    NAME_MAPS[name] = dict(mapping)


def _key(name: str) -> str:
    """Names compare without namespaces (mixamorig:), case, spaces or punctuation."""
    return re.sub(r"[^0-9a-z]", "", name.split(":")[-1].lower())


def _names_in(spec: Spec) -> list[str]:
    return [spec] if isinstance(spec, str) else [spec[1], spec[2]]


def _resolve(spec_name: str, index: dict[str, int]) -> int | None:
    for alternative in spec_name.split("|"):
        if _key(alternative) in index:
            return index[_key(alternative)]
    return None


def _missing(mapping: Mapping[str, Spec], index: dict[str, int]) -> list[str]:
    return sorted({n for spec in mapping.values() for n in _names_in(spec) if _resolve(n, index) is None})


def _pick_map(clip: BvhClip, name_map: str | Mapping[str, Spec] | None) -> tuple[str, Mapping[str, Spec]]:
    index = {_key(n): i for i, n in enumerate(clip.names)}
    if name_map is not None and not isinstance(name_map, str):
        candidates = {"custom": name_map}
    elif name_map is not None:
        if name_map not in NAME_MAPS:
            raise MocapFormatError(f"{clip.path}: unknown name map {name_map!r}; known: {sorted(NAME_MAPS)}")
        candidates = {name_map: NAME_MAPS[name_map]}
    else:
        candidates = NAME_MAPS
    gaps = {name: _missing(m, index) for name, m in candidates.items()}
    for name, gap in gaps.items():
        if not gap:
            return name, candidates[name]
    closest = min(gaps, key=lambda n: len(gaps[n]))
    raise MocapFormatError(
        f"{clip.path}: cannot map the BVH joints to the 22-joint skeleton. Closest name map {closest!r} lacks "
        f"{gaps[closest]}. The file's joints: {list(n for n in clip.names if not n.endswith('_End'))}. "
        f"Pass name_map= or register one with simdiff.mocap.register_name_map.")


def _place(spec: Spec, pos: np.ndarray, index: dict[str, int]) -> np.ndarray:
    if isinstance(spec, str):
        return pos[:, _resolve(spec, index)]
    a, b = pos[:, _resolve(spec[1], index)], pos[:, _resolve(spec[2], index)]
    return a + spec[3] * (b - a)


def _to_22(clip: BvhClip, pos: np.ndarray, mapping: Mapping[str, Spec]) -> np.ndarray:
    index = {_key(n): i for i, n in enumerate(clip.names)}
    return np.stack([_place(mapping[j], pos, index) for j in JOINT_NAMES], 1)


def _body_size(joints: np.ndarray) -> float:
    """Median of leg length plus pelvis-to-neck length: about 1.4 for the template in metres."""
    legs = [(1, 4, 7), (2, 5, 8)]
    leg = np.mean([np.linalg.norm(joints[:, a] - joints[:, b], axis=-1) + np.linalg.norm(joints[:, b] - joints[:, c], axis=-1)
                   for a, b, c in legs], axis=0)
    trunk = sum(np.linalg.norm(joints[:, a] - joints[:, b], axis=-1) for a, b in ((0, 3), (3, 6), (6, 9), (9, 12)))
    return float(np.median(leg + trunk))


_TEMPLATE_SIZE = _body_size(TEMPLATE_JOINTS[None])


def _unit_scale(path: str, units: str | float | None, joints: np.ndarray) -> tuple[float, str]:
    if isinstance(units, (int, float)):
        if not units > 0:
            raise MocapFormatError(f"{path}: units must be a positive scale to metres, got {units}")
        return float(units), "given"
    if isinstance(units, str):
        if units not in UNIT_SCALES:
            raise MocapFormatError(f"{path}: unknown units {units!r}; known: {sorted(UNIT_SCALES)} or a number")
        return UNIT_SCALES[units], units
    size = _body_size(joints)
    if not size > 0:
        raise MocapFormatError(f"{path}: the skeleton has zero size; cannot detect its units")
    name = min(UNIT_SCALES, key=lambda n: abs(np.log(size * UNIT_SCALES[n] / _TEMPLATE_SIZE)))
    ratio = size * UNIT_SCALES[name] / _TEMPLATE_SIZE
    if not 0.6 < ratio < 1.5:
        log.warning("%s: body size %.3g file units matches no unit well (best %s gives %.2fx the template); pass "
                    "units=", path, size, name, ratio)
    return UNIT_SCALES[name], name


def _up_axis(path: str, up_axis: str | None, joints: np.ndarray) -> str:
    if up_axis is not None:
        if up_axis not in ("y", "z"):
            raise MocapFormatError(f"{path}: up_axis must be 'y' or 'z', got {up_axis!r}")
        return up_axis
    up = np.median(joints[:, 12] - joints[:, [7, 8]].mean(1), axis=0)  # ankles to neck
    axis = int(np.argmax(np.abs(up)))
    if axis == 1 and up[1] > 0:
        return "y"
    if axis == 2 and up[2] > 0:
        return "z"
    raise MocapFormatError(f"{path}: cannot tell which way is up (ankle-to-neck direction {np.round(up, 3)}); pass "
                           f"up_axis='y' or 'z'")


def _z_up_to_y_up(joints: np.ndarray) -> np.ndarray:
    """Right-handed Z-up -> Y-up: (x, y, z) -> (x, z, -y)."""
    return np.stack([joints[..., 0], joints[..., 2], -joints[..., 1]], -1)


def _array_up(path: str, up_axis: str | None, joints: np.ndarray) -> tuple[np.ndarray, str]:
    """Joint arrays are documented Y-up; ``up_axis='z'`` converts one that is not. Left to the default, an array
    whose ankle-to-neck direction points along +Z is refused rather than simulated lying on the floor."""
    if up_axis is None:
        try:
            detected = _up_axis(path, None, joints)
        except MocapFormatError:  # sideways or upside down on average: nothing to go on, take it as documented
            detected = "y"
        if detected == "z":
            raise MocapFormatError(f"{path}: the body's ankle-to-neck direction points along +Z, so this array looks "
                                   f"Z-up, but joint arrays are read as Y-up; pass up_axis='z' (simdiff-project "
                                   f"--up-axis z) to convert it, or up_axis='y' if it really lies along Z")
        return joints, "y"
    up = _up_axis(path, up_axis, joints)
    return (_z_up_to_y_up(joints) if up == "z" else joints), up


def _sample_times(path: str, frames: int, fps: float, method: str) -> tuple[np.ndarray, np.ndarray]:
    """Source frame index and blend weight for each output frame at 20 fps."""
    if method not in RESAMPLE_METHODS:
        raise MocapFormatError(f"{path}: resample must be one of {RESAMPLE_METHODS}, got {method!r}")
    if method == "stride":  # HumanML3D's shortcut: every int(fps/20)-th frame, whatever the remainder
        step = int(fps / FPS)
        if step < 1:
            raise MocapFormatError(f"{path}: resample='stride' needs a source of at least {FPS} fps, got {fps:g}")
        idx = np.arange(0, frames, step)
        return idx, np.zeros(len(idx))
    duration = (frames - 1) / fps
    t = np.arange(int(np.floor(duration * FPS + 1e-6)) + 1) / FPS * fps
    idx = np.minimum(np.floor(t).astype(int), max(frames - 2, 0))
    return idx, np.clip(t - idx, 0.0, 1.0) if frames > 1 else np.zeros(len(idx))


def _resample_positions(path: str, joints: np.ndarray, fps: float, method: str) -> np.ndarray:
    idx, w = _sample_times(path, len(joints), fps, method)
    if method == "stride" or len(joints) < 2:
        return joints[idx]
    return joints[idx] * (1 - w)[:, None, None] + joints[np.minimum(idx + 1, len(joints) - 1)] * w[:, None, None]


def _finish(path: str, joints: np.ndarray, canonical: bool, **fields: Any) -> Motion:
    if len(joints) < 2:
        raise MocapFormatError(f"{path}: need at least 2 frames at {FPS} fps, got {len(joints)}")
    if not np.isfinite(joints).all():
        raise MocapFormatError(f"{path}: joint positions contain NaN or inf")
    if canonical:  # moved joints no longer match stored rig rotations: let consumers derive them again
        joints = canonicalize(joints, retarget=False)
        fields.pop("rotations", None)
        fields.pop("root", None)
    try:
        return Motion(joints=joints, fps=FPS, **fields)
    except InvalidMotionError as exc:
        raise MocapFormatError(f"{path}: {exc}") from exc


def _load_bvh(path: str, resample: str, units: str | float | None, up_axis: str | None,
              name_map: str | Mapping[str, Spec] | None, canonical: bool, source_fps: float | None) -> Motion:
    clip = read_bvh(path)
    family, mapping = _pick_map(clip, name_map)
    fps = float(source_fps or clip.fps)
    quats, trans = clip.local_transforms()
    idx, w = _sample_times(path, clip.num_frames, fps, resample)
    if resample == "interpolate" and clip.num_frames > 1:
        nxt = np.minimum(idx + 1, clip.num_frames - 1)
        quats = rot.slerp(quats[idx], quats[nxt], np.broadcast_to(w[:, None], (len(idx), quats.shape[1])))
        trans = trans[idx] * (1 - w)[:, None, None] + trans[nxt] * w[:, None, None]
    else:
        quats, trans = quats[idx], trans[idx]
    joints = _to_22(clip, clip.world_positions(quats, trans), mapping)
    scale, unit_name = _unit_scale(path, units, joints)
    joints = joints * scale
    up = _up_axis(path, up_axis, joints)
    if up == "z":
        joints = _z_up_to_y_up(joints)
    meta = {"source": path, "format": "bvh", "source_fps": fps, "name_map": family, "units": unit_name,
            "units_scale": scale, "up_axis": up, "resample": resample}
    return _finish(path, joints, canonical, meta=meta)


def _check_joint_array(path: str, arr: Any, what: str) -> np.ndarray:
    arr = np.asarray(arr)
    if arr.ndim == 3 and arr.shape[2] == 3 and arr.shape[1] >= NUM_JOINTS:
        if arr.shape[1] > NUM_JOINTS:
            log.info("%s: %s has %d joints; keeping the first %d (SMPL body order)", path, what, arr.shape[1],
                     NUM_JOINTS)
        arr = arr[:, :NUM_JOINTS]
    else:
        raise MocapFormatError(f"{path}: {what} must have shape (T, 22, 3), got {arr.shape}")
    if not np.issubdtype(arr.dtype, np.number):
        raise MocapFormatError(f"{path}: {what} must be numeric, got dtype {arr.dtype}")
    return arr.astype(np.float64)


def _npz_fields(path: str, data: Any) -> dict[str, Any]:
    """Text and physics parameters: our exporter's ``text``, ``physics`` (JSON) and ``seed`` keys, or plain
    ``gravity`` / ``wind`` / ``alpha`` arrays."""
    fields: dict[str, Any] = {}
    if "text" in data.files:
        fields["text"] = str(data["text"].reshape(-1)[0]) if data["text"].size else ""
    physics: dict[str, Any] = {}
    if "physics" in data.files:
        try:
            physics = json.loads(str(data["physics"].reshape(-1)[0]))
        except (ValueError, IndexError) as exc:
            raise MocapFormatError(f"{path}: 'physics' must be JSON text, got {data['physics']!r}") from exc
    for key in ("gravity", "alpha", "wind"):
        if key in data.files and data[key].size:
            physics[key] = data[key].reshape(-1).tolist() if key == "wind" else float(data[key].reshape(-1)[0])
    for key in ("gravity", "alpha", "wind"):
        if physics.get(key) is not None:
            fields[key] = tuple(physics[key]) if key == "wind" else physics[key]
    if "seed" in data.files and data["seed"].size:
        fields["seed"] = int(data["seed"].reshape(-1)[0])
    return fields


def _load_npz(path: str, resample: str, canonical: bool, source_fps: float | None, up_axis: str | None) -> Motion:
    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise MocapFormatError(f"{path}: cannot read NPZ: {exc}") from exc
    with data:
        if "joints" not in data.files:
            hint = " (an AMASS/SMPL parameter file needs an SMPL body model; convert it to joints first)" \
                if "poses" in data.files else ""
            raise MocapFormatError(f"{path}: NPZ has no 'joints' array (keys: {sorted(data.files)}){hint}")
        joints = _check_joint_array(path, data["joints"], "'joints'")
        fps = float(source_fps or (data["fps"].item() if "fps" in data.files else FPS))
        fields = _npz_fields(path, data)
        if fps == FPS and "rotations" in data.files and "root" in data.files:
            fields["rotations"], fields["root"] = data["rotations"], data["root"]
    joints, up = _array_up(path, up_axis, joints)
    if up != "y":  # stored rig rotations are in the file's frame
        fields.pop("rotations", None)
        fields.pop("root", None)
    joints = _resample_positions(path, joints, fps, resample) if fps != FPS else joints
    return _finish(path, joints, canonical, meta={"source": path, "format": "npz", "source_fps": fps, "up_axis": up},
                   **fields)


def load_mdm_results(path: str | Path) -> list[Motion]:
    """Every clip of an MDM ``results.npy`` (trimmed to its length, with its prompt). A pickle: trusted files only."""
    path = str(path)
    try:
        raw = np.load(path, allow_pickle=True)
        results = raw.item() if raw.dtype == object and raw.ndim == 0 else None
    except pickle.UnpicklingError as exc:
        raise MocapFormatError(f"{path}: is neither a NumPy array file nor an MDM results.npy ({exc})") from exc
    except (OSError, ValueError, EOFError) as exc:
        raise MocapFormatError(f"{path}: cannot read MDM results: {exc}") from exc
    if not isinstance(results, dict) or "motion" not in results:
        raise MocapFormatError(f"{path}: expected MDM's results dict with 'motion' [N, 22, 3, T]")
    motion = np.asarray(results["motion"])
    if motion.ndim != 4 or motion.shape[1:3] != (NUM_JOINTS, 3):
        raise MocapFormatError(f"{path}: 'motion' must have shape [N, 22, 3, T], got {motion.shape}")
    texts = list(results.get("text", [""] * len(motion)))
    lengths = list(results.get("lengths", [motion.shape[-1]] * len(motion)))
    out = []
    for i in range(len(motion)):
        joints = np.transpose(motion[i], (2, 0, 1))[: int(lengths[i])]
        out.append(_finish(f"{path}[{i}]", joints.astype(np.float64), False, text=str(texts[i]),
                           meta={"source": path, "format": "mdm_results", "sample": i}))
    return out


def load_motion(path: str | Path, *, resample: str = "interpolate", units: str | float | None = None,
                up_axis: str | None = None, name_map: str | Mapping[str, Spec] | None = None,
                canonical: bool | None = None, source_fps: float | None = None, sample: int = 0) -> Motion:
    """Read a BVH, joints .npy, our NPZ or MDM results.npy as a Motion at 20 fps in the HumanML3D frame.

    resample: "interpolate" (slerp/lerp at exact 1/20 s steps) or "stride" (HumanML3D's every int(fps/20)-th
    frame, for compatibility). units: BVH units, a name from UNIT_SCALES or metres per unit (default: detected).
    up_axis: "y" or "z" (BVH default: detected; joint arrays are read as Y-up, and one that looks Z-up is refused
    unless up_axis is given). name_map: a NAME_MAPS key or a mapping (default: the first
    built-in map that fits). canonical: floor, origin and facing +Z (default: True for BVH, False otherwise).
    source_fps: the source frame rate where the file has none (.npy, default 20) or to override it.
    sample: which clip of an MDM results.npy.
    """
    path = str(path)
    if Path(path).is_dir():
        raise MocapFormatError(f"{path}: is a folder, not a motion file")
    if not Path(path).is_file():
        raise MocapFormatError(f"{path}: no such motion file")
    suffix = Path(path).suffix.lower()
    if suffix == ".bvh":
        return _load_bvh(path, resample, units, up_axis, name_map, True if canonical is None else canonical,
                         source_fps)
    canonical = bool(canonical)
    if suffix == ".npz":
        return _load_npz(path, resample, canonical, source_fps, up_axis)
    if suffix == ".npy":
        try:
            arr = np.load(path, allow_pickle=False)
        except EOFError as exc:
            raise MocapFormatError(f"{path}: cannot read .npy: the file is empty or cut short ({exc})") from exc
        except ValueError as exc:
            if "allow_pickle" not in str(exc):
                raise MocapFormatError(f"{path}: cannot read .npy: {exc}") from exc
            clips = load_mdm_results(path)  # object arrays: MDM's results dict
            if not 0 <= sample < len(clips):
                raise MocapFormatError(f"{path}: sample {sample} out of range; the file has {len(clips)} clips")
            motion = clips[sample]
            return motion.replace(joints=canonicalize(motion.joints, retarget=False)) if canonical else motion
        except OSError as exc:
            raise MocapFormatError(f"{path}: cannot read .npy: {exc}") from exc
        joints, up = _array_up(path, up_axis, _check_joint_array(path, arr, "the array"))
        fps = float(source_fps or FPS)
        joints = _resample_positions(path, joints, fps, resample) if fps != FPS else joints
        return _finish(path, joints, canonical, meta={"source": path, "format": "npy", "source_fps": fps,
                                                      "up_axis": up})
    raise MocapFormatError(f"{path}: unsupported motion file type {suffix!r}; expected .bvh, .npy or .npz")
