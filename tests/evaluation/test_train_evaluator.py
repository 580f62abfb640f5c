"""Training the evaluator: stats convention, loss, learning on a tiny captioned library, resume, entry point."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from simdiff.evaluation import train_evaluator as te
from simdiff.evaluation.evaluator import EvaluatorFiles, load_evaluator
from simdiff.evaluation.t2m import EvaluatorConfig
from simdiff.evaluation.t2m_dataset import CaptionedMotions

TINY = EvaluatorConfig(dim_movement_enc_hidden=32, dim_movement_latent=32, dim_motion_hidden=32,
                       dim_text_hidden=32, dim_coemb_hidden=16)
GROUPS = [(0, 1), (1, 3), (3, 4), (4, 67), (67, 193), (193, 259), (259, 263)]


def test_evaluator_stats_follow_the_t2m_convention():
    rng = np.random.default_rng(0)
    clips = [rng.standard_normal((n, 263)) * rng.uniform(0.1, 3, 263) + rng.standard_normal(263) for n in (50, 70)]
    mean, std = te.evaluator_stats(clips)
    frames = np.concatenate(clips)
    np.testing.assert_allclose(mean, frames.mean(0), rtol=1e-5, atol=1e-5)
    per_dim = frames.std(0)
    for a, b in GROUPS:  # group-averaged std; root groups and foot contacts 25x smaller
        expected = per_dim[a:b].mean() / (25.0 if a < 4 or a == 259 else 1.0)
        np.testing.assert_allclose(std[a:b], expected, rtol=1e-4)


def test_contrastive_loss_hand_values():
    a, b = torch.zeros(1, 2), torch.tensor([[3.0, 4.0]])  # distance 5
    assert te.contrastive_loss(a, b, False, 10.0).item() == pytest.approx(25.0)  # d^2
    assert te.contrastive_loss(a, b, True, 10.0).item() == pytest.approx(25.0)  # (10 - 5)^2
    assert te.contrastive_loss(a, b, True, 4.0).item() == 0.0  # already beyond the margin


def test_training_learns_to_match_captions_and_writes_a_loadable_evaluator(tiny_library, tmp_path):
    out = tmp_path / "evaluator"
    config = te.TrainConfig(evaluator=TINY, max_steps=60, eval_every=20)
    card = te.train_evaluator(tiny_library, out, config, replications=2)
    real = card["real_test_vs_itself"]
    # Eight actions in batches of 32: chance top-3 is 3/32; perfect action matching gives about 3/4.
    assert real["top3"]["mean"] > 0.3
    assert card["curve"][-1]["val_top3"] >= card["curve"][0]["val_top3"]
    assert not (out / "train_state.pt").exists()
    assert json.loads((out / "config.json").read_text())["evaluator"] == TINY.to_dict()
    assert "| top3 |" in (out / "CARD.md").read_text()
    ev = load_evaluator(EvaluatorFiles.in_folder(out))
    assert ev.config == TINY
    # Written stats are the training split's, in the t2m convention.
    train = CaptionedMotions(tiny_library, "train")
    np.testing.assert_allclose(ev.std, te.evaluator_stats([e.motion for e in train.entries])[1], rtol=1e-6)


def test_interrupted_training_resumes_where_it_stopped(tiny_library, tmp_path, monkeypatch):
    config = te.TrainConfig(evaluator=TINY, max_steps=12, eval_every=6)
    straight = te.train_evaluator(tiny_library, tmp_path / "a", config, replications=1)

    calls = {"n": 0}
    real_loss = te._batch_loss

    def interrupted(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 9:  # after the step-6 checkpoint
            raise KeyboardInterrupt
        return real_loss(*args, **kwargs)

    monkeypatch.setattr(te, "_batch_loss", interrupted)
    with pytest.raises(KeyboardInterrupt):
        te.train_evaluator(tiny_library, tmp_path / "b", config, replications=1)
    assert (tmp_path / "b" / "train_state.pt").is_file()
    monkeypatch.setattr(te, "_batch_loss", real_loss)
    resumed = te.train_evaluator(tiny_library, tmp_path / "b", config, replications=1)
    assert [c["loss"] for c in resumed["curve"]] == pytest.approx([c["loss"] for c in straight["curve"]], rel=1e-5)
    a = torch.load(tmp_path / "a" / "finest.tar", weights_only=True)
    b = torch.load(tmp_path / "b" / "finest.tar", weights_only=True)
    for key in ("movement_encoder", "text_encoder", "motion_encoder"):
        for name in a[key]:
            torch.testing.assert_close(a[key][name], b[key][name], msg=f"{key}.{name}")


def test_module_entry_point(tiny_library, tmp_path):
    assert te.main(["--dataset", str(tiny_library), "--out", str(tmp_path / "e"), "--steps", "2",
                    "--eval-every", "1", "--replications", "1"]) == 0
    assert (tmp_path / "e" / "finest.tar").is_file() and (tmp_path / "e" / "glove" / "our_vab_data.npy").is_file()
