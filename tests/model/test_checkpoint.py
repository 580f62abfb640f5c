"""Checkpoints: official MDM files (synthetic, written here in the official format) and SimDiff's own files."""
from __future__ import annotations

import json
import logging

import pytest
import torch

from simdiff.errors import CheckpointError, ConfigError, MissingAssetError
from simdiff.model import (AdapterConfig, BackboneConfig, MDMBackbone, ModelConfig, SimDiffModel, load_checkpoint,
                           load_mdm_checkpoint, read_mdm_args, save_checkpoint)
from simdiff.model.config import MDM_GUIDANCE
from tests.model.conftest import SMALL_ARGS, TINY, randomize_adapters, tiny_model, write_official

def outputs(model, seed=0):
    gen = torch.Generator().manual_seed(seed)
    x = torch.randn(2, 263, 1, 10, generator=gen)
    return model(x, torch.tensor([1, 900]), torch.randn(2, model.config.text_dim, generator=gen))


def test_official_plain_state_dict_loads_and_reproduces_outputs(tmp_path, caplog):
    path, reference = write_official(tmp_path, drop=("sequence_pos_encoder.pe", "embed_timestep.sequence_pos_encoder.pe"))
    with caplog.at_level(logging.INFO):
        loaded = load_mdm_checkpoint(path)
    assert "ignoring keys" in caplog.text and "batch_size" in caplog.text
    assert loaded.config.latent_dim == 64 and loaded.config.num_layers == 2
    assert loaded.config.ff_size == 1024 and loaded.config.num_heads == 4 and loaded.config.text_encoder == "clip-vit-b32"
    assert not loaded.training
    with torch.no_grad():
        assert torch.equal(outputs(loaded), outputs(reference))


def test_official_ema_file_takes_model_avg_when_asked(tmp_path):
    torch.manual_seed(1)
    avg = MDMBackbone(BackboneConfig(latent_dim=64, num_layers=2)).eval()
    path, raw = write_official(tmp_path, args={**SMALL_ARGS, "use_ema": True},
                               wrap=lambda sd: {"model": sd, "model_avg": avg.state_dict()})
    with torch.no_grad():
        assert torch.equal(outputs(load_mdm_checkpoint(path)), outputs(avg))  # args.json says use_ema
        assert torch.equal(outputs(load_mdm_checkpoint(path, use_ema=False)), outputs(raw))


def test_official_default_configuration_without_args_json(tmp_path):
    model = MDMBackbone(BackboneConfig())
    path = tmp_path / "model.pt"
    torch.save(model.state_dict(), path)
    args = read_mdm_args(path)
    assert args.backbone == BackboneConfig()
    assert args.schedule.num_timesteps == 1000 and args.schedule.noise_schedule == "cosine"
    loaded = load_mdm_checkpoint(path)
    assert {k for k in loaded.state_dict()} == {k for k in model.state_dict()}


@pytest.mark.parametrize("change, message", [
    ({"drop": ("embed_text.weight",)}, "missing 1 key.*embed_text.weight"),
    ({"extra": {"seqTransEncoder.layers.9.norm1.weight": torch.zeros(64)}}, "unexpected 1 key.*layers.9"),
    ({"extra": {"embed_text.weight": torch.zeros(64, 768)}}, r"embed_text.weight: shape \(64, 768\)"),
])
def test_official_state_dict_is_checked_strictly(tmp_path, change, message):
    path, _ = write_official(tmp_path, **change)
    with pytest.raises(CheckpointError, match=message):
        load_mdm_checkpoint(path)


@pytest.mark.parametrize("args, message", [({"arch": "trans_dec"}, "arch"), ({"dataset": "humanact12"}, "dataset"),
                                           ({"text_encoder_type": "bert"}, "text encoder")])
def test_official_args_we_cannot_run_are_refused(tmp_path, args, message):
    path, _ = write_official(tmp_path)
    (tmp_path / "args.json").write_text(json.dumps({**SMALL_ARGS, **args}))
    with pytest.raises(CheckpointError, match=message):
        load_mdm_checkpoint(path)


def test_unsafe_or_missing_files_are_refused(tmp_path):
    with pytest.raises(MissingAssetError):
        load_mdm_checkpoint(tmp_path / "nope.pt")
    bad = tmp_path / "evil.pt"
    torch.save({"model": logging.getLogger("x")}, bad)  # an arbitrary object: weights_only refuses to unpickle it
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        load_mdm_checkpoint(bad)


def test_full_checkpoint_round_trip_with_config_json_and_stats(tmp_path):
    model = randomize_adapters(tiny_model())
    mean, std = torch.randn(263).numpy(), (torch.rand(263) + 0.5).numpy()
    path = save_checkpoint(tmp_path / "run" / "model.pt", model, stats=(mean, std), meta={"provisional": True})
    side = json.loads((tmp_path / "run" / "model.json").read_text())
    assert side["kind"] == "full" and side["config"]["backbone"]["latent_dim"] == TINY.latent_dim
    assert side["config"]["adapters"]["placement"] == "after"
    ckpt = load_checkpoint(path, text_encoder="all-minilm-l6-v2")
    assert ckpt.meta == {"provisional": True} and ckpt.kind == "full"
    assert (ckpt.mean == mean).all() and (ckpt.std == std).all()
    phi = torch.tensor([[-3.0, 1.0, 0.0], [-9.81, 0.0, 0.0]])
    with torch.no_grad():
        gen = torch.Generator().manual_seed(0)
        x, text = torch.randn(2, 263, 1, 8, generator=gen), torch.randn(2, 384, generator=gen)
        t = torch.tensor([4, 40])
        assert torch.equal(ckpt.model(x, t, text, phi=phi, alpha=0.5), model(x, t, text, phi=phi, alpha=0.5))


def test_default_guidance_is_stored_and_files_without_one_read_as_mdms(tmp_path):
    model = tiny_model()
    path = save_checkpoint(tmp_path / "chosen" / "model.pt", model, default_guidance=1.5)
    assert json.loads((tmp_path / "chosen" / "model.json").read_text())["config"]["default_guidance"] == 1.5
    assert load_checkpoint(path).config.default_guidance == 1.5
    assert load_checkpoint(save_checkpoint(tmp_path / "plain" / "model.pt", model)).config.default_guidance == 2.5
    # a file written before the field existed: its embedded config has no such key
    old = ModelConfig.from_dict({k: v for k, v in ModelConfig(model.backbone_config).to_dict().items()
                                 if k != "default_guidance"})
    assert old.default_guidance == MDM_GUIDANCE == 2.5
    for bad in ("2", float("nan"), True):
        with pytest.raises(ConfigError, match="default_guidance"):
            ModelConfig(model.backbone_config, default_guidance=bad)


def test_text_encoder_mismatch_is_refused(tmp_path):
    path = save_checkpoint(tmp_path / "model.pt", tiny_model())
    with pytest.raises(CheckpointError, match="text_encoder.*all-minilm-l6-v2.*clip-vit-b32"):
        load_checkpoint(path, text_encoder="clip-vit-b32")


def test_adapter_only_checkpoint_names_its_backbone_and_refuses_another(tmp_path):
    backbone = tiny_model(adapters=False, seed=1)
    base = save_checkpoint(tmp_path / "base" / "model.pt", backbone, stats=(torch.zeros(263).numpy(),
                                                                            torch.ones(263).numpy()))
    model = tiny_model(seed=2)
    model.backbone.load_state_dict(backbone.backbone.state_dict())
    randomize_adapters(model)
    apath = save_checkpoint(tmp_path / "ad" / "adapters.pt", model, kind="adapters", backbone_path=base)
    raw = torch.load(apath, weights_only=True)
    assert all(k.startswith("adapters.") for k in raw["state_dict"])
    assert json.loads((tmp_path / "ad" / "adapters.json").read_text())["backbone"]["path"] == "../base/model.pt"
    ckpt = load_checkpoint(apath)
    assert ckpt.kind == "adapters" and ckpt.mean is not None  # stats come from the backbone file
    x, t, text = torch.randn(1, 263, 1, 6), torch.tensor([7]), torch.randn(1, 384)
    phi = torch.tensor([[-2.0, 0.0, 3.0]])
    with torch.no_grad():
        assert torch.equal(ckpt.model(x, t, text, phi=phi), model(x, t, text, phi=phi))
    # another backbone file under the same name: refused by its SHA-256
    save_checkpoint(base, tiny_model(adapters=False, seed=3))
    with pytest.raises(CheckpointError, match="SHA-256"):
        load_checkpoint(apath)
    # a backbone of another size: refused even without the hash check
    other = save_checkpoint(tmp_path / "other.pt", SimDiffModel(BackboneConfig(**{**TINY.to_dict(), "latent_dim": 16})))
    with pytest.raises(CheckpointError, match="trained on a backbone with config"):
        load_checkpoint(apath, backbone_path=other, verify_backbone=False)


def test_adapter_only_checkpoint_over_an_official_mdm_file(tmp_path):
    path, official = write_official(tmp_path)
    model = SimDiffModel(official.config, AdapterConfig())
    model.backbone.load_state_dict(official.state_dict())
    randomize_adapters(model)
    apath = save_checkpoint(tmp_path / "simdiff" / "adapters.pt", model, kind="adapters", backbone_path=path)
    ckpt = load_checkpoint(apath, text_encoder="clip-vit-b32")
    assert ckpt.mean is None  # an official file has no stats: generation asks for stats_dir
    x, t, text = torch.randn(1, 263, 1, 6), torch.tensor([7]), torch.randn(1, 512)
    phi = torch.tensor([[-2.0, 0.0, 3.0]])
    with torch.no_grad():
        assert torch.equal(ckpt.model.eval()(x, t, text, phi=phi), model.eval()(x, t, text, phi=phi))


def test_a_folder_is_read_as_the_model_pt_inside_it(tmp_path):
    from simdiff.errors import MissingAssetError

    path = save_checkpoint(tmp_path / "run" / "model.pt", tiny_model(adapters=False))
    assert load_checkpoint(tmp_path / "run").path == path  # simdiff-train --init-from RUN_DIR, as simdiff-eval takes
    (tmp_path / "empty").mkdir()
    with pytest.raises(MissingAssetError, match="is a folder with no model.pt"):
        load_checkpoint(tmp_path / "empty")
