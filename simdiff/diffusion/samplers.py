"""Samplers: a respaced schedule plus one update rule (DDPM ancestral or DDIM), diffusers-style.

A sampler knows its steps (``indices``, from last to first, and each one's original timestep for the network) and
``step(x0, index, x_t, noise) -> x_{prev}``; it never calls the model. :func:`simdiff.diffusion.sample` runs the loop.

Names: ``ddpm1000`` (ancestral DDPM over all 1000 steps), ``ddim50`` (DDIM over "15,15,8,6,6", the paper's
DDIM-50), and ``ddpm:<spec>`` / ``ddim:<spec>`` with any :func:`space_timesteps` spec ("15,15,8,6,6", "100",
"ddim25", ...).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import torch

from simdiff.errors import ConfigError
from simdiff.diffusion.respace import SPEC_FORMS, respace, space_timesteps
from simdiff.diffusion.schedule import GaussianDiffusion, ScheduleConfig

METHODS: tuple[str, ...] = ("ddpm", "ddim")

#: The named samplers and the (method, spacing spec) each stands for.
NAMED_SAMPLERS: dict[str, tuple[str, str]] = {
    "ddpm1000": ("ddpm", "1000"),
    "ddim50": ("ddim", "15,15,8,6,6"),
}

SAMPLER_FORMS = (
    f"{', '.join(repr(n) for n in NAMED_SAMPLERS)}, 'ddim:<spec>' or 'ddpm:<spec>' where <spec> is {SPEC_FORMS}"
)


def parse_sampler_name(name: str) -> tuple[str, str]:
    """(method, spacing spec) of a sampler name, or a ConfigError listing the allowed forms."""
    if not isinstance(name, str):
        raise ConfigError(f"sampler: expected a name ({SAMPLER_FORMS}), got {type(name).__name__}")
    if name in NAMED_SAMPLERS:
        return NAMED_SAMPLERS[name]
    method, sep, spec = name.partition(":")
    if sep and method in METHODS and spec:
        return method, spec
    raise ConfigError(f"sampler: unknown name {name!r}; expected {SAMPLER_FORMS}")


@dataclasses.dataclass(frozen=True, eq=False)
class Sampler:
    """A respaced schedule and its update rule. Build one with :func:`make_sampler`."""

    name: str
    method: str
    schedule: GaussianDiffusion  # the respaced chain, indexed 0..num_steps-1
    timestep_map: np.ndarray  # respaced index -> original timestep (what the network sees)
    eta: float = 0.0

    @property
    def num_steps(self) -> int:
        return self.schedule.num_timesteps

    @property
    def indices(self) -> list[int]:
        """Respaced step indices in sampling order (num_steps-1 down to 0; index 0 is the last step)."""
        return list(range(self.num_steps - 1, -1, -1))

    def timestep(self, index: int) -> int:
        """The original timestep of respaced step ``index``."""
        return int(self.timestep_map[index])

    def step(self, x0: torch.Tensor, index: int, x_t: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """x_{prev} from x_t and the predicted clean sample x0 at respaced step ``index``.

        Coefficients are computed in float64 and applied as scalars; ``noise`` is ignored at index 0 (and by DDIM
        with eta = 0), which is how the chain lands on x0.
        """
        s = self.schedule
        if self.method == "ddpm":
            mean = s.posterior_mean_coef1[index] * x0 + s.posterior_mean_coef2[index] * x_t
            if index == 0:
                return mean
            return mean + math.exp(0.5 * s.posterior_log_variance_clipped[index]) * noise
        abar, abar_prev = s.alphas_cumprod[index], s.alphas_cumprod_prev[index]
        eps = (s.sqrt_recip_alphas_cumprod[index] * x_t - x0) / s.sqrt_recipm1_alphas_cumprod[index]
        sigma = self.eta * math.sqrt((1.0 - abar_prev) / (1.0 - abar) * (1.0 - abar / abar_prev))
        out = math.sqrt(abar_prev) * x0 + math.sqrt(max(1.0 - abar_prev - sigma**2, 0.0)) * eps
        if index == 0 or sigma == 0.0:
            return out
        return out + sigma * noise


def make_sampler(name: str = "ddim50", schedule: ScheduleConfig | GaussianDiffusion | None = None,
                 eta: float = 0.0) -> Sampler:
    """The sampler ``name`` over ``schedule`` (default: cosine, T = 1000). ``eta`` is DDIM's noise scale."""
    method, spec = parse_sampler_name(name)
    base = schedule if isinstance(schedule, GaussianDiffusion) else GaussianDiffusion.from_config(schedule)
    eta = float(eta)
    if not math.isfinite(eta) or eta < 0:
        raise ConfigError(f"sampler eta: expected a finite value >= 0, got {eta!r}")
    if method == "ddpm" and eta != 0.0:
        raise ConfigError(f"sampler eta: only DDIM samplers take eta; {name!r} is ancestral DDPM (got eta={eta})")
    try:
        kept = space_timesteps(base.num_timesteps, spec)
    except ConfigError as exc:
        raise ConfigError(f"sampler {name!r} over a {base.num_timesteps}-step schedule: {exc}") from None
    respaced, timestep_map = respace(base, kept)
    return Sampler(name=name, method=method, schedule=respaced, timestep_map=timestep_map, eta=eta)
