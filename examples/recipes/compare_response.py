"""The full report's environment-response section for several models side by side, in minutes instead of an hour.

    python examples/recipes/compare_response.py simdiff-small runs/new-adapters/model.pt --out response.json

Why: choosing between adapter checkpoints needs the response targets first (apex against gravity, drift with the
wind, the unseen combination), and the full ``simdiff-eval`` spends 55 of its 59 minutes on the other sections.
This runs :func:`simdiff.evaluation.protocol.measure_response` at the report's full sizes (``--quick``: CI sizes)
for each model: the same prompts, seeds and noise as ``simdiff-eval``, so a model's numbers equal its report's.

Printed per model: Spearman rho of the pelvis apex against |g| per seed (how many reach the target <= -0.9);
flight time in Moon gravity against Earth's; per wind prompt the share of samples drifting along a 10 N wind, in
all and per axis and sign (+x, -x, +z, -z of the clip's frame); the unseen combination's "both effects" share.
"""
from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import sys
import threading
import time

import numpy as np

from simdiff.errors import SimDiffError
from simdiff.evaluation.environment_response import RHO_TARGET
from simdiff.evaluation.protocol import EvalConfig, measure_response

AXES = (("x", 1.0, "+x"), ("x", -1.0, "-x"), ("y", 1.0, "+z"), ("y", -1.0, "-z"))


def summarise(response: dict) -> dict:
    """The figures a model choice reads, from one ``measure_response`` result."""
    if "skipped" in response:
        return {"skipped": response["skipped"]}
    out: dict = {"gravity": {}, "wind": {}}
    for prompt, g in response["gravity"].items():
        rhos = np.asarray(g["rho_per_seed"], dtype=np.float64)
        flight = np.asarray(g["flight"], dtype=np.float64).mean(axis=1)
        gravities = list(g["gravities"])
        out["gravity"][prompt] = {
            "rho_met": int((rhos <= RHO_TARGET).sum()), "seeds": int(rhos.size),
            "rho_worst": float(np.nanmax(rhos)) if np.isfinite(rhos).any() else float("nan"),
            "flight_moon_s": float(flight[gravities.index(min(gravities, key=lambda v: abs(v + 1.62)))]),
            "flight_earth_s": float(flight[gravities.index(min(gravities, key=lambda v: abs(v + 9.81)))])}
    for prompt, w in response["wind"].items():
        strongest = w["strongest"]
        per_sign = {}
        for axis, sign, label in AXES:
            drifts = w[axis]["drift"][w[axis]["winds"].index(sign * strongest)]
            along = sign * np.asarray(drifts, dtype=np.float64)
            per_sign[label] = {"along": int((along > 0).sum()), "samples": int(along.size),
                               "mean_m": float(along.mean())}
        out["wind"][prompt] = {"sign_agreement": w["sign_agreement"], "samples": w["samples_at_strongest"],
                               "strongest": strongest, "per_sign": per_sign}
    unseen = response["unseen"]
    out["unseen"] = {"both_effects": unseen["both_effects"], "seeds": len(unseen["apex_gain"]),
                     "apex_gain_m": float(np.mean(unseen["apex_gain"])),
                     "drift_along_wind_m": float(np.mean(unseen["drift_along_wind"]))}
    return out


def table(names: list[str], summaries: list[dict]) -> list[str]:
    lines = ["| model | apex rho <= -0.9 (per prompt) | flight Moon / Earth s | wind sign at 10 N (per prompt) "
             "| per sign +x -x +z -z | unseen: both effects |", "|---|---|---|---|---|---|"]
    for name, s in zip(names, summaries):
        if "skipped" in s:
            lines.append(f"| {name} | {s['skipped']} | | | | |")
            continue
        rho = ", ".join(f"{g['rho_met']}/{g['seeds']}" for g in s["gravity"].values())
        flight = ", ".join(f"{g['flight_moon_s']:.2f} / {g['flight_earth_s']:.2f}" for g in s["gravity"].values())
        sign = ", ".join(f"{w['sign_agreement']:.0%} of {w['samples']}" for w in s["wind"].values())
        per = "; ".join(" ".join(f"{v['along']}/{v['samples']}" for v in w["per_sign"].values())
                        for w in s["wind"].values())
        u = s["unseen"]
        lines.append(f"| {name} | {rho} | {flight} | {sign} | {per} | {u['both_effects']:.0%} of {u['seeds']} "
                     f"(apex {u['apex_gain_m']:+.2f} m, drift {u['drift_along_wind_m']:+.2f} m) |")
    return lines


def at_alpha(model: str, alpha: float):
    """The model loaded with ``alpha`` as its default adapter scale, the scale the response samples at; a copy,
    so the cached model other callers get keeps its own."""
    from simdiff.errors import ConfigError
    from simdiff.generation import load_model
    from simdiff.model.config import check_alpha

    loaded = load_model(model)
    if not loaded.has_adapters:
        raise ConfigError(f"--alpha: {model} has no adapters to scale")
    checkpoint = copy.deepcopy(loaded.checkpoint)
    adapters = checkpoint.model.adapters
    adapters.config = dataclasses.replace(adapters.config, default_alpha=check_alpha(alpha))
    return dataclasses.replace(loaded, checkpoint=checkpoint, _text_encoder=None, _lock=threading.Lock())


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                epilog="example: python examples/recipes/compare_response.py simdiff-small "
                                       "runs/new-adapters/model.pt")
    p.add_argument("models", nargs="+", help="bundled model names or checkpoint paths")
    p.add_argument("--data", default="datasets/library",
                   help="HumanML3D-format folder with a test split (default: the built-in library); the response "
                        "samples its own prompts, so only a report's other sections read its motions")
    p.add_argument("--quick", action="store_true", help="simdiff-eval --quick's response sizes")
    p.add_argument("--seeds", type=int, help="samples per setting (default: the chosen sizes', 6 or 3)")
    p.add_argument("--workers", type=int, default=2, help="processes to sample in (each one torch thread)")
    p.add_argument("--alpha", type=float,
                   help="adapter scale for every model (default: each checkpoint's own default alpha)")
    p.add_argument("--out", help="JSON file: every model's full response section and its summary")
    args = p.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    overrides = {} if args.seeds is None else {"response_seeds": args.seeds}
    try:
        config = (EvalConfig.quick if args.quick else EvalConfig.full)(**overrides)
    except SimDiffError as exc:
        p.error(str(exc))
    responses, summaries = [], []
    names = args.models if args.alpha is None else [f"{n} at alpha {args.alpha:g}" for n in args.models]
    for name, model in zip(names, args.models):
        start = time.perf_counter()
        try:
            loaded = model if args.alpha is None else at_alpha(model, args.alpha)
            response = measure_response(loaded, args.data, config, workers=args.workers)
        except SimDiffError as exc:
            print(f"compare_response: {name}: {exc}", file=sys.stderr)
            return 2
        responses.append(response)
        summaries.append(summarise(response))
        print(f"{name}: {time.perf_counter() - start:.0f} s", file=sys.stderr, flush=True)
    print("\n".join(table(names, summaries)))
    if args.out:
        with open(args.out, "w") as fh:
            json.dump({"config": {"response_seeds": config.response_seeds, "quick": args.quick, "alpha": args.alpha},
                       "models": [{"model": n, "summary": s, "response": r}
                                  for n, s, r in zip(args.models, summaries, responses)]}, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
