"""Word vectors: the official GloVe file format (synthetic files written here), official token rules, MiniLM."""
from __future__ import annotations

import pickle

import numpy as np
import pytest

from simdiff.errors import DatasetError, MissingAssetError
from simdiff.evaluation.word_vectors import POS_ENUMERATOR, WordVectorizer, caption_words, minilm_word_vectors

from .official_files import WORDS, write_glove

def _tag(onehot):
    return [k for k, v in POS_ENUMERATOR.items() if v == int(np.argmax(onehot))][0]


def test_reads_official_files_and_applies_official_token_rules(tmp_path):
    vectors, idx = write_glove(tmp_path / "glove")
    wv = WordVectorizer.from_glove_dir(tmp_path / "glove")
    assert len(wv) == len(WORDS) and wv.dim == 300
    vec, pos = wv["person/NOUN"]
    np.testing.assert_array_equal(vec, vectors[idx["person"]])
    assert _tag(pos) == "NOUN" and pos.sum() == 1
    assert _tag(wv["walk/VERB"][1]) == "Act_VIP"  # VIP lists override the caption's tag
    assert _tag(wv["left/ADJ"][1]) == "Loc_VIP"
    assert _tag(wv["slowly/ADV"][1]) == "Desc_VIP"
    assert _tag(wv["chair/NOUN"][1]) == "Obj_VIP"
    assert _tag(wv["a/CCONJ"][1]) == "OTHER"  # a tag outside the 15 -> OTHER
    vec, pos = wv["zebra/NOUN"]  # unknown word -> unk vector, tagged OTHER
    np.testing.assert_array_equal(vec, vectors[idx["unk"]])
    assert _tag(pos) == "OTHER"


def test_encode_wraps_pads_and_crops_like_the_official_dataset(tmp_path):
    vectors, idx = write_glove(tmp_path / "glove")
    wv = WordVectorizer.from_glove_dir(tmp_path / "glove")
    words, pos, n = wv.encode(["a/DET", "person/NOUN", "walk/VERB"])
    assert words.shape == (22, 300) and pos.shape == (22, 15) and n == 5  # sos + 3 + eos
    np.testing.assert_array_equal(words[0], vectors[idx["sos"]])
    np.testing.assert_array_equal(words[4], vectors[idx["eos"]])
    np.testing.assert_array_equal(words[5:], np.repeat(vectors[idx["unk"]][None], 17, 0))
    assert {_tag(p) for p in pos[[0, 4, 5, 21]]} == {"OTHER"}
    words, _, n = wv.encode(["person/NOUN"] * 30)  # cropped to 20 tokens, then sos/eos
    assert n == 22 and words.shape == (22, 300)
    np.testing.assert_array_equal(words[21], vectors[idx["eos"]])


def test_save_roundtrip_and_errors(tmp_path):
    write_glove(tmp_path / "a")
    wv = WordVectorizer.from_glove_dir(tmp_path / "a")
    wv.save(tmp_path / "b")
    back = WordVectorizer.from_glove_dir(tmp_path / "b")
    for w in WORDS:
        np.testing.assert_array_equal(back[f"{w}/NOUN"][0], wv[f"{w}/NOUN"][0])
    with open(tmp_path / "b" / "our_vab_words.pkl", "rb") as fh:
        assert isinstance(pickle.load(fh), list)
    with pytest.raises(MissingAssetError, match="our_vab_idx.pkl"):
        (tmp_path / "b" / "our_vab_idx.pkl").unlink()
        WordVectorizer.from_glove_dir(tmp_path / "b")
    with pytest.raises(DatasetError, match="'unk'"):
        WordVectorizer(np.zeros((1, 300)), ["a"], {"a": 0})
    with pytest.raises(DatasetError, match="outside"):
        WordVectorizer(np.zeros((1, 300)), ["unk", "a"], {"unk": 0, "a": 3})


def test_caption_words():
    assert caption_words([("a/DET", "person/NOUN"), ("person/NOUN", "jump/VERB")]) == ["a", "jump", "person"]


def test_minilm_vectors_are_frozen_semantic_and_vocabulary_independent():
    small = minilm_word_vectors(["jump", "chair"])
    big = minilm_word_vectors(["walk", "jumping", "jump", "chair", "counterclockwise"])
    assert small.dim == 300 and {"sos", "eos", "unk"} <= set(small.word2idx)
    # The projection is fitted on the whole token table, so a word's vector does not depend on the vocabulary.
    np.testing.assert_allclose(small["jump/VERB"][0], big["jump/VERB"][0], rtol=1e-5, atol=1e-6)
    cos = lambda a, b: float(a @ b / np.linalg.norm(a) / np.linalg.norm(b))  # noqa: E731
    v = {w: big[f"{w}/X"][0] for w in ("jump", "jumping", "chair")}
    assert cos(v["jump"], v["jumping"]) > cos(v["jump"], v["chair"]) + 0.3  # inflections share WordPieces
    assert 0.2 < np.sqrt((big.vectors ** 2).mean()) < 0.8  # GloVe-like magnitude
