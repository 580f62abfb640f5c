"""Fixtures of tests/data: tiny datasets in the official HumanML3D layout, written by the test itself."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

TOKENS = "a/DET person/NOUN walk/VERB forward/ADV"


def write_official_folder(
    root: Path,
    clips: dict[str, np.ndarray],
    captions: dict[str, list[str]] | None = None,
    splits: dict[str, list[str]] | None = None,
    phi: dict[str, dict] | None = None,
    mean: np.ndarray | None = None,
    std: np.ndarray | None = None,
) -> Path:
    """``clips``: id -> (T,263) features; ``captions``: id -> raw lines (default one whole-clip caption)."""
    for sub in ("new_joint_vecs", "texts"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    for clip_id, feats in clips.items():
        np.save(root / "new_joint_vecs" / f"{clip_id}.npy", feats.astype(np.float32))
        lines = (captions or {}).get(clip_id, [f"a person walks forward.#{TOKENS}#0.0#0.0"])
        (root / "texts" / f"{clip_id}.txt").write_text("\n".join(lines) + "\n")
    np.save(root / "Mean.npy", (np.zeros(263) if mean is None else mean).astype(np.float32))
    np.save(root / "Std.npy", (np.ones(263) if std is None else std).astype(np.float32))
    for split, ids in (splits or {"train": list(clips), "val": [], "test": []}).items():
        (root / f"{split}.txt").write_text("".join(f"{i}\n" for i in ids))
    if phi is not None:
        (root / "phi").mkdir(exist_ok=True)
        for clip_id, data in phi.items():
            (root / "phi" / f"{clip_id}.json").write_text(json.dumps(data))
    return root


def ramp_clip(frames: int, offset: float = 0.0) -> np.ndarray:
    """Features whose rows are distinguishable: row t holds offset + t in every column."""
    return (offset + np.arange(frames, dtype=np.float32))[:, None].repeat(263, axis=1)


@pytest.fixture
def official_folder():
    """The writer of official-layout folders, as a fixture."""
    return write_official_folder
