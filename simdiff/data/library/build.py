"""Generate library clips and write the library in the HumanML3D folder format.

Clip ``i`` of a library with seed ``S`` depends only on ``(S, i)``: its family is the i-th in a fixed rotation
through every family, its random numbers come from ``numpy.random.default_rng([S, i])``. So the same command
always writes the same files, and a larger library extends a smaller one.
"""
from __future__ import annotations

import dataclasses
import json
import logging
import time
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from simdiff.data import folder
from simdiff.data.folder import Caption
from simdiff.data.library.artifacts import KINDS, apply_artifacts
from simdiff.data.library.body import assemble
from simdiff.data.library.family import FAMILIES
from simdiff.errors import DatasetError

log = logging.getLogger(__name__)

#: Share of clips that carry capture-like artifacts (documented in docs/library.md).
ARTIFACT_SHARE = 0.3
#: HumanML3D's split proportions (23,384 / 1,460 / 4,384).
SPLIT_SHARES = {"train": 0.80, "val": 0.05, "test": 0.15}
DEFAULT_CLIPS = 2000


@dataclasses.dataclass(frozen=True)
class LibraryClip:
    """One generated clip: raw joints (T,22,3) in metres, its captions and how it was made."""

    clip_id: str
    family: str
    joints: np.ndarray
    captions: list[Caption]
    meta: dict[str, Any]


def family_names() -> list[str]:
    return sorted(FAMILIES)


def generate_clip(index: int, seed: int = 0, family: str | None = None) -> LibraryClip:
    """Clip ``index`` of the library with ``seed`` (or of a given family)."""
    names = family_names()
    name = names[index % len(names)] if family is None else family
    if name not in FAMILIES:
        raise DatasetError(f"family: expected one of {', '.join(names)}, got {name!r}")
    rng = np.random.default_rng([seed, index])
    made = FAMILIES[name](rng)
    artifacts: dict[str, Any] = {}
    if rng.random() < ARTIFACT_SHARE:
        count = int(rng.integers(1, len(KINDS) + 1))
        kinds = tuple(str(k) for k in rng.choice(KINDS, size=count, replace=False))
        artifacts = apply_artifacts(made.tracks, rng, kinds)
    joints = assemble(made.tracks).astype(np.float32)
    meta = {"family": name, "index": index, "seed": seed, "params": made.params, "artifacts": artifacts,
            "clean": not artifacts, "frames": int(len(joints))}
    return LibraryClip(f"{index:06d}", name, joints, made.captions, meta)


def _split_ids(clips: list[tuple[str, str]], seed: int) -> dict[str, list[str]]:
    """Stratified by family, so every split holds every family in the same proportions."""
    rng = np.random.default_rng([seed, 2**31 - 1])
    out: dict[str, list[str]] = {k: [] for k in SPLIT_SHARES}
    by_family: dict[str, list[str]] = {}
    for clip_id, fam in clips:
        by_family.setdefault(fam, []).append(clip_id)
    for fam in sorted(by_family):
        ids = list(by_family[fam])
        rng.shuffle(ids)
        n_val = max(1, round(len(ids) * SPLIT_SHARES["val"])) if len(ids) >= 3 else 0
        n_test = max(1, round(len(ids) * SPLIT_SHARES["test"])) if len(ids) >= 3 else 0
        out["val"] += ids[:n_val]
        out["test"] += ids[n_val : n_val + n_test]
        out["train"] += ids[n_val + n_test :]
    return {k: sorted(v) for k, v in out.items()}


def build_library(out: str | Path, clips: int = DEFAULT_CLIPS, seed: int = 0, progress: bool = True) -> dict[str, Any]:
    """Write ``clips`` clips into ``out`` in the HumanML3D layout; returns a summary (also ``out/library.json``)."""
    from simdiff.motion import features_to_joints, joints_to_features
    from simdiff.normalization import compute_stats

    if clips < 1:
        raise DatasetError(f"clips: expected at least 1, got {clips}")
    root = Path(out)
    root.mkdir(parents=True, exist_ok=True)
    made, skipped, start = [], {}, time.perf_counter()
    train_feats: list[np.ndarray] = []
    per_family: dict[str, int] = {}
    for index in tqdm(range(clips), desc="library", unit="clip", disable=not progress):
        try:
            clip = generate_clip(index, seed)
            feats = joints_to_features(clip.joints)
            joints = features_to_joints(feats)
            if not (np.isfinite(feats).all() and np.isfinite(joints).all()):
                raise DatasetError("non-finite features")
        except Exception as exc:  # a bad clip is counted and reported, never allowed to stop the run
            skipped[f"{index:06d}"] = f"{type(exc).__name__}: {exc}"
            log.warning("library clip %06d skipped: %s", index, exc)
            continue
        folder.write_npy(root / folder.JOINTS_DIR / f"{clip.clip_id}.npy", joints)
        folder.write_npy(root / folder.FEATURES_DIR / f"{clip.clip_id}.npy", feats)
        folder.write_captions(root / folder.TEXTS_DIR / f"{clip.clip_id}.txt", clip.captions)
        folder.write_json(root / folder.META_DIR / f"{clip.clip_id}.json", clip.meta)
        made.append((clip.clip_id, clip.family, feats, bool(clip.meta["artifacts"])))
        per_family[clip.family] = per_family.get(clip.family, 0) + 1
    splits = _split_ids([(c, f) for c, f, _, _ in made], seed)
    for name, ids in splits.items():
        folder.write_split(root, name, ids)
    train = set(splits["train"])
    train_feats = [f for c, _, f, _ in made if c in train] or [f for _, _, f, _ in made]
    mean, std = compute_stats(train_feats)
    folder.write_npy(root / "Mean.npy", mean)
    folder.write_npy(root / "Std.npy", std)
    summary = {
        "clips": len(made), "seed": seed, "families": per_family, "skipped": skipped,
        "with_artifacts": sum(a for *_, a in made), "splits": {k: len(v) for k, v in splits.items()},
        "frames": int(sum(len(f) for _, _, f, _ in made)), "seconds": round(time.perf_counter() - start, 1),
    }
    folder.write_text_atomic(root / "library.json", json.dumps(summary, indent=1) + "\n")
    return summary
