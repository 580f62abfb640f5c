"""project(): bad input raises clearly, well-formed input always gets a report, runs are deterministic."""
from __future__ import annotations

import json

import numpy as np
import pytest

from simdiff.errors import ConfigError, InvalidEnvironmentError, InvalidMotionError
from simdiff.physics import Environment, project
from simdiff.physics.controller import ControllerConfig
from simdiff.physics.wind import canonical_axes, segment_count, wind_vector, wind_wrench
from simdiff.physics.humanoid import build_humanoid
from tests.conftest import shared_path

TINY = ControllerConfig(samples=8, horizon=0.2, knots=2)


def _clip(name: str) -> np.ndarray:
    return np.load(shared_path("mocap", "joints22", f"{name}_joints22.npy")).astype(np.float64)


@pytest.fixture(scope="module")
def hop() -> np.ndarray:
    return _clip("cmu_131_03")


def test_bad_motions_raise_naming_the_problem(hop):
    short = hop[:20].copy()
    nan = short.copy()
    nan[5, 3, 1] = np.nan
    with pytest.raises(InvalidMotionError, match="frame 5"):
        project(nan)
    with pytest.raises(InvalidMotionError, match="at least 2 frames"):
        project(short[:1])
    with pytest.raises(InvalidMotionError, match=r"\(T, 22, 3\)"):
        project(short[:, :21])
    jump = short.copy()
    jump[10:] += [3.0, 0.0, 0.0]  # the whole body moves 3 m in one frame
    with pytest.raises(InvalidMotionError, match="teleports"):
        project(jump)
    giant = short * 5.0
    with pytest.raises(InvalidMotionError, match="bone length"):
        project(giant)
    with pytest.raises(InvalidMotionError, match="fps"):
        project(short, fps=30)
    with pytest.raises(ConfigError, match="mode"):
        project(short, mode="best")
    with pytest.raises(InvalidEnvironmentError, match="env"):
        project(short, env={"gravity": -9.81})


def test_unphysical_motion_returns_a_report_not_an_exception(hop):
    flying = hop[:20].copy()
    flying[..., 1] += np.linspace(0.0, 3.0, 20)[:, None]  # rises 3 m in a second with nothing to push on
    result = project(flying, config=TINY)
    assert not result.success
    assert result.reason != "ok"
    assert result.joints.shape == flying.shape and np.isfinite(result.joints).all()
    json.dumps(result.to_dict())


def test_same_inputs_give_the_same_rollout(hop):
    clip = hop[:12]
    env = Environment(wind=(5.0, 0.0))
    a = project(clip, env, seed=3, config=TINY)
    b = project(clip, env, seed=3, config=TINY)
    np.testing.assert_array_equal(a.joints, b.joints)
    c = project(clip, env, seed=4, config=TINY)
    assert not np.array_equal(a.joints, c.joints)


def test_progress_reports_the_simulated_frames_and_its_exception_stops_the_projection(hop):
    clip = hop[:30]
    calls = []
    plain = project(clip, mode="fast", config=TINY)
    reported = project(clip, mode="fast", config=TINY, progress=lambda done, total: calls.append((done, total)))
    np.testing.assert_array_equal(reported.joints, plain.joints)  # watching does not change the rollout
    assert len(calls) > 5 and all(total == 29 for _, total in calls)
    assert [d for d, _ in calls] == sorted(d for d, _ in calls) and calls[-1][0] == 29

    class Stop(Exception):
        pass

    def stop_at_frame_10(done, total):
        if done >= 10:
            raise Stop("shutting down")

    with pytest.raises(Stop, match="shutting down"):  # not swallowed into a failed report
        project(clip, mode="fast", config=TINY, progress=stop_at_frame_10)


def test_standing_start_is_tracked_in_quality_mode(hop):
    clip = hop[:30]  # 1.5 s: the hop clip's standing start
    result = project(clip, mode="quality", seed=0)
    assert result.success and result.tracked and not result.fell, result.reason
    assert result.mpjpe_mm < 60.0
    assert result.assist_impulse == 0.0  # strict physics by default
    assert result.d_l2 is not None and result.d_l2_stats == "raw"
    report = result.to_dict()
    assert report["num_frames"] == 30 and report["environment"]["gravity"] == -9.81


def test_wind_points_along_the_clips_canonical_axes(hop):
    left, forward = canonical_axes(hop)
    assert abs(np.linalg.norm(left) - 1) < 1e-9 and abs(left @ forward) < 1e-9 and left[1] == 0.0
    # Turn the clip 90 degrees about Y: the wind turns with it.
    turn = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    w = wind_vector(hop, (3.0, 4.0))
    w_turned = wind_vector(hop @ turn.T, (3.0, 4.0))
    assert np.linalg.norm(w) == pytest.approx(5.0)
    assert np.linalg.norm(w_turned) == pytest.approx(5.0)
    h = build_humanoid()
    wrench = wind_wrench(h.model, np.array([1.0, 2.0, 0.0]))
    assert wrench[:, 0].sum() == pytest.approx(segment_count(h.model))
    assert (wrench[:, 3:] == 0).all() and (wrench[0] == 0).all()


def test_window_spans_cover_the_clip_with_overlaps():
    from simdiff.physics.projection import window_spans

    assert window_spans(36, 3.0, 0.5) == [(0, 36)]
    spans = window_spans(184, 3.0, 0.5)
    assert spans[0] == (0, 61) and spans[-1][1] == 184
    for (a0, b0), (a1, b1) in zip(spans, spans[1:]):
        assert a1 < b0 and b0 - a1 == 11  # 0.5 s overlap plus the shared frame


def test_windowed_projection_restarts_each_window_from_the_reference(hop):
    clip = hop[:30]
    result = project(clip, config=TINY, window=0.6, overlap=0.2)
    assert result.windows > 1 and result.joints.shape == clip.shape
    assert np.isfinite(result.joints).all()
    # The second window starts from the reference state, so its first frame is close to the input's.
    assert np.linalg.norm(result.joints[0] - clip[0], axis=-1).mean() < 0.02


def test_assist_force_is_off_by_default_and_its_impulse_is_reported(hop):
    import dataclasses

    clip = hop[:12]
    strict = project(clip, config=TINY)
    assisted = project(clip, config=dataclasses.replace(TINY, assist=0.3))
    assert strict.assist_impulse == 0.0
    weight = assisted.mass_kg * 9.81
    duration = (len(clip) - 1) / 20
    assert 0.0 < assisted.assist_impulse <= 0.3 * weight * duration + 1e-6  # capped at 30% of body weight


def test_settle_on_floor_lifts_only_the_points_below_it():
    from simdiff.physics.projection import settle_on_floor

    flat = np.zeros((3, 22, 3))
    flat[..., 1] = 0.5
    flat[1, 10, 1] = -0.04  # a toe sunk 4 cm into the soft contact for one frame
    flat[2, 11, 1] = 0.001
    settled, depth = settle_on_floor(flat)
    assert depth == pytest.approx(0.04)
    assert settled[1, 10, 1] == 0.0 and settled[2, 11, 1] == 0.001
    changed = settled != flat
    assert changed.sum() == 1 and flat[1, 10, 1] == -0.04  # the input is not modified


def test_simulated_joints_never_go_below_the_floor_and_the_contact_depth_is_reported():
    from simdiff.physics.retarget import fit_floor

    jump = _clip("deepmimic_jump")  # a landing: the soft contact lets the feet sink for a moment
    result = project(jump, config=TINY)
    first, stop = result.simulated_frames
    heights = fit_floor(jump[first:stop]).flatten(result.joints.astype(np.float64))[..., 1]
    assert heights.min() >= -1e-5
    assert 0.0 < result.contact_depth_mm < 100.0
    assert result.to_dict()["contact_depth_mm"] == result.contact_depth_mm
