"""Train the T2M text-motion evaluator on a HumanML3D-layout dataset (Guo et al.'s matching objective).

Recipe (Guo et al. 2022, ``train_tex_mot_match``), with the deviations this machine asks for:

- loss: contrastive with margin (``ContrastiveLoss(margin=10)``) on each text's own motion (pulled together) and
  on the batch's motions shifted by a random 1..B-1 (pushed beyond the margin);
- motions are normalised with evaluator statistics computed on the training split in the t2m convention: the
  dataset's group-averaged Mean/Std with the root (0:4) and foot-contact (259:263) stds divided by 25;
- word vectors: frozen MiniLM token embeddings (:mod:`simdiff.evaluation.word_vectors`) over the vocabulary of all
  splits' captions (they are general-purpose inputs, not fitted to the data);
- deviation: the movement encoder trains jointly with the co-embedding encoders, instead of being pre-trained as
  an autoencoder and frozen, and the widths are smaller than the official ones (a few MB shipped, minutes to
  train on two CPU cores); the architecture is otherwise the official one, layer for layer;
- the checkpoint kept is the one with the best validation R-precision top-3 (the official ``finest.tar``).

Writes ``finest.tar``, ``glove/``, ``t2m_mean.npy``, ``t2m_std.npy``, ``config.json`` and ``CARD.md`` into
``out_dir``; ``train_state.pt`` there lets an interrupted run resume and is removed at the end.

    python -m simdiff.evaluation.train_evaluator --dataset datasets/library --out simdiff/assets/evaluator
"""
from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import logging
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
import torch.nn.functional as F

from simdiff import normalization
from simdiff.errors import ConfigError
from simdiff.evaluation import text_motion
from simdiff.evaluation.evaluator import EvaluatorFiles, TextMotionEvaluator, load_evaluator
from simdiff.evaluation.t2m import EvaluatorConfig, T2MEncoders, save_encoders
from simdiff.evaluation.t2m_dataset import CaptionedMotions
from simdiff.evaluation.word_vectors import VIP_WORDS, caption_words, minilm_word_vectors

log = logging.getLogger(__name__)

#: The widths we train and ship (the official ones are EvaluatorConfig()'s defaults).
SMALL_CONFIG = EvaluatorConfig(dim_movement_enc_hidden=192, dim_movement_latent=128, dim_motion_hidden=256,
                               dim_text_hidden=192, dim_coemb_hidden=128)


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    evaluator: EvaluatorConfig = SMALL_CONFIG
    batch_size: int = 32
    lr: float = 1e-3
    margin: float = 10.0
    max_steps: int = 6000
    max_minutes: float = 20.0
    eval_every: int = 250
    seed: int = 0
    threads: int = 1

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _resume_key(config: dict[str, Any]) -> dict[str, Any]:
    # Budgets may change between an interrupted run and its resumption; the model and data recipe may not.
    return {k: v for k, v in config.items() if k not in ("max_steps", "max_minutes", "eval_every", "threads")}


def evaluator_stats(features: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The t2m convention on a set of clips: their group-averaged Mean/Std, root and contact stds divided by 25."""
    return normalization.evaluator_stats(*normalization.compute_stats(features))


def contrastive_loss(a: torch.Tensor, b: torch.Tensor, negative: bool, margin: float) -> torch.Tensor:
    """Guo et al.'s ContrastiveLoss: d^2 for matching pairs, max(0, margin - d)^2 for mismatched ones."""
    d = F.pairwise_distance(a, b)
    return (torch.clamp(margin - d, min=0.0) ** 2).mean() if negative else (d ** 2).mean()


def _batch_loss(ev: TextMotionEvaluator, data: CaptionedMotions, idx: np.ndarray, rng: np.random.Generator,
                margin: float) -> torch.Tensor:
    draws = data.draws(rng, idx)
    text = ev.encoders.encode_text(*ev.text_batch([d.caption.tokens for d in draws]))
    motion = ev.encoders.encode_motion(*ev.motion_batch([d.motion for d in draws]))
    shift = int(rng.integers(1, len(draws)))  # never 0: a shifted "negative" must not be the positive itself
    return (contrastive_loss(text, motion, False, margin)
            + contrastive_loss(text, torch.roll(motion, shift, dims=0), True, margin))


def real_metrics(ev: TextMotionEvaluator, data: CaptionedMotions, replications: int = 20,
                 seed: int = 0) -> dict[str, text_motion.Estimate]:
    """Real data against itself: R-precision and MM-Dist of captions vs their motions, FID between two
    independent draws of the split, Diversity; each over ``replications`` shuffles (mean +- 95% half-width)."""
    rng = np.random.default_rng(seed)
    runs: dict[str, list[float]] = {k: [] for k in ("top1", "top2", "top3", "mm_dist", "fid", "diversity")}
    for _ in range(replications):
        order = rng.permutation(len(data))
        draws = data.draws(rng, order)
        text = ev.text_embeddings([d.caption.tokens for d in draws])
        motion = ev.motion_embeddings([d.motion for d in draws])
        m = text_motion.matching_scores(text, motion)
        for k, v in zip(("top1", "top2", "top3"), m.r_precision):
            runs[k].append(v)
        runs["mm_dist"].append(m.mm_dist)
        other = ev.motion_embeddings([d.motion for d in data.draws(rng)])
        runs["fid"].append(text_motion.fid(other, motion))
        if len(motion) >= text_motion.DIVERSITY_TIMES:
            runs["diversity"].append(text_motion.diversity(motion, rng=rng))
    return {k: text_motion.summarize(v) for k, v in runs.items() if v}


def _val_top3(ev: TextMotionEvaluator, data: CaptionedMotions, seed: int, passes: int = 4) -> tuple[float, float]:
    """Validation R-precision top-3 and MM-Dist, averaged over a few fixed shuffles (a small split is noisy)."""
    was_training = ev.encoders.training
    ev.encoders.eval()
    rng = np.random.default_rng(seed)
    scores = []
    for _ in range(passes):
        draws = data.draws(rng, rng.permutation(len(data)))
        scores.append(text_motion.matching_scores(ev.text_embeddings([d.caption.tokens for d in draws]),
                                                  ev.motion_embeddings([d.motion for d in draws])))
    ev.encoders.train(was_training)
    return float(np.mean([m.r_precision[2] for m in scores])), float(np.mean([m.mm_dist for m in scores]))


def train_evaluator(dataset_root: str | Path, out_dir: str | Path, config: TrainConfig = TrainConfig(),
                    replications: int = 20) -> dict[str, Any]:
    """Train, keep the best-on-validation weights, write the evaluator folder; returns what the card says."""
    torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    root, out = Path(dataset_root), Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    splits = {s: CaptionedMotions(root, s) for s in ("train", "val", "test")}
    train, val = splits["train"], splits["val"]
    if len(train) < config.batch_size or len(val) < text_motion.R_PRECISION_BATCH:
        raise ConfigError(f"dataset {root}: need >= {config.batch_size} train and >= 32 val entries, "
                          f"got {len(train)} and {len(val)}")

    vocab = caption_words(t for s in splits.values() for t in s.token_lists())
    vocab = sorted(set(vocab) | {w for words in VIP_WORDS.values() for w in words})
    words = minilm_word_vectors(vocab, config.evaluator.dim_word)
    mean, std = evaluator_stats([e.motion for e in train.entries])
    ev = TextMotionEvaluator(T2MEncoders(config.evaluator), words, mean, std)
    optimizer = torch.optim.Adam(ev.encoders.parameters(), lr=config.lr)

    state_path = out / "train_state.pt"
    step, elapsed, best, curve = 0, 0.0, (-1.0, None), []
    if state_path.is_file():
        state = torch.load(state_path, weights_only=False)  # our own file: holds numpy RNG state and the curve
        if _resume_key(state["config"]) != _resume_key(config.to_dict()):
            raise ConfigError(f"{state_path}: saved by a run with another config; delete it to start over")
        ev.encoders.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        step, elapsed, curve = state["step"], state["elapsed"], state["curve"]
        best = (state["best_top3"], state["best_model"])
        rng = np.random.default_rng()
        rng.bit_generator.state = state["rng"]
        torch.set_rng_state(state["torch_rng"])  # dropout masks: a resumed run repeats an uninterrupted one
        log.info("resuming %s at step %d", state_path, step)
    else:
        rng = np.random.default_rng(config.seed)

    ev.encoders.train()
    start, losses = time.monotonic() - elapsed, []
    while step < config.max_steps and (time.monotonic() - start) < config.max_minutes * 60:
        idx = rng.choice(len(train), config.batch_size, replace=False)
        loss = _batch_loss(ev, train, idx, rng, config.margin)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
        step += 1
        if step % config.eval_every == 0 or step == config.max_steps:
            top3, mm = _val_top3(ev, val, config.seed)
            curve.append({"step": step, "loss": float(np.mean(losses)), "val_top3": top3, "val_mm_dist": mm,
                          "minutes": (time.monotonic() - start) / 60})
            losses = []
            log.info("step %d loss %.3f val top3 %.3f mm %.3f", step, curve[-1]["loss"], top3, mm)
            if top3 > best[0]:
                best = (top3, copy.deepcopy(ev.encoders.state_dict()))
            torch.save({"config": config.to_dict(), "model": ev.encoders.state_dict(),
                        "optimizer": optimizer.state_dict(), "step": step, "elapsed": time.monotonic() - start,
                        "curve": curve, "best_top3": best[0], "best_model": best[1],
                        "rng": rng.bit_generator.state, "torch_rng": torch.get_rng_state()}, state_path)
    wall = time.monotonic() - start
    if best[1] is not None:
        ev.encoders.load_state_dict(best[1])
    ev.encoders.eval()

    save_encoders(ev.encoders, out / "finest.tar", half=True, epoch=0, iter=step)
    words.save(out / "glove")
    np.save(out / normalization.EVALUATOR_MEAN_FILE, mean)
    np.save(out / normalization.EVALUATOR_STD_FILE, std)
    card: dict[str, Any] = {
        "evaluator": config.evaluator.to_dict(),
        "training": {**config.to_dict(), "steps": step, "wall_minutes": wall / 60, "best_val_top3": best[0],
                     "device": "cpu", "dataset": root.name,
                     "entries": {s: len(d) for s, d in splits.items()}, "vocabulary": len(words)},
        "word_vectors": "all-MiniLM-L6-v2 input token embeddings, WordPiece mean, PCA to 300 (frozen)",
        "curve": curve,
    }
    (out / "config.json").write_text(json.dumps(card, indent=1) + "\n")
    # Score what was written, read back through the public loader (fp16 weights included).
    shipped = load_evaluator(EvaluatorFiles.in_folder(out))
    sanity = real_metrics(shipped, splits["test"], replications, config.seed)
    card["real_test_vs_itself"] = {k: dataclasses.asdict(v) for k, v in sanity.items()}
    (out / "config.json").write_text(json.dumps(card, indent=1) + "\n")
    (out / "CARD.md").write_text(_card_markdown(card))
    state_path.unlink(missing_ok=True)
    return card


def _card_markdown(card: dict[str, Any]) -> str:
    tr, real = card["training"], card["real_test_vs_itself"]
    rows = "\n".join(f"| {k} | {v['mean']:.3f} ± {v['conf']:.3f} |" for k, v in real.items())
    widths = ", ".join(f"{k}={v}" for k, v in card["evaluator"].items())
    return f"""# Text-motion evaluator (T2M architecture, trained on `{tr['dataset']}`)

Guo et al.'s T2M evaluator, layer for layer (FACTS.md section 6), at smaller widths: {widths}.
Word vectors: {card['word_vectors']}; POS tags from the caption files. Trained with
`python -m simdiff.evaluation.train_evaluator` (contrastive matching loss, margin {tr['margin']}, batch
{tr['batch_size']}, Adam lr {tr['lr']}), {tr['steps']} steps in {tr['wall_minutes']:.1f} min on {tr['device']}
({tr['threads']} thread); entries {tr['entries']}; vocabulary {tr['vocabulary']} words. Kept: the step with the
best validation R-precision top-3 ({tr['best_val_top3']:.3f}).

Sanity numbers, real test split against itself ({next(iter(real.values()))['n']} replications, mean ± 1.96 std/sqrt(n);
chance R-precision top-3 is 3/32 = 0.094; FID between two independent draws of the split):

| metric | value |
|---|---|
{rows}

Numbers from this evaluator are comparable only with each other, not with papers using the official one.
"""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m simdiff.evaluation.train_evaluator", description=__doc__.split("\n\n")[0],
        epilog="example: python -m simdiff.evaluation.train_evaluator --dataset datasets/library "
               "--out simdiff/assets/evaluator --minutes 20",
    )
    parser.add_argument("--dataset", required=True, help="HumanML3D-layout folder with train/val/test splits")
    parser.add_argument("--out", required=True, help="folder to write the evaluator into")
    parser.add_argument("--steps", type=int, default=TrainConfig.max_steps)
    parser.add_argument("--minutes", type=float, default=TrainConfig.max_minutes, help="wall-clock budget")
    parser.add_argument("--lr", type=float, default=TrainConfig.lr)
    parser.add_argument("--eval-every", type=int, default=TrainConfig.eval_every)
    parser.add_argument("--threads", type=int, default=TrainConfig.threads)
    parser.add_argument("--seed", type=int, default=TrainConfig.seed)
    parser.add_argument("--replications", type=int, default=20, help="for the sanity numbers on the test split")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    config = TrainConfig(max_steps=args.steps, max_minutes=args.minutes, lr=args.lr, eval_every=args.eval_every,
                         threads=args.threads, seed=args.seed)
    card = train_evaluator(args.dataset, args.out, config, args.replications)
    top3 = card["real_test_vs_itself"]["top3"]
    logging.info("wrote %s: real test R-precision top-3 %.3f, MM-Dist %.3f", args.out, top3["mean"],
                 card["real_test_vs_itself"]["mm_dist"]["mean"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
