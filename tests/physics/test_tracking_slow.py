"""Whole real clips in strict physics, several seeds (slow tier: minutes on 2 cores)."""
from __future__ import annotations

import numpy as np
import pytest

from simdiff.physics import Environment, project
from simdiff.physics.wind import canonical_axes
from tests.conftest import shared_path

pytestmark = pytest.mark.slow


def _clip(name: str) -> np.ndarray:
    return np.load(shared_path("mocap", "joints22", f"{name}_joints22.npy"))


@pytest.mark.parametrize("name", ["cmu_02_01", "deepmimic_jump"])
def test_walk_and_jump_succeed_on_most_seeds(name):
    runs = [project(_clip(name), Environment(), mode="quality", seed=s) for s in range(3)]
    assert sum(r.success for r in runs) >= 2, [r.reason for r in runs]
    assert np.median([r.mpjpe_mm for r in runs]) < 200.0
    assert all(r.assist_impulse == 0.0 for r in runs)


def test_lower_gravity_jumps_higher_without_falling():
    clip = _clip("deepmimic_jump")
    apex = {}
    for g in (-1.62, -9.81, -20.0):
        runs = [project(clip, Environment(gravity=g), seed=s) for s in range(2)]
        assert not any(r.fell for r in runs), (g, [r.reason for r in runs])
        apex[g] = np.mean([r.joints[:, 0, 1].max() - r.joints[0, 0, 1] for r in runs])
    assert apex[-1.62] > apex[-9.81] > apex[-20.0]


def test_forward_wind_pushes_the_jump_forward():
    clip = _clip("deepmimic_jump")
    _, forward = canonical_axes(clip)
    drift = []
    for s in range(2):
        calm = project(clip, Environment(), seed=s)
        windy = project(clip, Environment(wind=(0.0, 10.0)), seed=s)
        drift.append(float((windy.joints[-1, 0] - calm.joints[-1, 0]) @ forward))
    assert np.mean(drift) > 0.1, drift  # bench: +0.45, -0.04, +0.27 m on seeds 0-2
