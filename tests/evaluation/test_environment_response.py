"""Apex, flight, drift and rank-correlation helpers against values worked out by hand."""
from __future__ import annotations

import math

import numpy as np
import pytest

from simdiff.errors import InvalidMotionError
from simdiff.evaluation import environment_response as er
from simdiff.skeleton import FOOT_JOINTS


def clip(frames: int, height: float = 0.5) -> np.ndarray:
    """Every joint at ``height`` except one joint kept on the floor (y = 0) so the clip's floor is 0."""
    joints = np.full((frames, 22, 3), height)
    joints[:, :, [0, 2]] = 0.0
    joints[:, 15, 1] = 0.0  # the head on the floor: an odd pose, but it fixes the floor at 0 in every frame
    return joints


def test_pelvis_apex_is_the_highest_pelvis_above_the_clips_lowest_joint():
    j = clip(3)
    j[:, 0, 1] = [0.9, 1.2, 0.95]
    j[:, :, 1] += 0.1  # the whole clip floats 10 cm: the apex is measured from its own floor
    assert er.pelvis_apex(j) == pytest.approx(1.2 - 0.0)


def test_flight_time_is_the_longest_run_with_every_foot_off_the_floor():
    j = clip(8, height=0.5)
    feet = list(FOOT_JOINTS)
    heights = [0.0, 0.0, 0.2, 0.2, 0.2, 0.0, 0.2, 0.0]  # runs of 3 and 1 frames above 12 cm
    for t, h in enumerate(heights):
        j[t, feet, 1] = h
    assert er.flight_time(j) == pytest.approx(3 / 20)
    j[3, feet[0], 1] = 0.05  # one foot down in the middle: the longest run is now 1 frame
    assert er.flight_time(j) == pytest.approx(1 / 20)


def test_horizontal_drift_and_wind_drift_along_the_wind():
    windy, calm = clip(4), clip(4)
    windy[:, 0, 0] = np.linspace(0.0, 0.5, 4)
    windy[:, 0, 2] = np.linspace(0.0, 1.0, 4)
    calm[:, 0, 0] = np.linspace(0.0, 0.2, 4)
    calm[:, 0, 2] = np.linspace(0.0, 1.0, 4)
    np.testing.assert_allclose(er.horizontal_drift(windy), [0.5, 1.0])
    assert er.wind_drift(windy, calm, (10.0, 0.0)) == pytest.approx(0.3)
    assert er.wind_drift(windy, calm, (-10.0, 0.0)) == pytest.approx(-0.3)
    assert er.wind_drift(windy, calm, (0.0, 5.0)) == pytest.approx(0.0)
    assert er.wind_drift(windy, calm, (7.0, 7.0)) == pytest.approx(0.3 / math.sqrt(2))
    with pytest.raises(InvalidMotionError, match="wind"):
        er.wind_drift(windy, calm, (0.0, 0.0))


def test_spearman_rho_by_hand():
    # ranks of y: 5 3 4 1 2; d = -4 -1 -1 3 3; 1 - 6 * 36 / (5 * 24) = -0.8
    assert er.spearman_rho([1, 2, 3, 4, 5], [10, 8, 9, 1, 2]) == pytest.approx(-0.8)
    # ties take average ranks: (1, 2, 3) against (1.5, 1.5, 3) -> 1.5 / sqrt(2 * 1.5)
    assert er.spearman_rho([1, 2, 3], [1, 1, 2]) == pytest.approx(1.5 / math.sqrt(3.0))
    assert er.spearman_rho([1.62, 3.71, 9.81, 15, 20], [1.4, 1.3, 1.1, 1.0, 0.9]) == pytest.approx(-1.0)
    assert math.isnan(er.spearman_rho([1, 2, 3], [0.5, 0.5, 0.5]))  # no response at all: no ranking


def test_one_swapped_pair_of_five_meets_the_target_exactly():
    # 1 - 6 * 2 / (5 * 24) = -0.9 exactly; scipy's floating point alone gives -0.8999999999999998, which failed
    # the target in a real measurement (an apex series falling with |g| but for two neighbours)
    apex = [1.219, 1.243, 1.165, 1.070, 1.004]
    rho = er.spearman_rho([1.62, 3.71, 9.81, 15, 20], apex)
    assert rho == -0.9 and rho <= er.RHO_TARGET


def test_sign_agreement_counts_strictly_positive_drifts():
    assert er.sign_agreement([0.1, -0.2, 0.3, 0.0]) == pytest.approx(0.5)
    assert math.isnan(er.sign_agreement([]))


def test_bad_input_is_refused_with_the_shape():
    with pytest.raises(InvalidMotionError, match=r"\(T >= 2, 22, 3\)"):
        er.pelvis_apex(np.zeros((5, 21, 3)))
    bad = clip(3)
    bad[1, 0, 1] = np.nan
    with pytest.raises(InvalidMotionError, match="non-finite"):
        er.flight_time(bad)
    with pytest.raises(InvalidMotionError, match="equal-length"):
        er.spearman_rho([1, 2], [1, 2, 3])
