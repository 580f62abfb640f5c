"""The 263-d HumanML3D motion representation: joints -> features (``process_file``) and back (``recover_from_ric``).

``features_to_joints`` takes numpy arrays or torch tensors (batched, differentiable) and returns the same kind.
``joints_to_features`` and ``canonicalize`` are numpy only: they run once per clip when a dataset is built.

The official code's arithmetic is reproduced where it decides bit-compatibility with the released data:
quaternion maths in float32 in HumanML3D's operation order, forward smoothing with
``gaussian_filter1d(sigma=20, mode='nearest')``, foot contacts on squared displacement. ``official=True`` also keeps
its quirks (docs/CONVENTIONS.md, "HumanML3D quirks"); ``official=False`` corrects them.
"""
from __future__ import annotations

from typing import Any

import numpy as np
from scipy.ndimage import gaussian_filter1d

from simdiff import rotations as rot
from simdiff.errors import InvalidMotionError
from simdiff.motion_value import FEATURE_DIM
from simdiff.skeleton import (
    FACE_JOINTS,
    FOOT_CONTACT_THRESHOLD,
    KINEMATIC_CHAINS,
    LEFT_FOOT,
    LEG_SCALE_JOINTS,
    MIRROR_JOINTS,
    NUM_JOINTS,
    PARENTS,
    RAW_OFFSETS,
    RIGHT_FOOT,
    TEMPLATE_JOINTS,
)

# Feature layout (FACTS.md section 1). Each block is also a normalisation group (one Std value per block).
ROOT_ROT_VEL = slice(0, 1)
ROOT_LIN_VEL = slice(1, 3)
ROOT_Y = slice(3, 4)
RIC = slice(4, 4 + (NUM_JOINTS - 1) * 3)  # 4:67
ROT6D = slice(RIC.stop, RIC.stop + (NUM_JOINTS - 1) * 6)  # 67:193
LOCAL_VEL = slice(ROT6D.stop, ROT6D.stop + NUM_JOINTS * 3)  # 193:259
FOOT_CONTACT = slice(LOCAL_VEL.stop, LOCAL_VEL.stop + 4)  # 259:263
FEATURE_BLOCKS: tuple[slice, ...] = (ROOT_ROT_VEL, ROOT_LIN_VEL, ROOT_Y, RIC, ROT6D, LOCAL_VEL, FOOT_CONTACT)
assert FOOT_CONTACT.stop == FEATURE_DIM

FORWARD_SMOOTHING_SIGMA = 20.0  # frames; HumanML3D smooths the facing direction before the feature IK

_F32 = np.float32
_UP = np.array([[0, 1, 0]])  # int, as in the official code: np.cross(int, float32) promotes to float64
_FACING = np.array([[0, 0, 1]])


# ----------------------------------------------------------------------------------------------- features -> joints
def features_to_joints(features: Any) -> Any:
    """HumanML3D's ``recover_from_ric``: (..., T, 263) features -> (..., T, 22, 3) joint positions.

    Works on numpy arrays and torch tensors (any leading batch dimensions; differentiable in torch).
    """
    xp = rot.array_module(features)
    if xp is np:
        features = np.asarray(features)
        if not np.issubdtype(features.dtype, np.floating):
            features = features.astype(np.float32)
    if features.ndim < 2 or features.shape[-1] != FEATURE_DIM:
        raise InvalidMotionError(f"features: expected shape (..., T, {FEATURE_DIM}), got {tuple(features.shape)}")
    if xp is np and not np.isfinite(features).all():
        raise InvalidMotionError("features: contains NaN or inf")
    rot_vel = features[..., 0]
    angle = xp.cumsum(xp.concatenate((0 * rot_vel[..., :1], rot_vel[..., :-1]), -1), -1)
    zero = 0 * angle
    r_quat = xp.stack((xp.cos(angle), zero, xp.sin(angle), zero), -1)  # facing rotation, a yaw of 2 * angle
    inv_quat = rot.quat_conjugate(r_quat)

    # Root x, z: integrate the facing-frame velocities rotated back to the world; root y is stored directly.
    vel = features[..., :-1, 1:3]
    step = xp.stack((vel[..., 0], 0 * vel[..., 0], vel[..., 1]), -1)
    step = xp.concatenate((0 * step[..., :1, :], step), -2)
    r_pos = xp.cumsum(rot.quat_rotate(inv_quat, step), -2)
    r_pos = xp.stack((r_pos[..., 0], features[..., 3], r_pos[..., 2]), -1)

    ric = features[..., RIC].reshape(tuple(features.shape[:-1]) + (NUM_JOINTS - 1, 3))
    local = rot.quat_rotate(inv_quat[..., None, :], ric)
    offset_xz = xp.stack((r_pos[..., 0], 0 * r_pos[..., 0], r_pos[..., 2]), -1)
    return xp.concatenate((r_pos[..., None, :], local + offset_xz[..., None, :]), -2)


# ----------------------------------------------------------------------------------------------------- mirror
def _mirror_channels() -> tuple[np.ndarray, np.ndarray]:
    """(source channel, sign) per feature channel of the mirror image in the x = 0 plane (see mirror_features)."""
    perm, sign = np.arange(FEATURE_DIM), np.ones(FEATURE_DIM, dtype=_F32)
    sign[ROOT_ROT_VEL] = -1.0  # a yaw turns the other way
    sign[ROOT_LIN_VEL.start] = -1.0  # facing-frame x velocity
    blocks = ((RIC, 1, 3, (-1, 1, 1)), (LOCAL_VEL, 0, 3, (-1, 1, 1)),
              # rot6d = columns 0 and 1 of R; the mirror's rotation is M R M (M = diag(-1, 1, 1)): column 0 becomes
              # -M c0 = (x, -y, -z), column 1 M c1 = (-x, y, z)
              (ROT6D, 1, 6, (1, -1, -1, -1, 1, 1)))
    for block, first, width, signs in blocks:  # first: the block's first joint (ric and rot6d skip the root)
        for j in range(first, NUM_JOINTS):
            dst = block.start + (j - first) * width
            src = block.start + (MIRROR_JOINTS[j] - first) * width
            perm[dst:dst + width] = np.arange(src, src + width)
            sign[dst:dst + width] = signs
    contacts = np.arange(FOOT_CONTACT.start, FOOT_CONTACT.stop)  # left ankle, left foot, right ankle, right foot
    perm[FOOT_CONTACT] = np.concatenate((contacts[2:], contacts[:2]))
    return perm, sign


_MIRROR_PERM, _MIRROR_SIGN = _mirror_channels()


def mirror_joints(joints: Any) -> Any:
    """(..., 22, 3) joint positions -> their mirror image in the x = 0 plane (+X is the body's left), left and
    right joints swapped. numpy or torch."""
    if tuple(joints.shape[-2:]) != (NUM_JOINTS, 3):
        raise InvalidMotionError(f"joints: expected shape (..., {NUM_JOINTS}, 3), got {tuple(joints.shape)}")
    xp = rot.array_module(joints)
    if xp is not np:  # torch
        return joints[..., list(MIRROR_JOINTS), :] * xp.tensor([-1.0, 1.0, 1.0], dtype=joints.dtype,
                                                                 device=joints.device)
    joints = np.asarray(joints)
    return joints[..., list(MIRROR_JOINTS), :] * np.array([-1.0, 1.0, 1.0], dtype=joints.dtype)


def mirror_features(features: Any) -> Any:
    """(..., T, 263) features -> the features of the mirror image, channel by channel; numpy or torch.

    Exact: ``features_to_joints(mirror_features(f)) == mirror_joints(features_to_joints(f))`` up to rounding, and
    the mirror of the mirror is the clip itself. Re-encoding mirrored joints with ``joints_to_features`` is not
    the same thing: its retargeting to HumanML3D's template (whose left and right bones differ by up to 9 mm)
    turns the mirrored clip's heading a little, which moves a long walk's root tens of centimetres sideways, and
    it drops a frame. The rotation channels map as the feature IK maps them (its raw offsets are left/right
    symmetric, and the official swapped-hip facing direction mirrors to the mirrored one).
    """
    if features.shape[-1] != FEATURE_DIM:
        raise InvalidMotionError(f"features: expected shape (..., T, {FEATURE_DIM}), got {tuple(features.shape)}")
    xp = rot.array_module(features)
    if xp is not np:  # torch
        return (features[..., xp.as_tensor(_MIRROR_PERM, device=features.device)]
                * xp.as_tensor(_MIRROR_SIGN, dtype=features.dtype, device=features.device))
    features = np.asarray(features)
    return features[..., _MIRROR_PERM] * _MIRROR_SIGN.astype(features.dtype)


# ----------------------------------------------------------------------------------------------- joints -> features
def _check_joints(joints: Any, name: str = "joints") -> np.ndarray:
    arr = np.asarray(joints)
    if arr.ndim != 3 or arr.shape[1:] != (NUM_JOINTS, 3):
        raise InvalidMotionError(f"{name}: expected shape (T, {NUM_JOINTS}, 3), got {arr.shape}")
    if arr.shape[0] < 2:
        raise InvalidMotionError(f"{name}: need at least 2 frames, got {arr.shape[0]}")
    if not np.issubdtype(arr.dtype, np.number) or not np.isfinite(arr).all():
        raise InvalidMotionError(f"{name}: contains NaN or inf (or is not numeric)")
    return arr.astype(_F32)


def _bone_offsets(joints0: np.ndarray) -> np.ndarray:
    """Raw offset directions times the bone lengths of one pose, float32 (Skeleton.get_offsets_joints)."""
    parents = np.array(PARENTS[1:])
    lengths = np.sqrt(((joints0[1:] - joints0[parents]) ** 2).sum(-1)).astype(_F32)
    offsets = RAW_OFFSETS.astype(_F32).copy()
    offsets[1:] *= lengths[:, None]
    return offsets


_TARGET_OFFSETS = _bone_offsets(TEMPLATE_JOINTS.astype(_F32))


def _forward(joints: np.ndarray, official: bool, smooth: bool) -> np.ndarray:
    """Per-frame facing direction (T, 3), float64: normalize(Y x across), optionally smoothed over time."""
    r_hip, l_hip, r_sdr, l_sdr = FACE_JOINTS
    if official:  # the official IK unpacks the hips in swapped order: across = (l_hip - r_hip) + shoulders
        r_hip, l_hip = l_hip, r_hip
    across = (joints[:, r_hip] - joints[:, l_hip]) + (joints[:, r_sdr] - joints[:, l_sdr])
    across = across / np.sqrt((across**2).sum(axis=-1))[:, None]
    forward = np.cross(_UP, across, axis=-1)
    if smooth:
        forward = gaussian_filter1d(forward, FORWARD_SMOOTHING_SIGMA, axis=0, mode="nearest")
    return forward / np.sqrt((forward**2).sum(axis=-1))[:, None]


def _face_z(forward: np.ndarray) -> np.ndarray:
    """Yaw quaternions (T, 4) float32 taking each forward direction to +Z."""
    target = np.repeat(_FACING, len(forward), axis=0).astype(_F32)
    return rot.quat_between(forward.astype(_F32), target)


def _chain_ik(joints: np.ndarray, root_quat: np.ndarray) -> np.ndarray:
    """HumanML3D's Skeleton.inverse_kinematics_np after the root: (T, 22, 4) local quaternions, float32.

    Each bone's world rotation is the shortest arc from its raw offset to the bone; its local rotation is relative
    to the rotation accumulated along its kinematic chain, which for the arms starts again at the root.
    """
    quats = np.zeros(joints.shape[:-1] + (4,), dtype=_F32)
    quats[:, 0] = root_quat
    raw = RAW_OFFSETS.astype(_F32)
    for chain in KINEMATIC_CHAINS:
        accumulated = root_quat
        for parent, child in zip(chain[:-1], chain[1:]):
            bone = joints[:, child] - joints[:, parent]
            bone = bone / np.sqrt((bone**2).sum(axis=-1))[:, None]
            world = rot.quat_between(np.broadcast_to(raw[child], bone.shape), bone)
            local = rot.quat_mul(rot.quat_conjugate(accumulated), world)
            quats[:, child] = local
            accumulated = rot.quat_mul(accumulated, local)
    return quats


def _chain_fk(quats: np.ndarray, root_pos: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """HumanML3D's Skeleton.forward_kinematics_np (positions float64, quaternion maths float32)."""
    joints = np.zeros(quats.shape[:-1] + (3,), dtype=np.float64)
    joints[:, 0] = root_pos
    offsets = np.broadcast_to(offsets.astype(_F32), quats.shape[:-1] + (3,))
    for chain in KINEMATIC_CHAINS:
        accumulated = quats[:, 0]
        for parent, child in zip(chain[:-1], chain[1:]):
            accumulated = rot.quat_mul(accumulated, quats[:, child])
            joints[:, child] = rot.quat_rotate(accumulated, offsets[:, child]) + joints[:, parent]
    return joints


def _retarget(joints: np.ndarray) -> np.ndarray:
    """HumanML3D's uniform_skeleton: same bone directions, template bone lengths, root scaled by leg length."""
    source = _bone_offsets(joints[0])
    knee, ankle = LEG_SCALE_JOINTS
    source_leg = np.abs(source[knee]).max() + np.abs(source[ankle]).max()
    target_leg = np.abs(_TARGET_OFFSETS[knee]).max() + np.abs(_TARGET_OFFSETS[ankle]).max()
    if source_leg <= 0:
        raise InvalidMotionError("joints: frame 0 has zero-length legs (knee and ankle on top of their parents)")
    root = joints[:, 0] * (target_leg / source_leg)
    root_quat = _face_z(_forward(joints, official=True, smooth=False))
    root_quat[0] = (1.0, 0.0, 0.0, 0.0)
    return _chain_fk(_chain_ik(joints, root_quat), root, _TARGET_OFFSETS)


def _canonical(joints: Any, official: bool, retarget: bool = True) -> np.ndarray:
    positions = _check_joints(joints)
    positions = _retarget(positions) if retarget else positions.astype(np.float64)
    positions[:, :, 1] -= positions.min(axis=0).min(axis=0)[1]  # floor at the lowest joint of the clip
    positions = positions - positions[0, 0] * np.array([1, 0, 1])  # frame-0 root x, z at the origin
    if official:  # face +Z by frame 0's raw forward (correct hip order)
        forward0 = _forward(positions[:1], official=False, smooth=False)
    else:  # face +Z by the same smoothed forward the feature IK uses, so its frame-0 root rotation is identity
        forward0 = _forward(positions, official=False, smooth=True)[:1]
    face = np.broadcast_to(_face_z(forward0).astype(np.float64), positions.shape[:-1] + (4,))
    return rot.quat_rotate(face.astype(_F32), positions.astype(_F32))


def canonicalize(joints: Any, official: bool = True, retarget: bool = True) -> np.ndarray:
    """Retarget to the template skeleton, put the floor at the lowest joint, move frame-0 root x, z to the origin
    and turn the clip to face +Z at frame 0: (T, 22, 3) -> (T, 22, 3) float32, the frame the features live in.

    ``retarget=False`` keeps the clip's own bone lengths (placement only). ``official=False`` faces +Z by the
    smoothed forward direction the corrected feature IK uses (see ``joints_to_features``).
    """
    return _canonical(joints, official, retarget)


def _foot_contacts(positions: np.ndarray) -> np.ndarray:
    disp = ((positions[1:] - positions[:-1]) ** 2).sum(-1)  # (T-1, 22) squared per-frame displacement
    feet = list(LEFT_FOOT) + list(RIGHT_FOOT)
    return (disp[:, feet] < FOOT_CONTACT_THRESHOLD).astype(_F32)


def joints_to_features(joints: Any, official: bool = True) -> np.ndarray:
    """HumanML3D's ``process_file``: (T, 22, 3) joints at 20 fps -> (T-1, 263) float32 features.

    ``official=True`` matches the released HumanML3D data, quirks included; ``official=False`` corrects them
    (docs/CONVENTIONS.md). Raises InvalidMotionError for wrong shapes, NaN/inf or fewer than 2 frames.
    """
    positions = _canonical(joints, official)
    contacts = _foot_contacts(positions)

    # Feature IK: smoothed facing direction; official: swapped hips and a frame-0 root forced to identity.
    root_quat = _face_z(_forward(positions, official=official, smooth=True))
    if official:
        root_quat[0] = (1.0, 0.0, 0.0, 0.0)
    quats = _chain_ik(positions, root_quat)
    rot6d = rot.quat_to_rot6d(quats[:, 1:]).reshape(len(quats), -1)

    root = positions[:, 0]
    lin_vel = rot.quat_rotate(root_quat[1:], root[1:] - root[:-1])[:, [0, 2]]
    rel = rot.quat_mul(root_quat[1:], rot.quat_conjugate(root_quat[:-1]))
    if not official:  # q and -q are one rotation: take the short way so a turn through 180 degrees stays smooth
        rel = rot.quat_standardize(rel)
    rot_vel = np.arcsin(rel[:, 2:3])

    local = positions.copy()
    local[..., [0, 2]] -= positions[:, :1, [0, 2]]
    ric = rot.quat_rotate(root_quat[:, None], local)
    joint_vel = rot.quat_rotate(root_quat[:-1, None], positions[1:] - positions[:-1])

    features = np.concatenate(
        [
            rot_vel,
            lin_vel,
            ric[:-1, 0, 1:2],
            ric[:-1, 1:].reshape(len(ric) - 1, -1),
            rot6d[:-1],
            joint_vel.reshape(len(joint_vel), -1),
            contacts,
        ],
        axis=-1,
    )
    return features.astype(_F32)
