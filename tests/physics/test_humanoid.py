"""The per-motion humanoid and its retargeting (real MuJoCo, real mocap)."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest

from simdiff.physics import Environment
from simdiff.physics.frames import to_mujoco
from simdiff.physics.humanoid import GAINS, MASS_FRACTION, BodyMeasure, build_humanoid
from simdiff.physics.retarget import (Floor, finite_difference_qvel, fit_floor, retarget, stance_flags,
                                      valid_span)
from simdiff.skeleton import TEMPLATE_BONE_LENGTHS, bone_lengths
from tests.conftest import shared_path


def _clip(name: str) -> np.ndarray:
    return np.load(shared_path("mocap", "joints22", f"{name}_joints22.npy")).astype(np.float64)


def test_template_body_mass_dofs_and_integrator():
    h = build_humanoid()
    m = h.model
    assert abs(h.mass - 72.0) < 0.05 and abs(sum(MASS_FRACTION.values()) - 1) < 1e-9
    assert m.nq == 47 and m.nv == 46 and m.nu == 40  # free root + 12 x 3 hinges + knees and elbows
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_DISCRETE
    # Rest pose: body origins are the template's bone lengths apart.
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    pos = d.xpos[h.body_ids]
    np.testing.assert_allclose(bone_lengths(pos), TEMPLATE_BONE_LENGTHS, atol=1e-4)
    assert h.kp[0] == pytest.approx(GAINS["hip"][0])


def test_size_scales_mass_and_gains_and_gravity_scales_gains():
    small = BodyMeasure.template()
    small = BodyMeasure(small.lengths * 0.8, small.directions, small.foot_pitch, 0.8)
    h, hs = build_humanoid(), build_humanoid(small)
    assert hs.mass == pytest.approx(72.0 * 0.8 ** 3, rel=1e-3)
    np.testing.assert_allclose(hs.kp, h.kp * 0.8 ** 4, rtol=1e-3)
    heavy = build_humanoid(env=Environment(gravity=-19.62))
    np.testing.assert_allclose(heavy.kp, h.kp * 2.0, rtol=1e-3)


def test_glitch_frame_trimmed_and_floor_slope_found():
    walk = _clip("cmu_02_01")
    assert valid_span(walk) == (1, len(walk))  # frame 0 jumps 0.6 m: a capture glitch
    # A level clip tilted by a known 5% slope along +Z: the fit recovers it.
    span = walk[1:]
    floor = fit_floor(span)
    tilted = span.copy()
    tilted[..., 1] += 0.05 * tilted[..., 2]
    fit = fit_floor(tilted)
    assert fit.slope_z - floor.slope_z == pytest.approx(0.05, abs=0.005)
    np.testing.assert_allclose(fit.unflatten(fit.flatten(tilted)), tilted, atol=1e-12)


def test_floor_slope_only_along_the_span_of_the_footholds():
    # cmu_12_01 walks 4 m along Z within 0.18 m in X: a 6 mm height difference across its steps once read as a
    # 3.5% lateral slope. Now no X slope is fitted, while the walk's own Z slope (level: under 1%) is as before.
    walk = _clip("cmu_12_01")
    a, b = valid_span(walk)
    floor = fit_floor(walk[a:b])
    assert floor.slope_x == 0.0 and floor.slope_z == 0.0
    # A real slope along the walk is still found, and a lateral tilt of the same clip is not taken for one.
    def tilted(slope: float, axis: int) -> np.ndarray:
        out = walk[a:b].copy()
        out[..., 1] += slope * out[..., axis]
        return out

    steep, steeper = fit_floor(tilted(0.03, 2)), fit_floor(tilted(0.05, 2))
    assert steeper.slope_z - steep.slope_z == pytest.approx(0.02, abs=0.002)
    assert steep.slope_x == steeper.slope_x == 0.0
    assert fit_floor(tilted(0.05, 0)).slope_x == 0.0


@pytest.mark.parametrize("name, limit_mm", [("cmu_02_01", 6.0), ("deepmimic_jump", 8.0)])
def test_ik_reaches_the_clip_joints(name, limit_mm):
    clip = _clip(name)
    a, b = valid_span(clip)
    clip = clip[a:b]
    floor = fit_floor(clip)
    flat = floor.flatten(clip)
    h = build_humanoid(BodyMeasure.from_joints(flat, stance_flags(flat)))
    ref = retarget(h, clip, floor, 6)
    assert ref.ik_error.mean() * 1000 < limit_mm
    # Soles on the floor: stance feet sit within 3 cm of z = 0 in the simulator.
    toes = ref.targets[:, [10, 11], 2][ref.stance]
    assert np.abs(np.median(toes)) < 0.03
    # FK of the solved qpos reproduces the targets (the solution is a real pose of this body).
    d = mujoco.MjData(h.model)
    d.qpos[:] = ref.qpos[len(clip) // 2]
    mujoco.mj_kinematics(h.model, d)
    assert np.linalg.norm(d.xpos[h.body_ids] - ref.targets[len(clip) // 2], axis=-1).mean() < 0.02


def test_finite_difference_velocity_of_a_constant_spin():
    h = build_humanoid()
    m = h.model
    q = np.tile(m.qpos0, (5, 1))
    yaw = np.arange(5) * 0.1  # rad per frame about z
    q[:, 3] = np.cos(yaw / 2)
    q[:, 6] = np.sin(yaw / 2)
    q[:, 0] = np.arange(5) * 0.05
    v = finite_difference_qvel(m, q, 0.05)
    np.testing.assert_allclose(v[:, 5], 2.0, atol=1e-9)  # 0.1 rad / 0.05 s
    np.testing.assert_allclose(v[:, 0], 1.0, atol=1e-9)


def test_floor_shear_is_invertible():
    floor = Floor(0.02, -0.03, 0.1)
    pts = np.random.default_rng(1).normal(size=(4, 22, 3))
    np.testing.assert_allclose(floor.unflatten(floor.flatten(pts)), pts, atol=1e-12)
    assert to_mujoco(floor.flatten(pts)).shape == pts.shape
