"""Text encoders: the bundled MiniLM (real weights, offline) and CLIP from a local folder (a tiny random CLIP
text tower with a real tokenizer, written here in the Hugging Face layout a user's ViT-B/32 folder has)."""
from __future__ import annotations

import shutil
import string

import pytest
import torch

from simdiff.errors import ConfigError, MissingAssetError
from simdiff.text import CLIP_MAX_TOKENS, CLIPTextEncoder, MiniLMTextEncoder, load_text_encoder
from tests.model.conftest import write_clip_folder


@pytest.fixture(scope="module")
def minilm():
    return load_text_encoder("all-minilm-l6-v2")


def test_minilm_is_offline_384d_unit_length_and_cached(minilm, monkeypatch):
    assert isinstance(minilm, MiniLMTextEncoder) and minilm.dim == 384
    emb = minilm.encode(["a person walks forward", "a person jumps", "a person walks forward"])
    assert emb.shape == (3, 384) and emb.dtype == torch.float32
    torch.testing.assert_close(emb.norm(dim=1), torch.ones(3))
    assert torch.equal(emb[0], emb[2]) and not torch.allclose(emb[0], emb[1])
    # cached: a second call does not reach the network
    monkeypatch.setattr(minilm, "_encode", lambda prompts: pytest.fail(f"re-encoded {prompts}"))
    assert torch.equal(minilm.encode(["a person jumps"])[0], emb[1])
    assert load_text_encoder("all-minilm-l6-v2") is minilm


def test_a_prompts_embedding_does_not_depend_on_the_batch_it_first_came_in():
    prompt = "a person walks forward"
    batched = MiniLMTextEncoder().encode(["someone waves with the left hand, then turns around slowly", prompt])
    alone = MiniLMTextEncoder().encode([prompt])
    assert torch.equal(batched[1], alone[0])  # bit for bit: a run's results must not depend on its order


def test_minilm_similar_prompts_are_closer(minilm):
    walk, stroll, flip = minilm.encode(["a person walks forward", "someone walks ahead", "a person does a backflip"])
    assert walk @ stroll > walk @ flip


def test_bad_prompts_name_the_field(minilm):
    with pytest.raises(ConfigError, match=r"prompts\[1\].*non-empty"):
        minilm.encode(["a person walks", "   "])
    with pytest.raises(ConfigError, match=r"prompts\[0\].*string"):
        minilm.encode([3])
    with pytest.raises(ConfigError, match="text_encoder"):
        load_text_encoder("bert")


def test_minilm_warns_when_truncating(minilm):
    with pytest.warns(UserWarning, match="truncated"):
        minilm.encode(["walk " * 300])


@pytest.fixture(scope="module")
def clip_folder(tmp_path_factory):
    return write_clip_folder(tmp_path_factory.mktemp("clip-vit-base-patch32"))


def test_clip_from_local_folder_gives_512d_and_batch_padding_does_not_matter(clip_folder):
    enc = CLIPTextEncoder(clip_folder)
    assert enc.dim == 512 and enc.max_tokens == CLIP_MAX_TOKENS == 20
    both = enc.encode(["a person walks", "b"])
    enc2 = CLIPTextEncoder(clip_folder)
    alone = enc2.encode(["b"])
    assert both.shape == (2, 512)
    torch.testing.assert_close(both[1], alone[0], rtol=1e-5, atol=1e-5)


def test_clip_truncates_to_20_tokens_with_a_warning(clip_folder):
    enc = CLIPTextEncoder(clip_folder)
    letters = string.ascii_lowercase[:25]  # the test tokenizer makes one token per single-letter word
    long_prompt = " ".join(letters)
    with pytest.warns(UserWarning, match="25 tokens.*takes 20"):
        long = enc.encode([long_prompt])
    first20 = enc.encode([" ".join(letters[:20])])
    torch.testing.assert_close(long, first20, rtol=1e-6, atol=1e-6)
    assert not torch.allclose(first20, enc.encode([" ".join(letters[:19])]))


def test_clip_missing_file_is_a_clear_missing_asset_error(tmp_path, monkeypatch):
    monkeypatch.delenv("SIMDIFF_CLIP_PATH", raising=False)
    with pytest.raises(MissingAssetError, match="CLIP ViT-B/32.*SIMDIFF_CLIP_PATH"):
        CLIPTextEncoder()
    with pytest.raises(MissingAssetError, match="no CLIP model folder"):
        CLIPTextEncoder(tmp_path / "absent")


def test_clip_folder_without_its_tokenizer_takes_a_tokenizer_folder(clip_folder, tmp_path, monkeypatch):
    monkeypatch.delenv("SIMDIFF_CLIP_TOKENIZER_PATH", raising=False)
    weights_only = tmp_path / "clip-weights"
    weights_only.mkdir()
    for name in ("config.json", "model.safetensors"):
        shutil.copy(clip_folder / name, weights_only / name)
    with pytest.raises(MissingAssetError, match=r"not its BPE tokenizer: vocab\.json, merges\.txt not found.*"
                                                r"tokenizer_path.*tokenizer\.json"):
        load_text_encoder("clip-vit-b32", weights_only)
    enc = load_text_encoder("clip-vit-b32", weights_only, tokenizer_path=clip_folder)
    torch.testing.assert_close(enc.encode(["a person walks", "b"]), CLIPTextEncoder(clip_folder).encode(
        ["a person walks", "b"]), rtol=0, atol=0)
