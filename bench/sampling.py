"""Sampling cost: SimDiff (backbone + Sim Encoder + 16 Motion Adapters) against the MDM backbone alone.

``python -m bench sampling [--repeats R] [--ddpm-steps N] [--threads K] [--sizes official,bundled]
[--physdiff-clip JOINTS.npy] [--no-memory] [--unfolded]``

One CFG sampling step is one forward on a doubled batch (196 frames, batch 1 -> 2) plus the sampler update. For
each size (official MDM d512 x 8 layers; the bundled model's size) and precision (fp32; bf16 autocast), the
backbone's chain and SimDiff's run in lockstep, step by step, alternating which goes first, so that the load of a
shared machine hits both alike; the per-step ratio is the median over steps of SimDiff's time over the backbone's
at the same step, and a sample's time is the sum of its steps (median over R repeats).

- DDIM-50 ("15,15,8,6,6"): all 50 steps, R times;
- DDPM-1000: the first N steps of the 1000-step chain (t = 999 down), extrapolated to 1000 steps (a full sample
  at the official size takes over a minute; every step costs the same network call).

The bf16 check runs :func:`simdiff.diffusion.sample` end to end in fp32 and bf16 from the same seed and compares
the final DDIM-50 samples (relative RMS difference, normalised feature units). Peak memory is the high-water RSS
(VmHWM) of a fresh process that builds one model and runs 5 CFG steps. Official-size weights are random (no MDM
checkpoint can be had here); the bundled size uses the bundled checkpoint when it loads, else random weights of
the provisional size below.

With ``--physdiff-clip JOINTS.npy`` it also prices PhysDiff, the paper's baseline, as a composite: the backbone's
sampling time plus its 4 projections (End4/Space1 for DDIM-50, [60, 40, 20, 0] for DDPM-1000), each timed as one
:func:`simdiff.physics.project` of that real clip (up to 196 frames) per mode. Projecting an untrained network's
x0 would time a simulator chasing noise, so the clip stands in for the predicted motion.

With ``--unfolded`` a third chain runs in the same lockstep: SimDiff with its adapters computed term by term,
``h + alpha * W_up SiLU(W_down(h + e_sim W_sim))`` (``unfolded_forward``, e_sim W_sim still once per chain), as
the model computed them before W_down (e_sim W_sim) and alpha were folded into per-chain constants; its per-step
ratio to the backbone is the "before" beside the folded model's "after".
"""
from __future__ import annotations

import argparse
import multiprocessing
import statistics
import sys
import time
from pathlib import Path

import torch

from simdiff.diffusion import Sampler, make_sampler, sample
from simdiff.model import AdapterConfig, BackboneConfig, CFGDenoiser, SimDiffModel
from simdiff.model.config import MDM_GUIDANCE
from simdiff.model.simdiff_model import unfolded_forward

FRAMES = 196
GUIDANCE = MDM_GUIDANCE  # a speed benchmark: the scale changes no cost unless it is 1 (no null pass)
#: Used when the bundled checkpoint cannot be loaded: the size FACTS.md section 9 plans for a 2-core CPU.
FALLBACK_BUNDLED = dict(latent_dim=256, num_layers=4, ff_size=1024, text_encoder="all-minilm-l6-v2", text_dim=384)
GOAL = 1.3


def _configs(sizes: list[str]) -> dict[str, tuple[BackboneConfig, AdapterConfig, dict | None, str]]:
    """size -> (backbone config, adapter config, state dict or None, where the weights come from)."""
    out = {}
    if "official" in sizes:
        out["official"] = (BackboneConfig(), AdapterConfig(), None, "random weights, official MDM config")
    if "bundled" in sizes:
        try:
            from simdiff.generation import load_model

            model = load_model().checkpoint.model
            adapters = model.adapter_config or AdapterConfig()
            state = {"backbone": model.backbone.state_dict(),
                     "adapters": model.adapters.state_dict() if model.adapters is not None else None}
            source = "the bundled checkpoint" + ("" if model.adapters is not None else " (backbone; random adapters)")
            out["bundled"] = (model.backbone_config, adapters, state, source)
        except Exception as exc:  # a missing or broken bundled model must not stop the timing
            out["bundled"] = (BackboneConfig(**FALLBACK_BUNDLED), AdapterConfig(), None,
                              f"random weights, provisional size (bundled model not loadable: {type(exc).__name__})")
    return out


def _unfolded(denoiser: CFGDenoiser, phi: torch.Tensor):
    """``denoiser``'s CFG step with the adapters computed term by term (``unfolded_forward``)."""
    model, batch = denoiser.model, phi.shape[0]
    with torch.no_grad():
        projections = model.adapters.sim_projections(torch.cat((phi, phi)))

    def step(x_t: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        out = unfolded_forward(model, torch.cat((x_t, x_t)), torch.cat((t, t)), denoiser.text_emb,
                               sim_projections=projections, alpha=denoiser.alpha, text_drop=denoiser.text_drop)
        cond, uncond = out[:batch], out[batch:]
        return uncond + denoiser.guidance * (cond - uncond)

    return step


def _denoisers(backbone: BackboneConfig, adapters: AdapterConfig, state: dict | None,
               only: str | None = None, unfolded: bool = False) -> dict[str, CFGDenoiser]:
    """CFG denoisers for the backbone alone (a model with no Sim Encoder or adapters, not even in memory) and for
    SimDiff, sharing the backbone weights. ``only`` builds just one of them (for the memory probe); ``unfolded``
    adds SimDiff computed term by term (same weights)."""
    torch.manual_seed(0)
    with_sim = only in (None, "simdiff")
    model = SimDiffModel(backbone, adapters if with_sim else None)
    if state is not None:
        model.backbone.load_state_dict(state["backbone"])
    if with_sim and state is not None and state["adapters"] is not None:
        model.adapters.load_state_dict(state["adapters"])
    elif with_sim:
        for layer in model.adapters.modules():  # a zero W_up costs the same, but make SimDiff's output differ
            if isinstance(layer, torch.nn.Linear) and not layer.weight.any():
                torch.nn.init.normal_(layer.weight, std=0.02)
    text = torch.randn(1, backbone.text_dim, generator=torch.Generator().manual_seed(1))
    out = {}
    if only in (None, "backbone"):
        plain = model if not with_sim else SimDiffModel(backbone, None)
        plain.backbone.load_state_dict(model.backbone.state_dict())
        out["backbone"] = CFGDenoiser(plain.eval(), text, guidance=GUIDANCE)
    if with_sim:
        phi = torch.tensor([[-1.62, 3.0, 0.0]])
        out["simdiff"] = CFGDenoiser(model.eval(), text, phi=phi, alpha=1.0, guidance=GUIDANCE)
        if unfolded:
            out["simdiff-unfolded"] = _unfolded(out["simdiff"], phi)
    return out


def _shape(backbone: BackboneConfig) -> tuple[int, ...]:
    return (1, backbone.njoints, backbone.nfeats, FRAMES)


def _lockstep(denoisers: dict[str, CFGDenoiser], sampler: Sampler, shape, precision: str,
              steps: int | None = None) -> dict[str, list[float]]:
    """Seconds per step of each variant's chain (the loop of :func:`sample`), run side by side step by step."""
    gens = {v: torch.Generator().manual_seed(0) for v in denoisers}
    xs = {v: torch.randn(shape, generator=gens[v]) for v in denoisers}
    times: dict[str, list[float]] = {v: [] for v in denoisers}
    order = list(denoisers)
    with torch.no_grad():
        for k, index in enumerate(sampler.indices[:steps]):
            t = torch.full((shape[0],), sampler.timestep(index), dtype=torch.long)
            for variant in (order if k % 2 == 0 else order[::-1]):
                start = time.perf_counter()
                with torch.autocast("cpu", dtype=torch.bfloat16, enabled=precision == "bf16"):
                    x0 = denoisers[variant](xs[variant], t)
                xs[variant] = sampler.step(x0.float(), index, xs[variant], torch.randn(shape, generator=gens[variant]))
                times[variant].append(time.perf_counter() - start)
    return times


def _step_ratio(times: list[dict[str, list[float]]], variant: str = "simdiff", base: str = "backbone") -> float:
    return statistics.median(s / b for run in times for s, b in zip(run[variant], run[base]))


def _peak_rss_child(backbone: dict, adapters: dict, variant: str, precision: str, threads: int, queue) -> None:
    torch.set_num_threads(threads)
    cfg = BackboneConfig(**backbone)
    denoiser = _denoisers(cfg, AdapterConfig(**adapters), None, only=variant)[variant]
    params = sum(p.numel() * p.element_size() for p in denoiser.model.parameters()) / 2**20
    sample(denoiser, _shape(cfg), "ddim:5", torch.Generator().manual_seed(0), precision=precision)
    # VmHWM belongs to this process's address space; ru_maxrss would carry the parent's peak across fork + exec.
    status = Path("/proc/self/status").read_text().splitlines()
    queue.put((next(int(line.split()[1]) for line in status if line.startswith("VmHWM:")) / 1024, params))


def _peak_rss_mib(backbone: BackboneConfig, adapters: AdapterConfig, variant: str, precision: str,
                  threads: int) -> tuple[float, float]:
    """(peak RSS, parameter memory) in MiB."""
    ctx = multiprocessing.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=_peak_rss_child,
                       args=(backbone.to_dict(), adapters.to_dict(), variant, precision, threads, queue))
    proc.start()
    value = queue.get(timeout=600)
    proc.join()
    return value


def _physdiff_section(clip_path: str, per_step: dict, configs: dict) -> list[str]:
    import numpy as np

    from simdiff.physdiff import PROJECTION_STEPS
    from simdiff.physics import Environment, project

    joints = np.load(clip_path)[:FRAMES]
    lines = [f"PhysDiff (composite: backbone steps + {len(PROJECTION_STEPS['ddim50'])} projections of "
             f"`{clip_path.rsplit('/', 1)[-1]}`, {len(joints)} frames, Earth, seed 0):", "",
             "| size | projection mode | one projection (s) | sampler | PhysDiff s/sample | SimDiff s/sample | "
             "PhysDiff / SimDiff |", "|---|---|---|---|---|---|---|"]
    for mode in ("fast", "quality"):
        start = time.perf_counter()
        result = project(joints, Environment(), mode=mode, seed=0)
        seconds = time.perf_counter() - start
        for size in configs:
            for sampler, steps in (("ddim50", 50), ("ddpm1000", 1000)):
                projections = len(PROJECTION_STEPS[sampler])
                simdiff = per_step[(size, "fp32", "simdiff")] * steps
                physdiff = per_step[(size, "fp32", "backbone")] * steps + projections * seconds
                lines.append(f"| {size} | {mode} (success {result.success}) | {seconds:.1f} | {sampler} | "
                             f"{physdiff:.1f} | {simdiff:.1f} | {physdiff / simdiff:.1f}x |")
    lines += ["", "DDPM-1000 network time is extrapolated from the per-step figure above; fp32."]
    return lines




def run(argv: list[str]) -> str:
    parser = argparse.ArgumentParser(prog="python -m bench sampling", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=3, help="DDIM-50 runs per variant (default 3)")
    parser.add_argument("--ddpm-steps", type=int, default=20, help="DDPM-1000 steps timed, then extrapolated")
    # One thread by default: on a shared 2-core machine two OpenMP threads oversubscribe and time the scheduler
    # (measured 4-5x slower per step under load, and the small adapter ops suffer most, skewing the ratio).
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1; 2 on an idle machine)")
    parser.add_argument("--sizes", default="official,bundled", help="comma list of official, bundled")
    parser.add_argument("--no-memory", action="store_true", help="skip the peak-RSS subprocesses")
    parser.add_argument("--physdiff-clip", help="a (T, 22, 3) joints .npy: also price PhysDiff's projections on it")
    parser.add_argument("--unfolded", action="store_true",
                        help="also time SimDiff with its adapters unfolded (term by term), in the same lockstep")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    configs = _configs([s.strip() for s in args.sizes.split(",")])
    ddim50, ddpm1000 = make_sampler("ddim50"), make_sampler("ddpm1000")

    rows, memory_rows, bf16_rows, notes = [], [], [], []
    per_step: dict[tuple[str, str, str], float] = {}
    ratios: dict[tuple[str, str], float] = {}
    for size, (backbone, adapters, state, source) in configs.items():
        notes.append(f"- {size}: d{backbone.latent_dim}, {backbone.num_layers} layers, ff {backbone.ff_size}, "
                     f"text {backbone.text_encoder} ({backbone.text_dim}-d); {source}")
        denoisers = _denoisers(backbone, adapters, state, unfolded=args.unfolded)
        shape = _shape(backbone)
        for precision in ("fp32", "bf16"):
            _lockstep(denoisers, ddim50, shape, precision, steps=3)  # warm-up: oneDNN kernel choice, autocast
            ddim = [_lockstep(denoisers, ddim50, shape, precision) for _ in range(args.repeats)]
            ddpm = _lockstep(denoisers, ddpm1000, shape, precision, steps=args.ddpm_steps)
            ratios[(size, precision)] = _step_ratio(ddim + [ddpm])
            if args.unfolded:
                ratios[(size, precision, "unfolded")] = _step_ratio(ddim + [ddpm], "simdiff-unfolded")
                ratios[(size, precision, "fold")] = _step_ratio(ddim + [ddpm], "simdiff", "simdiff-unfolded")
            for variant in denoisers:
                sample_s = statistics.median(sum(run[variant]) for run in ddim)
                step_s = statistics.median(t for run in ddim + [ddpm] for t in run[variant])
                per_step[(size, precision, variant)] = step_s
                rows.append((size, precision, variant, 1000 * step_s, sample_s))
            print(f"sampling bench: {size} {precision}: ms/step " + ", ".join(
                f"{v} {1000 * per_step[(size, precision, v)]:.1f}" for v in denoisers), file=sys.stderr, flush=True)
            if not args.no_memory:
                for variant in ("backbone", "simdiff"):
                    memory_rows.append((size, precision, variant,
                                        _peak_rss_mib(backbone, adapters, variant, precision, args.threads)))
        for variant in ("backbone", "simdiff"):
            denoiser = denoisers[variant]
            ref, low = (sample(denoiser, shape, ddim50, torch.Generator().manual_seed(0), precision=p)
                        for p in ("fp32", "bf16"))
            rel = float((low - ref).pow(2).mean().sqrt() / ref.pow(2).mean().sqrt())
            bf16_rows.append((size, variant, rel, float((low - ref).abs().max())))

    lines = [f"Batch 1 with CFG (one forward on batch 2), 196 frames, guidance {GUIDANCE:g}, {args.threads} torch thread(s); "
             f"DDIM-50 x {args.repeats} and DDPM-1000 steps t = 999..{1000 - args.ddpm_steps}, in lockstep.", "",
             *notes, "",
             "| size | precision | model | ms/step (median) | DDIM-50 s/sample | DDPM-1000 s/sample (extrapolated) |",
             "|---|---|---|---|---|---|"]
    for size, precision, variant, step_ms, ddim_s in rows:
        lines.append(f"| {size} | {precision} | {variant} | {step_ms:.1f} | {ddim_s:.2f} | {step_ms:.1f} |")
        if variant == "simdiff":
            lines.append(f"| {size} | {precision} | **SimDiff / backbone per step** | "
                         f"**{ratios[(size, precision)]:.3f}x** | | |")
        if variant == "simdiff-unfolded":
            lines.append(f"| {size} | {precision} | **SimDiff unfolded / backbone per step** | "
                         f"**{ratios[(size, precision, 'unfolded')]:.3f}x** | | |")
            lines.append(f"| {size} | {precision} | SimDiff folded / unfolded per step | "
                         f"{ratios[(size, precision, 'fold')]:.3f}x | | |")
    lines += ["", "DDPM-1000 s/sample = 1000 x the median step (a full chain was not run).", "",
              "| size | model | bf16 speed-up per step (fp32 / bf16) |", "|---|---|---|"]
    for size in configs:
        for variant in ("backbone", "simdiff"):
            speed = per_step[(size, "fp32", variant)] / per_step[(size, "bf16", variant)]
            lines.append(f"| {size} | {variant} | {speed:.2f}x |")
    if "official" in configs:
        worst = max(ratios[("official", p)] for p in ("fp32", "bf16"))
        verdict = "met" if worst <= GOAL else "NOT met"
        lines += ["", f"Goal SimDiff / backbone <= {GOAL} per step at the official size: **{verdict}** "
                      f"(fp32 {ratios[('official', 'fp32')]:.3f}x, bf16 {ratios[('official', 'bf16')]:.3f}x)."]
    lines += ["", "bf16 against fp32, final DDIM-50 sample through `sample()`, same seed (normalised features):", "",
              "| size | model | relative RMS difference | max abs difference |", "|---|---|---|---|"]
    lines += [f"| {s} | {v} | {r:.4f} | {m:.4f} |" for s, v, r, m in bf16_rows]
    if args.physdiff_clip:
        lines += ["", *_physdiff_section(args.physdiff_clip, per_step, configs)]
    if memory_rows:
        lines += ["", "Peak RSS (VmHWM) of a fresh process that builds one model and runs 5 CFG steps:", "",
                  "| size | precision | model | peak RSS (MiB) | parameters (MiB) |", "|---|---|---|---|---|"]
        lines += [f"| {s} | {p} | {v} | {m[0]:.0f} | {m[1]:.1f} |" for s, p, v, m in memory_rows]
    return "\n".join(lines) + "\n"
