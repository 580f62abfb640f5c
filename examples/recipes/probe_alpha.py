"""Environment response of a checkpoint at several adapter scales: the figures behind a model card's alpha choice.

    python examples/recipes/probe_alpha.py runs/adapters/model.pt --alphas 0.1,0.5,1 --out probe.json

Per alpha, over ``--seeds`` samples that share their noise across environments (so each sample is a series):
Spearman rho of the pelvis apex against |g| for g in {-1.62, -3.71, -9.81, -15, -20} per sample and jump prompt
(target <= -0.9); the wind's added drift (same sample with and without wind, along the wind) at |w| = 10 N on
each axis and sign, for the jumps and a walk, and the share that follows the wind (target >= 95%; pooled, and per
prompt); how many jump samples the physics
projection would refuse (``check_motion``: teleporting root, bones that change length); and CLoSD floor metrics
of 2 samples of each of 6 everyday captions at Earth gravity; frame-to-frame smoothness (``smoothness``: the share
of frames whose pelvis jumps vertically by more than 2 g, and mean joint acceleration) over every sample. Public
API only (``simdiff.generate`` and the evaluation helpers); text-motion quality is ``simdiff-eval --split val``'s
job.
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from simdiff.errors import SimDiffError
from simdiff.evaluation import physics_metrics
from simdiff.evaluation.physics_metrics import smoothness
from simdiff.evaluation.environment_response import GRAVITIES, flight_time, pelvis_apex, spearman_rho, wind_drift
from simdiff.generation import generate, load_model
from simdiff.physics.projection import check_motion

WINDS = ((10.0, 0.0), (-10.0, 0.0), (0.0, 10.0), (0.0, -10.0))
JUMPS = ("a person jumps in place twice.", "a person jumps forward.")
WALK = "a person walks forward."  # the wind probe's walk (the full report's wind prompts are a jump and this)
EVERYDAY = ("a person walks forward.", "a person waves with the right hand.", "a person does a squat.",
            "a person runs forward.", "a person kicks with the left leg.", "a person hops on one foot.")


def _refused(motions: list[np.ndarray]) -> int:
    count = 0
    for joints in motions:
        try:
            check_motion(joints)
        except SimDiffError:
            count += 1
    return count


def probe(model, alpha: float, seeds: int, seconds: float, guidance: float | None = None) -> dict:
    """``guidance``: the classifier-free guidance scale (None: the checkpoint's default)."""
    def sample(prompt, gravity=-9.81, wind=(0.0, 0.0), n=seeds, seed=0):
        return [m.joints for m in generate(prompt, gravity=gravity, wind=wind, alpha=alpha, seconds=seconds,
                                           seed=seed, num_samples=n, model=model, guidance=guidance)]

    start = time.perf_counter()
    out = {"rho": [], "apex": {}, "flight": {}, "wind": {}, "refused": 0, "samples": 0}
    every: list[np.ndarray] = []  # all of them, for the frame-to-frame smoothness
    for prompt in JUMPS:
        by_g = {g: sample(prompt, gravity=g) for g in GRAVITIES}
        for motions in by_g.values():
            out["refused"] += _refused(motions)
            out["samples"] += len(motions)
            every += motions
        apex = np.array([[pelvis_apex(j) for j in by_g[g]] for g in GRAVITIES])  # (gravities, seeds)
        out["rho"] += [spearman_rho([abs(g) for g in GRAVITIES], apex[:, s]) for s in range(seeds)]
        out["apex"][prompt] = apex.mean(axis=1).tolist()
        out["flight"][prompt] = [float(np.mean([flight_time(j) for j in by_g[g]])) for g in GRAVITIES]
        calm = by_g[-9.81]
        for wind in WINDS:
            motions = sample(prompt, wind=wind)
            out["refused"] += _refused(motions)
            out["samples"] += len(motions)
            every += motions
            out["wind"][f"{prompt} {wind}"] = [wind_drift(m, c, wind) for m, c in zip(motions, calm)]
    # A walk's wind too, as the full report asks: a model can answer jumps and walks differently (the v6 candidate
    # of the simdiff-small card took the wind's sign in 98% of jumps and drifted its walks against a +x wind).
    calm = sample(WALK)
    for wind in WINDS:
        out["wind"][f"{WALK} {wind}"] = [wind_drift(m, c, wind) for m, c in zip(sample(WALK, wind=wind), calm)]
    everyday = [j for prompt in EVERYDAY for j in sample(prompt, n=2, seed=7)]
    out["refused_everyday"] = _refused(everyday)
    metrics = physics_metrics(everyday)
    out["everyday_metrics"] = {k: float(metrics[k]) for k in ("penetration", "floating", "sliding", "skating_ratio")}
    smooth = smoothness(every + everyday)
    out["jitter_ratio"], out["acceleration"] = float(smooth["jitter_ratio"]), float(smooth["acceleration"])
    drifts = np.concatenate([np.asarray(v) for v in out["wind"].values()])
    out["wind_sign"] = float((drifts > 0).mean())
    out["wind_sign_by_prompt"] = {p: float((np.concatenate([np.asarray(v) for k, v in out["wind"].items()
                                                            if k.startswith(f"{p} (")]) > 0).mean())
                                  for p in (*JUMPS, WALK)}
    out["wind_mean"] = float(drifts.mean())
    rho = np.asarray(out["rho"], dtype=np.float64)
    out["rho_mean"] = float(rho[np.isfinite(rho)].mean()) if np.isfinite(rho).any() else float("nan")  # alpha 0: none
    out["wall_s"] = time.perf_counter() - start
    return out


def _alphas(text: str) -> list[float]:
    try:
        values = [float(a) for a in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers in [0, 1], got {text!r}") from None
    if not all(0.0 <= a <= 1.0 for a in values):
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers in [0, 1], got {text!r}")
    return values


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                epilog="example: python examples/recipes/probe_alpha.py simdiff-small --alphas 0.1,1")
    p.add_argument("model", help="bundled model name or checkpoint path")
    p.add_argument("--alphas", type=_alphas, default="0.1,0.2,0.3,0.5,0.7,0.85,1")
    p.add_argument("--seeds", type=int, default=3, choices=range(1, 33), metavar="N", help="samples per setting")
    p.add_argument("--seconds", type=float, default=4.0)
    p.add_argument("--out", help="JSON file for every figure (per sample)")
    args = p.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    try:
        model = load_model(args.model)
    except SimDiffError as exc:
        p.error(str(exc))
    results = {}
    for alpha in args.alphas:
        r = results[alpha] = probe(model, alpha, args.seeds, args.seconds)
        print(f"alpha {alpha:g}: rho mean {r['rho_mean']:.2f} (per series {np.round(r['rho'], 1).tolist()}), "
              f"wind sign {r['wind_sign']:.0%} mean {r['wind_mean']:+.2f} m, refused {r['refused']}/{r['samples']} "
              f"+ {r['refused_everyday']}/{2 * len(EVERYDAY)} everyday, floor {r['everyday_metrics']}, "
              f"jitter frames {r['jitter_ratio']:.1%}, "
              f"{r['wall_s']:.0f} s", flush=True)
    if args.out:
        with open(args.out, "w") as fh:
            json.dump({"model": str(args.model), "seeds": args.seeds, "seconds": args.seconds,
                       "alphas": {str(a): r for a, r in results.items()}}, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
