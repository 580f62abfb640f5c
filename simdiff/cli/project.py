"""``simdiff-project``: perform a motion file in MuJoCo under chosen gravity and wind, write what the body did.

A thin layer over :func:`simdiff.physics.project`: reads anything ``simdiff.mocap.load_motion`` reads (BVH,
joints .npy, our NPZ, MDM results.npy), simulates it, and writes to ``--out``: the simulated motion as NPZ, BVH and
USD (the exporters' formats), ``report.json`` (success, tracked, errors, d_l2, timings, environment) and
``filmstrip.png`` (reference vs simulated skeletons).
"""
from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path
from typing import Any, Sequence

from simdiff.cli.arguments import attach_negative_values, wind_pair

EPILOG = """\
examples:
  simdiff-project walk.bvh --gravity -1.62 --out moon_walk          # the walk on the Moon
  simdiff-project jump.npy --wind 10,0 --mode fast --out gale       # a side wind of 10 N per body segment
  simdiff-project results.npy --formats npz --seed 3 --out checked  # an MDM sample, NPZ only

Exit status: 0 when the projection succeeded (or --allow-failure), 1 when the body fell or lost the motion,
2 for bad arguments or an unreadable file. The report is written either way.
"""
FORMATS = ("npz", "bvh", "usd")


def _formats(text: str) -> tuple[str, ...]:
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    bad = [n for n in names if n not in FORMATS]
    if bad:
        raise argparse.ArgumentTypeError(f"unknown format(s) {bad}; choose from {', '.join(FORMATS)}")
    return names


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="simdiff-project", description="Simulate a motion file with a MuJoCo humanoid "
                                "under gravity and wind; write the simulated motion and a JSON report.",
                                epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("motion", type=Path, metavar="MOTION_FILE")
    p.add_argument("--gravity", type=float, default=-9.81, help="g_z in m/s^2, negative pulls down (default -9.81)")
    p.add_argument("--wind", type=wind_pair, default=(0.0, 0.0), metavar="WX,WY",
                   help="wind in N per body segment along +X (left) and +Z (facing) of the clip (default 0,0)")
    p.add_argument("--friction", type=float, default=1.0, help="ground friction coefficient (default 1)")
    p.add_argument("--mode", choices=("quality", "fast"), default="quality")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--retime-flights", action="store_true",
                   help="under gravity weaker than Earth's, let each flight last as long as its take-off carries it")
    p.add_argument("--formats", type=_formats, default=FORMATS, help="comma list of npz,bvh,usd (default all)")
    p.add_argument("--stats-dir", type=Path, help="folder with Mean.npy/Std.npy for d_l2 (default: raw features)")
    p.add_argument("--no-filmstrip", action="store_true", help="skip filmstrip.png")
    p.add_argument("--allow-failure", action="store_true", help="exit 0 even when the projection failed")
    p.add_argument("--out", type=Path, required=True, metavar="DIR")
    return p


def _load(path: Path):
    """``simdiff.mocap.load_motion``; until that module lands, joints .npy files only."""
    try:
        from simdiff.mocap import load_motion
    except ImportError:
        import numpy as np

        from simdiff import Motion
        from simdiff.errors import MocapFormatError

        if path.suffix.lower() != ".npy":
            raise MocapFormatError(f"{path}: only joints .npy files can be read until simdiff.mocap is installed")
        if not path.exists():
            raise FileNotFoundError(f"{path}: no such motion file")
        return Motion(joints=np.load(path))
    return load_motion(path)


def project_file(path: Path, out: Path, *, gravity: float = -9.81, wind: tuple[float, float] = (0.0, 0.0),
                 friction: float = 1.0, mode: str = "quality", seed: int = 0, formats: Sequence[str] = FORMATS,
                 stats_dir: Path | None = None, filmstrip: bool = True, retime_flights: bool = False) -> dict[str, Any]:
    """The library call behind the CLI: load, simulate, write outputs into ``out``; returns the report dict."""
    from simdiff.physics import Environment, project

    env = Environment(gravity=gravity, wind=wind, friction=friction)
    motion = _load(path)
    result = project(motion.joints, env, mode=mode, seed=seed, stats=stats_dir, retime_flights=retime_flights)
    simulated = motion.replace(joints=result.joints, features=None, rotations=None, root=None, gravity=env.gravity,
                               wind=env.wind, seed=seed,
                               meta={**motion.meta, "physics": {"source": str(path), "mode": mode,
                                                                "retime_flights": retime_flights}})
    out.mkdir(parents=True, exist_ok=True)
    written = []
    if formats:
        import exporters

        for name in formats:
            target = out / f"simulated.{name if name != 'usd' else 'usda'}"
            getattr(exporters, f"write_{name}")(simulated, target)
            written.append(target.name)
    if filmstrip:
        from simdiff.physics.filmstrip import write_filmstrip

        write_filmstrip(motion.joints, result.joints, out / "filmstrip.png",
                        title=f"{path.name}: g={env.gravity:g}, wind={env.wind}, {mode}, seed {seed}")
        written.append("filmstrip.png")
    report = {"input": str(path), "outputs": written, **result.to_dict()}
    (out / "report.json").write_text(json.dumps(report, indent=2, default=str) + "\n")
    return report


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser().parse_args(attach_negative_values(argv, ("--gravity", "--wind", "--friction", "--seed")))
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    from simdiff.errors import SimDiffError

    try:
        report = project_file(args.motion, args.out, gravity=args.gravity, wind=args.wind, friction=args.friction,
                              mode=args.mode, seed=args.seed, formats=args.formats, stats_dir=args.stats_dir,
                              filmstrip=not args.no_filmstrip, retime_flights=args.retime_flights)
    except (SimDiffError, OSError) as exc:
        print(f"simdiff-project: {exc}", file=sys.stderr)
        return 2
    verdict = "succeeded" if report["success"] else "tracked" if report["tracked"] else "failed"
    print(f"{args.motion.name}: {verdict} ({report['reason']}); MPJPE {report['mpjpe_mm']:.0f} mm, "
          f"root-relative {report['mpjpe_rootrel_mm']:.0f} mm, {report['realtime_factor']:.2f}x real time -> "
          f"{args.out}")
    return 0 if report["success"] or args.allow_failure else 1


if __name__ == "__main__":
    raise SystemExit(main())
