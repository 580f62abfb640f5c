"""The Gaussian diffusion schedule of MDM: betas, their float64 coefficients, forward noising and the x0 loss.

The network predicts the clean sample x0 (MDM's ``predict_xstart``), so the posterior q(x_{t-1} | x_t, x0) is all a
sampler needs; the posterior variance is "fixed small" (MDM's ``sigma_small``) with its log clipped at t = 0 by
t = 1's value, since the true variance is 0 there. Coefficients stay float64 numpy arrays (as in the official code)
and are cast to the sample's dtype only when gathered for a batch of timesteps.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Callable

import numpy as np
import torch

from simdiff.errors import ConfigError

#: Noise schedules MDM's ``args.json`` can name ("noise_schedule").
NOISE_SCHEDULES: tuple[str, ...] = ("cosine", "linear")

#: Largest beta the cosine schedule allows (improved-DDPM's clip; keeps the last step finite).
MAX_BETA = 0.999
#: The cosine schedule's offset s: abar(u) = cos^2(((u + s) / (1 + s)) * pi / 2).
COSINE_OFFSET = 0.008


@dataclasses.dataclass(frozen=True)
class ScheduleConfig:
    """The schedule a checkpoint was trained with (written to JSON beside it)."""

    num_timesteps: int = 1000
    noise_schedule: str = "cosine"

    def __post_init__(self) -> None:
        if isinstance(self.num_timesteps, bool) or not isinstance(self.num_timesteps, int) or self.num_timesteps < 2:
            raise ConfigError(f"ScheduleConfig.num_timesteps: expected an integer >= 2, got {self.num_timesteps!r}")
        if self.noise_schedule not in NOISE_SCHEDULES:
            raise ConfigError(
                f"ScheduleConfig.noise_schedule: expected one of {', '.join(NOISE_SCHEDULES)}, "
                f"got {self.noise_schedule!r}"
            )


def cosine_betas(num_timesteps: int, max_beta: float = MAX_BETA) -> np.ndarray:
    """beta_i = min(1 - abar((i+1)/T) / abar(i/T), max_beta), abar(u) = cos^2(((u + 0.008)/1.008) pi/2), float64."""

    def abar(u: float) -> float:
        return math.cos((u + COSINE_OFFSET) / (1.0 + COSINE_OFFSET) * math.pi / 2) ** 2

    t = num_timesteps
    return np.array([min(1.0 - abar((i + 1) / t) / abar(i / t), max_beta) for i in range(t)], dtype=np.float64)


def linear_betas(num_timesteps: int) -> np.ndarray:
    """DDPM's linear schedule, scaled so any T spans the same range as T = 1000 (as guided-diffusion does)."""
    scale = 1000.0 / num_timesteps
    return np.linspace(scale * 1e-4, scale * 0.02, num_timesteps, dtype=np.float64)


def make_betas(config: ScheduleConfig) -> np.ndarray:
    if config.noise_schedule == "cosine":
        return cosine_betas(config.num_timesteps)
    return linear_betas(config.num_timesteps)


def _gather(coef: np.ndarray, t: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """coef[t] as a tensor shaped [B, 1, 1, ...] to broadcast against ``like`` ([B, ...])."""
    out = torch.from_numpy(coef).to(device=t.device)[t.long()].to(like.dtype)
    return out.reshape(out.shape + (1,) * (like.ndim - out.ndim))


class GaussianDiffusion:
    """A diffusion schedule given by its betas (the full one, or a respaced one from :mod:`.respace`).

    All arrays are float64 and indexed by this schedule's own step index 0..num_timesteps-1.
    """

    def __init__(self, betas: np.ndarray) -> None:
        betas = np.asarray(betas, dtype=np.float64)
        if betas.ndim != 1 or len(betas) < 1 or not ((betas > 0) & (betas <= 1)).all():
            raise ConfigError(f"GaussianDiffusion.betas: expected a 1-D array with values in (0, 1], got {betas!r}")
        self.betas = betas
        self.num_timesteps = len(betas)
        alphas = 1.0 - betas
        self.alphas_cumprod = np.cumprod(alphas)
        self.alphas_cumprod_prev = np.append(1.0, self.alphas_cumprod[:-1])
        self.sqrt_alphas_cumprod = np.sqrt(self.alphas_cumprod)
        self.sqrt_one_minus_alphas_cumprod = np.sqrt(1.0 - self.alphas_cumprod)
        self.sqrt_recip_alphas_cumprod = np.sqrt(1.0 / self.alphas_cumprod)
        self.sqrt_recipm1_alphas_cumprod = np.sqrt(1.0 / self.alphas_cumprod - 1.0)
        # q(x_{t-1} | x_t, x0) = N(coef1 x0 + coef2 x_t, posterior_variance)
        self.posterior_variance = betas * (1.0 - self.alphas_cumprod_prev) / (1.0 - self.alphas_cumprod)
        # The variance is 0 at t = 0; its log is clipped with t = 1's value (a 1-step schedule has no t = 1:
        # its only step is deterministic anyway).
        first = self.posterior_variance[1] if self.num_timesteps > 1 else 1.0
        self.posterior_log_variance_clipped = np.log(np.append(first, self.posterior_variance[1:]))
        self.posterior_mean_coef1 = betas * np.sqrt(self.alphas_cumprod_prev) / (1.0 - self.alphas_cumprod)
        self.posterior_mean_coef2 = (1.0 - self.alphas_cumprod_prev) * np.sqrt(alphas) / (1.0 - self.alphas_cumprod)

    @classmethod
    def from_config(cls, config: ScheduleConfig | None = None) -> "GaussianDiffusion":
        return cls(make_betas(config or ScheduleConfig()))

    # --- forward process and training -------------------------------------------------------------------------

    def q_sample(self, x0: torch.Tensor, t: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """x_t = sqrt(abar_t) x0 + sqrt(1 - abar_t) noise, per sample t ([B] long)."""
        return _gather(self.sqrt_alphas_cumprod, t, x0) * x0 + _gather(self.sqrt_one_minus_alphas_cumprod, t, x0) * noise

    def sample_timesteps(self, batch: int, generator: torch.Generator | None = None,
                         device: torch.device | str | None = None) -> torch.Tensor:
        """Uniform t in [0, T) (MDM's UniformSampler), drawn on the generator's device."""
        gen_device = generator.device if generator is not None else "cpu"
        t = torch.randint(0, self.num_timesteps, (batch,), generator=generator, device=gen_device)
        return t.to(device) if device is not None else t

    def training_loss(self, denoiser, x0: torch.Tensor, mask: torch.Tensor | None = None,
                      t: torch.Tensor | None = None, noise: torch.Tensor | None = None,
                      generator: torch.Generator | None = None, velocity_weight: float = 0.0,
                      extra: Callable[[torch.Tensor, torch.Tensor, torch.Tensor | None], torch.Tensor] | None = None
                      ) -> torch.Tensor:
        """MDM's loss: masked L2 between x0 and denoiser(q_sample(x0, t, noise), t); one value per sample ([B]).

        ``denoiser(x_t, t) -> x0`` (conditioning closed over); ``mask`` broadcasts against x0 ([B,1,1,T] for MDM's
        [B,263,1,T]) and marks valid frames. ``t`` and ``noise`` default to fresh draws from ``generator``.
        ``velocity_weight`` > 0 adds that times the masked L2 of the frame-to-frame differences (last axis, pairs of
        valid frames): MDM's velocity loss on the features, which costs frame-to-frame jitter 2-4x more than a
        smooth error of the same size. ``extra(prediction, x0, mask) -> [B]`` is added as it is (a weighted
        geometric loss, :mod:`simdiff.geometric_losses`). Take ``.mean()`` for the batch loss (MDM weights every
        timestep equally).
        """
        if t is None:
            t = self.sample_timesteps(x0.shape[0], generator, x0.device)
        if noise is None:
            gen_device = generator.device if generator is not None else x0.device
            noise = torch.randn(x0.shape, generator=generator, device=gen_device, dtype=x0.dtype).to(x0.device)
        prediction = denoiser(self.q_sample(x0, t, noise), t)
        loss = masked_l2(prediction, x0, mask)
        if velocity_weight:
            pair = None if mask is None else torch.logical_and(mask[..., 1:], mask[..., :-1])
            loss = loss + velocity_weight * masked_l2(prediction.diff(dim=-1), x0.diff(dim=-1), pair)
        if extra is not None:
            loss = loss + extra(prediction, x0, mask)
        return loss

    # --- reverse process ------------------------------------------------------------------------------------------

    def posterior_mean_variance(self, x0: torch.Tensor, x_t: torch.Tensor, t: torch.Tensor):
        """Mean, variance and clipped log-variance of q(x_{t-1} | x_t, x0) (MDM's fixed-small variance)."""
        mean = _gather(self.posterior_mean_coef1, t, x_t) * x0 + _gather(self.posterior_mean_coef2, t, x_t) * x_t
        return mean, _gather(self.posterior_variance, t, x_t), _gather(self.posterior_log_variance_clipped, t, x_t)

    def eps_from_x0(self, x_t: torch.Tensor, t: torch.Tensor, x0: torch.Tensor) -> torch.Tensor:
        """The noise implied by x_t and a predicted x0 (DDIM re-derives epsilon this way)."""
        return (_gather(self.sqrt_recip_alphas_cumprod, t, x_t) * x_t - x0) / _gather(
            self.sqrt_recipm1_alphas_cumprod, t, x_t)


def masked_l2(prediction: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Mean squared error per sample over the entries ``mask`` keeps (MDM's ``masked_l2``); shape [B]."""
    sq = (prediction - target) ** 2
    if mask is None:
        return sq.flatten(1).mean(1)
    keep = mask.to(sq.dtype).expand_as(sq)
    # A sample with no valid frame would divide by zero; clamp so it contributes 0 instead of NaN.
    return (sq * keep).flatten(1).sum(1) / keep.flatten(1).sum(1).clamp_min(1.0)
