"""Where a model's floor penetration comes from: which joint sinks, and under which prompts.

    python examples/recipes/penetration_breakdown.py simdiff-small --samples 64 --alphas 0,1 --out pen.json

One sample per caption of the first ``--samples`` draws of a split (the caption's own length, ``--seed``), at
Earth gravity without wind, per alpha: the pooled CLoSD metrics, ``penetration_by_joint`` (the lowest joint of
each penetrating frame) and the prompts with the most penetration. Public API only (``simdiff.generate`` and the
evaluation helpers). Prints Markdown; ``--out`` also writes the figures as JSON.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from simdiff.errors import SimDiffError
from simdiff.evaluation import physics_metrics
from simdiff.evaluation.physics_metrics import penetration_by_joint
from simdiff.evaluation.t2m_dataset import CaptionedMotions
from simdiff.generation import generate, load_model
from simdiff.skeleton import FPS


def breakdown(model: str, data: str, split: str, samples: int, alphas: list[float], seed: int,
              worst: int = 8) -> dict:
    loaded = load_model(model)
    captions = CaptionedMotions(Path(data), split)
    rng = np.random.default_rng(seed)
    draws = captions.draws(rng, rng.permutation(len(captions))[:samples])
    out = {"model": model, "data": data, "split": split, "samples": len(draws), "seed": seed, "alphas": {}}
    for alpha in alphas:
        joints = [generate(d.caption.text, alpha=alpha, seconds=d.length / FPS, seed=seed + i, model=loaded)[0].joints
                  for i, d in enumerate(draws)]
        pooled = physics_metrics(joints)
        ranked = sorted(zip(pooled["per_clip"], draws), key=lambda pair: -pair[0]["penetration"])[:worst]
        out["alphas"][str(alpha)] = {
            **{k: pooled[k] for k in ("penetration", "floating", "sliding", "skating_ratio")},
            "by_joint": penetration_by_joint(joints),
            "worst": [{"prompt": d.caption.text, "penetration": c["penetration"]} for c, d in ranked
                      if c["penetration"] > 0],
        }
    return out


def render(result: dict) -> str:
    lines = [f"Penetration of `{result['model']}` on {result['samples']} `{result['split']}` captions "
             f"(seed {result['seed']}, g -9.81, no wind)", ""]
    for alpha, row in result["alphas"].items():
        lines.append(f"alpha {alpha}: penetration {row['penetration']:.3f} mm, floating {row['floating']:.1f} mm, "
                     f"sliding {row['sliding']:.3f} mm/frame")
        lines += ["", "| lowest joint | frames | penetration mm |", "|---|---|---|"]
        lines += [f"| {name} | {v['frames']} | {v['penetration']:.3f} |" for name, v in row["by_joint"].items()]
        lines += ["", "| prompt | penetration mm |", "|---|---|"]
        lines += [f"| {w['prompt']} | {w['penetration']:.2f} |" for w in row["worst"]]
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("model", help="bundled model name or checkpoint path")
    parser.add_argument("--data", default="datasets/library", help="HumanML3D-format folder with the split")
    parser.add_argument("--split", default="test")
    parser.add_argument("--samples", type=int, default=64)
    parser.add_argument("--alphas", default="0,1", help="comma-separated adapter scales")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", help="also write the figures here as JSON")
    args = parser.parse_args(argv)
    try:
        alphas = [float(a) for a in args.alphas.split(",")]
    except ValueError:
        print(f"penetration_breakdown: --alphas: expected comma-separated numbers, got {args.alphas!r}",
              file=sys.stderr)
        return 2
    if args.samples < 1:
        print(f"penetration_breakdown: --samples: expected >= 1, got {args.samples}", file=sys.stderr)
        return 2
    try:
        result = breakdown(args.model, args.data, args.split, args.samples, alphas, args.seed)
    except SimDiffError as exc:
        print(f"penetration_breakdown: {exc}", file=sys.stderr)
        return 2
    print(render(result))
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
