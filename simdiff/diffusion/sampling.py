"""The sampling loop, classifier-free guidance, and the x0 hook PhysDiff plugs into.

Determinism: every random draw (the initial noise, then one noise tensor per step, drawn whether or not the rule
uses it) comes from the caller's generator in a fixed order that depends only on the shape and the sampler, never
on the denoiser. Two calls with the same seed that differ only in conditioning (prompt, gravity, wind) therefore
start from the same noise and get the same draws, which isolates the condition's effect.
"""
from __future__ import annotations

import contextlib
import dataclasses
import logging
from typing import Any, Callable, Mapping, MutableMapping, Sequence

import torch

from simdiff.errors import ConfigError
from simdiff.diffusion.samplers import Sampler, make_sampler
from simdiff.diffusion.schedule import GaussianDiffusion, ScheduleConfig

#: denoiser(x_t [B,...], t [B] long, ORIGINAL timesteps) -> predicted x0, guidance included.
Denoiser = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
#: x0_hook(x0, index, t) -> replacement x0 or None; ``index`` is the respaced step (0 = last), ``t`` the original.
X0Hook = Callable[[torch.Tensor, int, int], "torch.Tensor | None"]

PRECISIONS: tuple[str, ...] = ("fp32", "bf16")
#: What a caller may ask for: a precision, or "auto" = bf16 where the device computes it natively, else fp32.
PRECISION_CHOICES: tuple[str, ...] = (*PRECISIONS, "auto")

log = logging.getLogger(__name__)
_warned_emulated: set[str] = set()  # devices already warned about: generate() and sample() both resolve


def native_bf16(device: torch.device | str) -> bool:
    """Whether ``device`` computes bfloat16 matmuls natively: a CUDA GPU with bf16, or a CPU with AMX or AVX512-BF16.

    Elsewhere autocast emulates bf16 and is far slower than fp32: on an AVX2-only CPU an adapter training step
    took 8.6 s in bf16 against 0.5 s in fp32 (2 threads, batch 16, 120 frames).
    """
    device = torch.device(device)
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    if device.type == "cpu":
        checks = ("_is_amx_tile_supported", "_is_avx512_bf16_supported")  # torch.cpu's own probes
        return any(bool(getattr(torch.cpu, name, lambda: False)()) for name in checks)
    return False


def resolve_precision(precision: str, device: torch.device | str, what: str = "precision") -> str:
    """``precision`` ("fp32", "bf16" or "auto") as the one to run on ``device``; bf16 where it is emulated is
    kept (the caller asked for it) with a warning that it is slow."""
    if precision not in PRECISION_CHOICES:
        raise ConfigError(f"{what}: expected one of {', '.join(PRECISION_CHOICES)}, got {precision!r}")
    if precision == "auto":
        return "bf16" if native_bf16(device) else "fp32"
    if precision == "bf16" and str(device) not in _warned_emulated and not native_bf16(device):
        _warned_emulated.add(str(device))
        log.warning("%s: bf16 on %s, which has no native bf16 (no AMX or AVX512-BF16 on a CPU): autocast emulates "
                    "it, 17x slower than fp32 where measured; use fp32 or auto", what, torch.device(device))
    return precision


@dataclasses.dataclass(frozen=True, eq=False)
class ChainState:
    """The reverse chain part-way: ``x`` just before the step with respaced ``index`` of ``sampler``, and the
    generator's state then (None: no generator was given). :func:`sample` keeps one on request (``states``) and
    goes on from one (``start``); going on gives bit for bit the chain that never stopped, which lets runs that
    share a prefix (PhysDiff's chain equals the plain one until its first projection) compute it once."""

    sampler: str
    index: int
    x: torch.Tensor
    rng: torch.Tensor | None


def _check_start(start: ChainState, sampler: Sampler, shape: tuple[int, ...],
                 generator: torch.Generator | None) -> None:
    if start.sampler != sampler.name or not 0 <= start.index < sampler.num_steps:
        raise ConfigError(f"sample start: a state of {start.sampler!r} at index {start.index} does not belong to the "
                          f"sampler {sampler.name!r} (indices 0..{sampler.num_steps - 1})")
    if tuple(start.x.shape) != shape:
        raise ConfigError(f"sample start: expected shape {shape}, got {tuple(start.x.shape)}")
    if (start.rng is None) != (generator is None):
        raise ConfigError("sample start: pass a generator exactly when the state was kept with one")


def sample(denoiser: Denoiser, shape: Sequence[int], sampler: str | Sampler = "ddim50",
           generator: torch.Generator | None = None, progress: Callable[[int, int], Any] | None = None,
           x0_hook: X0Hook | None = None, *, schedule: ScheduleConfig | GaussianDiffusion | None = None,
           eta: float = 0.0, device: torch.device | str | None = None, precision: str = "fp32",
           noise: torch.Tensor | None = None, start: ChainState | None = None,
           states: MutableMapping[int, ChainState | None] | None = None) -> torch.Tensor:
    """Run the reverse chain from pure noise and return the final sample (float32, ``shape``).

    ``sampler`` is a name (see :mod:`.samplers`) or a built :class:`Sampler`; ``schedule`` and ``eta`` build a named
    one. Noise is drawn on ``generator``'s device (CPU by default) and moved to ``device`` (default: the
    generator's), so a CPU generator gives the same chain on any device. ``precision="bf16"`` runs only the
    denoiser under bfloat16 autocast; the chain itself stays float32. ``progress(step, total)`` is called after
    each step (1..total); ``x0_hook`` is called at every step with the guided x0 and may replace it.
    ``states``: for each key (a respaced index), the :class:`ChainState` just before that step is stored under it.
    ``start``: go on from such a state instead of from noise (``generator`` is set to its state).
    """
    if not isinstance(sampler, Sampler):
        sampler = make_sampler(sampler, schedule, eta)
    shape = tuple(int(s) for s in shape)
    gen_device = generator.device if generator is not None else torch.device("cpu")
    device = torch.device(device) if device is not None else gen_device
    precision = resolve_precision(precision, device, "sample precision")

    def draw() -> torch.Tensor:
        return torch.randn(shape, generator=generator, device=gen_device, dtype=torch.float32).to(device)

    if noise is not None and start is not None:
        raise ConfigError("sample: pass noise or start, not both")
    indices = sampler.indices
    if start is not None:
        _check_start(start, sampler, shape, generator)
        if generator is not None:
            generator.set_state(start.rng)
        x = start.x.to(device=device, dtype=torch.float32)
        indices = indices[indices.index(start.index):]
    elif noise is not None:
        if tuple(noise.shape) != shape:
            raise ConfigError(f"sample noise: expected shape {shape}, got {tuple(noise.shape)}")
        x = noise.to(device=device, dtype=torch.float32)
    else:
        x = draw()
    autocast = (torch.autocast(device_type=device.type, dtype=torch.bfloat16) if precision == "bf16"
                else contextlib.nullcontext())
    total = sampler.num_steps
    with torch.no_grad():
        for step, index in enumerate(indices, start=total - len(indices) + 1):
            if states is not None and index in states:
                states[index] = ChainState(sampler.name, index, x.clone(),
                                           None if generator is None else generator.get_state())
            t_orig = sampler.timestep(index)
            t = torch.full((shape[0],), t_orig, dtype=torch.long, device=device)
            with autocast:
                x0 = denoiser(x, t)
            x0 = x0.float()
            if x0.shape != x.shape:
                raise ConfigError(f"sample denoiser: returned shape {tuple(x0.shape)}, expected {shape}")
            if x0_hook is not None:
                replaced = x0_hook(x0, index, t_orig)
                if replaced is not None:
                    if tuple(replaced.shape) != shape:
                        raise ConfigError(f"sample x0_hook: returned shape {tuple(replaced.shape)} at step "
                                          f"{index} (t={t_orig}), expected {shape}")
                    x0 = replaced.to(device=device, dtype=torch.float32)
            x = sampler.step(x0, index, x, draw())
            if progress is not None:
                progress(step, total)
    return x


def classifier_free_guidance(model_fn: Callable[[torch.Tensor, torch.Tensor, Any], torch.Tensor], cond: Any,
                             uncond: Any, scale: float) -> Denoiser:
    """A denoiser out = uncond + scale (cond - uncond) with both passes batched into ONE forward of ``model_fn``.

    ``model_fn(x, t, condition) -> x0`` where ``condition`` is batched along dim 0: a tensor, or a dict / tuple /
    list of tensors (non-tensor leaves such as alpha must be equal in ``cond`` and ``uncond`` and pass through
    once). The forward sees [x; x], [t; t] and [cond; uncond]. Everything that must stay active in both passes
    (SimDiff's sim embedding, the adapters) belongs in both ``cond`` and ``uncond``. ``scale == 1`` runs the
    conditional pass alone.
    """
    if scale == 1.0:
        return lambda x, t: model_fn(x, t, cond)
    both = _concat(cond, uncond, "condition")

    def guided(x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        out_cond, out_uncond = model_fn(torch.cat([x, x]), torch.cat([t, t]), both).chunk(2)
        return out_uncond + scale * (out_cond - out_uncond)

    return guided


def _concat(a: Any, b: Any, where: str) -> Any:
    if isinstance(a, torch.Tensor) and isinstance(b, torch.Tensor):
        return torch.cat([a, b])
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        if a.keys() != b.keys():
            raise ConfigError(f"classifier_free_guidance {where}: cond keys {sorted(a)} != uncond keys {sorted(b)}")
        return {k: _concat(a[k], b[k], f"{where}[{k!r}]") for k in a}
    if isinstance(a, (tuple, list)) and isinstance(b, (tuple, list)) and len(a) == len(b):
        return type(a)(_concat(x, y, f"{where}[{i}]") for i, (x, y) in enumerate(zip(a, b)))
    if isinstance(a, torch.Tensor) or isinstance(b, torch.Tensor) or a != b:
        raise ConfigError(f"classifier_free_guidance {where}: cond and uncond differ in a leaf that is not a pair "
                          f"of tensors ({type(a).__name__} vs {type(b).__name__})")
    return a
