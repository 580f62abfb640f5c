"""Frame-to-frame smoothness of generated motions, for several models side by side (and the library's own clips).

    python examples/recipes/smoothness.py simdiff-small runs/new-adapters/model.pt --seeds 3

Why: MDM's L2 loss cannot tell an error that alternates from frame to frame from a smooth one, and adapters trained
with it on a few hundred clips make the whole body jump up and down between frames (a Moon jump's pelvis moving
0.5 m from one frame to the next). Penetration, floating and sliding average over that jitter; this measures it.
It also measures foot plants (:func:`simdiff.evaluation.physics_metrics.foot_plants`): how often a toe stands
still in the recovered joints, and how often the model's own velocity channels say it does. A walk whose channels
plant the feet 60% of the time while the joints plant them 3% glides over the floor.

For each model: the prompts below (or ``--prompts``) under Earth, g -3.71, g -1.62 and a 10 N wind, ``--seeds``
seeds each (DDIM-50, the checkpoint's default alpha; ``--backbone`` adds the first model at alpha 0), then
:func:`simdiff.evaluation.physics_metrics.smoothness` (mean joint acceleration, share of frames whose pelvis
accelerates vertically by more than 20 m/s^2) and the CLoSD metrics, per condition and pooled. The first line is
the built-in library's test clips (the motions the backbone learned), for scale. ``--data`` adds a simulator-augmented
dataset (the motions the adapters learned) split by the rollout's gravity and by jump or other family, so a
model's jitter can be told apart from its training data's.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from simdiff.errors import SimDiffError
from simdiff.evaluation import physics_metrics
from simdiff.evaluation.physics_metrics import foot_plants, smoothness

PROMPTS = ("a person jumps in place", "a person jumps forward", "a person walks forward",
           "a person hops on one leg", "a person waves with the right hand")
CONDITIONS = {"earth": (-9.81, (0.0, 0.0)), "g -3.71": (-3.71, (0.0, 0.0)), "moon": (-1.62, (0.0, 0.0)),
              "wind +x 10 N": (-9.81, (10.0, 0.0))}


def measure(motions: list[np.ndarray], features: list[np.ndarray]) -> dict[str, float]:
    """``features``: the 263-d features each motion's joints were recovered from."""
    smooth, closd, plants = smoothness(motions), physics_metrics(motions), foot_plants(motions, features=features)
    return {"jitter_ratio": smooth["jitter_ratio"], "acceleration": smooth["acceleration"],
            **{k: closd[k] for k in ("penetration", "floating", "sliding")},
            "planted": plants["planted"], "planted_by_velocity": plants["planted_by_velocity"]}


def sample_model(model: str, seeds: int, alpha: float | None,
                 prompts: tuple[str, ...] = PROMPTS) -> dict[str, dict[str, float]]:
    from simdiff.generation import generate, load_model

    loaded = load_model(model)
    rows, everything = {}, []
    for name, (gravity, wind) in CONDITIONS.items():
        motions = [generate(p, gravity=gravity, wind=wind, seed=s, alpha=alpha, model=loaded)[0]
                   for p in prompts for s in range(seeds)]
        rows[name] = measure([m.joints for m in motions], [m.features for m in motions])
        everything += motions
    rows["all"] = measure([m.joints for m in everything], [m.features for m in everything])
    return rows


def library_reference(root: Path, count: int = 60) -> dict[str, float] | None:
    """The first ``count`` test clips, their joints recovered from ``new_joint_vecs/`` as a model's are."""
    from simdiff.motion import features_to_joints

    ids = (root / "test.txt").read_text().split()[:count] if (root / "test.txt").is_file() else []
    feats = [np.load(root / "new_joint_vecs" / f"{i}.npy") for i in ids
             if (root / "new_joint_vecs" / f"{i}.npy").is_file()]
    return measure([features_to_joints(f) for f in feats], feats) if feats else None


#: Gravity bands of ``--data``'s rows: (label, lowest g, highest g), g_z in m/s^2.
GRAVITY_BANDS = (("g >= -5 (Moon-like)", -5.0, 0.0), ("-12 <= g < -5 (Earth-like)", -12.0, -5.0),
                 ("g < -12 (strong)", -1e9, -12.0))


def dataset_reference(root: Path, library: Path) -> dict[str, dict[str, float]]:
    """An augmented dataset's train clips (``phi/<id>.json`` beside ``new_joint_vecs/``), each band of
    :data:`GRAVITY_BANDS` over its jump families (those of :mod:`simdiff.data.library.jumping`, found through each
    rollout's ``source_id`` in the library's ``meta/``) and over the rest; the row name gives the clip count."""
    from simdiff.data.library import FAMILIES
    from simdiff.motion import features_to_joints

    jumps = {name for name, fn in FAMILIES.items() if fn.__module__.endswith(".jumping")}
    ids = (root / "train.txt").read_text().split() if (root / "train.txt").is_file() else []
    if not ids:
        raise SimDiffError(f"--data: {root} has no train.txt listing its clips")
    groups: dict[str, list[np.ndarray]] = {}
    for i in ids:
        phi_file = root / "phi" / f"{i}.json"
        if not phi_file.is_file():
            raise SimDiffError(f"--data: {phi_file} is missing (not a simulator-augmented dataset?)")
        phi = json.loads(phi_file.read_text())
        meta = library / "meta" / f"{phi['source_id']}.json"
        if not meta.is_file():
            raise SimDiffError(f"--data: the source clip's {meta} is missing (pass the library the data came from)")
        kind = "jumps" if json.loads(meta.read_text())["family"] in jumps else "other"
        band = next(label for label, lo, hi in GRAVITY_BANDS if lo <= phi["gravity"] < hi)
        groups.setdefault(f"{kind}, {band}", []).append(np.load(root / "new_joint_vecs" / f"{i}.npy"))
    return {f"{name} ({len(feats)} clips)": measure([features_to_joints(f) for f in feats], feats)
            for name, feats in sorted(groups.items())}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("models", nargs="+", help="bundled model names or checkpoint paths")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--prompts", nargs="+", default=list(PROMPTS),
                   help="prompts to sample (default: five jumps, walks, hops and waves)")
    p.add_argument("--backbone", action="store_true", help="also the first model at alpha 0 (its backbone alone)")
    p.add_argument("--library", type=Path, default=Path("datasets/library"), help="library folder for the GT row")
    p.add_argument("--data", type=Path, help="also a simulator-augmented dataset's clips, by gravity band")
    p.add_argument("--out", type=Path, help="write every figure as JSON here")
    args = p.parse_args(argv)
    if args.seeds < 1:
        p.error(f"--seeds: expected at least 1, got {args.seeds}")
    runs = [(m, None) for m in args.models] + ([(args.models[0], 0.0)] if args.backbone else [])
    results: dict[str, dict] = {}
    reference = library_reference(args.library)
    if reference is not None:
        results["library test clips"] = {"all": reference}
    try:
        if args.data is not None:
            results[f"{args.data} (train)"] = dataset_reference(args.data, args.library)
        for model, alpha in runs:
            label = model if alpha is None else f"{model} (alpha 0)"
            results[label] = sample_model(model, args.seeds, alpha, tuple(args.prompts))
    except SimDiffError as exc:
        print(f"smoothness: {exc}", file=sys.stderr)
        return 2
    print("| motions | condition | jitter frames | joint accel m/s^2 | penetration mm | floating mm | sliding mm | "
          "toes planted (joints / velocity channels) |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for label, rows in results.items():
        for cond, r in rows.items():
            print(f"| {label} | {cond} | {r['jitter_ratio']:.1%} | {r['acceleration']:.1f} | {r['penetration']:.2f} | "
                  f"{r['floating']:.1f} | {r['sliding']:.2f} | {r['planted']:.0%} / {r['planted_by_velocity']:.0%} |")
    if args.out:
        args.out.write_text(json.dumps(results, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
