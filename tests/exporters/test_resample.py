"""Frame-rate conversion: slerp against scipy's Slerp, linear positions, durations, allowed rates."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from exporters.resample import EXPORT_FPS, resample_motion, resample_rig, sample_times, slerp
from exporters.rig import build_rig
from simdiff.errors import ExportError


def test_slerp_matches_scipy():
    rng = np.random.default_rng(0)
    quats = Rotation.random(10 * 3, random_state=1).as_quat(scalar_first=True).reshape(10, 3, 4)
    times = np.sort(rng.uniform(0, 9, size=25))
    ours = slerp(quats, times)
    for j in range(3):
        reference = Slerp(np.arange(10), Rotation.from_quat(quats[:, j], scalar_first=True))(times)
        angle = (Rotation.from_quat(ours[:, j], scalar_first=True) * reference.inv()).magnitude()
        assert angle.max() < 1e-6


@pytest.mark.parametrize("fps", EXPORT_FPS)
def test_rates_keep_duration_and_hit_source_frames(walk, fps):
    times = sample_times(walk.num_frames, walk.fps, fps)
    assert times[0] == 0 and times[-1] <= walk.num_frames - 1
    assert (walk.num_frames - 1 - times[-1]) * fps / walk.fps < 1  # nothing more than a frame is lost
    moved = resample_motion(walk, fps)
    assert moved.fps == fps and moved.num_frames == len(times)
    step = int(fps / walk.fps) if fps % walk.fps == 0 else None
    if step:  # 60 fps: every third frame is a source frame
        np.testing.assert_allclose(moved.joints[::step], walk.joints[: len(moved.joints[::step])], atol=1e-6)


def test_rig_resampling_slerps_rotations_and_lerps_positions(walk):
    rig = build_rig(walk)
    fast = resample_rig(rig, 60)
    np.testing.assert_allclose(fast.root[1], rig.root[0] * 2 / 3 + rig.root[1] / 3, atol=1e-9)
    np.testing.assert_allclose(fast.positions[3], rig.positions[1], atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(fast.rotations, axis=-1), 1.0, atol=1e-9)
    assert resample_rig(rig, None) is rig and resample_rig(rig, 20) is rig


def test_unknown_rate_lists_the_allowed_ones(walk):
    with pytest.raises(ExportError, match="24"):
        resample_motion(walk, 48)
