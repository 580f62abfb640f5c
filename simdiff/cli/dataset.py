"""``simdiff-dataset``: build the built-in motion library, a simulator-augmented dataset from any source, or one
folder from several.

Examples:
  simdiff-dataset library --out datasets/library                    # 2,000 clips, seed 0
  simdiff-dataset library --out /tmp/lib --clips 100 --seed 3
  simdiff-dataset augment datasets/library --out datasets/binary --setting binary
  simdiff-dataset augment datasets/library --out datasets/diverse --setting diverse --conditions 30 --mode fast
  simdiff-dataset augment datasets/library --out datasets/walk_wind --setting diverse --families walk,run --vary wind_x,wind_y --seed 1
      # more wind on walks only; seed 1 keeps its clip ids apart from a seed-0 run's, so the two merge
  simdiff-dataset augment HumanML3D/ --out aug --setting diverse --ray ray://head:10001   # on a Ray cluster
  simdiff-dataset merge datasets/aug_jumps datasets/aug_everyday --out datasets/aug_all     # one folder of both
  simdiff-dataset mirror datasets/aug_all --out datasets/aug_all_m          # mirror images (M<id>, w_x negated)
  simdiff-dataset sheet --out docs/library_families.png                          # contact sheet of every family
"""
from __future__ import annotations

import argparse
import json
import logging
import sys

from simdiff.cli.arguments import positive_int
from simdiff.errors import SimDiffError


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="simdiff-dataset", description=__doc__.split("\n")[0],
                                epilog=__doc__.split("\n", 2)[2], formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    lib = sub.add_parser("library", help="write the built-in motion library in the HumanML3D folder format")
    lib.add_argument("--out", required=True, help="output folder (created)")
    lib.add_argument("--clips", type=int, default=None, help="number of clips (default 2000)")
    lib.add_argument("--seed", type=int, default=0, help="library seed (same seed, same files)")
    aug = sub.add_parser("augment", help="replay a dataset in the simulator under Earth or randomised physics")
    aug.add_argument("src", help="source dataset folder (HumanML3D layout: the library or HumanML3D itself)")
    aug.add_argument("--out", required=True, help="output folder (created; re-running resumes)")
    aug.add_argument("--setting", required=True, choices=("binary", "diverse"))
    aug.add_argument("--conditions", type=int, default=30, help="environments per clip in the diverse setting")
    aug.add_argument("--mode", choices=("fast", "quality"), default="quality", help="physics projection mode")
    aug.add_argument("--dl2-space", choices=("normalised", "raw"), default="normalised",
                     help="feature space of the d_L2 filter (normalised with the source's Mean/Std, or raw)")
    aug.add_argument("--dl2-max", type=float, default=7.0, help="keep rollouts with d_L2 <= this")
    aug.add_argument("--split", action="append", default=None, help="source split(s) to augment (default all)")
    aug.add_argument("--limit", type=int, default=None, help="augment only the first N source clips")
    aug.add_argument("--families", default=None, metavar="A,B,...",
                     help="only clips of these families (comma-separated; needs meta/<id>.json, as the library has)")
    aug.add_argument("--per-family", type=int, default=None, metavar="N",
                     help="the first N clips by id of each family per split (before --max-seconds drops long ones)")
    aug.add_argument("--max-seconds", type=float, default=None, help="skip source clips longer than this")
    aug.add_argument("--seed", type=int, default=0,
                     help="environment and rollout seeds; other than 0 it also tags the clip ids (<id>_s<seed>_<k>), "
                          "so a second run over the same clips merges with the first")
    aug.add_argument("--vary", default=None, metavar="P,Q",
                     help="diverse setting: the parameters an environment may change, among gravity,wind_x,wind_y "
                          "(default all three, one at a time, as in the paper)")
    aug.add_argument("--retime-flights", action="store_true",
                     help="under gravity weaker than Earth's, let each flight last as long as its take-off carries it "
                          "(simdiff.physics.retime)")
    aug.add_argument("--workers", type=positive_int, default=None, help="local processes (default: CPU count)")
    aug.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                     help="run on a Ray cluster at ADDRESS (without ADDRESS: the local Ray, started if none runs)")
    merge = sub.add_parser("merge", help="one dataset folder holding the clips and splits of several")
    merge.add_argument("sources", nargs="+", help="dataset folders with the same Mean/Std and distinct clip ids")
    merge.add_argument("--out", required=True, help="output folder (must not exist, or be empty)")
    merge.add_argument("--copy", action="store_true", help="copy every file (default: hard links where possible)")
    mirror = sub.add_parser("mirror", help="the mirror image of every clip (ids M<id>; left/right and w_x swapped)")
    mirror.add_argument("src", help="dataset folder to mirror")
    mirror.add_argument("--out", required=True, help="output folder (must not exist, or be empty)")
    sheet = sub.add_parser("sheet", help="render a contact sheet PNG of every library family")
    sheet.add_argument("--out", required=True)
    sheet.add_argument("--seed", type=int, default=0)
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        if args.command == "library":
            from simdiff.data.library import build_library
            from simdiff.data.library.build import DEFAULT_CLIPS

            summary = build_library(args.out, DEFAULT_CLIPS if args.clips is None else args.clips, args.seed)
        elif args.command == "sheet":
            from simdiff.data.library.sheet import contact_sheet

            summary = {"png": str(contact_sheet(args.out, seed=args.seed))}
        elif args.command == "mirror":
            from simdiff.data.mirror import mirror_dataset

            summary = mirror_dataset(args.src, args.out)
        elif args.command == "merge":
            from simdiff.data.merge import merge_datasets

            summary = merge_datasets(args.sources, args.out, copy=args.copy)
        else:
            from simdiff.data.augment import AugmentConfig, augment

            cfg = AugmentConfig(setting=args.setting, conditions=args.conditions, mode=args.mode,
                                dl2_space=args.dl2_space, dl2_max=args.dl2_max, seed=args.seed,
                                splits=tuple(args.split) if args.split else None, limit=args.limit,
                                families=tuple(args.families.split(",")) if args.families else None,
                                per_family=args.per_family, max_seconds=args.max_seconds,
                                retime_flights=args.retime_flights,
                                **({"vary": tuple(args.vary.split(","))} if args.vary is not None else {}))
            summary = augment(args.src, args.out, cfg, workers=args.workers, ray_address=args.ray)
            summary = summary.to_dict()
    except SimDiffError as exc:
        print(f"simdiff-dataset: error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
