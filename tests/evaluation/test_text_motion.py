"""Text-motion metrics against hand-computed values, closed forms and slow obvious implementations."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from simdiff.errors import ConfigError
from simdiff.evaluation import text_motion as tm


def _slow_matching(text, motion, batch=32, top_k=3):
    """Row by row: rank of a text's own motion = how many motions of its batch are strictly nearer."""
    hits, total, n = np.zeros(top_k), 0.0, (len(text) // batch) * batch
    for b in range(0, n, batch):
        for i in range(batch):
            d = [np.linalg.norm(text[b + i] - motion[b + j]) for j in range(batch)]
            total += d[i]
            rank = sum(dj < d[i] for dj in d)
            hits += [rank < k for k in range(1, top_k + 1)]
    return hits / n, total / n


def test_distance_matrix_matches_scipy():
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal((7, 5)), rng.standard_normal((9, 5))
    np.testing.assert_allclose(tm.euclidean_distance_matrix(a, b), cdist(a, b), atol=1e-12)
    assert np.all(np.diag(tm.euclidean_distance_matrix(a, a)) < 1e-6)  # no NaN from a rounding-negative square


def test_r_precision_hand_computed_on_a_line():
    # Text i at i, motion i at i + 0.4: the own motion is nearest (next best is 0.6 away) -> top-1 = 1.
    i = np.arange(32, dtype=float)[:, None]
    m = tm.matching_scores(i, i + 0.4)
    assert m.r_precision == (1.0, 1.0, 1.0) and m.mm_dist == pytest.approx(0.4) and m.samples == 32
    # Offset 0.6: motion i-1 (0.4 away) beats the own one (0.6) for every text but text 0 -> top-1 = 1/32.
    m = tm.matching_scores(i, i + 0.6)
    assert m.r_precision == pytest.approx((1 / 32, 1.0, 1.0)) and m.mm_dist == pytest.approx(0.6)


def test_r_precision_matches_slow_oracle_and_drops_partial_batch():
    rng = np.random.default_rng(1)
    text = rng.standard_normal((100, 8))
    motion = text + 0.9 * rng.standard_normal((100, 8))
    m = tm.matching_scores(text, motion)
    hits, mm = _slow_matching(text, motion)
    assert m.samples == 96  # 3 full batches of 32, the last 4 rows dropped
    np.testing.assert_allclose(m.r_precision, hits)
    assert m.mm_dist == pytest.approx(mm)
    # Random pairing: R-precision top-3 near chance 3/32.
    shuffled = tm.matching_scores(rng.standard_normal((3200, 8)), rng.standard_normal((3200, 8)))
    assert shuffled.r_precision[2] == pytest.approx(3 / 32, abs=0.02)


def test_matching_needs_a_full_batch_and_paired_rows():
    with pytest.raises(ConfigError, match="full batch of 32"):
        tm.matching_scores(np.zeros((31, 4)), np.zeros((31, 4)))
    with pytest.raises(ConfigError, match="equal shapes"):
        tm.matching_scores(np.zeros((32, 4)), np.zeros((33, 4)))


def test_frechet_distance_closed_forms():
    # Commuting (diagonal) covariances: |mu1-mu2|^2 + sum (sqrt(a) - sqrt(b))^2 = (1 + 4) + (1 + 1) = 7.
    assert tm.frechet_distance(np.zeros(2), np.diag([1.0, 4.0]), np.array([1.0, 2.0]), np.diag([4.0, 9.0])) \
        == pytest.approx(7.0)
    # 1-D: (m1 - m2)^2 + (s1 - s2)^2.
    assert tm.frechet_distance(np.array([3.0]), np.array([[4.0]]), np.array([1.0]), np.array([[9.0]])) \
        == pytest.approx(4.0 + 1.0)


def test_frechet_distance_general_covariances_against_symmetric_route():
    # Tr((S1 S2)^1/2) = Tr((S1^1/2 S2 S1^1/2)^1/2), the second computed from symmetric eigendecompositions.
    rng = np.random.default_rng(2)
    a, b = rng.standard_normal((6, 6)), rng.standard_normal((6, 6))
    s1, s2 = a @ a.T + 0.1 * np.eye(6), b @ b.T + 0.1 * np.eye(6)
    mu1, mu2 = rng.standard_normal(6), rng.standard_normal(6)

    def sym_sqrt(s):
        w, v = np.linalg.eigh(s)
        return (v * np.sqrt(np.clip(w, 0, None))) @ v.T

    r1 = sym_sqrt(s1)
    expected = np.sum((mu1 - mu2) ** 2) + np.trace(s1) + np.trace(s2) - 2 * np.trace(sym_sqrt(r1 @ s2 @ r1))
    assert tm.frechet_distance(mu1, s1, mu2, s2) == pytest.approx(expected, rel=1e-9)


def test_fid_identical_sets_is_zero_and_sampled_gaussians_match_closed_form():
    rng = np.random.default_rng(3)
    x = rng.standard_normal((500, 16))
    assert abs(tm.fid(x, x)) < 1e-6
    real = rng.standard_normal((40000, 2)) * [1.0, 2.0]
    fake = rng.standard_normal((40000, 2)) * [2.0, 3.0] + [1.0, 2.0]
    assert tm.fid(real, fake) == pytest.approx(7.0, rel=0.03)


def test_diversity_and_multimodality():
    rng = np.random.default_rng(4)
    # Standard normal in D dims: E|x - y| = sqrt(2) E[chi_D] ~ sqrt(2 (D - 1/2)).
    x = rng.standard_normal((3000, 64))
    assert tm.diversity(x, rng=np.random.default_rng(0)) == pytest.approx(np.sqrt(2 * 63.5), rel=0.03)
    # Same pairs as two draws without replacement, paired in order.
    g = np.random.default_rng(7)
    first, second = g.choice(3000, 300, replace=False), g.choice(3000, 300, replace=False)
    assert tm.diversity(x, rng=np.random.default_rng(7)) == pytest.approx(
        np.mean(np.linalg.norm(x[first] - x[second], axis=1)))
    with pytest.raises(ConfigError, match="at least 300"):
        tm.diversity(x[:299])
    # Identical generations per caption: zero; independent standard normal ones: sqrt(2) E[chi_D] again.
    same = np.repeat(rng.standard_normal((4, 1, 8)), 30, axis=1)
    assert tm.multimodality(same) == 0.0
    gens = rng.standard_normal((100, 30, 32))
    assert tm.multimodality(gens, rng=np.random.default_rng(1)) == pytest.approx(np.sqrt(2 * 31.5), rel=0.05)
    with pytest.raises(ConfigError, match="generations >= 10"):
        tm.multimodality(np.zeros((5, 9, 3)))


def test_summarize_mean_and_conf_interval():
    est = tm.summarize([1.0, 2.0, 3.0, 4.0])
    assert est.mean == 2.5 and est.n == 4
    assert est.conf == pytest.approx(1.96 * np.sqrt(1.25) / 2)  # population std, as the official code
    assert str(est) == "2.500 ± 1.096"
    with pytest.raises(ConfigError):
        tm.summarize([])
