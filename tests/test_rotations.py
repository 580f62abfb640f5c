"""simdiff.rotations against scipy (the oracle), numpy and torch side by side."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation, Slerp

from simdiff import rotations as r
from simdiff.errors import ConfigError

N = 500
TAIT_BRYAN = ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX", "xyz", "xzy", "yxz", "yzx", "zxy", "zyx"]


@pytest.fixture(scope="module")
def rots() -> Rotation:
    return Rotation.random(N, random_state=7)


def wxyz(rotation: Rotation) -> np.ndarray:
    return rotation.as_quat()[..., [3, 0, 1, 2]]


def same_rotation(q1: np.ndarray, q2: np.ndarray) -> float:
    """Largest distance between quaternions up to sign."""
    return float(np.minimum(abs(q1 - q2).max(-1), abs(q1 + q2).max(-1)).max())


def test_quaternion_matrix_rotate_against_scipy(rots):
    q, m = wxyz(rots), rots.as_matrix()
    np.testing.assert_allclose(r.quat_to_matrix(q), m, atol=1e-12)
    assert same_rotation(r.matrix_to_quat(m), q) < 1e-12
    assert (r.matrix_to_quat(m)[:, 0] >= 0).all()
    v = np.random.default_rng(0).normal(size=(N, 3))
    np.testing.assert_allclose(r.quat_rotate(q, v), rots.apply(v), atol=1e-12)


def test_quat_mul_and_inverse_against_scipy(rots):
    a, b = rots[: N // 2], rots[N // 2:]
    assert same_rotation(r.quat_mul(wxyz(a), wxyz(b)), wxyz(a * b)) < 1e-12
    assert same_rotation(r.quat_conjugate(wxyz(a)), wxyz(a.inv())) < 1e-12


def test_matrix_to_quat_near_half_turns():
    # Rotations of ~180 degrees are where naive trace-based conversion loses precision.
    axes = r.normalize(np.random.default_rng(1).normal(size=(50, 3)))
    rotation = Rotation.from_rotvec(axes * (np.pi - 1e-9))
    assert same_rotation(r.matrix_to_quat(rotation.as_matrix()), wxyz(rotation)) < 1e-9


@pytest.mark.parametrize("order", TAIT_BRYAN)
def test_euler_against_scipy(rots, order):
    angles = rots.as_euler(order)
    np.testing.assert_allclose(r.euler_to_matrix(angles, order), rots.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(r.matrix_to_euler(rots.as_matrix(), order), angles, atol=1e-9)
    degrees = rots.as_euler(order, degrees=True)
    assert same_rotation(r.euler_to_quat(degrees, order, degrees=True), wxyz(rots)) < 1e-12
    np.testing.assert_allclose(r.quat_to_euler(wxyz(rots), order, degrees=True), degrees, atol=1e-7)


def test_euler_gimbal_lock_still_reproduces_the_matrix():
    angles = np.array([[0.3, np.pi / 2, 0.0], [-1.0, -np.pi / 2, 0.0]])
    m = r.euler_to_matrix(angles, "ZXY")
    np.testing.assert_allclose(r.euler_to_matrix(r.matrix_to_euler(m, "ZXY"), "ZXY"), m, atol=1e-7)


def test_axis_angle_against_scipy(rots):
    aa = rots.as_rotvec()
    np.testing.assert_allclose(r.quat_to_axis_angle(wxyz(rots)), aa, atol=1e-12)
    assert same_rotation(r.axis_angle_to_quat(aa), wxyz(rots)) < 1e-12
    np.testing.assert_allclose(r.axis_angle_to_matrix(aa), rots.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(r.matrix_to_axis_angle(rots.as_matrix()), aa, atol=1e-9)
    np.testing.assert_allclose(r.axis_angle_to_quat(np.zeros(3)), [1, 0, 0, 0])
    np.testing.assert_allclose(r.quat_to_axis_angle(np.array([1.0, 0, 0, 0])), [0, 0, 0])


def test_rot6d_is_first_two_columns_and_round_trips(rots):
    m = rots.as_matrix()
    d6 = r.matrix_to_rot6d(m)
    np.testing.assert_array_equal(d6[:, :3], m[:, :, 0])
    np.testing.assert_array_equal(d6[:, 3:], m[:, :, 1])
    np.testing.assert_allclose(r.rot6d_to_matrix(d6), m, atol=1e-12)
    # Gram-Schmidt makes any non-degenerate 6-vector a rotation.
    noisy = r.rot6d_to_matrix(d6 + 0.1 * np.random.default_rng(2).normal(size=d6.shape))
    np.testing.assert_allclose(noisy @ noisy.swapaxes(-1, -2), np.broadcast_to(np.eye(3), noisy.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(noisy), 1.0, atol=1e-12)
    assert same_rotation(r.rot6d_to_quat(r.quat_to_rot6d(wxyz(rots))), wxyz(rots)) < 1e-12


def test_quat_between_maps_v0_to_v1_including_opposites():
    rng = np.random.default_rng(3)
    v0, v1 = rng.normal(size=(200, 3)), rng.normal(size=(200, 3))
    v1[:20] = -v0[:20] * 2.5  # exactly opposite
    v1[20:40] = v0[20:40] * 0.5  # parallel
    q = r.quat_between(v0, v1)
    np.testing.assert_allclose(r.quat_rotate(q, r.normalize(v0)), r.normalize(v1), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-12)


def test_slerp_against_scipy(rots):
    a, b = rots[:100], rots[100:200]
    t = np.random.default_rng(4).uniform(size=100)
    expected = np.stack([wxyz(Slerp([0, 1], Rotation.concatenate([a[i], b[i]]))(t[i])) for i in range(100)])
    assert same_rotation(r.slerp(wxyz(a), wxyz(b), t), expected) < 1e-9
    assert same_rotation(r.slerp(wxyz(a), wxyz(a), 0.3), wxyz(a)) < 1e-12  # identical ends: no 0/0


def test_quat_fix_removes_sign_flips(rots):
    q = np.cumsum(np.random.default_rng(5).normal(scale=0.05, size=(100, 4)), 0) + [1, 0, 0, 0]
    q = r.normalize(q)
    flipped = q * np.where(np.random.default_rng(6).uniform(size=(100, 1)) < 0.5, -1, 1)
    fixed = r.quat_fix(flipped)
    assert ((fixed[1:] * fixed[:-1]).sum(-1) > 0).all()
    assert same_rotation(fixed, q) < 1e-12


@pytest.mark.parametrize(
    "fn, make",
    [
        (r.quat_to_matrix, lambda rots: wxyz(rots)),
        (r.matrix_to_quat, lambda rots: rots.as_matrix()),
        (r.rot6d_to_matrix, lambda rots: r.matrix_to_rot6d(rots.as_matrix())),
        (r.quat_to_axis_angle, lambda rots: wxyz(rots)),
        (r.axis_angle_to_quat, lambda rots: rots.as_rotvec()),
        (lambda m: r.matrix_to_euler(m, "ZXY"), lambda rots: rots.as_matrix()),
        (lambda a: r.euler_to_matrix(a, "yzx"), lambda rots: rots.as_euler("yzx")),
    ],
)
def test_torch_matches_numpy_and_is_differentiable(rots, fn, make):
    x = make(rots)
    expected = fn(x)
    t = torch.tensor(x, dtype=torch.float64, requires_grad=True)
    out = fn(t)
    assert isinstance(out, torch.Tensor)
    np.testing.assert_allclose(out.detach().numpy(), expected, atol=1e-12)
    out.sum().backward()
    assert torch.isfinite(t.grad).all()


def test_torch_axis_angle_gradient_is_finite_at_identity():
    t = torch.zeros(3, 3, dtype=torch.float64, requires_grad=True)
    r.axis_angle_to_quat(t).sum().backward()
    assert torch.isfinite(t.grad).all()


@pytest.mark.parametrize("order", ["XYX", "ZZY", "XyZ", "XY", 3])
def test_bad_euler_order_is_a_clear_error(order):
    with pytest.raises(ConfigError, match="Euler order"):
        r.euler_to_matrix(np.zeros(3), order)
