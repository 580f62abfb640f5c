"""The T2M architecture against a synthetic checkpoint in the official ``finest.tar`` layout.

The checkpoint is written here key by key with the official shapes (Guo et al.'s modules at HumanML3D widths),
not from our modules, and the loaded encoders are checked against a numpy forward pass written from the paper's
description (convolutions, GRU equations, LayerNorm), so a renamed, reshaped or reordered layer fails.
"""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from simdiff.errors import CheckpointError, MissingAssetError
from simdiff.evaluation.t2m import EvaluatorConfig, T2MEncoders, load_encoders, save_encoders

from .official_files import OFFICIAL_SHAPES


# ------------------------------------------------------------------------------- numpy reference forward
def _leaky(x):
    return np.where(x > 0, x, 0.2 * x)


def _conv1d_k4s2p1(x, w, b):  # x (C, T), w (O, C, 4)
    xp = np.pad(x, ((0, 0), (1, 1)))
    steps = (x.shape[1] + 2 - 4) // 2 + 1
    return np.stack([np.einsum("ock,ck->o", w, xp[:, 2 * t: 2 * t + 4]) for t in range(steps)], 1) \
        + b[:, None]


def _gru_last(xs, p, h0, suffix):  # xs (L, in): PyTorch gate order r, z, n
    wi, wh = p[f"gru.weight_ih_l0{suffix}"], p[f"gru.weight_hh_l0{suffix}"]
    bi, bh = p[f"gru.bias_ih_l0{suffix}"], p[f"gru.bias_hh_l0{suffix}"]
    sig = lambda v: 1 / (1 + np.exp(-v))  # noqa: E731
    h = h0
    for x in xs:
        gi, gh = wi @ x + bi, wh @ h + bh
        H = len(h)
        r, z = sig(gi[:H] + gh[:H]), sig(gi[H:2 * H] + gh[H:2 * H])
        n = np.tanh(gi[2 * H:] + r * gh[2 * H:])
        h = (1 - z) * n + z * h
    return h


def _bigru_co(xs, p):  # xs (L, in) valid steps only
    emb = xs @ p["input_emb.weight"].T + p["input_emb.bias"]
    last = np.concatenate([_gru_last(emb, p, p["hidden"][0, 0], ""), _gru_last(emb[::-1], p, p["hidden"][1, 0], "_reverse")])
    h = last @ p["output_net.0.weight"].T + p["output_net.0.bias"]
    h = (h - h.mean()) / np.sqrt(h.var() + 1e-5) * p["output_net.1.weight"] + p["output_net.1.bias"]
    return _leaky(h) @ p["output_net.3.weight"].T + p["output_net.3.bias"]


def _reference_motion(motion, length, ref):  # motion (T, 263) padded
    mv = ref["movement_encoder"]
    h = _leaky(_conv1d_k4s2p1(motion[:, :259].T, mv["main.0.weight"], mv["main.0.bias"]))
    h = _leaky(_conv1d_k4s2p1(h, mv["main.3.weight"], mv["main.3.bias"])).T
    movements = h @ mv["out_net.weight"].T + mv["out_net.bias"]
    return _bigru_co(movements[: length // 4], ref["motion_encoder"])


def _reference_text(words, pos, n, ref):
    p = ref["text_encoder"]
    return _bigru_co((words + pos @ p["pos_emb.weight"].T + p["pos_emb.bias"])[:n], p)


# ------------------------------------------------------------------------------------------------- tests
def test_official_checkpoint_loads_with_official_widths(official_checkpoint):
    path, _ = official_checkpoint
    model = load_encoders(path)
    assert model.config == EvaluatorConfig()  # widths read off the tensors are the official defaults
    assert not model.training
    assert set(model.state_dict()) == {f"{n}.{k}" for n, keys in OFFICIAL_SHAPES.items() for k in keys}


def test_loaded_encoders_match_numpy_reference(official_checkpoint):
    path, ref = official_checkpoint
    model = load_encoders(path)
    rng = np.random.default_rng(0)
    lengths = [44, 64]  # ascending on purpose: the official code sorts by length, ours must not need to
    motions = np.zeros((2, 64, 263))
    for i, n in enumerate(lengths):
        motions[i, :n] = rng.standard_normal((n, 263))
    with torch.no_grad():
        got = model.encode_motion(torch.tensor(motions, dtype=torch.float32), torch.tensor(lengths)).double().numpy()
    for i, n in enumerate(lengths):
        np.testing.assert_allclose(got[i], _reference_motion(motions[i], n, ref), rtol=1e-3, atol=1e-4)

    words, pos = rng.standard_normal((2, 22, 300)) * 0.4, np.eye(15)[rng.integers(0, 15, (2, 22))]
    counts = [7, 22]
    with torch.no_grad():
        got = model.encode_text(torch.tensor(words, dtype=torch.float32), torch.tensor(pos, dtype=torch.float32),
                                torch.tensor(counts)).double().numpy()
    for i, n in enumerate(counts):
        np.testing.assert_allclose(got[i], _reference_text(words[i], pos[i], n, ref), rtol=1e-3, atol=1e-4)


def test_padding_beyond_length_does_not_matter():
    model = T2MEncoders(EvaluatorConfig(dim_movement_enc_hidden=16, dim_movement_latent=16, dim_motion_hidden=16,
                                        dim_text_hidden=16, dim_coemb_hidden=8)).eval()
    x = torch.randn(1, 196, 263)
    y = x.clone()
    y[:, 120:] = 0.0
    with torch.no_grad():
        # The GRU stops at length // 4 = 25 units = 100 frames; the convolutions see at most 3 frames further.
        assert torch.allclose(model.encode_motion(x, torch.tensor([100])), model.encode_motion(y, torch.tensor([100])))


def test_save_roundtrip_half_precision_and_config_beside(tmp_path):
    cfg = EvaluatorConfig(dim_movement_enc_hidden=24, dim_movement_latent=16, dim_motion_hidden=32,
                          dim_text_hidden=20, dim_coemb_hidden=12)
    model = T2MEncoders(cfg).eval()
    save_encoders(model, tmp_path / "finest.tar", half=True, epoch=1, iter=5)
    loaded = load_encoders(tmp_path / "finest.tar")
    assert loaded.config == cfg
    for (k, a), b in zip(model.state_dict().items(), loaded.state_dict().values()):
        torch.testing.assert_close(a, b, atol=2e-3, rtol=1e-3, msg=k)
    # A config.json beside the checkpoint that disagrees with its shapes is refused, naming the field.
    (tmp_path / "config.json").write_text(json.dumps({"evaluator": {**cfg.to_dict(), "dim_motion_hidden": 64}}))
    with pytest.raises(CheckpointError, match="dim_motion_hidden"):
        load_encoders(tmp_path / "finest.tar")


def test_bad_checkpoints_are_named(tmp_path):
    with pytest.raises(MissingAssetError, match="finest.tar"):
        load_encoders(tmp_path / "finest.tar")
    (tmp_path / "junk.tar").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="junk.tar"):
        load_encoders(tmp_path / "junk.tar")
    torch.save({"movement_encoder": {}}, tmp_path / "partial.tar")
    with pytest.raises(CheckpointError, match="official layout"):
        load_encoders(tmp_path / "partial.tar")
