"""CLIP from OpenAI's ``ViT-B-32.pt``: a tiny random text tower written in OpenAI's key layout (as the TorchScript
archive the ``clip`` package ships and as a plain state dict) with a tiny BPE tokenizer beside it. The converted
encoder must give OpenAI's ``encode_text`` (written out below from OpenAI's model code, independently of
transformers) and the same embedding as the Hugging Face folder path given the same weights."""
from __future__ import annotations

import json
import string

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from simdiff.errors import ConfigError, MissingAssetError
from simdiff.text import CLIP, MINILM, CLIPTextEncoder, load_text_encoder

WIDTH, LAYERS, CONTEXT, EMBED = 128, 2, 77, 512  # heads = WIDTH // 64 = 2
PROMPTS = ["a person walks forward", "b", "a man jumps up, then sits"]


def tokenizer_files(folder):
    """A character-level BPE vocabulary with one merge; the special tokens last, so the end token has the
    highest id, as in OpenAI's vocabulary (its encode_text pools at argmax(token ids))."""
    tokens = [c + end for c in string.ascii_lowercase + ",.!?'" for end in ("", "</w>")] + ["th"]
    vocab = {t: i for i, t in enumerate(tokens + ["<|startoftext|>", "<|endoftext|>"])}
    (folder / "vocab.json").write_text(json.dumps(vocab))
    (folder / "merges.txt").write_text("#version: 0.2\nt h\n")
    return vocab


def openai_state_dict(vocab_size: int, seed: int = 0) -> dict[str, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)

    def rnd(*shape, scale=0.1):
        return torch.randn(shape, generator=gen) * scale

    sd = {"token_embedding.weight": rnd(vocab_size, WIDTH), "positional_embedding": rnd(CONTEXT, WIDTH),
          "ln_final.weight": 1 + rnd(WIDTH), "ln_final.bias": rnd(WIDTH), "text_projection": rnd(WIDTH, EMBED),
          "logit_scale": torch.tensor(4.6), "visual.proj": rnd(8, EMBED),
          "visual.transformer.resblocks.0.ln_1.weight": rnd(8)}  # image-tower keys the text encoder ignores
    for i in range(LAYERS):
        p = f"transformer.resblocks.{i}."
        sd.update({p + "attn.in_proj_weight": rnd(3 * WIDTH, WIDTH), p + "attn.in_proj_bias": rnd(3 * WIDTH),
                   p + "attn.out_proj.weight": rnd(WIDTH, WIDTH), p + "attn.out_proj.bias": rnd(WIDTH),
                   p + "ln_1.weight": 1 + rnd(WIDTH), p + "ln_1.bias": rnd(WIDTH),
                   p + "ln_2.weight": 1 + rnd(WIDTH), p + "ln_2.bias": rnd(WIDTH),
                   p + "mlp.c_fc.weight": rnd(4 * WIDTH, WIDTH), p + "mlp.c_fc.bias": rnd(4 * WIDTH),
                   p + "mlp.c_proj.weight": rnd(WIDTH, 4 * WIDTH), p + "mlp.c_proj.bias": rnd(WIDTH)})
    return sd


class _Holder(nn.Module):
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x


class _Root(nn.Module):
    def __init__(self, sd: dict[str, torch.Tensor]) -> None:
        super().__init__()
        for key, value in sd.items():
            *path, leaf = key.split(".")
            module: nn.Module = self
            for name in path:
                if not hasattr(module, name):
                    module.add_module(name, _Holder())
                module = getattr(module, name)
            module.register_parameter(leaf, nn.Parameter(value.clone()))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x @ self.text_projection.t()


def reference_encode_text(sd: dict[str, torch.Tensor], ids: torch.Tensor) -> torch.Tensor:
    """OpenAI CLIP's ``encode_text``: causal pre-norm blocks with QuickGELU, pooled at the end token."""
    heads, length = WIDTH // 64, ids.shape[1]
    x = sd["token_embedding.weight"][ids] + sd["positional_embedding"][:length]
    causal = torch.full((length, length), float("-inf")).triu(1)
    for i in range(LAYERS):
        p = f"transformer.resblocks.{i}."
        h = F.layer_norm(x, (WIDTH,), sd[p + "ln_1.weight"], sd[p + "ln_1.bias"], 1e-5)
        q, k, v = (h @ sd[p + "attn.in_proj_weight"].t() + sd[p + "attn.in_proj_bias"]).chunk(3, dim=-1)
        q, k, v = (t.reshape(len(ids), length, heads, 64).transpose(1, 2) for t in (q, k, v))
        att = ((q @ k.transpose(-1, -2)) / 8.0 + causal).softmax(-1) @ v
        att = att.transpose(1, 2).reshape(len(ids), length, WIDTH)
        x = x + att @ sd[p + "attn.out_proj.weight"].t() + sd[p + "attn.out_proj.bias"]
        h = F.layer_norm(x, (WIDTH,), sd[p + "ln_2.weight"], sd[p + "ln_2.bias"], 1e-5)
        h = h @ sd[p + "mlp.c_fc.weight"].t() + sd[p + "mlp.c_fc.bias"]
        h = h * torch.sigmoid(1.702 * h)
        x = x + h @ sd[p + "mlp.c_proj.weight"].t() + sd[p + "mlp.c_proj.bias"]
    x = F.layer_norm(x, (WIDTH,), sd["ln_final.weight"], sd["ln_final.bias"], 1e-5)
    return x[torch.arange(len(ids)), ids.argmax(dim=-1)] @ sd["text_projection"]


@pytest.fixture(scope="module")
def openai_files(tmp_path_factory):
    root = tmp_path_factory.mktemp("openai-clip")
    vocab = tokenizer_files(root)
    sd = openai_state_dict(len(vocab))
    torch.jit.save(torch.jit.script(_Root(sd)), root / "ViT-B-32.pt")
    torch.save(sd, root / "plain_state_dict.pt")
    return root, sd, vocab


@pytest.mark.parametrize("file", ["ViT-B-32.pt", "plain_state_dict.pt"])
def test_openai_file_gives_openai_encode_text(openai_files, file):
    root, sd, vocab = openai_files
    enc = CLIPTextEncoder(root / file)
    assert enc.dim == EMBED and enc._model.config.num_attention_heads == 2
    got = enc.encode(PROMPTS)
    for prompt, emb in zip(PROMPTS, got):  # one prompt at a time, so no padding enters the reference
        ids = torch.tensor([enc._tokenizer(prompt)["input_ids"]])
        assert ids[0, 0] == vocab["<|startoftext|>"] and ids[0, -1] == vocab["<|endoftext|>"]
        torch.testing.assert_close(emb, reference_encode_text(sd, ids)[0], rtol=1e-4, atol=1e-5)
    assert vocab["th"] in enc._tokenizer("the")["input_ids"]  # the merges file is read


def test_openai_file_and_hugging_face_folder_agree(openai_files, tmp_path):
    root, _, _ = openai_files
    enc = CLIPTextEncoder(root / "ViT-B-32.pt")
    enc._model.save_pretrained(tmp_path)
    enc._tokenizer.save_pretrained(tmp_path)
    torch.testing.assert_close(CLIPTextEncoder(tmp_path).encode(PROMPTS), enc.encode(PROMPTS), rtol=0, atol=0)


def test_tokenizer_folder_argument_and_missing_tokenizer(openai_files, tmp_path):
    root, _, _ = openai_files
    weights = tmp_path / "ViT-B-32.pt"
    weights.write_bytes((root / "ViT-B-32.pt").read_bytes())
    with pytest.raises(MissingAssetError, match=r"vocab\.json, merges\.txt not found.*tokenizer_path"):
        CLIPTextEncoder(weights)
    (tmp_path / "merges.txt").write_text("#version: 0.2\n")
    with pytest.raises(MissingAssetError, match=r"not its BPE tokenizer: vocab\.json not found"):
        CLIPTextEncoder(weights)
    torch.testing.assert_close(CLIPTextEncoder(weights, tokenizer_path=root).encode(PROMPTS),
                               CLIPTextEncoder(root / "ViT-B-32.pt").encode(PROMPTS))


def test_missing_openai_file_is_a_missing_asset_error(tmp_path):
    with pytest.raises(MissingAssetError, match=r"no OpenAI CLIP file.*ViT-B-32\.pt"):
        CLIPTextEncoder(tmp_path / "ViT-B-32.pt")


@pytest.fixture
def split_files(openai_files, tmp_path):
    """OpenAI's file alone in one folder, its tokenizer files in another (as a user's cache and a HF download)."""
    root, _, _ = openai_files
    (tmp_path / "weights").mkdir()
    weights = tmp_path / "weights" / "ViT-B-32.pt"
    weights.write_bytes((root / "ViT-B-32.pt").read_bytes())
    tokenizer = tmp_path / "clip-tokenizer"
    tokenizer.mkdir()
    tokenizer_files(tokenizer)
    return weights, tokenizer


def test_load_text_encoder_passes_a_tokenizer_folder_apart_from_the_weights(openai_files, split_files, monkeypatch):
    root, sd, _ = openai_files
    weights, tokenizer = split_files
    monkeypatch.delenv("SIMDIFF_CLIP_TOKENIZER_PATH", raising=False)
    with pytest.raises(MissingAssetError, match=r"vocab\.json, merges\.txt not found in .*weights.*tokenizer_path"):
        load_text_encoder(CLIP, weights)
    enc = load_text_encoder(CLIP, weights, tokenizer_path=tokenizer)
    ids = torch.tensor([enc._tokenizer(PROMPTS[0])["input_ids"]])
    torch.testing.assert_close(enc.encode(PROMPTS[:1])[0], reference_encode_text(sd, ids)[0], rtol=1e-4, atol=1e-5)
    # the tokenizer folder is part of the cache key: the same folder (however spelled) shares the instance
    assert load_text_encoder(CLIP, str(weights), tokenizer_path=str(tokenizer / ".." / tokenizer.name)) is enc
    other = load_text_encoder(CLIP, weights, tokenizer_path=root)
    assert other is not enc
    torch.testing.assert_close(other.encode(PROMPTS), enc.encode(PROMPTS))
    monkeypatch.setenv("SIMDIFF_CLIP_TOKENIZER_PATH", str(tokenizer))
    assert load_text_encoder(CLIP, weights) is enc  # the environment variable names the same folder


def test_missing_tokenizer_folder_or_file_names_what_is_missing(split_files, tmp_path, monkeypatch):
    weights, tokenizer = split_files
    monkeypatch.delenv("SIMDIFF_CLIP_TOKENIZER_PATH", raising=False)
    with pytest.raises(MissingAssetError, match=r"tokenizer_path .*absent is not a folder.*vocab\.json and merges"):
        load_text_encoder(CLIP, weights, tokenizer_path=tmp_path / "absent")
    (tokenizer / "merges.txt").unlink()
    with pytest.raises(MissingAssetError, match=r"merges\.txt not found in the tokenizer folder .*clip-tokenizer"):
        load_text_encoder(CLIP, weights, tokenizer_path=tokenizer)
    with pytest.raises(ConfigError, match=r"tokenizer_path: only the clip-vit-b32"):
        load_text_encoder(MINILM, tokenizer_path=tokenizer)


def test_load_model_threads_the_tokenizer_folder_to_sampling(split_files, tmp_path, monkeypatch):
    """An official MDM file sampled with OpenAI's ViT-B-32.pt and its tokenizer in another folder."""
    import numpy as np

    from simdiff.generation import generate, load_model
    from tests.model.conftest import write_official

    weights, tokenizer = split_files
    monkeypatch.delenv("SIMDIFF_CLIP_TOKENIZER_PATH", raising=False)
    (tmp_path / "mdm").mkdir()
    path, _ = write_official(tmp_path / "mdm")
    stats = tmp_path / "stats"
    stats.mkdir()
    np.save(stats / "Mean.npy", np.zeros(263, np.float32))
    np.save(stats / "Std.npy", np.ones(263, np.float32))
    without = load_model(path, stats_dir=stats, text_encoder_path=weights)
    with pytest.raises(MissingAssetError, match=r"vocab\.json, merges\.txt not found"):
        generate("a person walks", model=without, seconds=0.5, sampler="ddim:2")
    loaded = load_model(path, stats_dir=stats, text_encoder_path=weights, tokenizer_path=tokenizer)
    assert loaded is not without and loaded.tokenizer_path == str(tokenizer)
    assert loaded.text_encoder is load_text_encoder(CLIP, weights, tokenizer_path=tokenizer)
    [m] = generate("a person walks", model=loaded, seconds=0.5, sampler="ddim:2")
    assert m.num_frames == 10 and np.isfinite(m.joints).all()


def test_train_cli_passes_the_tokenizer_folder(split_files, tiny_dataset, tmp_path, monkeypatch, capsys):
    """simdiff-train on a CLIP-conditioned tiny backbone with OpenAI's file and a separate tokenizer folder."""
    from simdiff.cli.train import main
    from simdiff.model.checkpoint import load_checkpoint

    weights, tokenizer = split_files
    monkeypatch.delenv("SIMDIFF_CLIP_TOKENIZER_PATH", raising=False)
    tiny = ["--data", str(tiny_dataset), "--steps", "1", "--batch-size", "2", "--min-frames", "20",
            "--latent-dim", "32", "--layers", "1", "--ff-size", "64", "--heads", "2", "--diffusion-steps", "10",
            "--text-encoder", "clip-vit-b32", "--clip-path", str(weights)]
    assert main([*tiny, "--out", str(tmp_path / "no-tokenizer")]) == 2
    assert "merges.txt not found" in capsys.readouterr().err
    assert main([*tiny, "--out", str(tmp_path / "run"), "--clip-tokenizer-path", str(tokenizer)]) == 0
    ckpt = load_checkpoint(tmp_path / "run" / "model.pt")
    assert ckpt.text_encoder == "clip-vit-b32" and ckpt.config.backbone.text_dim == EMBED
