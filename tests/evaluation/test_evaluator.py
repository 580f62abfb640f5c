"""The assembled evaluator: official-format files (synthetic) in, embeddings out; stats and errors."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from simdiff.errors import InvalidMotionError, MissingAssetError
from simdiff.evaluation.evaluator import EvaluatorFiles, TextMotionEvaluator, load_evaluator
from simdiff.evaluation.t2m import EvaluatorConfig, T2MEncoders, save_encoders

from .official_files import write_glove

TINY = EvaluatorConfig(dim_movement_enc_hidden=16, dim_movement_latent=16, dim_motion_hidden=16,
                       dim_text_hidden=16, dim_coemb_hidden=8)


def test_official_release_layout_loads_and_embeds(tmp_path, official_checkpoint):
    # MDM's layout: t2m/text_mot_match/model/finest.tar, glove/, dataset/t2m_mean.npy + t2m_std.npy.
    ckpt = official_checkpoint[0]
    write_glove(tmp_path / "glove")
    (tmp_path / "dataset").mkdir()
    np.save(tmp_path / "dataset" / "t2m_mean.npy", np.zeros(263, np.float32))
    np.save(tmp_path / "dataset" / "t2m_std.npy", np.ones(263, np.float32))
    ev = load_evaluator(EvaluatorFiles(ckpt, tmp_path / "glove", tmp_path / "dataset" / "t2m_mean.npy",
                                       tmp_path / "dataset" / "t2m_std.npy"))
    text = ev.text_embeddings([("a/DET", "person/NOUN", "walk/VERB"), ("zebra/NOUN",)])
    motion = ev.motion_embeddings([np.zeros((60, 263)), np.ones((250, 263))])  # the second is cropped to 196
    assert text.shape == (2, 512) and motion.shape == (2, 512) and np.isfinite(motion).all()


def test_motions_are_normalised_with_the_evaluator_stats(tmp_path):
    rng = np.random.default_rng(0)
    mean, std = rng.standard_normal(263).astype(np.float32), rng.uniform(0.5, 2, 263).astype(np.float32)
    enc = T2MEncoders(TINY)
    save_encoders(enc, tmp_path / "finest.tar")
    write_glove(tmp_path / "glove")
    np.save(tmp_path / "t2m_mean.npy", mean)
    np.save(tmp_path / "t2m_std.npy", std)
    ev = load_evaluator(EvaluatorFiles.in_folder(tmp_path))
    raw = rng.standard_normal((44, 263)).astype(np.float32)
    padded = np.zeros((1, 196, 263), np.float32)
    padded[0, :44] = (raw - mean) / std  # zero padding in normalised space, as the official loader
    with torch.no_grad():
        expected = ev.encoders.encode_motion(torch.from_numpy(padded), torch.tensor([44])).numpy()
    np.testing.assert_allclose(ev.motion_embeddings([raw]), expected, rtol=1e-5, atol=1e-6)
    batch, lengths = ev.motion_batch([raw, raw[:40]])
    assert batch.shape == (2, 196, 263) and lengths.tolist() == [44, 40]


def test_errors_name_what_is_missing(tmp_path):
    with pytest.raises(MissingAssetError, match="finest.tar"):
        load_evaluator(EvaluatorFiles.in_folder(tmp_path))
    save_encoders(T2MEncoders(TINY), tmp_path / "finest.tar")
    with pytest.raises(MissingAssetError, match="our_vab"):
        load_evaluator(EvaluatorFiles.in_folder(tmp_path))
    write_glove(tmp_path / "glove")
    with pytest.raises(MissingAssetError, match="t2m_mean"):
        load_evaluator(EvaluatorFiles.in_folder(tmp_path))
    np.save(tmp_path / "t2m_mean.npy", np.zeros(263))
    np.save(tmp_path / "t2m_std.npy", np.ones(263))
    ev = load_evaluator(EvaluatorFiles.in_folder(tmp_path))
    with pytest.raises(InvalidMotionError, match=r"motions\[1\]"):
        ev.motion_embeddings([np.zeros((50, 263)), np.zeros((50, 22, 3))])
    assert isinstance(ev, TextMotionEvaluator)
