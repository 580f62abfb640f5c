"""Write a model folder's caption index (``captions.npz``): the training split's unique captions, embedded by the
model's own text encoder, which ``simdiff.generate`` compares every prompt with to say when it asks for a motion
the model never saw (``simdiff.prompt_coverage``).

    python examples/recipes/caption_index.py simdiff/assets/models/simdiff-small --data datasets/library

The bundled models' index was made this way from the built-in library the backbone was trained on; an
adapter-only model (simdiff-small-binary) uses its backbone's. Run it again only when the backbone is retrained.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from simdiff.errors import SimDiffError


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("model", type=Path, help="model folder (holding model.pt) or checkpoint file")
    p.add_argument("--data", type=Path, default=Path("datasets/library"), help="the dataset it was trained on")
    p.add_argument("--split", default="train")
    args = p.parse_args(argv)
    from simdiff.generation import load_model
    from simdiff.prompt_coverage import CAPTIONS_FILE, CaptionIndex, build_caption_index

    folder = args.model if args.model.is_dir() else args.model.parent
    start = time.perf_counter()
    try:
        loaded = load_model(args.model)
        out = build_caption_index(args.data, loaded.text_encoder, folder / CAPTIONS_FILE, split=args.split)
        index = CaptionIndex.load(out)
    except SimDiffError as exc:
        print(f"caption_index: {exc}", file=sys.stderr)
        return 2
    print(f"{out}: {len(index.captions)} captions of {args.data}'s {args.split} split, {index.text_encoder}, "
          f"{out.stat().st_size / 1e6:.1f} MB, {time.perf_counter() - start:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
