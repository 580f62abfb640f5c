"""Text-motion quality, foot plants and environment response of a checkpoint at several classifier-free guidance
scales: the figures behind a model card's guidance choice.

    python examples/recipes/probe_guidance.py simdiff-small --guidances 1,1.5,2,2.5 --out probe_guidance.json

Why: MDM's guidance 2.5 was chosen for MDM's network. Guidance extrapolates the conditional prediction away from the
unconditional one, uncond + s (cond - uncond), in the normalised features, where the root's velocity channels have
a standard deviation about 25x smaller than the rest: a small model's "walk" minus its "anything" becomes a root
that outruns its own legs at s = 2.5 (the bundled model's walks went 0.9-3.8 m/s with toes planted 3-9% of the
time, the library's 0.6-1.3 m/s and 77%).

Per guidance, on the same validation draws and noise (``--split val``: the test split stays untouched):

- the backbone (alpha 0) and SimDiff (the checkpoint's default alpha) on ``--samples`` captioned windows: R-precision
  top-3, MM-Dist, FID, Diversity (the shipped evaluator), CLoSD penetration / floating / sliding, the share of
  frames whose pelvis jumps vertically by more than 2 g, and toes planted (:func:`foot_plants`);
- locomotion: ``--seeds`` samples of each walk/run prompt, 6 s, Earth: root speed and toes planted;
- SimDiff's environment response (``probe_alpha.probe`` at the default alpha): apex-vs-gravity Spearman rho, the
  wind's sign at 10 N, and how many jump samples the simulator's input check refuses.
The ground-truth windows' figures come first, for scale.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # probe_alpha beside this file

from probe_alpha import JUMPS, probe  # noqa: E402,F401 (JUMPS: what the response probe samples)

from simdiff.errors import SimDiffError  # noqa: E402
from simdiff.evaluation.physics_metrics import foot_plants, smoothness  # noqa: E402

LOCOMOTION = ("a person walks forward.", "a person walks forward slowly.", "a person runs forward.",
              "a person jogs in a circle.")
SAMPLER = "ddim50"


def motion_figures(evaluator, draws, features, seed: int) -> dict[str, float]:
    from simdiff.evaluation.protocol import joints_of, pooled_physics, text_metrics

    joints = joints_of(features)
    out = {k: float(v) for k, v in text_metrics(evaluator, draws, features, np.random.default_rng(seed)).items()}
    out.update(pooled_physics(joints))
    out["jitter_ratio"] = float(smoothness(joints)["jitter_ratio"])
    out["planted"] = foot_plants(joints)["planted"]
    return out


def locomotion_figures(features: list[np.ndarray]) -> dict[str, float]:
    from simdiff.evaluation.protocol import joints_of
    from simdiff.skeleton import FPS

    joints = joints_of(features)
    speed = [float(np.linalg.norm(j[-1, 0, [0, 2]] - j[0, 0, [0, 2]]) / ((len(j) - 1) / FPS)) for j in joints]
    return {"speed": speed, "speed_median": float(np.median(speed)), "planted": foot_plants(joints)["planted"]}


def probe_guidance(loaded, guidances: list[float], *, data: Path, split: str, samples: int, seeds: int,
                   workers: int, response_seeds: int, seed: int = 0, progress=print) -> dict:
    from simdiff.evaluation.evaluator import load_evaluator
    from simdiff.evaluation.parallel import Workers
    from simdiff.evaluation.protocol import Generator, evaluation_draws
    from simdiff.evaluation.t2m_dataset import CaptionedMotions
    from simdiff.skeleton import FPS

    evaluator = load_evaluator()
    windows = CaptionedMotions(data, split)
    draws = evaluation_draws(windows, seed, 0, samples)  # the evaluation's first replication
    prompts, lengths = [d.caption.text for d in draws], [d.length for d in draws]
    walk_prompts = [p for p in LOCOMOTION for _ in range(seeds)]
    alpha = loaded.default_alpha if loaded.has_adapters else 0.0
    results: dict = {"ground truth": motion_figures(evaluator, draws, [d.motion for d in draws], seed),
                     "guidance": {}}
    rows = {"backbone": 0.0, "simdiff": alpha} if loaded.has_adapters else {"backbone": 0.0}
    for g in guidances:
        start = time.perf_counter()
        out: dict = {}
        with Workers(loaded, g, 8, workers, 1) if workers > 1 else contextlib.nullcontext() as pool:
            gen = Generator(loaded, g, 8, workers=pool)
            for name, a in rows.items():
                feats, _ = gen.run_set(prompts, lengths, SAMPLER, a, seed)
                walks, _ = gen.run_set(walk_prompts, [6 * FPS] * len(walk_prompts), SAMPLER, a, seed + 1)
                out[name] = {**motion_figures(evaluator, draws, feats, seed),
                             "locomotion": locomotion_figures(walks)}
        if loaded.has_adapters:
            r = probe(loaded, alpha, response_seeds, 4.0, guidance=g)
            out["response"] = {k: r[k] for k in ("rho_mean", "wind_sign", "wind_mean", "refused", "samples",
                                                 "jitter_ratio")}
        out["wall_s"] = time.perf_counter() - start
        results["guidance"][str(g)] = out
        progress(f"guidance {g:g}: {out['wall_s']:.0f} s")
    return results


def table(results: dict) -> str:
    lines = ["| guidance | row | R-prec top-3 | FID | MM-Dist | penetration mm | floating mm | sliding mm | "
             "jitter frames | toes planted | walk/run: median speed m/s, toes planted |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---|"]

    def row(g: str, name: str, r: dict) -> str:
        loco = r.get("locomotion")
        walk = f"{loco['speed_median']:.2f}, {loco['planted']:.0%}" if loco else ""
        return (f"| {g} | {name} | {r['r_precision_top3']:.3f} | {r['fid']:.2f} | {r['mm_dist']:.2f} | "
                f"{r['penetration']:.2f} | {r['floating']:.1f} | {r['sliding']:.2f} | {r['jitter_ratio']:.1%} | "
                f"{r['planted']:.0%} | {walk} |")

    lines.append(row("", "ground truth", results["ground truth"]))
    for g, out in results["guidance"].items():
        lines += [row(g, name, out[name]) for name in ("backbone", "simdiff") if name in out]
    resp = [(g, out["response"]) for g, out in results["guidance"].items() if "response" in out]
    if resp:
        lines += ["", "| guidance | apex rho (mean) | wind sign at 10 N | mean drift m | refused jump samples |",
                  "|---|---:|---:|---:|---:|"]
        lines += [f"| {g} | {r['rho_mean']:.2f} | {r['wind_sign']:.0%} | {r['wind_mean']:+.2f} | "
                  f"{r['refused']}/{r['samples']} |" for g, r in resp]
    return "\n".join(lines)


def _guidances(text: str) -> list[float]:
    try:
        values = [float(a) for a in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers >= 1, got {text!r}") from None
    if not values or not all(np.isfinite(v) and v >= 1.0 for v in values):
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers >= 1, got {text!r}")
    return values


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("model", help="bundled model name or checkpoint path")
    p.add_argument("--guidances", type=_guidances, default="1,1.5,2,2.5")
    p.add_argument("--data", type=Path, default=Path("datasets/library"))
    p.add_argument("--split", default="val")
    p.add_argument("--samples", type=int, default=64, help="captioned windows per row (a multiple of 32)")
    p.add_argument("--seeds", type=int, default=4, help="samples per locomotion prompt")
    p.add_argument("--response-seeds", type=int, default=3)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", type=Path, help="JSON file for every figure")
    args = p.parse_args(argv)
    if args.samples < 32 or args.samples % 32:
        p.error(f"--samples: expected a multiple of 32, got {args.samples}")
    for name in ("seeds", "response_seeds", "workers"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')}: expected at least 1, got {getattr(args, name)}")
    import torch

    from simdiff.generation import load_model

    torch.set_num_threads(1)
    try:
        loaded = load_model(args.model)
        results = probe_guidance(loaded, args.guidances, data=args.data, split=args.split, samples=args.samples,
                                 seeds=args.seeds, workers=args.workers, response_seeds=args.response_seeds)
    except SimDiffError as exc:
        print(f"probe_guidance: {exc}", file=sys.stderr)
        return 2
    print(table(results))
    if args.out:
        args.out.write_text(json.dumps({"model": str(args.model), "split": args.split, "samples": args.samples,
                                        **results}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
