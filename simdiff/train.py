"""Training: the MDM backbone (our small bundled one), or SimDiff's Sim Encoder + adapters on a frozen backbone.

Recipes (MDM and the paper):

- ``backbone``: AdamW lr 1e-4, masked L2 on the normalised x0, text dropped for 10% of samples (CFG).
- ``adapters``: the backbone frozen (its parameters never reach the optimizer), Adam lr 1e-4, text dropped 10%,
  the sim condition never dropped, phi = (g_z, w_x, w_y) read per clip from the dataset; alpha = 1.

Outputs in ``out_dir``: ``model.pt`` + ``model.json`` (full checkpoint: EMA weights when EMA is on), in adapter
mode also ``adapters.pt`` + ``adapters.json`` (adapter-only, naming its backbone); ``train_state.pt`` (optimizer,
step, raw weights, EMA, RNG) for ``resume``; ``loss.csv`` and ``loss.png``. Checkpoints are written every
``checkpoint_minutes`` and at the end. Multi-GPU / multi-node: run under ``torchrun``; the script reads the
environment torchrun sets and uses PyTorch DDP (NCCL on GPUs, gloo on CPUs). Only rank 0 writes files.
"""
from __future__ import annotations

import csv
import dataclasses
import json
import logging
import math
import os
import time
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np
import torch
import torch.distributed as dist
from torch import nn
from torch.utils.data import DataLoader, DistributedSampler

from simdiff.diffusion import GaussianDiffusion, ScheduleConfig
from simdiff.diffusion.sampling import PRECISION_CHOICES, resolve_precision
from simdiff.errors import ConfigError, DatasetError
from simdiff.model.checkpoint import load_checkpoint, save_checkpoint
from simdiff.model.config import MDM_GUIDANCE, AdapterConfig, BackboneConfig, check_guidance
from simdiff.model.simdiff_model import SimDiffModel

log = logging.getLogger(__name__)

MODES = ("backbone", "adapters")
PAD_MODES = ("max", "batch")
STATE_FILE = "train_state.pt"


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """One training run. ``init_from`` (adapters mode): the backbone checkpoint (SimDiff full or official MDM).

    pad_to: "max" pads every batch to 196 frames as MDM does; "batch" crops the batch to its longest clip
    (faster on a CPU; frames past a clip's end stay zero and masked out of the loss either way).
    min_frames: shortest clip the loader keeps (MDM's 40; lower it for short mocap clips).
    max_frames: longest training window (MDM's 196); longer clips are cropped at random, so a smaller value
    trains faster but the model then knows positions up to it only.
    """

    data: str
    out_dir: str
    mode: str = "backbone"
    split: str = "train"
    stats_dir: str | None = None
    init_from: str | None = None
    backbone: BackboneConfig = BackboneConfig(text_encoder="all-minilm-l6-v2", text_dim=384)
    adapters: AdapterConfig = AdapterConfig()
    schedule: ScheduleConfig = ScheduleConfig()
    text_encoder_path: str | None = None
    tokenizer_path: str | None = None  # CLIP's vocab.json + merges.txt when not beside text_encoder_path
    steps: int = 1000
    max_minutes: float | None = None
    batch_size: int = 64
    lr: float = 1e-4
    weight_decay: float = 0.0
    ema_decay: float | None = None
    checkpoint_minutes: float = 10.0
    log_every: int = 25
    seed: int = 0
    pad_to: str = "max"
    min_frames: int = 40
    max_frames: int = 196
    precision: str = "fp32"
    num_workers: int = 0
    resume: bool = False
    overwrite: bool = False  # start a new run in an out_dir that holds one (without it, that is refused)
    # > 0: add MDM's velocity loss on the features with this weight (the adapters of 2026-12-14 trained without
    # it add frame-to-frame jitter to every channel; see the simdiff-small card)
    velocity_weight: float = 0.0
    # > 0: add MDM's foot contact loss (simdiff.geometric_losses) with this weight: the recovered feet's velocity
    # where the data's contact labels say they stand, against walks whose legs step in place while the root slides
    foot_contact_weight: float = 0.0
    default_guidance: float = MDM_GUIDANCE  # stored in the checkpoint: generation's scale when a caller gives none
    meta: dict[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ConfigError(f"mode: expected one of {', '.join(MODES)}, got {self.mode!r}")
        if self.mode == "adapters" and not self.init_from:
            raise ConfigError("init_from: adapter training needs the backbone checkpoint to start from")
        if self.pad_to not in PAD_MODES:
            raise ConfigError(f"pad_to: expected one of {', '.join(PAD_MODES)}, got {self.pad_to!r}")
        if self.precision not in PRECISION_CHOICES:
            raise ConfigError(f"precision: expected one of {', '.join(PRECISION_CHOICES)}, got {self.precision!r}")
        for name in ("steps", "batch_size", "log_every", "min_frames", "max_frames"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"{name}: expected an integer >= 1, got {value!r}")
        for name in ("lr", "checkpoint_minutes"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ConfigError(f"{name}: expected a positive number, got {getattr(self, name)!r}")
        for name in ("velocity_weight", "foot_contact_weight"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ConfigError(f"{name}: expected a number >= 0, got {getattr(self, name)!r}")
        if not (math.isfinite(self.weight_decay) and self.weight_decay >= 0):
            raise ConfigError(f"weight_decay: expected a number >= 0, got {self.weight_decay!r}")
        if self.max_minutes is not None and not (math.isfinite(self.max_minutes) and self.max_minutes > 0):
            raise ConfigError(f"max_minutes: expected a positive number or None, got {self.max_minutes!r}")
        if isinstance(self.num_workers, bool) or not isinstance(self.num_workers, int) or self.num_workers < 0:
            raise ConfigError(f"num_workers: expected an integer >= 0, got {self.num_workers!r}")
        out = Path(self.out_dir)
        if out.exists() and not out.is_dir():
            raise ConfigError(f"out_dir: {out} is a file, expected a folder")
        if self.resume and self.overwrite:
            raise ConfigError("resume and overwrite: pick one (continue the run in out_dir, or start it again)")
        check_guidance(self.default_guidance, "default_guidance")
        if self.ema_decay is not None and not 0.0 < self.ema_decay < 1.0:
            raise ConfigError(f"ema_decay: expected a number in (0, 1) or None, got {self.ema_decay!r}")


@dataclasses.dataclass(frozen=True)
class TrainResult:
    steps: int
    final_loss: float
    checkpoint: Path
    losses: list[tuple[int, float]]


# ------------------------------------------------------------------------------------------- model and optimizer

def build_model(config: TrainConfig) -> SimDiffModel:
    """A fresh backbone, or (adapters mode) the init_from backbone, frozen, with fresh zero-W_up adapters."""
    if config.mode == "backbone":
        if config.init_from:
            base = load_checkpoint(config.init_from)
            model = SimDiffModel(base.config.backbone)
            model.backbone = base.model.backbone
            return model
        return SimDiffModel(config.backbone)
    base = load_checkpoint(config.init_from)  # type: ignore[arg-type]
    model = SimDiffModel(base.config.backbone, config.adapters)
    model.backbone = base.model.backbone
    model.freeze_backbone()
    return model


def trainable_parameters(model: SimDiffModel, mode: str) -> list[nn.Parameter]:
    """What the optimizer gets: everything (backbone mode) or only the Sim Encoder and adapters."""
    if mode == "backbone":
        return [p for p in model.parameters() if p.requires_grad]
    params = model.adapter_parameters()
    assert all(p.requires_grad for p in params)
    return params


def build_optimizer(model: SimDiffModel, config: TrainConfig) -> torch.optim.Optimizer:
    params = trainable_parameters(model, config.mode)
    if config.mode == "backbone":
        return torch.optim.AdamW(params, lr=config.lr, weight_decay=config.weight_decay)
    return torch.optim.Adam(params, lr=config.lr)


class EMA:
    """Exponential moving average of the trainable parameters (MDM's ``model_avg``)."""

    def __init__(self, named: dict[str, nn.Parameter], decay: float) -> None:
        self.decay = decay
        self.params = named
        self.shadow = {k: p.detach().clone() for k, p in named.items()}

    @torch.no_grad()
    def update(self) -> None:
        for k, p in self.params.items():
            self.shadow[k].lerp_(p.detach(), 1.0 - self.decay)

    def swap(self) -> None:
        """Exchange the live and the averaged weights (call twice to undo)."""
        with torch.no_grad():
            for k, p in self.params.items():
                tmp = p.detach().clone()
                p.copy_(self.shadow[k])
                self.shadow[k] = tmp


# ------------------------------------------------------------------------------------------- data

def _batches(loader: DataLoader, sampler: DistributedSampler | None) -> Iterator[dict[str, Any]]:
    epoch = 0
    while True:
        if sampler is not None:
            sampler.set_epoch(epoch)
        yield from loader
        epoch += 1


def _crop(batch: dict[str, Any], pad_to: str) -> tuple[torch.Tensor, torch.Tensor]:
    motion, mask = batch["motion"], batch["mask"]
    if pad_to == "batch":
        longest = int(batch["lengths"].max())
        motion, mask = motion[..., :longest], mask[..., :longest]
    return motion, mask


# ------------------------------------------------------------------------------------------- the loop

def _dist_env() -> tuple[int, int, int]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    return int(os.environ.get("RANK", "0")), world, int(os.environ.get("LOCAL_RANK", "0"))


def train(config: TrainConfig, progress: Callable[[int, int, float], Any] | None = None) -> TrainResult:
    """Run (or resume) one training run; returns what rank 0 saw. ``progress(step, total, loss)`` per step."""
    from simdiff.data.humanml3d import HumanML3D, collate
    from simdiff.text import load_text_encoder

    rank, world, local_rank = _dist_env()
    distributed = world > 1
    if distributed and not dist.is_initialized():
        dist.init_process_group(backend="nccl" if torch.cuda.is_available() else "gloo")
    device = torch.device(f"cuda:{local_rank}" if torch.cuda.is_available() else "cpu")
    torch.manual_seed(config.seed + rank)  # crops and text dropout differ per rank; weights are synced by DDP
    out = Path(config.out_dir)
    earlier = [n for n in (STATE_FILE, "model.pt") if (out / n).is_file()]
    if earlier and not (config.resume or config.overwrite):
        raise ConfigError(f"out_dir: {out} already holds a training run ({', '.join(earlier)}); pass --resume to "
                          f"continue it, --overwrite to start it again, or choose another folder")
    dataset = HumanML3D(config.data, config.split, stats_dir=config.stats_dir, min_frames=config.min_frames,
                        max_frames=config.max_frames, use_phi=config.mode == "adapters")
    if config.mode == "adapters" and not dataset.has_phi:
        raise DatasetError(f"{config.data}: adapter training needs physics parameters per clip (phi/<id>.json)")
    sampler = DistributedSampler(dataset, num_replicas=world, rank=rank, shuffle=True,
                                 seed=config.seed) if distributed else None
    per_rank = len(sampler) if sampler is not None else len(dataset)
    loader = DataLoader(dataset, batch_size=min(config.batch_size, per_rank), shuffle=sampler is None,
                        sampler=sampler, collate_fn=collate, num_workers=config.num_workers, drop_last=True,
                        generator=torch.Generator().manual_seed(config.seed) if sampler is None else None)

    model = build_model(config).to(device)
    encoder = load_text_encoder(model.backbone_config.text_encoder, config.text_encoder_path, config.tokenizer_path)
    if rank == 0:  # only now: a run refused for its data, backbone or encoder leaves no empty folder behind
        out.mkdir(parents=True, exist_ok=True)
    optimizer = build_optimizer(model, config)
    named = {n: p for n, p in model.named_parameters() if p.requires_grad}
    ema = EMA(named, config.ema_decay) if config.ema_decay else None
    diffusion = GaussianDiffusion.from_config(config.schedule)
    step, history = 0, []
    if config.resume and (out / STATE_FILE).is_file():
        step, history = _restore(out / STATE_FILE, model, optimizer, ema, config)
        log.info("resumed %s at step %d", out, step)
        if loader.generator is not None:  # a fresh shuffle from here, not the first epoch's order again
            loader.generator.manual_seed(config.seed + 1_000_003 * step)
    elif config.resume:
        log.warning("%s holds no %s: nothing to resume, starting a new run", out, STATE_FILE)
    net: nn.Module = model
    if distributed:
        net = nn.parallel.DistributedDataParallel(model, device_ids=[local_rank] if device.type == "cuda" else None)
    model.train()
    mean_std = (dataset.mean, dataset.std)
    geometric = (_foot_contact_term(config.foot_contact_weight, mean_std, device)
                 if config.foot_contact_weight else None)
    precision = resolve_precision(config.precision, device)  # "auto": bf16 only where the device has it natively
    log.info("precision %s on %s", precision, device)
    autocast = torch.autocast(device_type=device.type, dtype=torch.bfloat16, enabled=precision == "bf16")

    bar = None
    if rank == 0:
        from tqdm.auto import tqdm

        bar = tqdm(total=config.steps, initial=step, desc=f"train {config.mode}", unit="step", dynamic_ncols=True)
    start = time.monotonic()
    last_save = start
    running: list[float] = []
    batches = _batches(loader, sampler)
    try:
        while step < config.steps:
            batch = next(batches)
            motion, mask = (t.to(device) for t in _crop(batch, config.pad_to))
            text = encoder.encode(batch["text"]).to(device)
            phi = batch["phi"].to(device) if config.mode == "adapters" else None
            if phi is not None and model.adapter_config.sim_encoder == "categorical":
                phi = torch.zeros(phi.shape[0], dtype=torch.long, device=device)

            def denoiser(x_t: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
                with autocast:
                    return net(x_t, t, text, phi=phi, alpha=1.0, frame_mask=mask).float()

            loss = diffusion.training_loss(denoiser, motion, mask,  # mask [B,1,1,T] broadcasts over features
                                           velocity_weight=config.velocity_weight, extra=geometric).mean()
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            if ema is not None:
                ema.update()
            step += 1
            running.append(float(loss.detach()))
            if rank == 0:
                bar.update(1)  # type: ignore[union-attr]
                if progress is not None:
                    progress(step, config.steps, running[-1])
                if step % config.log_every == 0 or step == config.steps:
                    history.append((step, float(np.mean(running)), round(time.monotonic() - start, 2)))
                    bar.set_postfix(loss=f"{history[-1][1]:.4f}")  # type: ignore[union-attr]
                    running = []
            if _should_stop(config, start, distributed, device):
                break
            if rank == 0 and time.monotonic() - last_save >= config.checkpoint_minutes * 60:
                _save(config, out, model, optimizer, ema, step, history, mean_std)
                last_save = time.monotonic()
    except KeyboardInterrupt:  # Ctrl-C: leave a checkpoint that --resume continues from
        if rank == 0:
            log.warning("interrupted at step %d; saving %s for --resume", step, out / STATE_FILE)
            bar.close()  # type: ignore[union-attr]
            _save(config, out, model, optimizer, ema, step, history, mean_std)
        raise
    if running and rank == 0:
        history.append((step, float(np.mean(running)), round(time.monotonic() - start, 2)))
    path = out / "model.pt"
    if rank == 0:
        bar.close()  # type: ignore[union-attr]
        path = _save(config, out, model, optimizer, ema, step, history, mean_std)
    if distributed:
        # DDP keeps replicas identical; log a checksum per rank so a launcher (or a test) can confirm it.
        checksum = sum(float(p.detach().double().sum()) for p in trainable_parameters(model, config.mode))
        log.info("rank %d/%d finished at step %d, parameter checksum %.10e", rank, world, step, checksum)
        dist.barrier()
    return TrainResult(step, history[-1][1] if history else float("nan"), path, [(s, l) for s, l, _ in history])


def _should_stop(config: TrainConfig, start: float, distributed: bool, device: torch.device) -> bool:
    if config.max_minutes is None:
        return False
    stop = torch.tensor([float(time.monotonic() - start >= config.max_minutes * 60)], device=device)
    if distributed:  # every rank must stop at the same step, or the others would hang in all-reduce
        dist.all_reduce(stop, op=dist.ReduceOp.MAX)
    return bool(stop.item())


# ------------------------------------------------------------------------------------------- files

def _foot_contact_term(weight: float, stats: tuple[np.ndarray, np.ndarray], device: torch.device
                       ) -> Callable[[torch.Tensor, torch.Tensor, torch.Tensor | None], torch.Tensor]:
    """``weight`` x MDM's foot contact loss, on the network's layout: normalised [B, 263, 1, T] features and a
    [B, 1, 1, T] frame mask, de-normalised with the training data's Mean/Std before the joints are recovered."""
    from simdiff.geometric_losses import foot_contact_loss

    mean, std = (torch.as_tensor(np.asarray(a, dtype=np.float32), device=device) for a in stats)

    def term(prediction: torch.Tensor, x0: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
        def raw(x: torch.Tensor) -> torch.Tensor:
            return x[:, :, 0, :].transpose(1, 2) * std + mean

        frames = None if mask is None else mask[:, 0, 0, :].bool()
        return weight * foot_contact_loss(raw(prediction), raw(x0), frames)

    return term


def _save(config: TrainConfig, out: Path, model: SimDiffModel, optimizer: torch.optim.Optimizer, ema: EMA | None,
          step: int, history: list[tuple[int, float, float]], stats: tuple[np.ndarray, np.ndarray]) -> Path:
    raw = {n: p.detach().cpu().clone() for n, p in model.named_parameters() if p.requires_grad}
    tmp = out / (STATE_FILE + ".tmp")
    torch.save({"step": step, "history": [list(h) for h in history], "trainable": raw,
                "optimizer": optimizer.state_dict(), "ema": None if ema is None else ema.shadow,
                "rng": torch.get_rng_state(), "shape": json.dumps(_shape(config))}, tmp)
    os.replace(tmp, out / STATE_FILE)
    meta = {**config.meta, "mode": config.mode, "steps": step, "dataset": str(config.data),
            "final_loss": history[-1][1] if history else None,
            **({"velocity_weight": config.velocity_weight} if config.velocity_weight else {}),
            **({"foot_contact_weight": config.foot_contact_weight} if config.foot_contact_weight else {})}
    if ema is not None:
        ema.swap()  # the saved model is the averaged one, as MDM samples from model_avg
    try:
        path = save_checkpoint(out / "model.pt", model, kind="full", schedule=config.schedule, stats=stats,
                               meta=meta, default_guidance=config.default_guidance)
        if config.mode == "adapters":
            save_checkpoint(out / "adapters.pt", model, kind="adapters", schedule=config.schedule, stats=stats,
                            backbone_path=config.init_from, meta=meta, default_guidance=config.default_guidance)
    finally:
        if ema is not None:
            ema.swap()
    write_loss_curve(out, history)
    return path


def _shape(config: TrainConfig) -> dict[str, Any]:
    """What a resumed run must share with the run it continues: the mode and the network it trains."""
    shape: dict[str, Any] = {"mode": config.mode, "schedule": dataclasses.asdict(config.schedule)}
    if config.init_from:
        shape["init_from"] = str(Path(config.init_from).resolve())
    else:
        shape["backbone"] = dataclasses.asdict(config.backbone)
    if config.mode == "adapters":
        adapters = dataclasses.asdict(config.adapters)
        adapters.pop("default_alpha", None)  # stored in the checkpoint, not part of the network
        shape["adapters"] = adapters
    return shape


def _differences(saved: Any, asked: Any, prefix: str = "") -> list[str]:
    if isinstance(saved, dict) and isinstance(asked, dict):
        return [d for k in sorted(set(saved) | set(asked))
                for d in _differences(saved.get(k), asked.get(k), f"{prefix}{k}.")]
    return [] if saved == asked else [f"{prefix[:-1]}: {saved!r} there, {asked!r} now"]


def _restore(path: Path, model: SimDiffModel, optimizer: torch.optim.Optimizer, ema: EMA | None,
             config: TrainConfig) -> tuple[int, list[tuple[int, float, float]]]:
    state = torch.load(path, map_location="cpu", weights_only=True)
    if "shape" in state:  # written since the run's shape was recorded
        saved = json.loads(state["shape"])
        if differences := _differences(saved, json.loads(json.dumps(_shape(config)))):
            raise ConfigError(f"resume: {path.parent} was started with other settings ({'; '.join(differences)}); "
                              f"pass the same options to continue it, or use another --out")
    params = dict(model.named_parameters())
    if set(state["trainable"]) != {n for n, p in params.items() if p.requires_grad}:
        raise ConfigError(f"resume: {path} was written by a run with other trainable parameters (another mode or "
                          f"network size?); pass the options it was started with")
    shapes = {n: tuple(v.shape) for n, v in state["trainable"].items()}
    if wrong := [n for n, p in params.items() if p.requires_grad and tuple(p.shape) != shapes[n]]:
        raise ConfigError(f"resume: {path} holds other shapes for {len(wrong)} parameter(s), e.g. {wrong[0]} "
                          f"{shapes[wrong[0]]} there, {tuple(params[wrong[0]].shape)} now: another network size; "
                          f"pass the options it was started with")
    with torch.no_grad():
        for n, value in state["trainable"].items():
            params[n].copy_(value)
    optimizer.load_state_dict(state["optimizer"])
    for group in optimizer.param_groups:  # the lr asked for now, not the saved one (a lower lr to go on)
        if group["lr"] != config.lr:
            log.info("resume: lr %g (the run used %g)", config.lr, group["lr"])
            group["lr"] = config.lr
    if ema is not None:  # a run that had no EMA before starts its average at the restored weights
        saved = state.get("ema") or {k: p.detach() for k, p in ema.params.items()}
        ema.shadow = {k: v.to(params[k].device).clone() for k, v in saved.items()}
    torch.set_rng_state(state["rng"])
    return int(state["step"]), [tuple(h) for h in state["history"]]  # type: ignore[misc]


def write_loss_curve(out: Path, history: list[tuple[int, float, float]]) -> None:
    """loss.csv (step, loss, elapsed_s) and loss.png."""
    with open(out / "loss.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["step", "loss", "elapsed_s"])
        writer.writerows(history)
    if not history:
        return
    from matplotlib.figure import Figure  # no pyplot: no global backend state, works headless

    fig = Figure(figsize=(6, 3.5), dpi=100)
    ax = fig.subplots()
    steps, losses = [h[0] for h in history], [h[1] for h in history]
    ax.plot(steps, losses)
    ax.set_xlabel("step")
    ax.set_ylabel("masked L2 on x0 (normalised; + velocity term if weighted)")
    ax.set_yscale("log")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "loss.png")
