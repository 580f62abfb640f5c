"""MDM's Gaussian diffusion, kept apart from the model: schedule, respacing, samplers, the sampling loop.

- :mod:`.schedule`: cosine betas in float64, :class:`GaussianDiffusion` (q_sample, posterior, x0 training loss).
- :mod:`.respace`: :func:`space_timesteps` (the official accumulated loop) and :func:`respace`.
- :mod:`.samplers`: :func:`make_sampler` for ``ddpm1000``, ``ddim50``, ``ddpm:<spec>``, ``ddim:<spec>``.
- :mod:`.sampling`: :func:`sample` (progress callback, x0 hook, bf16 option, keep and resume a :class:`ChainState`), :func:`classifier_free_guidance`.
"""
from simdiff.diffusion.respace import respace, space_timesteps
from simdiff.diffusion.samplers import NAMED_SAMPLERS, SAMPLER_FORMS, Sampler, make_sampler, parse_sampler_name
from simdiff.diffusion.sampling import PRECISIONS, ChainState, classifier_free_guidance, sample
from simdiff.diffusion.schedule import GaussianDiffusion, ScheduleConfig, cosine_betas, masked_l2

__all__ = [
    "GaussianDiffusion", "ScheduleConfig", "cosine_betas", "masked_l2", "space_timesteps", "respace", "Sampler",
    "make_sampler", "parse_sampler_name", "NAMED_SAMPLERS", "SAMPLER_FORMS", "sample", "ChainState",
    "classifier_free_guidance", "PRECISIONS",
]
