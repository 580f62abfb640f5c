"""Several HumanML3D-format folders as one: the union of their clips and split lists.

Simulator-augmented data is often made in several runs (one per group of families, or per machine); the adapters
train on all of it. The sources must share Mean/Std (clips normalised differently cannot share one pair: augment
copies its source's, so runs from one source agree) and no clip id may appear in two of them. The merged folder is
built beside ``out`` and renamed into place at the end, so a failed merge leaves nothing half-written under ``out``.
Files are hard-linked where the filesystem allows (our writers replace files rather than rewrite them, so a link
never changes under the merge) and copied otherwise, or always with ``copy=True``.
"""
from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from simdiff.data import folder
from simdiff.errors import ConfigError, DatasetError

#: Per-clip subfolders and their file suffixes; the features are required, the rest are copied where present.
PER_CLIP_FILES: tuple[tuple[str, str], ...] = (
    (folder.FEATURES_DIR, ".npy"),
    (folder.JOINTS_DIR, ".npy"),
    (folder.TEXTS_DIR, ".txt"),
    (folder.META_DIR, ".json"),
    (folder.PHI_DIR, ".json"),
)
#: What the merge wrote, from which sources, inside the merged folder.
MERGE_RECORD = "merge.json"


def merge_datasets(sources: Sequence[str | Path], out: str | Path, *, copy: bool = False) -> dict[str, Any]:
    """Write ``out``: every clip listed in a split of any source, in the same split; returns (and writes to
    ``out/merge.json``) the clip counts per split and per source."""
    srcs = [Path(s) for s in sources]
    out = Path(out)
    if len(srcs) < 2:
        raise ConfigError(f"sources: merging needs at least two dataset folders, got {len(srcs)}")
    resolved = [s.resolve() for s in srcs]
    if len(set(resolved)) != len(resolved):
        raise ConfigError(f"sources: a folder is named twice: {[str(s) for s in srcs]}")
    folder.check_new_folder(out, "merge")
    for src in srcs:
        if not src.is_dir():
            raise DatasetError(f"sources: dataset folder {src} does not exist")

    mean, std = folder.load_stats_files(srcs[0])
    for src in srcs[1:]:
        m, s = folder.load_stats_files(src)
        if not (np.array_equal(m, mean) and np.array_equal(s, std)):
            raise DatasetError(f"{src}: Mean.npy/Std.npy differ from {srcs[0]}'s; clips normalised differently "
                               f"cannot share one pair (merge folders made from the same source dataset)")

    with_phi = [(src / folder.PHI_DIR).is_dir() for src in srcs]
    if any(with_phi) and not all(with_phi):
        plain = [str(src) for src, has in zip(srcs, with_phi) if not has]
        raise DatasetError(f"sources: {', '.join(plain)} {'has' if len(plain) == 1 else 'have'} no {folder.PHI_DIR}/ "
                           f"while the others are simulator-augmented; a merged folder is one or the other (its "
                           f"plain clips would be skipped as corrupt in adapter training)")

    owner: dict[str, Path] = {}
    splits: dict[str, list[str]] = {split: [] for split in folder.SPLITS}
    per_source: dict[str, dict[str, int]] = {}
    for src in srcs:
        per_source[str(src)] = {}
        for split in folder.SPLITS:
            ids = folder.read_split(src, split)
            for clip_id in ids:
                if clip_id in owner and owner[clip_id] != src:
                    raise DatasetError(f"{src}: clip id {clip_id!r} is also in {owner[clip_id]}; ids must be unique "
                                       f"across the merged folders")
                if not (src / folder.FEATURES_DIR / f"{clip_id}.npy").is_file():
                    raise DatasetError(f"{src / f'{split}.txt'}: lists {clip_id!r}, but "
                                       f"{src / folder.FEATURES_DIR / f'{clip_id}.npy'} is missing")
                owner[clip_id] = src
            splits[split].extend(ids)
            per_source[str(src)][split] = len(ids)

    with folder.built_beside(out, "merge", ".merging") as tmp:
        for clip_id, src in owner.items():
            for sub, suffix in PER_CLIP_FILES:
                path = src / sub / f"{clip_id}{suffix}"
                if path.is_file():
                    _place(path, tmp / sub / path.name, copy)
        for split, ids in splits.items():
            folder.write_split(tmp, split, sorted(ids))
        for name in ("Mean.npy", "Std.npy"):
            shutil.copyfile(srcs[0] / name, tmp / name)
        record = {"sources": [str(s) for s in srcs], "clips": {k: len(v) for k, v in splits.items()},
                  "per_source": per_source, "files": "copied" if copy else "hard-linked where possible"}
        folder.write_json(tmp / MERGE_RECORD, record)
    return record


def _place(src: Path, dst: Path, copy: bool) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    if not copy:
        try:
            os.link(src, dst)
            return
        except OSError:
            pass  # another filesystem, or links not allowed: copy instead
    shutil.copy2(src, dst)
