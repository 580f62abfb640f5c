"""An SMPL body for the USD character, loaded through ``smplx`` from model files the user supplies.

SMPL's files cannot be redistributed (or downloaded here), so nothing loads unless the user passes a path: an
``SMPL_<GENDER>.pkl`` file or the folder holding it, as smplx expects. The mesh is SMPL's template (betas = 0)
at its T-pose; it is bound to our rig with a bind pose that holds each joint at SMPL's rest position, turned by
the inverse of the rest-offset rotation of ``exporters.amass`` (so the rig at that pose *is* SMPL's T-pose).
SMPL's hand joints (22, 23) are folded into the wrists. smplx imports torch; this module is imported lazily.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from exporters.amass import rest_offset_rotations
from exporters.mannequin import SkinnedMesh
from exporters.rig import Rig, quat_to_matrix
from simdiff.errors import MissingAssetError, MocapFormatError
from simdiff.skeleton import NUM_JOINTS

INFLUENCES = 4  # SMPL's skinning weights have at most 4 non-negligible joints per vertex
_HANDS_TO_WRISTS = {22: 20, 23: 21}


@dataclasses.dataclass(frozen=True, eq=False)
class SmplModel:
    vertices: np.ndarray  # (V, 3) template at the T-pose, SMPL's Y-up frame
    faces: np.ndarray  # (F, 3)
    weights: np.ndarray  # (V, 24) linear-blend-skinning weights
    rest_joints: np.ndarray  # (24, 3) J_regressor x template


def _model_file(model_path: str | Path, gender: str) -> Path:
    path = Path(model_path)
    if path.is_dir():
        path = path / f"SMPL_{gender.upper()}.pkl"
    if not path.is_file():
        raise MissingAssetError(
            f"smpl_model: SMPL model file not found: {path} (download SMPL from https://smpl.is.tue.mpg.de and "
            f"pass the SMPL_{gender.upper()}.pkl file or its folder; it cannot be bundled)"
        )
    return path


def load_smpl(model_path: str | Path, *, gender: str = "neutral") -> SmplModel:
    """Load an SMPL model file with smplx and return its rest-pose arrays as numpy."""
    path = _model_file(model_path, gender)
    try:
        import smplx
    except ImportError as exc:
        raise MissingAssetError("smpl_model: the smplx package is needed to read SMPL files (pip install smplx)") from exc
    try:
        model = smplx.SMPL(model_path=str(path), gender=gender)
    except Exception as exc:  # smplx raises whatever pickle or numpy raise on a bad file
        raise MocapFormatError(f"smpl_model: {path} is not a readable SMPL model file ({exc})") from exc
    vertices = model.v_template.detach().cpu().numpy().astype(np.float64)
    regressor = model.J_regressor.detach().cpu().numpy().astype(np.float64)
    weights = model.lbs_weights.detach().cpu().numpy().astype(np.float64)
    faces = np.asarray(model.faces, dtype=np.int64)
    if regressor.shape[0] < 24 or weights.shape != (len(vertices), regressor.shape[0]):
        raise MocapFormatError(f"smpl_model: {path}: expected 24 joints, got J_regressor {regressor.shape}, weights {weights.shape}")
    return SmplModel(vertices, faces, weights, regressor @ vertices)


def build_smpl_body(rig: Rig, model_path: str | Path, *, gender: str = "neutral") -> SkinnedMesh:
    """SMPL's template mesh skinned to ``rig`` (see the module docstring)."""
    smpl = load_smpl(model_path, gender=gender)
    weights = smpl.weights[:, :NUM_JOINTS].copy()
    for hand, wrist in _HANDS_TO_WRISTS.items():
        weights[:, wrist] += smpl.weights[:, hand]
    top = np.argsort(-weights, axis=1)[:, :INFLUENCES]
    top_weights = np.take_along_axis(weights, top, axis=1)
    top_weights /= np.maximum(top_weights.sum(axis=1, keepdims=True), 1e-12)
    c = quat_to_matrix(rest_offset_rotations(rig, smpl.rest_joints[:NUM_JOINTS]))
    bind = np.tile(np.eye(4), (NUM_JOINTS, 1, 1))
    bind[:, :3, :3] = c  # row-vector matrices hold R^T, and R = C^-1 = C^T
    bind[:, 3, :3] = smpl.rest_joints[:NUM_JOINTS]
    return SkinnedMesh(smpl.vertices, smpl.faces, top.astype(np.int32), top_weights, bind)
