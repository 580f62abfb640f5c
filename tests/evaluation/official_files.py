"""Synthetic files in the official T2M release formats (``finest.tar``, ``glove/our_vab_*``), written key by key
from the official code's shapes (Guo et al.'s modules at HumanML3D widths), not from our modules."""
from __future__ import annotations

import pickle

import numpy as np
import torch

WORDS = ["sos", "eos", "unk", "a", "person", "walk", "left", "slowly", "chair"]


def _gru_keys(prefix, inp, hid):
    out = {}
    for suffix in ("", "_reverse"):
        out.update({f"{prefix}weight_ih_l0{suffix}": (3 * hid, inp), f"{prefix}weight_hh_l0{suffix}": (3 * hid, hid),
                    f"{prefix}bias_ih_l0{suffix}": (3 * hid,), f"{prefix}bias_hh_l0{suffix}": (3 * hid,)})
    return out


def _head_keys(hid, out):
    return {"output_net.0.weight": (hid, 2 * hid), "output_net.0.bias": (hid,), "output_net.1.weight": (hid,),
            "output_net.1.bias": (hid,), "output_net.3.weight": (out, hid), "output_net.3.bias": (out,)}


OFFICIAL_SHAPES = {
    "movement_encoder": {"main.0.weight": (512, 259, 4), "main.0.bias": (512,), "main.3.weight": (512, 512, 4),
                         "main.3.bias": (512,), "out_net.weight": (512, 512), "out_net.bias": (512,)},
    "text_encoder": {"hidden": (2, 1, 512), "pos_emb.weight": (300, 15), "pos_emb.bias": (300,),
                     "input_emb.weight": (512, 300), "input_emb.bias": (512,), **_gru_keys("gru.", 512, 512),
                     **_head_keys(512, 512)},
    "motion_encoder": {"hidden": (2, 1, 1024), "input_emb.weight": (1024, 512), "input_emb.bias": (1024,),
                       **_gru_keys("gru.", 1024, 1024), **_head_keys(1024, 512)},
}


def write_official_checkpoint(path, seed=0):
    """Random tensors in the official layout, with the optimizer states and counters the release also holds."""
    g = torch.Generator().manual_seed(seed)
    state = {name: {k: 0.05 * torch.randn(shape, generator=g) for k, shape in keys.items()}
             for name, keys in OFFICIAL_SHAPES.items()}
    for name in ("text_encoder", "motion_encoder"):
        state[name]["output_net.1.weight"] += 1.0  # LayerNorm gains near 1, as trained
    opt = {"state": {}, "param_groups": [{"lr": 1e-4, "betas": (0.9, 0.999), "params": [0, 1, 2]}]}
    torch.save({**state, "text_enc_opt": opt, "motion_enc_opt": opt, "epoch": 12, "iter": 3456}, path)
    return {name: {k: v.double().numpy() for k, v in sub.items()} for name, sub in state.items()}


def write_glove(folder, words=WORDS, dim=300, seed=0):
    """The three files of the official glove/ folder: (N, dim) float array, list of words, word -> row."""
    folder.mkdir(parents=True, exist_ok=True)
    vectors = np.random.default_rng(seed).standard_normal((len(words), dim)).astype(np.float32)
    order = np.random.default_rng(seed + 1).permutation(len(words))  # rows need not follow the word list
    np.save(folder / "our_vab_data.npy", vectors)
    with open(folder / "our_vab_words.pkl", "wb") as fh:
        pickle.dump(list(words), fh)
    with open(folder / "our_vab_idx.pkl", "wb") as fh:
        pickle.dump({w: int(order[i]) for i, w in enumerate(words)}, fh)
    return vectors, {w: int(order[i]) for i, w in enumerate(words)}
