"""simdiff.normalization against the official Mean/Std and T2M evaluator stats in ../shared."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from simdiff.errors import DatasetError, MissingAssetError
from simdiff.motion import FEATURE_BLOCKS, RIC, ROT6D, joints_to_features
from simdiff.normalization import (
    compute_stats,
    denormalize,
    evaluator_stats,
    load_evaluator_stats,
    load_stats,
    normalize,
    to_evaluator,
)
from tests.conftest import shared_path


def test_official_stats_load_and_follow_the_group_convention():
    mean, std = load_stats(shared_path("humanml3d"))
    assert mean.shape == std.shape == (263,) and mean.dtype == np.float32
    for block in FEATURE_BLOCKS:
        assert np.unique(std[block]).size == 1


def test_compute_stats_reproduces_the_convention_on_real_clips():
    feats = [np.load(p) for p in sorted(shared_path("mocap", "feats263").glob("*.npy"))]
    mean, std = compute_stats(feats)
    data = np.concatenate(feats).astype(np.float64)
    np.testing.assert_allclose(mean, data.mean(0), rtol=1e-5, atol=1e-6)
    for block in FEATURE_BLOCKS:
        np.testing.assert_allclose(std[block], data[:, block].std(0).mean(), rtol=1e-5)
    # The official stats came from 29k clips; seven clips land in the same range for the position blocks.
    _, official_std = load_stats(shared_path("humanml3d"))
    assert 0.3 < std[RIC][0] / official_std[RIC][0] < 3
    assert 0.3 < std[ROT6D][0] / official_std[ROT6D][0] < 3


def test_evaluator_stats_are_the_dataset_stats_with_feat_bias_25():
    mean, std = load_stats(shared_path("humanml3d"))
    t2m_mean, t2m_std = load_evaluator_stats(shared_path("humanml3d"))
    _, derived = evaluator_stats(mean, std)
    # The evaluators' stats came from a slightly different data version: equal within ~1%, not bit for bit.
    np.testing.assert_allclose(derived, t2m_std, rtol=0.015)
    np.testing.assert_allclose(mean, t2m_mean, atol=0.03)


def test_to_evaluator_equals_explicit_denormalise_then_renormalise():
    stats = load_stats(shared_path("humanml3d"))
    evaluator = load_evaluator_stats(shared_path("humanml3d"))
    raw = joints_to_features(np.load(shared_path("mocap", "joints22", "cmu_02_01_joints22.npy")))
    x = normalize(raw, *stats)
    np.testing.assert_allclose(denormalize(x, *stats), raw, atol=1e-5)
    np.testing.assert_allclose(to_evaluator(x, stats, evaluator), (raw - evaluator[0]) / evaluator[1], rtol=1e-4,
                               atol=1e-4)
    tx = torch.tensor(x)[None]
    out = to_evaluator(tx, stats, evaluator)
    assert isinstance(out, torch.Tensor)
    np.testing.assert_allclose(out[0].numpy(), to_evaluator(x, stats, evaluator), rtol=1e-5, atol=1e-5)


def test_missing_and_malformed_stats_are_clear(tmp_path):
    with pytest.raises(MissingAssetError, match="Mean.npy"):
        load_stats(tmp_path)
    np.save(tmp_path / "Mean.npy", np.zeros(262, np.float32))
    np.save(tmp_path / "Std.npy", np.ones(263, np.float32))
    with pytest.raises(DatasetError, match="263"):
        load_stats(tmp_path)
    np.save(tmp_path / "Mean.npy", np.zeros(263, np.float32))
    np.save(tmp_path / "Std.npy", np.zeros(263, np.float32))
    with pytest.raises(DatasetError, match="non-positive"):
        load_stats(tmp_path)


def test_compute_stats_rejects_bad_arrays():
    with pytest.raises(DatasetError, match=r"features\[1\]"):
        compute_stats([np.ones((4, 263)), np.ones((4, 262))])
    bad = np.random.default_rng(0).normal(size=(4, 263))
    bad[0, 0] = np.nan
    with pytest.raises(DatasetError, match="NaN"):
        compute_stats([bad])
    with pytest.raises(DatasetError, match="no feature arrays"):
        compute_stats([])
