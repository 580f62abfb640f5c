"""Fixtures of tests/model: tiny network configs and a tiny HumanML3D-format dataset written by the test."""
from __future__ import annotations

import json
import string
from pathlib import Path

import numpy as np
import pytest
import torch

from simdiff.data import folder
from simdiff.model import AdapterConfig, BackboneConfig, MDMBackbone, SimDiffModel

TINY = BackboneConfig(latent_dim=32, ff_size=64, num_layers=2, num_heads=2, text_encoder="all-minilm-l6-v2",
                      text_dim=384, pos_embed_max_len=1000)
TINY_ADAPTERS = AdapterConfig()


def randomize_adapters(model: SimDiffModel, seed: int = 0, scale: float = 0.2) -> SimDiffModel:
    """Give every W_up non-zero weights, as training would (a fresh model has them at zero)."""
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for layer in model.adapters.layers:
            for adapter in layer.values():
                adapter.up.weight.copy_(torch.randn(adapter.up.weight.shape, generator=gen) * scale)
                adapter.up.bias.copy_(torch.randn(adapter.up.bias.shape, generator=gen) * scale)
    return model


def tiny_model(adapters: bool = True, seed: int = 0, **adapter_kw) -> SimDiffModel:
    torch.manual_seed(seed)
    return SimDiffModel(TINY, AdapterConfig(**adapter_kw) if adapters else None).eval()


def write_dataset(root: Path, clips: dict[str, tuple[np.ndarray, str]], phi: dict[str, tuple] | None = None) -> Path:
    """clips: id -> ((T,263) raw features, caption). Stats are computed from the clips."""
    for clip_id, (feats, caption) in clips.items():
        folder.write_npy(root / folder.FEATURES_DIR / f"{clip_id}.npy", feats)
        folder.write_captions(root / folder.TEXTS_DIR / f"{clip_id}.txt",
                              [folder.Caption(caption, tuple(f"{w}/OTHER" for w in caption.split()))])
        if phi is not None:
            g, wx, wy = phi[clip_id]
            folder.write_json(root / folder.PHI_DIR / f"{clip_id}.json", {"gravity": g, "wind": [wx, wy]})
    allf = np.concatenate([f for f, _ in clips.values()])
    folder.write_npy(root / "Mean.npy", allf.mean(0))
    folder.write_npy(root / "Std.npy", allf.std(0) + 0.1)
    folder.write_split(root, "train", list(clips))
    return root


def smooth_clip(frames: int, seed: int) -> np.ndarray:
    """A smooth random (T,263) feature sequence (sums of a few sinusoids per channel)."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames)[:, None] / 20.0
    freq = rng.uniform(0.2, 1.5, size=(1, 263))
    phase = rng.uniform(0, 2 * np.pi, size=(1, 263))
    return (rng.normal(size=(1, 263)) + np.sin(2 * np.pi * freq * t + phase)).astype(np.float32)


@pytest.fixture
def tiny_dataset(tmp_path: Path) -> Path:
    clips = {f"c{i}": (smooth_clip(48 + 8 * i, i), cap) for i, cap in
             enumerate(["a person walks forward", "a person jumps up", "a person turns around"])}
    return write_dataset(tmp_path / "data", clips)


@pytest.fixture
def tiny_phi_dataset(tmp_path: Path) -> Path:
    clips = {f"c{i}": (smooth_clip(48 + 8 * i, i), cap) for i, cap in
             enumerate(["a person walks forward", "a person jumps up", "a person turns around"])}
    phi = {"c0": (-9.81, 0.0, 0.0), "c1": (-3.0, 0.0, 0.0), "c2": (-9.81, 5.0, 0.0)}
    return write_dataset(tmp_path / "phidata", clips, phi)


def write_clip_folder(root: Path) -> Path:
    """A CLIP text tower in the Hugging Face layout of a user's ViT-B/32 folder: random, tiny width, the real
    projection_dim 512, and a real CLIP tokenizer over a character vocabulary (one token per letter)."""
    from transformers import CLIPTextConfig, CLIPTextModelWithProjection, CLIPTokenizer

    vocab = {"<|startoftext|>": 0, "<|endoftext|>": 1}
    for c in string.ascii_lowercase + string.digits + ".,!?'":
        vocab[c] = len(vocab)
        vocab[c + "</w>"] = len(vocab)
    CLIPTokenizer(vocab=vocab, merges=[]).save_pretrained(root)
    config = CLIPTextConfig(vocab_size=len(vocab), hidden_size=32, intermediate_size=64, num_hidden_layers=2,
                            num_attention_heads=2, max_position_embeddings=77, projection_dim=512,
                            bos_token_id=0, eos_token_id=1, pad_token_id=1)
    torch.manual_seed(0)
    CLIPTextModelWithProjection(config).save_pretrained(root)
    return root


SMALL_ARGS = {"arch": "trans_enc", "latent_dim": 64, "layers": 2, "dataset": "humanml", "cond_mask_prob": 0.1,
              "noise_schedule": "cosine", "diffusion_steps": 1000, "sigma_small": True, "clip_version": "ViT-B/32",
              "text_encoder_type": "clip", "pos_embed_max_len": 5000, "mask_frames": False,
              # keys MDM writes that do not shape the network
              "lr": 0.0001, "batch_size": 64, "save_dir": "save/humanml_trans_enc_512", "emb_trans_dec": False}


def write_official(tmp_path, args=SMALL_ARGS, wrap=None, extra=None, drop=(), seed=0):
    """An MDM-style checkpoint: state_dict of a backbone built from ``args`` (+ CLIP junk), args.json beside it."""
    torch.manual_seed(seed)
    cfg = BackboneConfig(latent_dim=args.get("latent_dim", 512), num_layers=args.get("layers", 8))
    model = MDMBackbone(cfg)
    sd = dict(model.state_dict())
    sd["clip_model.positional_embedding"] = torch.zeros(77, 512)  # older files kept the CLIP weights
    for key in drop:
        sd.pop(key)
    sd.update(extra or {})
    path = tmp_path / "model000475000.pt"
    torch.save(wrap(sd) if wrap else sd, path)
    (tmp_path / "args.json").write_text(json.dumps(args))
    return path, model.eval()
