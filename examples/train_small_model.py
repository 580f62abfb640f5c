"""Train a small SimDiff backbone from your own motion clips (22-joint .npy files at 20 fps) and captions.

This is how the backbone of the bundled simdiff-small model was made (stage 1 of its MODEL_CARD.md; the
adapters were trained on it afterwards), from the built-in library:

    simdiff-dataset library --out datasets/library --clips 2000   # docs/library.md
    python examples/train_small_model.py --data datasets/library --out runs/provisional --minutes 30 \\
        --bundle runs/backbone-bundle

From your own clips: they become a HumanML3D-format folder (features through the official representation,
left/right mirrored copies as HumanML3D adds them), then ``simdiff-train`` trains on it:

    python examples/train_small_model.py --joints-dir my_clips --captions captions.json --out runs/small

captions.json maps a clip's file stem to its captions: {"walk_01": ["a person walks forward", ...], ...}.
Without --captions, the built-in captions for the shared CMU/DeepMimic clips are used.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from simdiff.data import folder
from simdiff.data.mirror import MIRROR_PREFIX, mirror_text
from simdiff.motion import joints_to_features, mirror_features, mirror_joints
from simdiff.normalization import compute_stats

#: Hand-written captions for the real clips shipped beside the project (shared/mocap/joints22).
SHARED_CLIP_CAPTIONS = {
    "cmu_02_01": ["a person walks forward", "someone walks straight ahead at a normal pace",
                  "a man takes a few steps forward"],
    "cmu_12_01": ["a person walks forward slowly", "someone walks ahead in a straight line",
                  "a person strolls forward"],
    "cmu_131_03": ["a person walks forward, hops on one foot and stops", "someone starts moving, hops, then stops",
                   "a person hops forward on one leg and comes to a stop"],
    "deepmimic_cartwheel": ["a person does a cartwheel", "someone turns a cartwheel to the side",
                            "a person flips sideways over their hands"],
    "deepmimic_dance_a": ["a person dances", "someone dances in place swinging their arms",
                          "a person does a short dance"],
    "deepmimic_jump": ["a person jumps forward", "someone jumps forward with both feet",
                       "a person leaps ahead and lands"],
    "deepmimic_spinkick": ["a person does a spinning kick", "someone spins and kicks with the right leg",
                           "a person turns around and kicks"],
}

def build_dataset(joints_dir: Path, captions: dict[str, list[str]], out: Path, stats_dir: Path | None) -> Path:
    """Write a HumanML3D-format folder (features, captions, train split, Mean/Std) and return it."""
    ids, feats = [], []
    for stem, texts in sorted(captions.items()):
        matches = sorted(joints_dir.glob(f"{stem}*.npy"))
        if not matches:
            raise SystemExit(f"--joints-dir: no {stem}*.npy in {joints_dir}")
        joints = np.load(matches[0]).astype(np.float32)
        features = joints_to_features(joints)
        # The mirror image is mirrored in the features too, channel by channel (exact), rather than re-encoded
        # from mirrored joints: re-encoding retargets onto a template whose left and right bones differ slightly,
        # which turns the heading and moves the root sideways (docs/library.md, `simdiff-dataset mirror`).
        for clip_id, clip, f, lines in ((stem, joints, features, texts),
                                        (MIRROR_PREFIX + stem, mirror_joints(joints), mirror_features(features),
                                         [mirror_text(t) for t in texts])):
            folder.write_npy(out / folder.JOINTS_DIR / f"{clip_id}.npy", clip)
            folder.write_npy(out / folder.FEATURES_DIR / f"{clip_id}.npy", f)
            folder.write_captions(out / folder.TEXTS_DIR / f"{clip_id}.txt",
                                  [folder.Caption(t, tuple(f"{w}/OTHER" for w in t.split())) for t in lines])
            ids.append(clip_id)
            feats.append(f)
    if stats_dir is not None:
        mean, std = folder.load_stats_files(stats_dir)
    else:
        mean, std = compute_stats(feats)
    folder.write_npy(out / "Mean.npy", mean)
    folder.write_npy(out / "Std.npy", std)
    folder.write_split(out, "train", ids)
    return out


def bundle(run_model_dir: Path, dest: Path, **meta: object) -> Path:
    """Copy a trained backbone into a model folder with fresh (zero W_up) adapters, so the file already has the
    final shape: alpha and phi are accepted and have no effect until adapters are trained on phi-labelled data."""
    from simdiff.model import AdapterConfig, SimDiffModel, load_checkpoint, save_checkpoint

    trained = load_checkpoint(run_model_dir / "model.pt")
    model = SimDiffModel(trained.config.backbone, trained.config.adapters or AdapterConfig())
    model.backbone.load_state_dict(trained.model.backbone.state_dict())
    if trained.model.adapters is not None:
        model.adapters.load_state_dict(trained.model.adapters.state_dict())
    meta = {**trained.meta, "adapters_trained": trained.model.adapters is not None, **meta}
    path = save_checkpoint(dest / "model.pt", model, schedule=trained.config.schedule,
                           stats=(trained.mean, trained.std), meta=meta)
    return path


def train_command(data: Path, out: Path, minutes: float, steps: int, threads: int, meta: dict) -> list[str]:
    """The simdiff-train call the provisional model was made with (d 256, 4 layers, ff 512, 6 s windows)."""
    return [sys.executable, "-m", "simdiff.cli.train", "--data", str(data), "--out", str(out),
            "--latent-dim", "256", "--layers", "4", "--ff-size", "512", "--heads", "4", "--batch-size", "16",
            "--pad-to", "batch", "--max-frames", "120", "--min-frames", "24", "--steps", str(steps),
            "--max-minutes", str(minutes), "--lr", "2e-4", "--ema", "0.999", "--checkpoint-minutes", "5",
            "--log-every", "25", "--threads", str(threads), "--precision", "auto", "--meta", json.dumps(meta)]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--data", type=Path, help="an existing HumanML3D-format folder (e.g. the built-in library)")
    src.add_argument("--joints-dir", type=Path, help="folder of (T,22,3) .npy clips at 20 fps")
    p.add_argument("--captions", type=Path, help="with --joints-dir: JSON, clip stem -> list of captions")
    p.add_argument("--out", type=Path, required=True, help="run folder (dataset/ and model/ go inside)")
    p.add_argument("--stats-dir", type=Path, help="Mean.npy/Std.npy to normalise with (default: computed)")
    p.add_argument("--minutes", type=float, default=30.0)
    p.add_argument("--steps", type=int, default=100000)
    p.add_argument("--threads", type=int, default=1, help="1 is fastest on a busy 2-core machine")
    p.add_argument("--bundle", type=Path, help="then write a model folder here (model.pt, model.json)")
    args = p.parse_args(argv)
    if args.data is not None:
        data, source = args.data, f"HumanML3D-format folder {args.data.name}"
    else:
        captions = json.loads(args.captions.read_text()) if args.captions else SHARED_CLIP_CAPTIONS
        data = build_dataset(args.joints_dir, captions, args.out / "dataset", args.stats_dir)
        source = f"{len(captions)} clips from {args.joints_dir.name} and their mirrors"
    cmd = train_command(data, args.out / "model", args.minutes, args.steps, args.threads,
                        {"provisional": True, "data": source})
    print(" ".join(cmd), flush=True)
    rc = subprocess.call(cmd)
    if rc == 0 and args.bundle is not None:
        print("bundled:", bundle(args.out / "model", args.bundle))
    return rc


if __name__ == "__main__":
    sys.exit(main())
