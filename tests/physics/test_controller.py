"""The controller's environment-aware targets: ballistic flight under the asked-for gravity, wind drift in flight."""
from __future__ import annotations

import numpy as np
import pytest

from simdiff.physics.controller import flight_targets, wind_drift
from simdiff.physics.humanoid import BodyMeasure, build_humanoid
from simdiff.physics.retarget import fit_floor, retarget, stance_flags
from tests.conftest import shared_path

DT = 1.0 / 120.0  # Environment().timestep: 6 steps per 20 fps frame


@pytest.fixture(scope="module")
def jump_ref():
    joints = np.load(shared_path("mocap", "joints22", "deepmimic_jump_joints22.npy")).astype(np.float64)
    floor = fit_floor(joints)
    flat = floor.flatten(joints)
    humanoid = build_humanoid(BodyMeasure.from_joints(flat, stance_flags(flat)))
    return retarget(humanoid, joints, floor, steps_per_frame=6), humanoid


def _flights(ref) -> list[np.ndarray]:
    air = ~ref.stance_sim.any(axis=-1)
    edges = np.flatnonzero(np.diff(np.r_[0, air.astype(int), 0]))
    return [np.arange(a, b) for a, b in zip(edges[::2], edges[1::2])]


def test_flight_target_is_the_recorded_centroid_on_the_ground_and_ballistic_in_the_air(jump_ref):
    ref, _ = jump_ref
    recorded = ref.joints[..., 2].mean(axis=-1)
    offset = recorded - ref.com_sim[:, 2]  # the limbs' own motion about the centre of mass
    flights = _flights(ref)
    assert flights and max(len(f) for f in flights) * DT > 0.2  # the clip has a real flight phase
    for g in (-1.62, -9.81, -20.0):
        z = flight_targets(ref, g, DT)
        ground = ref.stance_sim.any(axis=-1)
        np.testing.assert_array_equal(z[ground], recorded[ground])
        for f in flights:
            if len(f) >= 3:  # the centre of mass has constant second difference g dt^2: ballistic under g
                np.testing.assert_allclose(np.diff(z[f] - offset[f], 2), g * DT ** 2, atol=1e-9)


def test_flight_target_follows_gravity_and_matches_the_recording_on_earth(jump_ref):
    ref, _ = jump_ref
    recorded = ref.joints[..., 2].mean(axis=-1)
    longest = max(_flights(ref), key=len)
    apex = {g: flight_targets(ref, g, DT)[longest].max() for g in (-1.62, -3.71, -9.81, -15.0, -20.0)}
    heights = list(apex.values())
    assert all(a > b for a, b in zip(heights, heights[1:]))
    # The mocap jump is itself (nearly) ballistic on Earth: the rebuilt arc stays within a few cm of it.
    earth = flight_targets(ref, -9.81, DT)
    assert np.abs(earth[longest] - recorded[longest]).max() < 0.05


def test_wind_drifts_the_body_only_while_it_is_airborne(jump_ref):
    ref, humanoid = jump_ref
    shift, vel = wind_drift(ref, np.zeros(3), humanoid.mass, DT)
    assert not shift.any() and not vel.any()
    force = np.array([200.0, -100.0, 0.0])
    shift, vel = wind_drift(ref, force, humanoid.mass, DT)
    ground = ref.stance_sim.any(axis=-1)
    assert not vel[ground].any()  # landing absorbs the drift velocity
    first_air = _flights(ref)[0][0]
    assert not shift[:first_air].any()
    # Free body: tau^2 F / (2 m) per flight (Euler sums, one step of slack), displacement kept after landing.
    expected = sum((len(f) * DT) ** 2 for f in _flights(ref)) * force[:2] / (2 * humanoid.mass)
    np.testing.assert_allclose(shift[-1], expected, rtol=0.1)
    assert np.sign(shift[-1]).tolist() == [1.0, -1.0]


def test_a_reference_that_starts_in_the_air_gets_finite_targets(jump_ref):
    import dataclasses

    ref, humanoid = jump_ref
    stance = ref.stance_sim.copy()
    stance[0] = False  # airborne for the very first step only: no take-off to fit
    starts_airborne = dataclasses.replace(ref, stance_sim=stance)
    z = flight_targets(starts_airborne, -1.62, DT)
    assert np.isfinite(z).all() and z[0] == ref.joints[0, :, 2].mean()
    shift, vel = wind_drift(starts_airborne, np.array([100.0, 0.0, 0.0]), humanoid.mass, DT)
    assert np.isfinite(shift).all() and shift[0, 0] > 0


def _open_loop_hinge_error(humanoid, ref, feedforward: str, steps: int = 36) -> float:
    """Mean |hinge angle - reference| (rad) of the servos alone (no planner) over ``steps`` simulation steps."""
    import dataclasses

    import mujoco

    from simdiff.physics.controller import MODES, _nominal_controls, with_sensors

    model = with_sensors(humanoid)
    nominal = _nominal_controls(humanoid, model, ref, dataclasses.replace(MODES["quality"],
                                                                           torque_feedforward=feedforward))
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:] = ref.qpos[0], ref.qvel[0]
    errors = []
    for n in range(steps):
        data.ctrl[:] = nominal[n]
        mujoco.mj_step(model, data)
        errors.append(np.abs(data.qpos[humanoid.actuator_qpos] - ref.hinge_qpos[n + 1]).mean())
    return float(np.mean(errors))


def test_inverse_dynamics_feedforward_tracks_a_standing_crouch_better_than_gravity_compensation(jump_ref):
    """The jump starts crouched on both feet: the stance legs carry the body, which fixed-base gravity compensation
    (it holds each limb up as if hanging from the pelvis) gets wrong and the contact-aware torques get right."""
    from simdiff.physics.controller import inverse_dynamics_torques, with_sensors

    ref, humanoid = jump_ref
    assert ref.stance[:8].all()
    tau = inverse_dynamics_torques(humanoid, with_sensors(humanoid), ref)
    assert tau.shape == (ref.num_frames, humanoid.nu) and np.isfinite(tau).all()
    inverse = _open_loop_hinge_error(humanoid, ref, "inverse")
    gravity = _open_loop_hinge_error(humanoid, ref, "gravity")
    none = _open_loop_hinge_error(humanoid, ref, "none")
    assert inverse < 0.8 * min(gravity, none), (inverse, gravity, none)


def test_an_unknown_torque_feedforward_is_refused(jump_ref):
    import dataclasses

    from simdiff.physics.controller import MODES, _nominal_controls, with_sensors

    ref, humanoid = jump_ref
    with pytest.raises(ValueError, match="torque_feedforward"):
        _nominal_controls(humanoid, with_sensors(humanoid), ref,
                          dataclasses.replace(MODES["quality"], torque_feedforward="gravity-comp"))


def test_the_planner_explores_wider_and_chooses_greedier_as_the_wind_grows():
    from simdiff.physics.controller import MODES, WIND_FULL_NOISE, in_wind

    cfg = MODES["quality"]
    assert in_wind(cfg, 0.0) == cfg  # still air: the calm-air settings, nothing else changed
    full = in_wind(cfg, WIND_FULL_NOISE)
    assert full.sigma_body == pytest.approx(cfg.sigma_wind) and full.temperature == pytest.approx(cfg.temperature_wind)
    assert in_wind(cfg, 10 * WIND_FULL_NOISE) == full  # capped
    ramp = [in_wind(cfg, f) for f in np.linspace(0.0, WIND_FULL_NOISE, 6)]
    assert all(a.sigma_body < b.sigma_body and a.temperature > b.temperature for a, b in zip(ramp, ramp[1:]))
    assert in_wind(cfg, -3.0) == in_wind(cfg, 3.0)
    assert in_wind(cfg, 3.0).samples == cfg.samples and in_wind(cfg, 3.0).weights == cfg.weights


def test_engine_warnings_go_to_the_log_not_to_stderr_or_a_file(tmp_path, monkeypatch, capfd, caplog):
    """Diverging sample rollouts are expected; MuJoCo's own warning about them must not reach the console or
    ./MUJOCO_LOG.TXT of the caller, and the handler found before is restored."""
    import logging

    import mujoco

    from simdiff.physics.controller import engine_warnings_logged

    monkeypatch.chdir(tmp_path)
    model = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><body><freejoint/><geom size="0.1"/></body></worldbody></mujoco>')
    data = mujoco.MjData(model)
    before = mujoco.get_mju_user_warning()
    with caplog.at_level(logging.DEBUG, logger="simdiff.physics.controller"):
        with engine_warnings_logged(), engine_warnings_logged():  # nested, as concurrent trackers are
            data.qvel[:] = 1e30
            mujoco.mj_step(model, data)
    assert data.warning[mujoco.mjtWarning.mjWARN_BADQVEL].number >= 1  # MuJoCo did warn
    assert "simulation is unstable" in caplog.text
    assert "unstable" not in capfd.readouterr().err
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    assert mujoco.get_mju_user_warning() is before


def test_rollout_chunking_changes_the_wall_time_not_the_rollout(mocap_joints_dir):
    """bench physics --rollout-chunks: the same projections at two chunk sizes, identical rollouts (checked inside),
    one table row per size, and the controller's default put back."""
    from bench.physics import _chunking
    from simdiff.physics import controller

    clip = np.load(mocap_joints_dir / "deepmimic_jump_joints22.npy")[:16]
    lines = _chunking({"jump": clip}, seed=0, mode="fast", chunks=[4, 1])
    rows = [line for line in lines if line.startswith("| 4 ") or line.startswith("| 1 ")]
    assert len(rows) == 2 and "(default)" in rows[1] and rows[0].endswith("| 1.00 |")
    assert controller.ROLLOUT_CHUNK == 1


@pytest.mark.parametrize("bad", ["6,x", "6", "6,0", ""])
def test_rollout_chunk_sizes_are_checked_before_anything_runs(bad, capsys):
    from bench.physics import run

    with pytest.raises(SystemExit):
        run(["--rollout-chunks", bad, "--skip-env"])
    assert "--rollout-chunks: expected two or more positive integers" in capsys.readouterr().err
