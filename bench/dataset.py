"""Dataset benchmark: simulator-augmentation throughput per mode and the filter's keep rate.

``python -m bench dataset [--clips N] [--conditions K] [--workers W]``: builds an N-clip library (one clip per
family for N = 25), augments it in the binary setting in fast and quality mode side by side, and in the diverse
setting (K conditions, fast mode); reports rollouts and kept clips per hour (per worker process, from the
simulation wall time) and the keep rate by family and by environment bin.
"""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from simdiff.data.augment import AugmentConfig, AugmentSummary, augment
from simdiff.data.library import build_library


def _rates(name: str, s: AugmentSummary) -> str:
    per_hour = 3600.0 / s.seconds_per_clip if s.seconds_per_clip else 0.0
    return (f"| {name} | {s.units} | {s.kept} | {s.kept / max(s.units, 1):.0%} | {s.seconds_per_clip:.2f} | "
            f"{per_hour:.0f} | {s.kept_per_hour:.0f} |")


def run(argv: list[str]) -> str:
    p = argparse.ArgumentParser(prog="python -m bench dataset")
    p.add_argument("--clips", type=int, default=25)
    p.add_argument("--conditions", type=int, default=2)
    p.add_argument("--workers", type=int, default=1)
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "library"
        build_library(src, clips=args.clips, seed=0, progress=False)
        # every clip of the little library, whatever split the stratification put it in
        ids = sorted(x.stem for x in (src / "new_joint_vecs").glob("*.npy"))
        for split in ("train", "val", "test"):
            (src / f"{split}.txt").write_text("\n".join(ids) + "\n" if split == "train" else "")
        runs = {}
        for mode in ("fast", "quality"):
            runs[f"binary / {mode}"] = augment(src, Path(tmp) / f"binary_{mode}", AugmentConfig(setting="binary", mode=mode),
                                               workers=args.workers, progress=False)
        runs["diverse / fast"] = augment(src, Path(tmp) / "diverse_fast", AugmentConfig(
            setting="diverse", conditions=args.conditions, mode="fast"), workers=args.workers, progress=False)
    lines = [
        f"{args.clips} library clips (seed 0, mean length shown by the seconds per rollout), {args.workers} worker(s); "
        "rates are per worker process from the simulation wall time; filter: tracked and d_L2 <= 7.0 on "
        "Mean/Std-normalised features.",
        "",
        "| setting / mode | rollouts | kept | keep rate | s per rollout | rollouts per hour | kept per hour |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    lines += [_rates(name, s) for name, s in runs.items()]
    for name, s in runs.items():
        lines += ["", f"**{name}**: keep rate by family and environment bin"
                  + (f" (bins under 50%: {', '.join(s.low_bins)})" if s.low_bins else ""), "", s.table()]
    return "\n".join(lines)
