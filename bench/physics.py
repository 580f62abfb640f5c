"""``python -m bench physics``: the physics projection on real clips, and its response to gravity and wind.

Part 1 (every clip in ../shared/mocap/joints22, Earth gravity, no wind, strict physics): success / tracked /
MPJPE per clip and seed for each mode, real-time factor per mode (simulated seconds per wall second, side by
side in one run, with the machine's load average), and CLoSD physics metrics of the reference vs the rollouts
(both shifted to their own lowest joint, HumanML3D's floor convention).
Part 2 (the hop cmu_131_03 and the jump deepmimic_jump, over seeds): pelvis apex (highest pelvis height above
the floor minus the first frame's) for g_z in {-1.62, -3.71, -9.81, -15, -20}; pelvis drift at the last frame
relative to the same seed without wind, along the wind's axis, for w_x in {-10, -5, 5, 10} N and w_y = +-10 N.

Options: ``--seeds 0,1,2``, ``--modes quality,fast``, ``--clips a,b`` (names without _joints22.npy),
``--library N`` (also the first N built-in library clips), ``--skip-env`` (part 1 only), ``--env-only``,
``--env-mode quality|fast``, ``--skip-wind`` (the gravity sweep only), ``--retime-flights`` (the gravity sweep
also with retimed flights, side by side), ``--filmstrips DIR`` (a PNG per clip,
default bench/figures/physics/, linked from the section), ``--no-filmstrips``, ``--rollout-chunks 6,1`` (also
time the first mode's projections, first seed, at these mujoco.rollout chunk sizes, alternating, side by side).
"""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

from simdiff.errors import SimDiffError
from simdiff.evaluation.environment_response import GRAVITIES
from simdiff.physics import Environment, project
from simdiff.physics.environment import EARTH_GRAVITY
from simdiff.physics.wind import canonical_axes

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "mocap" / "joints22"
ENV_CLIPS = ("cmu_131_03", "deepmimic_jump")
FIGURES = Path(__file__).resolve().parent / "figures" / "physics"


def _relative(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(Path(__file__).resolve().parent))
    except ValueError:
        return str(path)
WINDS = ((-10.0, 0.0), (-5.0, 0.0), (5.0, 0.0), (10.0, 0.0), (0.0, -10.0), (0.0, 10.0))


def _clips(names: list[str] | None) -> dict[str, np.ndarray]:
    files = sorted(SHARED.glob("*_joints22.npy"))
    if not files:
        raise SystemExit(f"no clips found in {SHARED} (the benchmark reads ../shared/mocap/joints22)")
    clips = {f.name.removesuffix("_joints22.npy"): np.load(f) for f in files}
    return {k: v for k, v in clips.items() if not names or k in names}


def _library(count: int) -> dict[str, np.ndarray]:
    """The first ``count`` clips of the built-in motion library (seed 0), named lib_<index>_<family>."""
    if count <= 0:
        return {}
    from simdiff.data.library import generate_clip

    clips = [generate_clip(i, seed=0) for i in range(count)]
    return {f"lib_{c.clip_id}_{c.family}": c.joints for c in clips}


def _metrics(motions: list[np.ndarray]) -> dict[str, float]:
    from simdiff.evaluation import physics_metrics

    out = physics_metrics([m.astype(np.float64) for m in motions], floor="lowest_joint")
    return {k: out[k] for k in ("penetration", "floating", "sliding", "skating_ratio")}


def _slip(rollouts: list[np.ndarray], references: list[np.ndarray]) -> dict[str, float]:
    from simdiff.evaluation.physics_metrics import sliding_against_reference

    return sliding_against_reference([m.astype(np.float64) for m in rollouts],
                                     [m.astype(np.float64) for m in references])


def _tracking(clips: dict[str, np.ndarray], seeds: list[int], modes: list[str], filmstrips: Path | None) -> list[str]:
    lines = ["### Real clips, Earth gravity, no wind, strict physics (no assist force)", "",
             f"Load average before: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores "
             "(the machine is shared; real-time factors are only comparable within this run).", "",
             "| clip | s | mode | success | tracked | MPJPE mm (per seed) | root-rel mm | RT factor |",
             "|---|---|---|---|---|---|---|---|"]
    speed: dict[str, list[float]] = {m: [] for m in modes}
    tracked_rate: dict[str, list[bool]] = {m: [] for m in modes}
    rollouts: list[np.ndarray] = []
    references: list[np.ndarray] = []
    depths: list[float] = []
    slips: dict[str, dict[str, float]] = {}
    for name, joints in clips.items():
        for mode in modes:
            try:
                runs = [project(joints, Environment(), mode=mode, seed=s) for s in seeds]
            except SimDiffError as exc:  # a library clip with a deliberate capture flaw may be refused
                lines.append(f"| {name} | {(len(joints) - 1) / 20:.1f} | {mode} | refused: {exc} | | | | |")
                continue
            speed[mode] += [r.realtime_factor for r in runs]
            tracked_rate[mode] += [r.tracked for r in runs]
            if mode == modes[0]:
                rollouts += [r.joints for r in runs]
                depths += [r.contact_depth_mm for r in runs]
                references.append(joints)
                slips[name] = _slip([r.joints for r in runs], [joints] * len(runs))
                if filmstrips is not None:
                    from simdiff.physics.filmstrip import write_filmstrip

                    write_filmstrip(joints, runs[0].joints, filmstrips / f"{name}_{mode}.png",
                                    title=f"{name}: {mode}, seed {seeds[0]}, MPJPE {runs[0].mpjpe_mm:.0f} mm")
            lines.append(
                f"| {name} | {(len(joints) - 1) / 20:.1f} | {mode} | {sum(r.success for r in runs)}/{len(runs)} | "
                f"{sum(r.tracked for r in runs)}/{len(runs)} | {', '.join(f'{r.mpjpe_mm:.0f}' for r in runs)} | "
                f"{', '.join(f'{r.mpjpe_rootrel_mm:.0f}' for r in runs)} | "
                f"{np.mean([r.realtime_factor for r in runs]):.2f}x |")
    lines += ["", "| mode | mean RT factor | ratio to first mode | tracked |", "|---|---|---|---|"]
    base = np.mean(speed[modes[0]])
    for mode in modes:
        lines.append(f"| {mode} | {np.mean(speed[mode]):.2f}x | {np.mean(speed[mode]) / base:.2f} | "
                     f"{sum(tracked_rate[mode])}/{len(tracked_rate[mode])} |")
    ref_m, sim_m = _metrics(references), _metrics(rollouts)
    lines += ["", f"Physics metrics ({modes[0]} mode, all seeds; each clip on its own lowest joint):", "",
              "| motion | penetration mm | floating mm | sliding mm/frame | skating ratio |", "|---|---|---|---|---|",
              *(f"| {label} | {m['penetration']:.2f} | {m['floating']:.2f} | {m['sliding']:.3f} | "
                f"{m['skating_ratio']:.3f} |" for label, m in (("reference", ref_m), ("rollout", sim_m)))]
    if slips:
        lines += ["", f"Rollout sliding ({modes[0]} mode, mm/frame, mean over seeds) split by what the reference does over "
                  "the same transitions (`sliding_against_reference`): *as the reference* is the part of each counted "
                  "step the reference's same joint also moves (a foot swivel or pivot the recording makes above the "
                  "5 mm band, tracked onto the floor), *added* the rest.", "",
                  "| clip | reference | rollout | as the reference | added |", "|---|---|---|---|---|",
                  *(f"| {name} | {m['reference_sliding']:.3f} | {m['sliding']:.3f} | {m['as_reference']:.3f} | "
                    f"{m['added']:.3f} |" for name, m in slips.items())]
        pooled = _slip(rollouts, [r for r in references for _ in seeds])
        lines.append(f"| all, pooled | {pooled['reference_sliding']:.3f} | {pooled['sliding']:.3f} | "
                     f"{pooled['as_reference']:.3f} | {pooled['added']:.3f} |")
    if depths:
        lines += ["", f"Soft-contact depth (the deepest a joint sank below the simulator's floor, lifted back onto it "
                  f"in the rollout, `contact_depth_mm`): median {np.median(depths):.1f} mm, max {max(depths):.1f} mm "
                  f"over the {len(depths)} {modes[0]} rollouts."]
    return lines


def _chunk_sizes(text: str) -> list[int]:
    """``--rollout-chunks``: two or more positive integers, comma-separated."""
    try:
        sizes = [int(c) for c in text.split(",")]
    except ValueError:
        sizes = []
    if len(sizes) < 2 or min(sizes) < 1:
        raise argparse.ArgumentTypeError(f"expected two or more positive integers separated by commas, got {text!r}")
    return sizes


def _chunking(clips: dict[str, np.ndarray], seed: int, mode: str, chunks: list[int], rounds: int = 2) -> list[str]:
    """Wall time of the same projections at each ``controller.ROLLOUT_CHUNK``, rounds in alternating order (the
    machine's drift spreads over all sizes); the rollouts must come out identical."""
    from simdiff.physics import controller

    default, wall = controller.ROLLOUT_CHUNK, {c: 0.0 for c in chunks}
    first: dict[str, np.ndarray] = {}
    try:
        for r in range(rounds):
            for chunk in chunks if r % 2 == 0 else chunks[::-1]:
                controller.ROLLOUT_CHUNK = chunk
                for name, joints in clips.items():
                    result = project(joints, Environment(), mode=mode, seed=seed)
                    wall[chunk] += result.wall_s
                    if not np.array_equal(first.setdefault(name, result.joints), result.joints):
                        raise SystemExit(f"rollout chunk {chunk} changed the rollout of {name}")
    finally:
        controller.ROLLOUT_CHUNK = default
    sim = rounds * sum((len(j) - 1) / 20 for j in clips.values())
    lines = [f"### Planner rollout chunking ({mode} mode, seed {seed}, {rounds} rounds in alternating order)", "",
             "The same projections of every clip at each `controller.ROLLOUT_CHUNK` (sampled rollouts per "
             "mujoco.rollout task); identical rollouts checked.", "",
             "| rollouts per task | wall s | RT factor | wall ratio to the first |", "|---|---|---|---|"]
    lines += [f"| {c}{' (default)' if c == default else ''} | {wall[c]:.1f} | {sim / wall[c]:.2f}x | "
              f"{wall[c] / wall[chunks[0]]:.2f} |" for c in chunks]
    return lines


def _apex(result, joints: np.ndarray) -> float:
    return float(result.joints[:, 0, 1].max() - result.joints[0, 0, 1])


def _environment(clips: dict[str, np.ndarray], seeds: list[int], mode: str, wind: bool = True,
                 retime: bool = False) -> list[str]:
    lines = [f"### Environment response ({mode} mode, seeds {seeds})", "",
             "Pelvis apex = highest pelvis height minus the first frame's (m), mean over seeds; falls counted; "
             "d_L2 (raw features) against the reference tracked, mean over seeds.", "",
             "| clip | " + " | ".join(f"g={g:g}" for g in GRAVITIES) + " | monotone |",
             "|---|" + "---|" * (len(GRAVITIES) + 1)]
    variants = (False, True) if retime else (False,)
    for name in ENV_CLIPS:
        if name not in clips:
            continue
        joints = clips[name]
        recorded: dict[float, list] = {}
        for retimed in variants:
            cells, means = [], []
            for g in GRAVITIES:
                if retimed and abs(g) >= abs(EARTH_GRAVITY):  # retiming leaves these as recorded: same runs
                    runs = recorded[g]
                else:
                    runs = [project(joints, Environment(gravity=g), mode=mode, seed=s, retime_flights=retimed)
                            for s in seeds]
                recorded.setdefault(g, runs)
                apex = [_apex(r, joints) for r in runs]
                means.append(np.mean(apex))
                cells.append(f"{np.mean(apex):.3f} ({', '.join(f'{a:.2f}' for a in apex)}; "
                             f"falls {sum(r.fell for r in runs)}; d_L2 {np.mean([r.d_l2 for r in runs]):.2f})")
            mono = all(a >= b for a, b in zip(means, means[1:]))
            label = f"{name}, flights retimed" if retimed else name
            lines.append(f"| {label} | " + " | ".join(cells) + f" | {'yes' if mono else 'NO'} |")
    if not wind:
        return lines
    lines += ["", "Drift = last-frame pelvis displacement relative to the same seed without wind, along the wind's "
              "canonical axis (m), mean (per seed); wind acts on every body segment (simdiff.physics.wind).", "",
              "| clip | " + " | ".join(f"w=({w[0]:g},{w[1]:g})" for w in WINDS) + " | follows sign and size |",
              "|---|" + "---|" * (len(WINDS) + 1)]
    for name in ENV_CLIPS:
        if name not in clips:
            continue
        joints = clips[name]
        left, forward = canonical_axes(joints)
        calm = {s: project(joints, Environment(), mode=mode, seed=s) for s in seeds}
        cells, drift_by_wind = [], {}
        for wind in WINDS:
            axis, sign = (left, np.sign(wind[0])) if wind[0] else (forward, np.sign(wind[1]))
            drifts, falls = [], 0
            for s in seeds:
                r = project(joints, Environment(wind=wind), mode=mode, seed=s)
                falls += r.fell
                d = r.joints[-1, 0] - calm[s].joints[-1, 0]
                drifts.append(float(d[[0, 2]] @ axis[[0, 2]]))
            drift_by_wind[wind] = (np.mean(drifts), sign)
            cells.append(f"{np.mean(drifts):+.2f} ({', '.join(f'{d:+.2f}' for d in drifts)}; falls {falls})")
        x = [drift_by_wind[w][0] for w in WINDS[:4]]
        ok = x[0] < x[1] < 0 < x[2] < x[3] and drift_by_wind[WINDS[4]][0] < 0 < drift_by_wind[WINDS[5]][0]
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {'yes' if ok else 'NO'} |")
    return lines


def run(argv: list[str]) -> str:
    p = argparse.ArgumentParser(prog="python -m bench physics", description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--modes", default="quality,fast")
    p.add_argument("--clips", default="")
    p.add_argument("--library", type=int, default=0, help="also track this many built-in library clips")
    p.add_argument("--skip-env", action="store_true")
    p.add_argument("--env-only", action="store_true")
    p.add_argument("--env-mode", default="quality", choices=("quality", "fast"))
    p.add_argument("--skip-wind", action="store_true", help="environment response: the gravity sweep only")
    p.add_argument("--retime-flights", action="store_true",
                   help="gravity sweep: also with project(..., retime_flights=True), side by side")
    p.add_argument("--filmstrips", type=Path, default=FIGURES, help=f"PNG folder (default {FIGURES.name}/)")
    p.add_argument("--no-filmstrips", action="store_true")
    p.add_argument("--rollout-chunks", type=_chunk_sizes, default=[],
                   help="e.g. 6,1: time the planner's rollouts at these chunk sizes")
    args = p.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")]
    clips = {**_clips([c for c in args.clips.split(",") if c] or None), **_library(args.library)}
    start = time.perf_counter()
    lines: list[str] = []
    if not args.env_only:
        strips = None if args.no_filmstrips else args.filmstrips
        lines += _tracking(clips, seeds, args.modes.split(","), strips)
        if strips is not None:
            first = args.modes.split(",")[0]
            links = [f"[{n}]({_relative(strips / f'{n}_{first}.png')})" for n in clips]
            lines += ["", "Filmstrips (reference grey, simulation blue, first seed): " + ", ".join(links)]
    if args.rollout_chunks:
        lines += [""] + _chunking(clips, seeds[0], args.modes.split(",")[0], args.rollout_chunks)
    if not args.skip_env:
        lines += [""] + _environment(clips, seeds, args.env_mode, wind=not args.skip_wind,
                                   retime=args.retime_flights)
    lines += ["", f"Wall time {time.perf_counter() - start:.0f} s; load average after {os.getloadavg()[0]:.1f}."]
    return "\n".join(lines)
