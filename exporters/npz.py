"""NPZ export: our arrays plus AMASS/SMPL-compatible keys in one file that loads with ``allow_pickle=False``.

Our keys (``simdiff.mocap.load_motion`` reads ``joints`` and ``fps`` back):

==================  ===============  ==========================================================================
key                 dtype, shape     meaning
==================  ===============  ==========================================================================
joints              float32 (T,22,3) world joint positions, metres, HumanML3D frame (Y up, facing +Z)
rotations           float32 (T,22,4) local quaternions w first, HumanML3D convention (``simdiff.ik``)
root                float32 (T,3)    root translation matching ``rotations``
parents             int32 (22,)      parent of each joint, -1 for the root
joint_names         unicode (22,)    ``simdiff.skeleton.JOINT_NAMES`` (or Mixamo names)
fps                 float64 ()       frames per second
up_axis             unicode ()       "Y"
text                unicode ()       the prompt ("" when unknown)
physics             unicode ()       JSON text: gravity, wind, alpha where known ("{}" when none is)
seed                int64 (0,)/(1,)  the sampling seed; empty when unknown
sample              int64 (0,)/(2,)  (index, count) when sampled with others under one seed; else empty
generator_version   unicode ()       "simdiff <version>"
==================  ===============  ==========================================================================

AMASS keys (Z up, see ``exporters.amass``): ``poses`` (T,72) SMPL axis-angle (T,156 SMPL+H or T,165 SMPL-X with
``layout``), ``trans`` (T,3), ``root_orient`` (T,3), ``pose_body`` (T,63), ``betas`` (zeros), ``gender`` (plain
string), ``mocap_framerate`` and ``mocap_frame_rate``, ``surface_model_type``. ``write_mdm_results`` writes MDM's
pickled ``results.npy`` layout instead, for users of MDM's own scripts.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Literal, Sequence

import numpy as np

from exporters.amass import LAYOUT_BETAS, Layout, amass_parameters
from exporters.atomic import atomic_path, check_output_path
from exporters.motion_input import check_choice, check_motion, describe, sample_of
from exporters.resample import resample_motion
from exporters.rig import NAMINGS, Naming, reference_rotations, build_rig
from simdiff import Motion
from simdiff.errors import ExportError
from simdiff.skeleton import PARENTS

GENDERS = ("neutral", "male", "female")


def npz_arrays(motion: Motion, *, layout: Layout = "smpl", names: Naming = "smpl", gender: str = "neutral",
               smpl_rest: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Every array ``write`` stores, by key (no object arrays)."""
    rotations = reference_rotations(motion)
    root = np.asarray(motion.root if motion.root is not None else motion.joints[:, 0], dtype=np.float32)
    meta = describe(motion)
    seed = np.array([] if motion.seed is None else [motion.seed], dtype=np.int64)
    sample = np.array(sample_of(motion) or [], dtype=np.int64)
    arrays = {
        "joints": np.asarray(motion.joints, dtype=np.float32),
        "rotations": rotations.astype(np.float32),
        "root": root,
        "parents": np.array(PARENTS, dtype=np.int32),
        "joint_names": np.array(NAMINGS[names], dtype=np.str_),
        "fps": np.array(motion.fps, dtype=np.float64),
        "up_axis": np.array("Y"),
        "text": np.array(meta["text"], dtype=np.str_),
        "physics": np.array(meta["physics"], dtype=np.str_),
        "seed": seed,
        "sample": sample,
        "generator_version": np.array(meta["generator"], dtype=np.str_),
    }
    amass = amass_parameters(build_rig(motion, names=names), layout=layout, smpl_rest=smpl_rest)
    arrays.update({key: value.astype(np.float64) for key, value in amass.items()})
    arrays.update({
        "betas": np.zeros(LAYOUT_BETAS[layout], dtype=np.float64),
        "gender": np.array(gender),
        "mocap_framerate": np.array(motion.fps, dtype=np.float64),
        "mocap_frame_rate": np.array(motion.fps, dtype=np.float64),
        "surface_model_type": np.array(layout),
    })
    assert all(a.dtype != object for a in arrays.values())
    return arrays


def write(motion: Motion, path: str | Path, *, fps: float | None = None, layout: Layout = "smpl",
          names: Naming = "smpl", gender: Literal["neutral", "male", "female"] = "neutral",
          smpl_model: str | Path | None = None, compressed: bool = True) -> Path:
    """Write ``motion`` as an NPZ (see the module docstring for the keys).

    Args:
        fps: None for the motion's rate, or one of ``exporters.resample.EXPORT_FPS``.
        layout: AMASS ``poses`` layout: "smpl" (T,72), "smplh" (T,156) or "smplx" (T,165).
        names: joint names stored in ``joint_names``: "smpl" or "mixamo".
        gender: the AMASS ``gender`` string.
        smpl_model: an SMPL model file whose rest joints define ``poses`` exactly (else a built-in neutral rest).
        compressed: ``np.savez_compressed`` (default) or plain ``np.savez``.
    """
    motion = check_motion(motion)
    check_choice("layout", layout, LAYOUT_BETAS)
    check_choice("gender", gender, GENDERS)
    check_choice("names", names, NAMINGS)
    path = check_output_path(path, (".npz",))
    smpl_rest = None
    if smpl_model is not None:
        from exporters.smpl_body import load_smpl  # lazy: smplx imports torch

        smpl_rest = load_smpl(smpl_model, gender=gender).rest_joints[:22]
    motion = resample_motion(motion, fps)
    arrays = npz_arrays(motion, layout=layout, names=names, gender=gender, smpl_rest=smpl_rest)
    with atomic_path(path) as tmp:
        (np.savez_compressed if compressed else np.savez)(tmp, **arrays)
    return path


def write_mdm_results(motions: Sequence[Motion], path: str | Path, *, num_repetitions: int = 1) -> Path:
    """MDM's ``results.npy``: dict(motion [N,22,3,T] zero-padded, text, lengths, num_samples, num_repetitions).

    This is a pickled dict (MDM loads it with ``allow_pickle=True``); prefer ``write`` for anything else.
    """
    if not motions:
        raise ExportError("motions: expected at least one Motion, got none")
    motions = [check_motion(m) for m in motions]
    rates = {m.fps for m in motions}
    if len(rates) != 1:
        raise ExportError(f"motions: all must share one frame rate, got {sorted(rates)}")
    if num_repetitions < 1 or len(motions) % num_repetitions:
        raise ExportError(f"num_repetitions: must divide the {len(motions)} motions, got {num_repetitions}")
    path = check_output_path(path, (".npy",))
    longest = max(m.num_frames for m in motions)
    stacked = np.zeros((len(motions), 22, 3, longest), dtype=np.float32)
    for i, m in enumerate(motions):
        stacked[i, :, :, :m.num_frames] = np.transpose(m.joints, (1, 2, 0))
    results = {
        "motion": stacked, "text": [m.text for m in motions], "lengths": np.array([m.num_frames for m in motions]),
        "num_samples": len(motions) // num_repetitions, "num_repetitions": num_repetitions,
    }
    with atomic_path(path) as tmp:
        np.save(tmp, results, allow_pickle=True)
    return path


def physics_from_npz(data: np.lib.npyio.NpzFile) -> dict:
    """The physics parameters stored in an NPZ written by ``write``."""
    return json.loads(str(data["physics"]))
