"""The MDM backbone: official state-dict layout, the written-out encoder layer, conditioning, padding mask."""
from __future__ import annotations

import pytest
import torch

from simdiff.errors import ConfigError
from simdiff.model import BackboneConfig, MDMBackbone, SimDiffModel
from tests.conftest import shared_path
from tests.model.conftest import TINY


def reference_layout() -> dict[str, tuple[int, ...]]:
    lines = shared_path("reference", "mdm_humanml_state_dict.txt").read_text().splitlines()
    rows = [ln.split() for ln in lines if ln.strip() and not ln.startswith("#")]
    return {name: tuple(int(n) for n in shape.split("x")) for name, shape in rows}


def test_official_config_state_dict_equals_reference_file():
    ref = reference_layout()
    model = MDMBackbone(BackboneConfig())
    got = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    assert got == ref
    assert list(got) == list(ref)  # same order too
    trainable = sum(p.numel() for p in model.parameters())
    assert 17.8e6 < trainable < 18.0e6  # FACTS.md: ~17.9M


def test_simdiff_backbone_state_dict_stays_official_and_adapters_live_outside():
    ref = reference_layout()
    from simdiff.model import AdapterConfig

    model = SimDiffModel(BackboneConfig(), AdapterConfig())
    assert {k: tuple(v.shape) for k, v in model.backbone.state_dict().items()} == ref
    adapter_keys = [k for k in model.state_dict() if not k.startswith("backbone.")]
    assert adapter_keys and all(k.startswith("adapters.") for k in adapter_keys)
    assert not any("seqTransEncoder" in k for k in adapter_keys)
    assert model.adapters.num_adapters == 16
    assert model.adapters.layers[0]["attn"].down.out_features == 256  # bottleneck d/2


def test_written_out_layers_match_torch_transformer_encoder():
    model = MDMBackbone(TINY).eval()
    x = torch.randn(3, 263, 1, 17)
    t = torch.tensor([0, 10, 999])
    text = torch.randn(3, TINY.text_dim)
    with torch.no_grad():
        ours = model(x, t, text)
        seq = model.embed(x, t, text)
        theirs = model.output_process(model.seqTransEncoder(seq)[1:])
    assert ours.shape == x.shape
    torch.testing.assert_close(ours, theirs, rtol=1e-5, atol=1e-5)


def test_condition_token_uses_text_and_timestep_and_null_text_is_zero():
    model = MDMBackbone(TINY).eval()
    x = torch.randn(2, 263, 1, 12)
    t = torch.tensor([5, 5])
    text = torch.randn(2, TINY.text_dim)
    with torch.no_grad():
        base = model(x, t, text)
        other_text = model(x, t, text.flip(0))
        other_t = model(x, torch.tensor([700, 700]), text)
        dropped = model(x, t, text, text_drop=torch.tensor([True, False]))
        zero = model(x, t, torch.cat([torch.zeros(1, TINY.text_dim), text[1:]]))
    assert not torch.allclose(base, other_text)
    assert not torch.allclose(base, other_t)
    torch.testing.assert_close(dropped, zero, rtol=0, atol=0)
    torch.testing.assert_close(dropped[1], base[1], rtol=0, atol=0)


def test_training_mode_drops_text_at_cond_mask_prob():
    model = MDMBackbone(TINY).train()
    torch.manual_seed(0)
    text = torch.ones(20000, TINY.text_dim)
    kept = (model.mask_text(text).abs().sum(1) > 0).float().mean()
    assert abs(float(kept) - 0.9) < 0.01


def test_padding_mask_off_by_default_and_isolates_padding_when_on():
    x = torch.randn(1, 263, 1, 20)
    x_other_pad = x.clone()
    x_other_pad[..., 12:] = torch.randn(1, 263, 1, 8)
    mask = torch.zeros(1, 1, 1, 20, dtype=torch.bool)
    mask[..., :12] = True
    t, text = torch.tensor([50]), torch.randn(1, TINY.text_dim)
    torch.manual_seed(0)
    plain = MDMBackbone(TINY).eval()
    assert not plain.config.mask_frames
    masked = MDMBackbone(BackboneConfig(**{**TINY.to_dict(), "mask_frames": True})).eval()
    masked.load_state_dict(plain.state_dict())
    with torch.no_grad():
        # off: the padded frames influence the valid ones (full attention, as in the paper's model)
        assert not torch.allclose(plain(x, t, text, frame_mask=mask)[..., :12],
                                  plain(x_other_pad, t, text, frame_mask=mask)[..., :12])
        a = masked(x, t, text, frame_mask=mask)[..., :12]
        b = masked(x_other_pad, t, text, frame_mask=mask)[..., :12]
    torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("bad, field", [({"latent_dim": 30, "num_heads": 4}, "latent_dim"),
                                        ({"activation": "tanh"}, "activation"),
                                        ({"text_encoder": "clip-vit-b32", "text_dim": 384}, "text_dim"),
                                        ({"num_layers": 0}, "num_layers"),
                                        ({"dropout": 1.5}, "dropout")])
def test_bad_backbone_config_names_the_field(bad, field):
    with pytest.raises(ConfigError, match=field):
        BackboneConfig(**bad)
    with pytest.raises(ConfigError, match="unknown keys"):
        BackboneConfig.from_dict({"latent_dim": 64, "no_such_key": 1})
