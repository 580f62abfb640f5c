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
import math
import sys
from pathlib import Path
from typing import Any, Sequence

from exporters.resample import EXPORT_FPS
from simdiff.atomic_file import write_json_atomic
from simdiff.cli.arguments import attach_negative_values, seed_value, wind_pair

EPILOG = """\
examples:
  simdiff-project walk.bvh --gravity -1.62 --out moon_walk          # the walk on the Moon
  simdiff-project jump.npy --wind 10,0 --mode fast --out gale       # a side wind of 10 N per body segment
  simdiff-project take.npy --fps 60 --up-axis z --out checked       # a 60 fps Z-up joint array
  simdiff-project results.npy --sample 2 --formats npz --out mdm    # clip 2 of an MDM results.npy, NPZ only

The outputs are at 20 fps, Y up, in metres (--out-fps, --out-units, --out-up-axis change that, as a request's
fps, units and up_axis do), in the frame the motion was loaded in (a BVH is put on the floor, at the origin,
facing +Z, unless --source-frame); report.json's "input" says what was read and how.

Exit status: 0 when the body performed the motion: it succeeded (PHC criterion) on Earth in still air, or it
tracked it (no fall, pose kept) under any other gravity or wind, where the global path is meant to change;
1 when it did not (exit 0 anyway with --allow-failure); 2 for bad arguments, an unreadable file, or an output
folder that already holds results (pass --overwrite). The report is written whenever a simulation ran.
"""
FORMATS = ("npz", "bvh", "usd")
#: Every file a run writes into --out; --overwrite removes them all first so none is left from an earlier run.
OUTPUT_NAMES = ("simulated.npz", "simulated.bvh", "simulated.usda", "filmstrip.png", "report.json")


def _formats(text: str) -> tuple[str, ...]:
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    bad = [n for n in names if n not in FORMATS]
    if bad:
        raise argparse.ArgumentTypeError(f"unknown format(s) {bad}; choose from {', '.join(FORMATS)}")
    return names


def _units(text: str) -> str | float:
    try:
        return float(text)
    except ValueError:
        return text


def _positive(text: str) -> float:
    value = float(text)
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a positive frame rate, got {text!r}")
    return value


def _folder(text: str) -> Path:
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a folder name, got an empty string")
    return Path(text)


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
    p.add_argument("--seed", type=seed_value, default=0, help="controller seed, 0 to 4294967295 (default 0)")
    p.add_argument("--retime-flights", action="store_true",
                   help="under gravity weaker than Earth's, let each flight last as long as its take-off carries it")
    src = p.add_argument_group("reading the motion file (simdiff.mocap.load_motion)")
    src.add_argument("--fps", type=_positive, metavar="FPS",
                     help="source frame rate of a joint array (.npy has none: default 20), or to override a file's")
    src.add_argument("--up-axis", choices=("y", "z"),
                     help="BVH: default detected; joint arrays: Y (one that looks Z-up is refused without this)")
    src.add_argument("--units", type=_units, metavar="NAME|M",
                     help="BVH units: a name (cm, m, mm, inch, ...) or metres per unit (default: from the body's size)")
    src.add_argument("--sample", type=int, default=0, help="which clip of an MDM results.npy (default 0)")
    src.add_argument("--source-frame", action="store_true",
                     help="BVH: keep the take's own position and heading (Y up, metres) instead of putting it at the "
                          "origin facing +Z, so the result overlays the take")
    p.add_argument("--formats", type=_formats, default=FORMATS, help="comma list of npz,bvh,usd (default all)")
    dst = p.add_argument_group("writing the simulated motion (as a request's fps, units and up_axis)")
    dst.add_argument("--out-fps", type=int, choices=EXPORT_FPS, help="frame rate of the files (default 20)")
    dst.add_argument("--out-units", choices=("m", "cm"), default="m", help="USD and BVH lengths (NPZ stays in m)")
    dst.add_argument("--out-up-axis", choices=("Y", "Z"), default="Y", help="USD up axis (BVH is Y-up)")
    p.add_argument("--stats-dir", type=Path, help="folder with Mean.npy/Std.npy for d_l2 (default: raw features)")
    p.add_argument("--no-filmstrip", action="store_true", help="skip filmstrip.png")
    p.add_argument("--allow-failure", action="store_true", help="exit 0 even when the projection failed")
    p.add_argument("--out", type=_folder, required=True, metavar="DIR")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the results of an earlier run in --out (all of them, so none is left stale)")
    return p


def prepare_out(out: Path, overwrite: bool = False) -> None:
    """Check ``out`` before any simulation: a folder (made if missing) with no earlier results, or with
    ``overwrite`` those results removed. Raises ExportError naming the problem."""
    from simdiff.errors import ExportError

    if not str(out).strip():
        raise ExportError("--out: expected a folder name, got an empty string")
    if out.exists() and not out.is_dir():
        raise ExportError(f"--out {str(out)!r}: is a file, expected a folder")
    earlier = [n for n in OUTPUT_NAMES if (out / n).exists() or (out / n).is_symlink()]
    if earlier and not overwrite:
        raise ExportError(f"--out {str(out)!r}: already holds {', '.join(earlier)} from an earlier run; pass "
                          f"--overwrite to replace them, or choose another folder")
    folders = [n for n in earlier if (out / n).is_dir() and not (out / n).is_symlink()]
    if folders:  # checked before anything is removed
        raise ExportError(f"--out {str(out)!r}: {folders[0]} is a folder; remove it or choose another folder")
    for name in earlier:
        (out / name).unlink()
    out.mkdir(parents=True, exist_ok=True)


def _strict_json(value: Any) -> Any:
    """NaN and inf -> None, so report.json is strict JSON any parser reads."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _strict_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_strict_json(v) for v in value]
    return value


def project_file(path: Path, out: Path, *, gravity: float = -9.81, wind: tuple[float, float] = (0.0, 0.0),
                 friction: float = 1.0, mode: str = "quality", seed: int = 0, formats: Sequence[str] = FORMATS,
                 stats_dir: Path | None = None, filmstrip: bool = True, retime_flights: bool = False,
                 source_fps: float | None = None, up_axis: str | None = None, units: str | float | None = None,
                 sample: int = 0, overwrite: bool = False, source_frame: bool = False, out_fps: int | None = None,
                 out_units: str = "m", out_up_axis: str = "Y") -> dict[str, Any]:
    """The library call behind the CLI: load, simulate, write outputs into ``out``; returns the report dict.

    Everything that can be checked is checked before the simulation (environment, seed, the file, ``out``). When
    the simulator itself fails, nothing was simulated: only report.json is written, with no motion files.
    """
    from simdiff.errors import InvalidMotionError
    from simdiff.mocap import load_motion
    from simdiff.physics import Environment, project
    from simdiff.seeds import check_seed

    env = Environment(gravity=gravity, wind=wind, friction=friction)
    seed = check_seed(seed)
    motion = load_motion(path, source_fps=source_fps, up_axis=up_axis, units=units, sample=sample,
                         canonical=False if source_frame else None)
    prepare_out(out, overwrite)
    try:
        result = project(motion.joints, env, mode=mode, seed=seed, stats=stats_dir, retime_flights=retime_flights)
    except InvalidMotionError as exc:
        if motion.meta.get("format") == "bvh" and "bone length" in str(exc):
            raise InvalidMotionError(f"{exc} (the file was read in {motion.meta.get('units')}, detected from the "
                                     f"body's size; pass --units if that is wrong)") from exc
        raise
    written = []
    simulated = result.simulated_frames != (0, 0)
    if simulated:
        moved = motion.replace(joints=result.joints, features=None, rotations=None, root=None, gravity=env.gravity,
                               wind=env.wind, seed=seed,
                               meta={**motion.meta, "physics": {"source": str(path), "mode": mode,
                                                                "retime_flights": retime_flights}})
        if formats:
            from simdiff.pipeline import export_motion

            for name in formats:
                target = out / f"simulated.{name if name != 'usd' else 'usda'}"
                export_motion(name, moved, target, fps=out_fps, up_axis=out_up_axis, units=out_units)
                written.append(target.name)
        if filmstrip:
            from simdiff.physics.filmstrip import write_filmstrip

            write_filmstrip(motion.joints, result.joints, out / "filmstrip.png",
                            title=f"{path.name}: g={env.gravity:g}, wind={env.wind}, {mode}, seed {seed}")
            written.append("filmstrip.png")
    read = {k: v for k, v in motion.meta.items() if k != "source"}
    read["placed"] = ("at the origin on the floor, facing +Z" if motion.meta.get("format") == "bvh" and not source_frame
                      else "as in the file")
    frame = (f"{out_fps or 20} fps; lengths in {'centimetres' if out_units == 'cm' else 'metres'} (NPZ: metres); "
             f"{out_up_axis} up in USD, Y up in BVH and NPZ; the frame the motion was loaded in")
    report = {"input": {"path": str(path), **read, "frames_at_20fps": int(motion.num_frames)},
              "outputs": written, "output_frame": frame,
              **result.to_dict()}
    report["performed"] = env.performed(result.success, result.tracked)
    write_json_atomic(out / "report.json", _strict_json(json.loads(json.dumps(report, default=str))))
    return report


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser().parse_args(attach_negative_values(argv, ("--gravity", "--wind", "--friction", "--seed")))
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    from simdiff.errors import SimDiffError

    try:
        report = project_file(args.motion, args.out, gravity=args.gravity, wind=args.wind, friction=args.friction,
                              mode=args.mode, seed=args.seed, formats=args.formats, stats_dir=args.stats_dir,
                              filmstrip=not args.no_filmstrip, retime_flights=args.retime_flights,
                              source_fps=args.fps, up_axis=args.up_axis, units=args.units, sample=args.sample,
                              overwrite=args.overwrite, source_frame=args.source_frame, out_fps=args.out_fps,
                              out_units=args.out_units, out_up_axis=args.out_up_axis)
    except (SimDiffError, OSError) as exc:
        print(f"simdiff-project: {exc}", file=sys.stderr)
        return 2
    verdict = "succeeded" if report["success"] else "tracked" if report["tracked"] else "failed"
    mpjpe = report["mpjpe_mm"]
    errors = (f"MPJPE {mpjpe:.0f} mm, root-relative {report['mpjpe_rootrel_mm']:.0f} mm, "
              f"{report['realtime_factor']:.2f}x real time" if math.isfinite(mpjpe) else "nothing simulated")
    print(f"{args.motion.name}: {verdict} ({report['reason']}); {errors} -> {args.out}")
    return 0 if report["performed"] or args.allow_failure else 1


if __name__ == "__main__":
    raise SystemExit(main())
