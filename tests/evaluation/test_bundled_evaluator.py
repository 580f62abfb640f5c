"""The evaluator shipped in the package: it loads with no argument, matches its card, and tells captions apart."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from simdiff.evaluation import text_motion as tm
from simdiff.evaluation.evaluator import BUNDLED_DIR, load_evaluator
from simdiff.evaluation.t2m import EvaluatorConfig

REPO = Path(__file__).resolve().parents[2]


def test_bundled_evaluator_loads_and_matches_its_config():
    ev = load_evaluator()
    card = json.loads((BUNDLED_DIR / "config.json").read_text())
    assert ev.config == EvaluatorConfig.from_dict(card["evaluator"])
    assert card["real_test_vs_itself"]["top3"]["mean"] > 3 / 32 * 3  # far above chance, as the card claims
    size = sum(p.stat().st_size for p in BUNDLED_DIR.rglob("*") if p.is_file())
    assert size < 8e6, f"bundled evaluator is {size / 1e6:.1f} MB"
    assert not (BUNDLED_DIR / "train_state.pt").exists()


def test_bundled_evaluator_separates_different_actions():
    ev = load_evaluator()
    text = ev.text_embeddings([("a/DET", "person/NOUN", "walk/VERB", "forward/ADV"),
                               ("a/DET", "man/NOUN", "walk/VERB", "forward/ADV"),
                               ("a/DET", "person/NOUN", "jump/VERB", "in/ADP", "place/NOUN")])
    d = tm.euclidean_distance_matrix(text, text)
    assert d[0, 1] < d[0, 2]  # a subject swap moves a caption less than an action swap


@pytest.mark.slow
def test_bundled_evaluator_on_the_library_test_split():
    root = REPO / "datasets" / "library"
    if not (root / "test.txt").is_file():
        pytest.skip(f"no library at {root} (simdiff-dataset library --out datasets/library)")
    from simdiff.evaluation.t2m_dataset import CaptionedMotions
    from simdiff.evaluation.train_evaluator import real_metrics

    metrics = real_metrics(load_evaluator(), CaptionedMotions(root, "test"), replications=3)
    assert metrics["top3"].mean > 0.5 and np.isfinite(metrics["mm_dist"].mean)
