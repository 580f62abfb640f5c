"""Rotation conversions for numpy arrays and torch tensors: quaternions (w, x, y, z), matrices, 6-D, axis-angle,
Euler angles, and slerp.

Every function takes arrays of shape (..., k) and returns the same array type it was given (numpy in, numpy out;
torch in, torch out, differentiable). The module never imports torch itself: a tensor can only reach it when the
caller already has torch loaded, so exporters and the watcher stay torch-free.

Conventions: Hamilton quaternions, w first (scipy is x, y, z, w); matrices act on column vectors (v' = R v);
the 6-D representation is the first column of the matrix followed by the second (HumanML3D's cont6d);
Euler orders follow scipy: upper case ("ZXY") is intrinsic (R = Rz Rx Ry, what a BVH CHANNELS line means),
lower case ("zxy") extrinsic.
"""
from __future__ import annotations

import sys
from typing import Any

import numpy as np

from simdiff.errors import ConfigError

_EPS = 1e-8


def array_module(x: Any) -> Any:
    """torch for a torch tensor, else numpy (without importing torch)."""
    torch = sys.modules.get("torch")
    if torch is not None and isinstance(x, torch.Tensor):
        return torch
    return np


def _as_float(x: Any) -> Any:
    """A float array of the caller's kind (lists and integer arrays become float64 numpy)."""
    if array_module(x) is np:
        x = np.asarray(x)
        if not np.issubdtype(x.dtype, np.floating):
            x = x.astype(np.float64)
    return x


def _cross(a: Any, b: Any) -> Any:
    xp = array_module(a)
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    return xp.stack((ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx), -1)


def _dot(a: Any, b: Any) -> Any:
    return (a * b).sum(-1)


def normalize(v: Any, eps: float = _EPS) -> Any:
    """v / |v| along the last axis (zero vectors stay zero)."""
    v = _as_float(v)
    xp = array_module(v)
    n = xp.sqrt((v * v).sum(-1))[..., None]
    return v / xp.clip(n, eps, None)


# ----------------------------------------------------------------------------------------------- quaternions
def quat_mul(q: Any, r: Any) -> Any:
    """Hamilton product q * r (apply r first, then q)."""
    q, r = _as_float(q), _as_float(r)
    xp = array_module(q)
    qw, qx, qy, qz = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    rw, rx, ry, rz = r[..., 0], r[..., 1], r[..., 2], r[..., 3]
    # Same summation order as HumanML3D's qmul so float32 results agree bit for bit.
    return xp.stack(
        (
            rw * qw - rx * qx - ry * qy - rz * qz,
            rw * qx + rx * qw - ry * qz + rz * qy,
            rw * qy + rx * qz + ry * qw - rz * qx,
            rw * qz - rx * qy + ry * qx + rz * qw,
        ),
        -1,
    )


def quat_conjugate(q: Any) -> Any:
    """(w, -x, -y, -z): the inverse of a unit quaternion."""
    q = _as_float(q)
    xp = array_module(q)
    return xp.concatenate((q[..., :1], -q[..., 1:]), -1)


quat_inv = quat_conjugate


def quat_normalize(q: Any) -> Any:
    return normalize(q)


def quat_rotate(q: Any, v: Any) -> Any:
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4); shapes broadcast."""
    q, v = _as_float(q), _as_float(v)
    qvec = q[..., 1:]
    uv = _cross(qvec, v + 0 * qvec)
    uuv = _cross(qvec + 0 * uv, uv)
    return v + 2 * (q[..., :1] * uv + uuv)


def quat_between(v0: Any, v1: Any) -> Any:
    """Shortest-arc rotation taking direction v0 to direction v1 (neither needs unit length).

    w = |v0||v1| + v0.v1, xyz = v0 x v1, normalised (HumanML3D's qbetween). Opposite directions, where that
    formula is 0/0, get a half turn about an axis perpendicular to v0.
    """
    v0, v1 = _as_float(v0), _as_float(v1)
    xp = array_module(v0)
    v0 = v0 + 0 * v1
    v1 = v1 + 0 * v0
    w = xp.sqrt((v0 * v0).sum(-1) * (v1 * v1).sum(-1)) + _dot(v0, v1)
    q = xp.concatenate((w[..., None], _cross(v0, v1)), -1)
    norm = xp.sqrt((q * q).sum(-1))
    scale = xp.sqrt((v0 * v0).sum(-1) * (v1 * v1).sum(-1))
    degenerate = norm <= 1e-6 * xp.clip(scale, _EPS, None)
    if bool(degenerate.any()):
        # Half turn about v0 x (the axis least aligned with v0).
        a = abs(v0)
        pick_x = (a[..., 0] <= a[..., 1]) & (a[..., 0] <= a[..., 2])
        pick_y = ~pick_x & (a[..., 1] <= a[..., 2])
        e = xp.stack((pick_x, pick_y, ~pick_x & ~pick_y), -1) * 1.0
        e = e + 0 * v0
        axis = normalize(_cross(v0, e))
        half_turn = xp.concatenate((0 * w[..., None], axis), -1)
        q = xp.where(degenerate[..., None], half_turn, q)
    return normalize(q)


def quat_standardize(q: Any) -> Any:
    """The sign of each quaternion chosen so that w >= 0 (q and -q are the same rotation)."""
    q = _as_float(q)
    xp = array_module(q)
    return xp.where(q[..., :1] < 0, -q, q)


def quat_fix(q: Any, axis: int = 0) -> Any:
    """Flip signs along ``axis`` (time) so consecutive quaternions lie in the same hemisphere (numpy only)."""
    q = np.array(q, dtype=np.result_type(q, np.float32), copy=True)
    q = np.moveaxis(q, axis, 0)
    dots = (q[1:] * q[:-1]).sum(-1)
    flips = np.cumsum(dots < 0, axis=0) % 2
    q[1:][flips.astype(bool)] *= -1
    return np.moveaxis(q, 0, axis)


def slerp(q0: Any, q1: Any, t: Any) -> Any:
    """Spherical linear interpolation from unit q0 (t = 0) to unit q1 (t = 1) along the shorter arc.

    ``t`` broadcasts against the leading dimensions (a float, or an array shaped like q0[..., 0]).
    """
    q0, q1 = _as_float(q0), _as_float(q1)
    xp = array_module(q0)
    if xp is np:
        t = np.asarray(t, dtype=q0.dtype)
    elif not isinstance(t, xp.Tensor):
        t = xp.as_tensor(t, dtype=q0.dtype, device=q0.device)
    t = t[..., None]
    d = _dot(q0, q1)[..., None]
    q1 = xp.where(d < 0, -q1, q1)
    d = abs(d)
    theta = xp.arccos(xp.clip(d, -1.0, 1.0))
    sin_theta = xp.sin(theta)
    close = sin_theta < 1e-6
    safe = xp.where(close, 1.0 + 0 * sin_theta, sin_theta)
    w0 = xp.where(close, 1 - t + 0 * theta, xp.sin((1 - t) * theta) / safe)
    w1 = xp.where(close, t + 0 * theta, xp.sin(t * theta) / safe)
    return normalize(w0 * q0 + w1 * q1)


# ----------------------------------------------------------------------------------------------- matrices
def quat_to_matrix(q: Any) -> Any:
    """(..., 4) -> (..., 3, 3); q need not be unit (HumanML3D's quaternion_to_matrix)."""
    q = _as_float(q)
    xp = array_module(q)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    two_s = 2.0 / (q * q).sum(-1)
    m = xp.stack(
        (
            1 - two_s * (y * y + z * z), two_s * (x * y - z * w), two_s * (x * z + y * w),
            two_s * (x * y + z * w), 1 - two_s * (x * x + z * z), two_s * (y * z - x * w),
            two_s * (x * z - y * w), two_s * (y * z + x * w), 1 - two_s * (x * x + y * y),
        ),
        -1,
    )
    return m.reshape(tuple(q.shape[:-1]) + (3, 3))


def matrix_to_quat(m: Any) -> Any:
    """(..., 3, 3) rotation matrices -> (..., 4) unit quaternions with w >= 0 (Shepperd's method)."""
    m = _as_float(m)
    xp = array_module(m)
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    four = xp.stack(
        (1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22), -1
    )
    q_abs = xp.sqrt(xp.clip(four, 0.0, None))
    candidates = xp.stack(
        (
            xp.stack((q_abs[..., 0] ** 2, m21 - m12, m02 - m20, m10 - m01), -1),
            xp.stack((m21 - m12, q_abs[..., 1] ** 2, m10 + m01, m02 + m20), -1),
            xp.stack((m02 - m20, m10 + m01, q_abs[..., 2] ** 2, m12 + m21), -1),
            xp.stack((m10 - m01, m20 + m02, m21 + m12, q_abs[..., 3] ** 2), -1),
        ),
        -2,
    )
    candidates = candidates / (2.0 * xp.clip(q_abs[..., None], 0.1, None))
    # The candidate with the largest |component| is the well-conditioned one.
    a0, a1, a2, a3 = q_abs[..., 0], q_abs[..., 1], q_abs[..., 2], q_abs[..., 3]
    best = xp.where(
        (a0 >= a1) & (a0 >= a2) & (a0 >= a3), 0,
        xp.where((a1 >= a2) & (a1 >= a3), 1, xp.where(a2 >= a3, 2, 3)),
    )
    q = candidates[..., 0, :]
    for i in (1, 2, 3):
        q = xp.where((best == i)[..., None], candidates[..., i, :], q)
    return quat_standardize(normalize(q))


def matrix_to_rot6d(m: Any) -> Any:
    """(..., 3, 3) -> (..., 6): first column, then second column."""
    m = _as_float(m)
    xp = array_module(m)
    return xp.concatenate((m[..., :, 0], m[..., :, 1]), -1)


def rot6d_to_matrix(d6: Any) -> Any:
    """(..., 6) -> (..., 3, 3) by Gram-Schmidt (Zhou et al.); columns a1, a2 orthonormalised, third = a1 x a2."""
    d6 = _as_float(d6)
    xp = array_module(d6)
    b1 = normalize(d6[..., :3])
    a2 = d6[..., 3:]
    b2 = normalize(a2 - _dot(b1, a2)[..., None] * b1)
    b3 = _cross(b1, b2)
    return xp.stack((b1, b2, b3), -1)


def quat_to_rot6d(q: Any) -> Any:
    return matrix_to_rot6d(quat_to_matrix(q))


def rot6d_to_quat(d6: Any) -> Any:
    return matrix_to_quat(rot6d_to_matrix(d6))


# ----------------------------------------------------------------------------------------------- axis-angle
def axis_angle_to_quat(aa: Any) -> Any:
    """Rotation vectors (..., 3) (axis times angle in radians) -> (..., 4)."""
    aa = _as_float(aa)
    xp = array_module(aa)
    angle2 = (aa * aa).sum(-1)[..., None]
    small = angle2 < 1e-12
    # Series near zero (no sqrt there) keep torch gradients finite at the identity.
    angle = xp.sqrt(xp.where(small, 1.0 + 0 * angle2, angle2))
    k = xp.where(small, 0.5 - angle2 / 48, xp.sin(angle / 2) / angle)
    w = xp.where(small, 1 - angle2 / 8, xp.cos(angle / 2))
    return xp.concatenate((w, aa * k), -1)


def quat_to_axis_angle(q: Any) -> Any:
    """(..., 4) -> rotation vectors (..., 3) with angle in [0, pi]."""
    q = quat_standardize(_as_float(q))
    xp = array_module(q)
    s = xp.sqrt((q[..., 1:] ** 2).sum(-1))[..., None]
    angle = 2 * xp.arctan2(s, q[..., :1])
    small = s < 1e-6
    safe = xp.where(small, 1.0 + 0 * s, s)
    k = xp.where(small, 2.0 / xp.clip(q[..., :1], _EPS, None), angle / safe)
    return q[..., 1:] * k


def axis_angle_to_matrix(aa: Any) -> Any:
    return quat_to_matrix(axis_angle_to_quat(aa))


def matrix_to_axis_angle(m: Any) -> Any:
    return quat_to_axis_angle(matrix_to_quat(m))


# ----------------------------------------------------------------------------------------------- Euler angles
_AXES = {"x": 0, "y": 1, "z": 2}


def _parse_order(order: str) -> tuple[list[int], bool]:
    if not isinstance(order, str) or len(order) != 3 or not (order.isupper() or order.islower()):
        raise ConfigError(f"Euler order: expected three axis letters, all upper case (intrinsic) or all lower "
                          f"case (extrinsic), e.g. 'ZXY' or 'xyz'; got {order!r}")
    axes = [_AXES.get(c) for c in order.lower()]
    if None in axes or len(set(axes)) != 3:
        raise ConfigError(f"Euler order: expected three distinct axes from x, y, z (Tait-Bryan), got {order!r}")
    return axes, order.isupper()  # type: ignore[return-value]


def axis_matrix(axis: int, angle: Any) -> Any:
    """Rotation matrices (..., 3, 3) about axis 0, 1 or 2 (x, y, z) by ``angle`` radians (...)."""
    xp = array_module(angle)
    c, s = xp.cos(angle), xp.sin(angle)
    one, zero = 1 + 0 * angle, 0 * angle
    if axis == 0:
        rows = (one, zero, zero, zero, c, -s, zero, s, c)
    elif axis == 1:
        rows = (c, zero, s, zero, one, zero, -s, zero, c)
    else:
        rows = (c, -s, zero, s, c, zero, zero, zero, one)
    return xp.stack(rows, -1).reshape(tuple(angle.shape) + (3, 3))


def euler_to_matrix(angles: Any, order: str, degrees: bool = False) -> Any:
    """(..., 3) angles, one per letter of ``order``, -> (..., 3, 3).

    Intrinsic "ABC": R = R_A(a0) R_B(a1) R_C(a2); extrinsic "abc": R = R_C(a2) R_B(a1) R_A(a0).
    """
    axes, intrinsic = _parse_order(order)
    angles = _as_float(angles)
    if degrees:
        angles = angles * (np.pi / 180.0)
    mats = [axis_matrix(ax, angles[..., i]) for i, ax in enumerate(axes)]
    if intrinsic:
        return mats[0] @ mats[1] @ mats[2]
    return mats[2] @ mats[1] @ mats[0]


def matrix_to_euler(m: Any, order: str, degrees: bool = False) -> Any:
    """(..., 3, 3) -> (..., 3) angles in ``order``; the middle angle lies in [-90, 90] degrees.

    At gimbal lock (middle angle at +-90 degrees) the third angle is set to zero, as scipy does.
    """
    axes, intrinsic = _parse_order(order)
    m = _as_float(m)
    xp = array_module(m)
    if not intrinsic:  # extrinsic abc == intrinsic CBA with the angles reversed
        axes = axes[::-1]
    a, b, c = axes
    sign = 1.0 if (b - a) % 3 == 1 else -1.0  # even permutation of (x, y, z)?
    sin_mid = xp.clip(sign * m[..., a, c], -1.0, 1.0)
    mid = xp.arcsin(sin_mid)
    first = xp.arctan2(-sign * m[..., b, c], m[..., c, c])
    third = xp.arctan2(-sign * m[..., a, b], m[..., a, a])
    locked = abs(sin_mid) > 1 - 1e-7
    first = xp.where(locked, xp.arctan2(sign * m[..., c, b], m[..., b, b]), first)
    third = xp.where(locked, 0 * third, third)
    out = xp.stack((first, mid, third), -1) if intrinsic else xp.stack((third, mid, first), -1)
    return out * (180.0 / np.pi) if degrees else out


def euler_to_quat(angles: Any, order: str, degrees: bool = False) -> Any:
    return matrix_to_quat(euler_to_matrix(angles, order, degrees))


def quat_to_euler(q: Any, order: str, degrees: bool = False) -> Any:
    return matrix_to_euler(quat_to_matrix(q), order, degrees)
