"""AMASS/SMPL pose parameters from the exported rig: axis-angle relative to SMPL's T-pose, Z up.

SMPL's rest pose is a T-pose (arms out along +-X) while our rig's rest hangs the arms down, so each joint's
rotation is re-expressed through a fixed rest-offset rotation ``C_j`` that turns SMPL's rest bone onto ours:
SMPL world rotation = our world rotation x C_j, hence SMPL local = C_parent^-1 x our local x C_j. One-child
joints take the shortest arc between the two rest bones, the pelvis and spine3 the best rotation (Kabsch)
between their children, leaves their parent's. AMASS is Z up: HumanML3D made its Y-up joints from AMASS as
(x, y, z)_hml = (-x, z, y)_amass, so we apply the inverse, and ``trans`` is the pelvis position minus SMPL's rest
pelvis (SMPL rotates the root about its rest pelvis, then adds ``trans``).

SMPL's rest joints come from the user's SMPL model file when one is given (``exporters.smpl_body``); otherwise
from ``SMPL_NEUTRAL_REST``, the neutral model's joints rounded to the centimetre, which is enough for rest
directions (the body-shape-dependent part is a few degrees at most).
"""
from __future__ import annotations

from typing import Literal

import numpy as np
from scipy.spatial.transform import Rotation

from exporters.rig import LEAVES, TRIADS, Rig, qbetween, qconj, qmul, quat_from_matrix, qrot
from simdiff.skeleton import NUM_JOINTS, PARENTS, children

#: SMPL neutral model, 22 body joints at the T-pose (betas = 0), metres, SMPL's own Y-up frame (approximate).
SMPL_NEUTRAL_REST = np.array([
    [0.00, -0.22, 0.03], [0.07, -0.31, 0.01], [-0.07, -0.31, 0.02], [0.00, -0.10, -0.01], [0.10, -0.69, 0.02],
    [-0.10, -0.70, 0.01], [0.01, 0.03, 0.01], [0.09, -1.09, -0.03], [-0.09, -1.09, -0.04], [0.00, 0.09, 0.03],
    [0.12, -1.15, 0.09], [-0.12, -1.15, 0.10], [0.00, 0.29, -0.02], [0.08, 0.20, -0.01], [-0.08, 0.20, -0.01],
    [0.01, 0.36, 0.05], [0.18, 0.23, -0.02], [-0.18, 0.23, -0.02], [0.43, 0.22, -0.04], [-0.43, 0.22, -0.04],
    [0.68, 0.22, -0.05], [-0.68, 0.22, -0.05],
])
#: HumanML3D (Y up) -> AMASS (Z up): the inverse of HumanML3D's (x, y, z)_hml = (-x, z, y)_amass.
HML_TO_AMASS = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
#: Joints per layout: SMPL 24 (+2 hands), SMPL+H 52 (+30 finger joints), SMPL-X 55 (+jaw, eyes, fingers).
LAYOUT_JOINTS = {"smpl": 24, "smplh": 52, "smplx": 55}
LAYOUT_BETAS = {"smpl": 10, "smplh": 16, "smplx": 10}
Layout = Literal["smpl", "smplh", "smplx"]


def rest_offset_rotations(rig: Rig, smpl_rest: np.ndarray) -> np.ndarray:
    """(22, 4) fixed rotations C_j taking SMPL's rest bones onto the rig's rest bones."""
    smpl_rest = np.asarray(smpl_rest, dtype=np.float64)
    c = np.zeros((NUM_JOINTS, 4))
    for j in range(NUM_JOINTS):
        kids = children(j)
        if j in TRIADS:
            triad = list(TRIADS[j])
            smpl_vectors = smpl_rest[triad] - smpl_rest[j]
            h = smpl_vectors.T @ rig.offsets[triad]  # Kabsch: R smpl_vectors ~ offsets
            u, _, vt = np.linalg.svd(h)
            d = np.sign(np.linalg.det(vt.T @ u.T))
            c[j] = quat_from_matrix(vt.T @ np.diag([1.0, 1.0, d]) @ u.T)
        elif kids:
            (child,) = kids
            c[j] = qbetween(smpl_rest[child] - smpl_rest[j], rig.offsets[child])
    for j in LEAVES:
        c[j] = c[PARENTS[j]]
    return c


def smpl_local_rotations(rig: Rig, smpl_rest: np.ndarray) -> np.ndarray:
    """(T, 22, 4) SMPL-convention local rotations in the motion's Y-up frame (root: world rotation)."""
    c = rest_offset_rotations(rig, smpl_rest)
    local = qmul(rig.rotations, np.broadcast_to(c, rig.rotations.shape))
    parents = np.array(PARENTS[1:])
    local[:, 1:] = qmul(np.broadcast_to(qconj(c[parents]), local[:, 1:].shape), local[:, 1:])
    return local


def amass_parameters(rig: Rig, *, layout: Layout = "smpl", smpl_rest: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """``poses`` (T, 3 x joints), ``trans`` (T, 3), ``root_orient`` (T, 3), ``pose_body`` (T, 63), Z up."""
    smpl_rest = SMPL_NEUTRAL_REST if smpl_rest is None else np.asarray(smpl_rest, dtype=np.float64)
    local = smpl_local_rotations(rig, smpl_rest)
    to_amass = quat_from_matrix(HML_TO_AMASS)
    local[:, 0] = qmul(np.broadcast_to(to_amass, local[:, 0].shape), local[:, 0])
    frames = rig.num_frames
    axis_angle = Rotation.from_quat(local.reshape(-1, 4), scalar_first=True).as_rotvec().reshape(frames, NUM_JOINTS, 3)
    poses = np.zeros((frames, LAYOUT_JOINTS[layout], 3))
    poses[:, :NUM_JOINTS] = axis_angle  # hands, fingers, jaw and eyes stay at rest
    trans = rig.positions[:, 0] @ HML_TO_AMASS.T - smpl_rest[0]
    return {
        "poses": poses.reshape(frames, -1), "trans": trans, "root_orient": axis_angle[:, 0],
        "pose_body": axis_angle[:, 1:NUM_JOINTS].reshape(frames, -1),
    }


def smpl_forward_kinematics(poses: np.ndarray, trans: np.ndarray, smpl_rest: np.ndarray) -> np.ndarray:
    """FK of an SMPL-like tree: (T, 3J) axis-angle + (T, 3) trans -> (T, 22, 3) joints in AMASS's Z-up frame."""
    frames = len(poses)
    rot = Rotation.from_rotvec(np.asarray(poses).reshape(frames, -1, 3)[:, :NUM_JOINTS].reshape(-1, 3))
    local = rot.as_quat(scalar_first=True).reshape(frames, NUM_JOINTS, 4)
    world = np.empty_like(local)
    joints = np.empty((frames, NUM_JOINTS, 3))
    world[:, 0] = local[:, 0]
    joints[:, 0] = smpl_rest[0] + trans
    for j in range(1, NUM_JOINTS):
        p = PARENTS[j]
        world[:, j] = qmul(world[:, p], local[:, j])
        joints[:, j] = joints[:, p] + qrot(world[:, p], np.broadcast_to(smpl_rest[j] - smpl_rest[p], (frames, 3)))
    return joints
