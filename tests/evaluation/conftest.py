"""Fixtures of tests/evaluation: a tiny captioned library in the HumanML3D folder layout, written here.

Eight "actions", each with its own caption (``word/POS`` tokens, as the library's templates write them) and its
own motion signature (a sinusoid of action-specific frequency and phase in a block of feature columns), so an
evaluator can learn to match them and a test can ask for better-than-chance retrieval.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

ACTIONS: tuple[tuple[str, str], ...] = (
    ("a person walks forward.", "a/DET person/NOUN walk/VERB forward/ADV"),
    ("a person jumps up high.", "a/DET person/NOUN jump/VERB up/ADP high/ADV"),
    ("someone sits down on a chair.", "someone/PRON sit/VERB down/ADV on/ADP a/DET chair/NOUN"),
    ("a man waves his right hand.", "a/DET man/NOUN wave/VERB his/PRON right/ADJ hand/NOUN"),
    ("a person kicks with the left leg.", "a/DET person/NOUN kick/VERB with/ADP the/DET left/ADJ leg/NOUN"),
    ("the person turns around slowly.", "the/DET person/NOUN turn/VERB around/ADV slowly/ADV"),
    ("a figure runs backward.", "a/DET figure/NOUN run/VERB backward/ADV"),
    ("a person squats twice.", "a/DET person/NOUN squat/VERB twice/ADV"),
)


def action_clip(action: int, frames: int, rng: np.random.Generator) -> np.ndarray:
    """(frames, 263) features: noise plus a sinusoid whose frequency, phase and columns depend on ``action``."""
    t = np.arange(frames)[:, None] / 20.0
    feats = 0.1 * rng.standard_normal((frames, 263))
    cols = slice(4 + 30 * action, 4 + 30 * action + 30)
    feats[:, cols] += np.sin(2 * np.pi * (0.5 + 0.4 * action) * t + action)
    feats[:, 3] = 0.9 + 0.05 * action  # root height
    return feats.astype(np.float32)


def write_library(root: Path, per_split: dict[str, int], seed: int = 0) -> Path:
    """Clips ``<split>_<k>`` cycling through the actions; 40..80 frames; one span caption every fifth clip."""
    rng = np.random.default_rng(seed)
    for sub in ("new_joint_vecs", "texts"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    all_feats = []
    for split, count in per_split.items():
        ids = []
        for k in range(count):
            action = k % len(ACTIONS)
            clip_id = f"{split}_{k:03d}"
            feats = action_clip(action, int(rng.integers(40, 81)), rng)
            np.save(root / "new_joint_vecs" / f"{clip_id}.npy", feats)
            text, tokens = ACTIONS[action]
            lines = [f"{text}#{tokens}#0.0#0.0"]
            if k % 5 == 4:  # a caption-span sub-clip: frames 0..40 (2 s) of the same action
                lines.append(f"{text}#{tokens}#0.0#2.0")
            (root / "texts" / f"{clip_id}.txt").write_text("\n".join(lines) + "\n")
            ids.append(clip_id)
            all_feats.append(feats)
        (root / f"{split}.txt").write_text("".join(f"{i}\n" for i in ids))
    stacked = np.concatenate(all_feats)
    np.save(root / "Mean.npy", stacked.mean(0).astype(np.float32))
    np.save(root / "Std.npy", (stacked.std(0) + 1e-3).astype(np.float32))
    return root


@pytest.fixture(scope="session")
def tiny_library(tmp_path_factory) -> Path:
    return write_library(tmp_path_factory.mktemp("library"), {"train": 96, "val": 40, "test": 40})


@pytest.fixture(scope="session")
def official_checkpoint(tmp_path_factory):
    """(path, numpy copy of its tensors): a synthetic finest.tar in the official layout at official widths."""
    from .official_files import write_official_checkpoint

    path = tmp_path_factory.mktemp("t2m") / "text_mot_match" / "model" / "finest.tar"
    path.parent.mkdir(parents=True)
    return path, write_official_checkpoint(path)


@pytest.fixture(scope="session")
def tiny_model(tiny_library, tmp_path_factory):
    """A 1-layer SimDiff with non-zero adapters (so alpha and phi change the output), the library's stats."""
    import torch

    from simdiff.generation import load_model
    from simdiff.model import AdapterConfig, BackboneConfig, SimDiffModel, save_checkpoint

    cfg = BackboneConfig(latent_dim=32, ff_size=64, num_layers=1, num_heads=2, text_encoder="all-minilm-l6-v2",
                         text_dim=384, pos_embed_max_len=1001)
    torch.manual_seed(0)
    model = SimDiffModel(cfg, AdapterConfig(sim_encoder="continuous", default_alpha=0.1)).eval()
    gen = torch.Generator().manual_seed(1)
    with torch.no_grad():
        for layer in model.adapters.layers:
            for adapter in layer.values():
                adapter.up.weight.copy_(torch.randn(adapter.up.weight.shape, generator=gen) * 0.2)
    stats = (np.load(tiny_library / "Mean.npy"), np.load(tiny_library / "Std.npy"))
    path = save_checkpoint(tmp_path_factory.mktemp("model") / "tiny" / "model.pt", model, stats=stats,
                           meta={"note": "untrained tiny model for the report test"})
    return load_model(path)


@pytest.fixture(scope="module")
def one_thread():
    """One torch thread: the tiny model's steps are overhead-bound, and the machine is shared (worker processes
    take this process's count, so both sides of a comparison run alike)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="session")
def tiny_categorical(tiny_model, tmp_path_factory):
    """The binary setting's variant of :func:`tiny_model`: the same backbone weights, categorical adapters (one
    class) made non-zero, default alpha 1, as ``simdiff-small-binary`` is of ``simdiff-small``."""
    import torch

    from simdiff.generation import load_model
    from simdiff.model import AdapterConfig, SimDiffModel, save_checkpoint

    base = tiny_model.checkpoint
    torch.manual_seed(2)
    model = SimDiffModel(base.model.backbone_config,
                         AdapterConfig(sim_encoder="categorical", num_classes=1, default_alpha=1.0)).eval()
    model.backbone.load_state_dict(base.model.backbone.state_dict())
    gen = torch.Generator().manual_seed(3)
    with torch.no_grad():
        for layer in model.adapters.layers:
            for adapter in layer.values():
                adapter.up.weight.copy_(torch.randn(adapter.up.weight.shape, generator=gen) * 0.2)
    path = save_checkpoint(tmp_path_factory.mktemp("model") / "tiny-binary" / "model.pt", model,
                           stats=(base.mean, base.std), meta={"note": "untrained tiny binary-setting variant"})
    return load_model(path)
