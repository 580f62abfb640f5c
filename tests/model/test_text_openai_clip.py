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

from simdiff.errors import MissingAssetError
from simdiff.text import CLIPTextEncoder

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
