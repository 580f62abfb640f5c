"""Environment validation and the frame conversion (the one HumanML3D Y-up <-> MuJoCo Z-up map)."""
from __future__ import annotations

import logging

import numpy as np
import pytest

from simdiff.errors import InvalidEnvironmentError
from simdiff.physics import Environment
from simdiff.physics.frames import from_mujoco, gravity_vector, to_mujoco


def test_defaults_are_earth_without_wind():
    env = Environment()
    assert env.gravity == -9.81 and env.wind == (0.0, 0.0) and env.friction == 1.0
    assert env.steps_per_frame == 6
    assert env.to_dict() == {"gravity": -9.81, "wind": [0.0, 0.0], "friction": 1.0, "timestep": 1 / 120}


@pytest.mark.parametrize("kwargs, words", [
    ({"gravity": float("nan")}, "gravity"), ({"gravity": 5.0}, "gravity"), ({"gravity": -500.0}, "gravity"),
    ({"gravity": 0.0}, "gravity"), ({"gravity": "heavy"}, "gravity"), ({"wind": (1.0,)}, "wind"),
    ({"wind": (0.0, float("inf"))}, "wind[1]"), ({"wind": (1000.0, 0.0)}, "wind[0]"), ({"wind": 3.0}, "wind"),
    ({"friction": 0.0}, "friction"), ({"timestep": 0.1}, "timestep"), ({"timestep": 1 / 130}, "whole number"),
])
def test_absurd_values_are_refused_naming_the_argument(kwargs, words):
    with pytest.raises(InvalidEnvironmentError, match=words.replace("[", r"\[").replace("]", r"\]")):
        Environment(**kwargs)


def test_outside_documented_range_warns_but_is_accepted(caplog):
    with caplog.at_level(logging.WARNING, logger="simdiff.physics.environment"):
        env = Environment(gravity=-25.0, wind=(15.0, 0.0))
    assert env.gravity == -25.0
    assert "gravity" in caplog.text and "wind[0]" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="simdiff.physics.environment"):
        Environment(gravity=-1.62, wind=(-10.0, 10.0))
    assert caplog.text == ""


def test_frame_map_is_a_proper_rotation_and_round_trips():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(5, 22, 3))
    np.testing.assert_allclose(from_mujoco(to_mujoco(pts)), pts, atol=1e-12)
    basis = to_mujoco(np.eye(3))
    assert np.isclose(np.linalg.det(basis), 1.0)
    # Y up -> Z up; facing +Z -> MuJoCo +X (forward); body's left +X -> MuJoCo +Y (left).
    np.testing.assert_allclose(basis, [[0, 1, 0], [0, 0, 1], [1, 0, 0]])
    np.testing.assert_allclose(from_mujoco(gravity_vector(-9.81)), [0.0, -9.81, 0.0])


def test_the_verdict_that_applies_follows_the_environment():
    from simdiff.physics import Environment

    assert Environment().recorded and Environment().performed(success=True, tracked=True)
    assert not Environment().performed(success=False, tracked=True)  # on Earth the path must be kept too
    for env in (Environment(gravity=-1.62), Environment(wind=(0.0, 3.0))):
        assert not env.recorded and env.performed(success=False, tracked=True)
