"""``simdiff-train``: train the MDM backbone or SimDiff's adapters on a HumanML3D-format folder."""
from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

from simdiff.cli.arguments import positive_int

EXAMPLES = """\
examples:
  # a small backbone (d 256, 4 layers) on a HumanML3D-format folder, 30 minutes on a CPU
  simdiff-train --data data/library --out runs/backbone --latent-dim 256 --layers 4 --ff-size 512 \\
      --batch-size 32 --steps 100000 --max-minutes 30 --pad-to batch

  # SimDiff adapters on simulator-augmented data (phi/<id>.json per clip), the backbone frozen
  simdiff-train --mode adapters --data data/augmented --init-from runs/backbone/model.pt --out runs/adapters

  # adapters on the official MDM checkpoint (needs a local CLIP ViT-B/32 folder)
  simdiff-train --mode adapters --data HumanML3D-aug --init-from mdm/model000475000.pt \\
      --clip-path clip-vit-base-patch32 --out runs/simdiff

  # the same with OpenAI's ViT-B-32.pt and the tokenizer files (vocab.json, merges.txt) in another folder
  simdiff-train --mode adapters --data HumanML3D-aug --init-from mdm/model000475000.pt \\
      --clip-path ~/.cache/clip/ViT-B-32.pt --clip-tokenizer-path clip-tokenizer --out runs/simdiff

  # two processes (GPUs, or CPUs with gloo) through PyTorch DDP
  torchrun --nproc-per-node 2 -m simdiff.cli.train --data ... --out ...

  # continue an interrupted run
  simdiff-train --data ... --out runs/backbone --resume
"""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="simdiff-train", description=__doc__, epilog=EXAMPLES,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True, help="HumanML3D-format dataset folder")
    p.add_argument("--out", required=True, help="output folder (checkpoints, loss.csv, loss.png)")
    p.add_argument("--mode", choices=("backbone", "adapters"), default="backbone")
    p.add_argument("--split", default="train")
    p.add_argument("--stats-dir", help="folder with Mean.npy/Std.npy (default: the dataset's)")
    p.add_argument("--init-from", help="backbone checkpoint to start from (required for --mode adapters)")
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--max-minutes", type=float, help="stop (and save) after this much wall time")
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--lr", type=float, default=1e-4)
    p.add_argument("--weight-decay", type=float, default=0.0)
    p.add_argument("--ema", type=float, metavar="DECAY", help="keep an EMA of the weights (e.g. 0.9999)")
    p.add_argument("--foot-contact-loss", type=float, default=0.0, metavar="W",
                   help="add MDM's foot contact loss (recovered feet's squared velocity, m/frame, where the data's "
                        "contact labels say they stand) with weight W (default 0)")
    p.add_argument("--velocity-loss", type=float, default=0.0, metavar="W",
                   help="add MDM's velocity loss (L2 of frame-to-frame differences of x0) with weight W (default 0)")
    p.add_argument("--checkpoint-minutes", type=float, default=10.0)
    p.add_argument("--log-every", type=int, default=25)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--pad-to", choices=("max", "batch"), default="max",
                   help="pad batches to 196 frames (MDM) or crop to the batch's longest clip (faster)")
    p.add_argument("--min-frames", type=int, default=40, help="shortest clip kept (MDM: 40)")
    p.add_argument("--max-frames", type=int, default=196, help="longest training window (MDM: 196)")
    p.add_argument("--precision", choices=("fp32", "bf16", "auto"), default="fp32",
                   help="bf16 autocast is fast only on GPUs and on CPUs with AMX or AVX512-BF16; auto picks it there")
    p.add_argument("--num-workers", type=int, default=0)
    p.add_argument("--threads", type=positive_int, help="torch CPU threads")
    p.add_argument("--resume", action="store_true",
                   help="continue from OUT/train_state.pt, with the run's own mode and network options for any not "
                        "given (options given must match them)")
    p.add_argument("--overwrite", action="store_true", help="start again in an OUT that holds a run")
    g = p.add_argument_group("backbone (new backbones only)")
    g.add_argument("--text-encoder", choices=("all-minilm-l6-v2", "clip-vit-b32"), default="all-minilm-l6-v2")
    g.add_argument("--clip-path", help="local CLIP ViT-B/32: a Hugging Face folder, or OpenAI's ViT-B-32.pt")
    g.add_argument("--clip-tokenizer-path", metavar="DIR",
                   help="folder with CLIP's vocab.json and merges.txt, when they are not beside --clip-path")
    g.add_argument("--latent-dim", type=int, default=512)
    g.add_argument("--layers", type=int, default=8)
    g.add_argument("--ff-size", type=int, default=1024)
    g.add_argument("--heads", type=int, default=4)
    g.add_argument("--dropout", type=float, default=0.1)
    g.add_argument("--cond-mask-prob", type=float, default=0.1)
    g.add_argument("--mask-frames", action="store_true", help="attention padding mask (off in the paper's model)")
    g.add_argument("--diffusion-steps", type=int, default=1000)
    a = p.add_argument_group("adapters")
    a.add_argument("--sim-encoder", choices=("continuous", "categorical"), default="continuous")
    a.add_argument("--placement", choices=("after", "parallel"), default="after")
    a.add_argument("--default-alpha", type=float, default=1.0, help="alpha stored in the checkpoint")
    p.add_argument("--default-guidance", type=float,
                   help="classifier-free guidance scale stored in the checkpoint (default: MDM's 2.5)")
    p.add_argument("--meta", default="{}", help="JSON object stored in the checkpoint (e.g. '{\"provisional\": true}')")
    return p


#: Options that shape the network, and where the run's model.json keeps them: --resume takes each one not given.
_SHAPE_OPTIONS = {"latent_dim": ("backbone", "latent_dim"), "layers": ("backbone", "num_layers"),
                  "ff_size": ("backbone", "ff_size"), "heads": ("backbone", "num_heads"),
                  "dropout": ("backbone", "dropout"), "cond_mask_prob": ("backbone", "cond_mask_prob"),
                  "mask_frames": ("backbone", "mask_frames"), "text_encoder": ("backbone", "text_encoder"),
                  "diffusion_steps": ("schedule", "num_timesteps"), "sim_encoder": ("adapters", "sim_encoder"),
                  "placement": ("adapters", "placement")}


def _given(argv: list[str]) -> set[str]:
    """The options written on the command line (not left at their defaults)."""
    parser = build_parser()
    for action in parser._actions:
        action.default = argparse.SUPPRESS
    return set(vars(parser.parse_args(argv)))


def resumed_options(argv: list[str], args: argparse.Namespace) -> dict[str, object]:
    """With --resume, the run's own options (mode, network shape, the backbone it started from) for each one not
    given now, read from OUT/model.json and OUT/adapters.json; {} when there is no run to resume."""
    side = Path(args.out) / "model.json"
    if not args.resume or not side.is_file():
        return {}
    saved = json.loads(side.read_text())
    config, given = saved.get("config", {}), _given(argv)
    found: dict[str, object] = {"mode": saved.get("meta", {}).get("mode")}
    for option, (section, key) in _SHAPE_OPTIONS.items():
        found[option] = (config.get(section) or {}).get(key)
    adapters = Path(args.out) / "adapters.json"
    if found["mode"] == "adapters" and adapters.is_file():  # its backbone path is relative to that file
        backbone = json.loads(adapters.read_text()).get("backbone", {}).get("path")
        found["init_from"] = str((adapters.parent / backbone).resolve()) if backbone else None
    return {k: v for k, v in found.items() if v is not None and k not in given and getattr(args, k) != v}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        restored = resumed_options(argv, args)
    except (OSError, ValueError) as exc:
        print(f"simdiff-train: --resume: cannot read {args.out}'s model.json ({exc})", file=sys.stderr)
        return 2
    if restored:
        logging.getLogger("simdiff.train").info("resume: the run's own %s", ", ".join(
            f"--{k.replace('_', '-')} {v}" for k, v in restored.items()))
        args = argparse.Namespace(**{**vars(args), **restored})
    import torch

    from simdiff.diffusion import ScheduleConfig
    from simdiff.errors import SimDiffError
    from simdiff.model.config import TEXT_ENCODER_DIMS, AdapterConfig, BackboneConfig
    from simdiff.train import TrainConfig, train

    if args.threads:
        torch.set_num_threads(args.threads)
    try:
        meta = json.loads(args.meta)
        if not isinstance(meta, dict):
            raise ValueError("not an object")
    except ValueError as exc:
        print(f"simdiff-train: --meta: expected a JSON object, got {args.meta!r} ({exc})", file=sys.stderr)
        return 2
    try:
        config = TrainConfig(
            data=args.data, out_dir=args.out, mode=args.mode, split=args.split, stats_dir=args.stats_dir,
            init_from=args.init_from,
            backbone=BackboneConfig(latent_dim=args.latent_dim, num_layers=args.layers, ff_size=args.ff_size,
                                    num_heads=args.heads, dropout=args.dropout, cond_mask_prob=args.cond_mask_prob,
                                    mask_frames=args.mask_frames, text_encoder=args.text_encoder,
                                    text_dim=TEXT_ENCODER_DIMS[args.text_encoder]),
            adapters=AdapterConfig(sim_encoder=args.sim_encoder, placement=args.placement,
                                   default_alpha=args.default_alpha),
            schedule=ScheduleConfig(num_timesteps=args.diffusion_steps), text_encoder_path=args.clip_path,
            tokenizer_path=args.clip_tokenizer_path,
            **({} if args.default_guidance is None else {"default_guidance": args.default_guidance}),
            steps=args.steps, max_minutes=args.max_minutes, batch_size=args.batch_size, lr=args.lr,
            weight_decay=args.weight_decay, ema_decay=args.ema, checkpoint_minutes=args.checkpoint_minutes,
            log_every=args.log_every, seed=args.seed, pad_to=args.pad_to, min_frames=args.min_frames,
            max_frames=args.max_frames, precision=args.precision,
            num_workers=args.num_workers, resume=args.resume, overwrite=args.overwrite,
            velocity_weight=args.velocity_loss,
            foot_contact_weight=args.foot_contact_loss, meta=meta)
        result = train(config)
    except SimDiffError as exc:
        print(f"simdiff-train: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # train() saved the run first
        print(f"simdiff-train: interrupted; the run is saved in {args.out}: continue it with the same options and "
              f"--resume", file=sys.stderr)
        return 130
    logging.getLogger("simdiff.train").info("done: %d steps, final loss %.5f, checkpoint %s",
                                            result.steps, result.final_loss, result.checkpoint)
    return 0


if __name__ == "__main__":
    sys.exit(main())
