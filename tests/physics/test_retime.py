"""Flights retimed for weaker gravity: an exactly ballistic clip, the real mocap jump, and project() using it."""
from __future__ import annotations

import numpy as np
import pytest

from simdiff.physics import Environment, project
from simdiff.physics.controller import ControllerConfig
from simdiff.physics.retarget import fit_floor, stance_flags
from simdiff.physics.retime import find_flights, measure_flights, retime_flights
from simdiff.skeleton import FPS
from tests.conftest import shared_path

EARTH, MOON = -9.81, -1.62
TINY = ControllerConfig(samples=8, horizon=0.2, knots=2)
TAKEOFF, FLIGHT = 9, 10  # frames: take-off at frame 9, airborne 10..19, landing at 20
VELOCITY = np.array([0.4, 0.5 * -EARTH * (FLIGHT + 1) / FPS, 0.0])  # lands at its take-off height on Earth


def _clip(name: str) -> np.ndarray:
    return np.load(shared_path("mocap", "joints22", f"{name}_joints22.npy")).astype(np.float64)


@pytest.fixture(scope="module")
def ballistic() -> tuple[np.ndarray, np.ndarray]:
    """A rigid standing pose that waits, flies an exact Earth parabola, and stands again (floor-flattened)."""
    stand = _clip("cmu_02_01")[5]
    stand = stand - [0.0, stand[:, 1].min(), 0.0]
    frames = 100  # room for the Moon flight (67 frames) and a landing
    tau = np.clip(np.arange(frames) - TAKEOFF, 0, FLIGHT + 1) / FPS
    lift = np.outer(tau, VELOCITY)
    lift[:, 1] += 0.5 * EARTH * tau ** 2
    joints = stand[None] + lift[:, None]
    stance = np.repeat((np.abs(lift[:, 1]) < 1e-9)[:, None], 2, axis=1)
    return joints, stance


def test_flights_are_found_between_stance_frames(ballistic):
    joints, stance = ballistic
    assert find_flights(stance) == [(TAKEOFF, TAKEOFF + FLIGHT + 1)]
    assert find_flights(np.ones((10, 2), bool)) == []
    air_at_edges = np.ones((10, 2), bool)
    air_at_edges[:2] = air_at_edges[-3:] = False
    assert find_flights(air_at_edges) == []  # a clip that starts or ends in the air: nothing to stretch


def test_take_off_velocity_and_duration_follow_from_the_recording(ballistic):
    joints, stance = ballistic
    (flight,) = measure_flights(joints, stance, MOON)
    np.testing.assert_allclose(flight.velocity, VELOCITY, atol=1e-9)
    assert flight.recorded_s == pytest.approx((FLIGHT + 1) / FPS)
    assert flight.retimed_s == pytest.approx(flight.recorded_s * EARTH / MOON)  # level landing: T ~ 1 / |g|


@pytest.mark.parametrize("gravity", [EARTH, -15.0, -20.0])
def test_earth_or_stronger_gravity_leaves_the_recording_as_it_is(ballistic, gravity):
    joints, stance = ballistic
    out, flights = retime_flights(joints, stance, gravity)
    assert flights == [] and out is not joints
    np.testing.assert_array_equal(out, joints)


def test_moon_flight_is_the_same_take_off_flying_longer_and_further(ballistic):
    joints, stance = ballistic
    out, (flight,) = retime_flights(joints, stance, MOON)
    assert out.shape == joints.shape
    np.testing.assert_array_equal(out[: TAKEOFF + 1], joints[: TAKEOFF + 1])  # nothing changes before take-off
    centroid = out.mean(axis=1)
    landing = TAKEOFF + flight.retimed_s * FPS
    air = np.arange(TAKEOFF, int(landing) + 1)
    tau = (air - TAKEOFF) / FPS
    start = joints[TAKEOFF].mean(axis=0)
    np.testing.assert_allclose(centroid[air, 1], start[1] + VELOCITY[1] * tau + 0.5 * MOON * tau ** 2, atol=1e-9)
    np.testing.assert_allclose(centroid[air, 0], start[0] + VELOCITY[0] * tau, atol=1e-9)
    apex = centroid[:, 1].max() - start[1]
    assert apex == pytest.approx(VELOCITY[1] ** 2 / (2 * -MOON), rel=0.01)  # ~6x the Earth apex
    # After the landing: the recording's standing pose, further along by the extra flight time's travel.
    after = out[int(np.ceil(landing)) + 1:]
    assert len(after) > 0
    expected = joints[-1] + [VELOCITY[0] * (flight.retimed_s - flight.recorded_s), 0.0, 0.0]
    np.testing.assert_allclose(after, np.broadcast_to(expected, after.shape), atol=1e-9)


def test_the_mocap_jump_flies_as_long_as_physics_says():
    joints = _clip("deepmimic_jump")
    flat = fit_floor(joints).flatten(joints)
    stance = stance_flags(flat)
    ((takeoff, landing),) = find_flights(stance)
    (earth,) = measure_flights(flat, stance, EARTH)
    assert earth.retimed_s == pytest.approx(earth.recorded_s, abs=0.1)  # the recording is ballistic on Earth
    out, (moon,) = retime_flights(flat, stance, MOON)
    assert 4.0 < moon.retimed_s / moon.recorded_s < 7.0
    rise = {name: clip[:, 0, 1].max() - clip[takeoff, 0, 1] for name, clip in (("earth", flat), ("moon", out))}
    assert rise["moon"] > 3.0 * rise["earth"]
    # About the centroid, the limbs play the recorded flight at its speed, then hold the pose before landing.
    shape = lambda clip, k: clip[k] - clip[k].mean(axis=0)  # noqa: E731
    for k in range(takeoff, landing):
        np.testing.assert_allclose(shape(out, k), shape(flat, k), atol=1e-9)
    for k in range(landing, min(len(out), takeoff + int(moon.retimed_s * FPS))):
        np.testing.assert_allclose(shape(out, k), shape(flat, landing - 1), atol=1e-9)


def test_project_tracks_the_retimed_flight_on_the_moon_only_when_asked():
    joints = _clip("deepmimic_jump")
    fast = ControllerConfig(samples=16)
    moon = project(joints, Environment(gravity=MOON), config=fast, retime_flights=True)
    assert moon.retimed_flights == 1 and moon.retimed_s > 1.5
    assert moon.tracked and not moon.fell, moon.reason
    earth = project(joints, Environment(), config=fast, retime_flights=True)
    assert earth.retimed_flights == 0 and earth.retimed_s == 0.0
    rise = {name: p.joints[:, 0, 1].max() - p.joints[0, 0, 1] for name, p in (("moon", moon), ("earth", earth))}
    assert rise["moon"] > 3.0 * rise["earth"]
    recorded = project(joints[:30], Environment(gravity=MOON), config=TINY)  # the default: recorded timing
    assert recorded.retimed_flights == 0 and recorded.retimed_s == 0.0
