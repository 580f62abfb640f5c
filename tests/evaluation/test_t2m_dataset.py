"""The evaluator's view of a split: entry rules (length filter, caption spans) and official crops."""
from __future__ import annotations

import numpy as np
import pytest

from simdiff.errors import DatasetError
from simdiff.evaluation.t2m_dataset import CaptionedMotions


def _write(root, clips, captions):
    (root / "new_joint_vecs").mkdir(parents=True)
    (root / "texts").mkdir()
    for cid, n in clips.items():
        np.save(root / "new_joint_vecs" / f"{cid}.npy", np.arange(n, dtype=np.float32)[:, None].repeat(263, 1))
        (root / "texts" / f"{cid}.txt").write_text("\n".join(captions[cid]) + "\n")
    (root / "test.txt").write_text("".join(f"{c}\n" for c in clips))


def test_entries_follow_the_official_rules(tmp_path):
    _write(tmp_path, {"long": 120, "short": 39, "huge": 200, "spans": 150}, {
        "long": ["a person walks.#a/DET person/NOUN walk/VERB#0.0#0.0",
                 "someone walks.#someone/PRON walk/VERB#0.0#0.0"],
        "short": ["too short.#too/ADV short/ADJ#0.0#0.0"],
        "huge": ["too long.#too/ADV long/ADJ#0.0#0.0"],
        "spans": ["first part.#first/ADJ part/NOUN#0.0#2.5", "tiny part.#tiny/ADJ part/NOUN#3.0#4.0",
                  "whole.#whole/ADJ#0.0#0.0"],
    })
    data = CaptionedMotions(tmp_path, "test")
    names = [e.name for e in data.entries]
    assert names == ["long", "spans#0", "spans"]  # 39 and 200 frames dropped; the 20-frame span too
    assert len(data.entries[0].captions) == 2
    np.testing.assert_array_equal(data.entries[1].motion[:, 0], np.arange(50))  # frames 0..2.5 s at 20 fps
    assert ("a/DET", "person/NOUN", "walk/VERB") in data.token_lists()


def test_draws_are_unit_multiples_and_contiguous(tmp_path):
    _write(tmp_path, {"c": 121}, {"c": ["x.#x/NOUN#0.0#0.0"]})
    data = CaptionedMotions(tmp_path, "test")
    rng = np.random.default_rng(0)
    lengths = set()
    for _ in range(60):
        d = data.draw(0, rng)
        assert d.length % 4 == 0 and len(d.motion) == d.length
        np.testing.assert_array_equal(np.diff(d.motion[:, 0]), 1.0)  # one contiguous window
        lengths.add(d.length)
    assert lengths == {120, 116}  # 30 units, or 29 with probability 1/3


def test_empty_split_is_an_error(tmp_path):
    _write(tmp_path, {"s": 20}, {"s": ["x.#x/NOUN#0.0#0.0"]})
    with pytest.raises(DatasetError, match="test.txt"):
        CaptionedMotions(tmp_path, "test")
