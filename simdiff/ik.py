"""Joint positions -> rig rotations (``joints_to_rotations``) and back (``forward_kinematics``).

The rig is HumanML3D's skeleton convention: the rest pose puts every bone along its raw offset direction
(``skeleton.RAW_OFFSETS``: legs and arms straight down, feet and head forward) with the template bone lengths.
``quats[:, j]`` (w first) is the local rotation of the bone that ends at joint j, relative to the bone that ends at
its parent (``quats[:, 0]`` is the pelvis orientation in the world). Forward kinematics:

    W[0] = q[0];  W[j] = W[parent(j)] * q[j];  p[0] = root;  p[j] = p[parent(j)] + W[j] * offset[j]

Each bone carries its own rotation, so any pose with the rig's bone lengths is reproduced exactly, including the
hips and collars that leave the pelvis and the chest at angles no rigid rest pose has (docs/CONVENTIONS.md).

Positions fix a bone's direction but not its twist about itself. The twist comes from body references that stay
well defined for every reachable pose, so rotations are smooth and never flip half a turn:
pelvis from the hips and the spine; spine and neck twist blended from the hip line to the shoulder line, the
head carried by the neck (its bone already points where the face turns);
collars and shoulders from the chest; thighs, shins, upper arms and forearms from the knee or elbow hinge
when the limb is bent, fading into a swing from the pelvis or chest when it straightens; feet from the ankle.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from simdiff import rotations as rot
from simdiff.errors import InvalidMotionError
from simdiff.skeleton import NUM_JOINTS, PARENTS, RAW_OFFSETS, TEMPLATE_OFFSETS

_X, _Y, _Z = np.eye(3)
# Rest secondary axis of each bone (perpendicular to its raw offset): the axis whose image fixes the twist.
_REST_SECONDARY = np.array([
    _X,  # pelvis (unused: the pelvis frame is built whole)
    _Y, _Y,  # hip bones (rest +-X)
    _X, _X, _X,  # spine1 (+Y); thighs (-Y): the knee hinge axis
    _X, _X, _X,  # spine2; shins: the knee hinge axis
    _X, _X, _X,  # spine3; feet (+Z): the ankle axis
    _X, _Y, _Y,  # neck; collar bones (rest +-X)
    _X, _Z, _Z,  # head (+Z); shoulder bones (collar -> shoulder, rest -Y)
    _X, _X, _X, _X,  # upper arms, forearms: the elbow hinge axis
])
_SPINE_BLEND = {3: 0.25, 6: 0.5, 9: 0.75, 12: 1.0}  # share of the shoulder line in the twist
_HEAD = 15  # no twist of its own: the head bone's direction already says where the face turns and nods
_HIP_BONES, _COLLAR_BONES, _SHOULDER_BONES = (1, 2), (13, 14), (16, 17)
_THIGHS = {4: 7, 5: 8}  # thigh bone (ends at the knee) -> shin bone (ends at the ankle)
_SHINS = {7: 4, 8: 5}
_FEET = {10: 7, 11: 8}  # foot bone -> shin bone
_UPPER_ARMS = {18: 20, 19: 21}  # upper arm (ends at the elbow) -> forearm (ends at the wrist)
_FOREARMS = {20: 18, 21: 19}
# Straight limbs have no hinge: blend from the hinge (bent past 30 deg) to the swing reference (under 10 deg).
_HINGE_FADE = (np.deg2rad(10.0), np.deg2rad(30.0))
_TINY = 1e-9


def _unit(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, _TINY), n[..., 0]


def _perp(s: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """s with its component along unit d removed, normalised, and the length it had before normalising."""
    return _unit(s - (s * d).sum(-1, keepdims=True) * d)


def _smoothstep(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    t = np.clip((x - lo) / (hi - lo), 0.0, 1.0)
    return t * t * (3 - 2 * t)


def _frame(x: np.ndarray, y_hint: np.ndarray) -> np.ndarray:
    """Rotation matrices with columns (x, y, x cross y) from unit x and a hint for y."""
    y, _ = _perp(y_hint, x)
    return np.stack((x, y, np.cross(x, y)), -1)


def _swing(frame: np.ndarray, rest_dir: np.ndarray, d: np.ndarray, rest_axis: np.ndarray) -> np.ndarray:
    """Image of ``frame @ rest_axis`` under the shortest arc taking ``frame @ rest_dir`` to d, in the world."""
    local_d = np.einsum("tji,tj->ti", frame, d)
    q = rot.quat_between(np.broadcast_to(rest_dir, local_d.shape), local_d)
    return np.einsum("tij,tj->ti", frame, rot.quat_rotate(q, np.broadcast_to(rest_axis, local_d.shape)))


def _check(joints: Any) -> np.ndarray:
    arr = np.asarray(joints)
    if arr.ndim != 3 or arr.shape[1:] != (NUM_JOINTS, 3):
        raise InvalidMotionError(f"joints: expected shape (T, {NUM_JOINTS}, 3), got {arr.shape}")
    if arr.shape[0] < 1 or not np.issubdtype(arr.dtype, np.number) or not np.isfinite(arr).all():
        raise InvalidMotionError("joints: expected at least one frame of finite numbers (no NaN or inf)")
    return arr.astype(np.float64)


def joints_to_rotations(joints: Any) -> tuple[np.ndarray, np.ndarray]:
    """(T, 22, 3) joint positions -> (quats (T, 22, 4) float32 w-first local rotations, root (T, 3) float32).

    ``forward_kinematics(quats, root, offsets)`` reproduces the joints exactly when ``offsets`` has their bone
    lengths (the default template offsets otherwise give the template's lengths along the same directions).
    """
    j = _check(joints)
    frames = len(j)
    bone = np.zeros_like(j)
    bone[:, 1:] = j[:, 1:] - j[:, list(PARENTS[1:])]
    d, length = _unit(bone)

    pelvis_left, _ = _unit(j[:, 1] - j[:, 2])
    chest_left, _ = _unit(j[:, 16] - j[:, 17])
    pelvis = _frame(pelvis_left, j[:, 3] - j[:, 0])  # x = left, y = up the spine, z = forward
    chest = _frame(chest_left, j[:, 12] - j[:, 9])

    world = np.zeros((frames, NUM_JOINTS, 3, 3))
    world[:, 0] = pelvis
    raw = RAW_OFFSETS
    for k in range(1, NUM_JOINTS):
        parent = PARENTS[k]
        e = _REST_SECONDARY[k]
        transported = world[:, parent] @ e  # the parent's idea of this bone's secondary axis
        # A zero-length bone has no direction: keep it where the parent's frame puts it.
        dk = np.where(length[:, k, None] > 1e-6, d[:, k], world[:, parent] @ raw[k])
        if k in _SPINE_BLEND:
            w = _SPINE_BLEND[k]
            hint = (1 - w) * pelvis[..., 0] + w * chest[..., 0]
        elif k == _HEAD:
            hint = transported
        elif k in _HIP_BONES:
            hint = pelvis[..., 1]
        elif k in _COLLAR_BONES:
            hint = chest[..., 1]
        elif k in _SHOULDER_BONES:
            hint = chest[..., 2]
        elif k in _FEET:  # ankle axis: foot x shin is +X at rest (shin -Y, foot +Z)
            hint = np.cross(dk, d[:, _FEET[k]])
        else:
            hint = _limb_hint(k, dk, d, world, pelvis, chest)
        s, size = _perp(hint, dk)
        fallback, _ = _perp(transported, dk)
        s = np.where(size[:, None] > 1e-6, s, fallback)
        rest = _frame(raw[k] * 1.0, e)
        world[:, k] = _frame(dk, s) @ rest.T

    local = np.zeros_like(world)
    local[:, 0] = world[:, 0]
    parents = list(PARENTS[1:])
    local[:, 1:] = np.swapaxes(world[:, parents], -1, -2) @ world[:, 1:]
    quats = rot.quat_fix(rot.matrix_to_quat(local), axis=0)
    return quats.astype(np.float32), j[:, 0].astype(np.float32)


def _limb_hint(k: int, dk: np.ndarray, d: np.ndarray, world: np.ndarray, pelvis: np.ndarray,
               chest: np.ndarray) -> np.ndarray:
    """Twist hint for thighs, shins, upper arms and forearms: the hinge when bent, a swing when straight."""
    if k in _THIGHS:  # knee hinge: thigh x shin is +X at rest when the shin swings back
        upper, lower = dk, d[:, _THIGHS[k]]
        swing = _swing(pelvis, -_Y, dk, _X)
    elif k in _SHINS:
        upper, lower = d[:, _SHINS[k]], dk
        swing = world[:, _SHINS[k]] @ _X
    elif k in _UPPER_ARMS:  # elbow hinge: forearm x upper arm is +X at rest when the forearm swings forward
        upper, lower = dk, d[:, _UPPER_ARMS[k]]
        side = 1.0 if k == 18 else -1.0  # the swing starts from the arm held out sideways
        swing = _swing(chest, side * _X, dk, side * _Y)
    else:
        upper, lower = d[:, _FOREARMS[k]], dk
        swing = world[:, _FOREARMS[k]] @ _X
    hinge = np.cross(upper, lower) if k in _THIGHS or k in _SHINS else np.cross(lower, upper)
    hinge, size = _unit(hinge)
    bend = np.arctan2(size, (upper * lower).sum(-1))
    weight = _smoothstep(bend, *_HINGE_FADE)[:, None]
    swing, _ = _perp(swing, dk)
    return weight * hinge + (1 - weight) * swing


def rig_offsets(joints: Any) -> np.ndarray:
    """(22, 3) rest offsets with the bone lengths of ``joints`` (T, 22, 3): raw directions times the median length
    of each bone over the clip. Pass them to ``forward_kinematics`` to keep a motion's own proportions."""
    j = _check(joints)
    lengths = np.median(np.linalg.norm(j[:, 1:] - j[:, list(PARENTS[1:])], axis=-1), axis=0)
    offsets = RAW_OFFSETS.copy()
    offsets[1:] *= lengths[:, None]
    return offsets


def rest_joints(offsets: Any = None) -> np.ndarray:
    """(22, 3) joint positions of the rest pose (every rotation the identity, pelvis at the origin)."""
    offsets = TEMPLATE_OFFSETS if offsets is None else np.asarray(offsets, dtype=np.float64)
    joints = np.zeros((NUM_JOINTS, 3))
    for k in range(1, NUM_JOINTS):
        joints[k] = joints[PARENTS[k]] + offsets[k]
    return joints


def forward_kinematics(quats: Any, root: Any, offsets: Any = None) -> Any:
    """(…, T, 22, 4) local rotations and (…, T, 3) root positions -> (…, T, 22, 3) joint positions.

    ``offsets`` (22, 3) or (…, T, 22, 3): each bone's rest vector from its parent (default: TEMPLATE_OFFSETS,
    raw directions times template lengths). numpy or torch in, the same kind out (differentiable in torch).
    """
    xp = rot.array_module(quats)
    if xp is np:
        quats, root = np.asarray(quats, dtype=np.float64), np.asarray(root, dtype=np.float64)
    if quats.shape[-2:] != (NUM_JOINTS, 4) or tuple(root.shape) != tuple(quats.shape[:-2]) + (3,):
        raise InvalidMotionError(
            f"forward_kinematics: expected quats (..., T, {NUM_JOINTS}, 4) and root (..., T, 3), got "
            f"{tuple(quats.shape)} and {tuple(root.shape)}")
    if offsets is None:
        offsets = TEMPLATE_OFFSETS
    if xp is np:
        offsets = np.asarray(offsets, dtype=np.float64)
    elif not isinstance(offsets, xp.Tensor):
        offsets = xp.as_tensor(np.array(offsets), dtype=quats.dtype, device=quats.device)
    if offsets.shape[-2:] != (NUM_JOINTS, 3):
        raise InvalidMotionError(f"forward_kinematics: expected offsets (22, 3), got {tuple(offsets.shape)}")
    offsets = offsets + 0 * quats[..., :3]  # broadcast to (..., T, 22, 3)
    world = [quats[..., 0, :]]
    positions = [root]
    for k in range(1, NUM_JOINTS):
        parent = PARENTS[k]
        world.append(rot.quat_mul(world[parent], quats[..., k, :]))
        positions.append(positions[parent] + rot.quat_rotate(world[k], offsets[..., k, :]))
    return xp.stack(positions, -2)
