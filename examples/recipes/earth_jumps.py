"""Do the jumps jump? Earth jump prompts through several models: apex, flight, forward progress, floor metrics.

    python examples/recipes/earth_jumps.py                              # backbone, simdiff-small, simdiff-small-binary
    python examples/recipes/earth_jumps.py --models simdiff-small runs/new/model.pt --seeds 8 --out jumps.json

Why: the CLoSD floor metrics reward a motion that never leaves the floor, so a model can float less than the
recorded motions (ground truth floats ~19 mm on the library's test split: it jumps) by not jumping. This measures
what the metrics cannot: per prompt and model, over ``--seeds`` samples (``num_samples`` of one ``generate`` call,
the same noise for every model), the pelvis apex, the flight time (every foot joint 12 cm above the clip's floor),
how many samples fly at all, the forward progress (pelvis z from first to last frame, the body's facing at frame
0), and penetration / floating of those samples. "backbone" is the default model at alpha 0. Earth gravity, no
wind (what a binary-setting model accepts). Public API only.
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from simdiff.errors import SimDiffError
from simdiff.evaluation import physics_metrics
from simdiff.evaluation.environment_response import flight_time, horizontal_drift, pelvis_apex
from simdiff.generation import generate, load_model

PROMPTS = ("a person jumps in place twice.", "a person jumps forward twice.", "a person jumps forward.",
           "a person performs a broad jump.")
MODELS = ("backbone", "simdiff-small", "simdiff-small-binary")


def measure(model: str, prompt: str, seeds: int, seconds: float, seed: int, cache: dict,
            sampler: str = "ddim50") -> dict:
    name, alpha = ("simdiff-small", 0.0) if model == "backbone" else (model, None)
    if name not in cache:
        cache[name] = load_model(name)
    motions = generate(prompt, alpha=alpha, seconds=seconds, seed=seed, num_samples=seeds, model=cache[name],
                       sampler=sampler)
    joints = [m.joints for m in motions]
    flights = [flight_time(j) for j in joints]
    floor = physics_metrics(joints)
    return {"model": model, "prompt": prompt, "apex_m": float(np.mean([pelvis_apex(j) for j in joints])),
            "flight_s": float(np.mean(flights)), "flying": int(sum(f > 0 for f in flights)), "samples": seeds,
            "forward_m": float(np.mean([horizontal_drift(j)[1] for j in joints])),
            "penetration_mm": float(floor["penetration"]), "floating_mm": float(floor["floating"])}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--models", nargs="+", default=list(MODELS),
                   help="model names or checkpoint paths; 'backbone' = the bundled default at alpha 0")
    p.add_argument("--prompts", nargs="+", default=list(PROMPTS))
    p.add_argument("--seeds", type=int, default=6, help="samples per prompt and model")
    p.add_argument("--seconds", type=float, default=4.0)
    p.add_argument("--seed", type=int, default=17)
    p.add_argument("--sampler", default="ddim50")
    p.add_argument("--out", help="also write the rows as JSON here")
    args = p.parse_args(argv)
    cache: dict = {}
    rows = []
    print("| prompt | model | apex m | flight s | flying | forward m | penetration mm | floating mm |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    try:
        for prompt in args.prompts:
            for model in args.models:
                r = measure(model, prompt, args.seeds, args.seconds, args.seed, cache, args.sampler)
                rows.append(r)
                print(f"| {prompt} | {model} | {r['apex_m']:.2f} | {r['flight_s']:.2f} | {r['flying']} of "
                      f"{r['samples']} | {r['forward_m']:+.2f} | {r['penetration_mm']:.2f} | {r['floating_mm']:.1f} |",
                      flush=True)
    except SimDiffError as exc:
        print(f"earth_jumps: {exc}", file=sys.stderr)
        return 2
    if args.out:
        with open(args.out, "w", encoding="utf-8") as f:
            json.dump({"args": vars(args), "rows": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
