"""A tiny, untrained SimDiff checkpoint written with the model's own API, for fast end-to-end pipeline tests.

It has the real architecture (MDM backbone, continuous Sim Encoder, adapters), the real MiniLM text encoder and
HumanML3D's real Mean/Std, so generate -> export runs exactly as with a trained model, in milliseconds.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

NAME = "tiny-test"


def write_tiny_model(models_dir: Path, stats_dir: Path) -> Path:
    """``models_dir/tiny-test/model.pt`` (+ its config JSON); returns ``models_dir``."""
    import torch

    from simdiff.model import AdapterConfig, BackboneConfig, SimDiffModel, save_checkpoint

    cfg = BackboneConfig(latent_dim=32, ff_size=64, num_layers=1, num_heads=2, text_encoder="all-minilm-l6-v2",
                         text_dim=384, pos_embed_max_len=1001)
    torch.manual_seed(0)
    model = SimDiffModel(cfg, AdapterConfig(sim_encoder="continuous")).eval()
    gen = torch.Generator().manual_seed(1)
    with torch.no_grad():  # W_up starts at zero; give it weights so gravity and wind reach the output
        for layer in model.adapters.layers:
            for adapter in layer.values():
                adapter.up.weight.copy_(torch.randn(adapter.up.weight.shape, generator=gen) * 0.2)
    stats = (np.load(stats_dir / "Mean.npy"), np.load(stats_dir / "Std.npy"))
    save_checkpoint(models_dir / NAME / "model.pt", model, stats=stats,
                    meta={"provisional": True, "note": "untrained tiny model for pipeline tests"})
    return models_dir
