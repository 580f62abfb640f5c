"""SimDiff = a (frozen) MDM backbone + Sim Encoder + Motion Adapters, and the classifier-free-guidance denoiser.

The adapters live in ``SimDiffModel.adapters``, beside ``SimDiffModel.backbone``, so ``model.backbone.state_dict()``
stays exactly the official MDM layout and an adapter-only checkpoint is just ``model.adapters.state_dict()``.
"""
from __future__ import annotations

from typing import Sequence

import torch
from torch import nn

from simdiff.errors import ConfigError
from simdiff.model.adapters import MotionAdapters, SimContext
from simdiff.model.backbone import MDMBackbone
from simdiff.model.config import MDM_GUIDANCE, AdapterConfig, BackboneConfig, check_alpha, check_guidance


class SimDiffModel(nn.Module):
    """``forward(x_t, t, text_emb, phi=..., alpha=...) -> x0``. Without adapters it is the plain backbone."""

    def __init__(self, backbone_config: BackboneConfig | None = None,
                 adapter_config: AdapterConfig | None = None) -> None:
        super().__init__()
        self.backbone = MDMBackbone(backbone_config)
        bc = self.backbone.config
        self.adapters = (MotionAdapters(adapter_config, bc.latent_dim, bc.num_layers)
                         if adapter_config is not None else None)

    @property
    def backbone_config(self) -> BackboneConfig:
        return self.backbone.config

    @property
    def adapter_config(self) -> AdapterConfig | None:
        return self.adapters.config if self.adapters is not None else None

    @property
    def default_alpha(self) -> float:
        return self.adapters.config.default_alpha if self.adapters is not None else 0.0

    def freeze_backbone(self) -> None:
        """SimDiff training: the MDM weights never change (their grads are not even computed)."""
        for p in self.backbone.parameters():
            p.requires_grad_(False)

    def adapter_parameters(self) -> list[nn.Parameter]:
        if self.adapters is None:
            raise ConfigError("model: has no Sim Encoder / Motion Adapters (its checkpoint has no adapter config)")
        return list(self.adapters.parameters())

    def sim_context(self, phi: torch.Tensor, alpha: float | None = None) -> SimContext:
        """The adapters' constants for ``phi`` and ``alpha`` (None = the default), folded once for many forwards."""
        if self.adapters is None:
            raise ConfigError("phi: this model has no Sim Encoder (a backbone-only checkpoint); pass phi=None")
        return self.adapters.sim_context(phi, self.default_alpha if alpha is None else check_alpha(alpha))

    def forward(self, x: torch.Tensor, timesteps: torch.Tensor, text_emb: torch.Tensor, *,
                phi: torch.Tensor | None = None, alpha: float | None = None,
                text_drop: torch.Tensor | None = None, frame_mask: torch.Tensor | None = None,
                sim_context: SimContext | None = None) -> torch.Tensor:
        """x [B, J, F, T], timesteps [B] long, text_emb [B, D] -> x0 [B, J, F, T].

        phi: simulator parameters for the Sim Encoder ([B, 3] float, or [B] long for the categorical one), or a
        precomputed ``sim_context`` (see :meth:`sim_context`, folded for this alpha). alpha: adapter scale; None =
        the checkpoint's default; 0 = the backbone alone, bit for bit. No phi also means the backbone alone (no
        physics condition).
        """
        alpha = self.default_alpha if alpha is None else check_alpha(alpha)
        if self.adapters is None and (phi is not None or sim_context is not None):
            raise ConfigError("phi: this model has no Sim Encoder (a backbone-only checkpoint); pass phi=None")
        if self.adapters is None or alpha == 0.0 or (phi is None and sim_context is None):
            return self.backbone(x, timesteps, text_emb, text_drop=text_drop, frame_mask=frame_mask)
        ctx = sim_context if sim_context is not None else self.adapters.sim_context(phi, alpha)  # type: ignore
        if ctx.alpha != alpha:
            raise ConfigError(f"alpha: the sim_context was folded for alpha {ctx.alpha}, the call asks for {alpha}")
        adapters, folded = self.adapters.layers, ctx.layers

        if self.adapters.config.placement == "after":
            def after(h: torch.Tensor, index: int, site: str) -> torch.Tensor:
                return h + adapters[index][site].scaled_delta(h, folded[index][site])

            return self.backbone(x, timesteps, text_emb, text_drop=text_drop, frame_mask=frame_mask, after=after)

        def parallel(h: torch.Tensor, index: int, site: str) -> torch.Tensor:
            return adapters[index][site].scaled_delta(h, folded[index][site])

        return self.backbone(x, timesteps, text_emb, text_drop=text_drop, frame_mask=frame_mask, parallel=parallel)


def unfolded_forward(model: SimDiffModel, x: torch.Tensor, timesteps: torch.Tensor, text_emb: torch.Tensor, *,
                     sim_projections: Sequence[dict[str, torch.Tensor]], alpha: float,
                     text_drop: torch.Tensor | None = None, frame_mask: torch.Tensor | None = None) -> torch.Tensor:
    """``model.forward`` with the adapters computed term by term, ``h + alpha * W_up SiLU(W_down(h + e_sim W_sim))``
    (``sim_projections``: :meth:`MotionAdapters.sim_projections`): the reference the folded forward is tested and
    timed against (``python -m bench sampling --unfolded``)."""
    adapters = model.adapters.layers

    def delta(h: torch.Tensor, index: int, site: str) -> torch.Tensor:
        return alpha * adapters[index][site].delta(h, sim_projections[index][site])

    if model.adapters.config.placement == "after":
        return model.backbone(x, timesteps, text_emb, text_drop=text_drop, frame_mask=frame_mask,
                              after=lambda h, index, site: h + delta(h, index, site))
    return model.backbone(x, timesteps, text_emb, text_drop=text_drop, frame_mask=frame_mask, parallel=delta)


class CFGDenoiser:
    """``denoiser(x_t, t) -> x0`` with classifier-free guidance, for :func:`simdiff.diffusion.sample`.

    One forward on a doubled batch: the first half conditioned on the text, the second on the null (zero) text;
    both halves carry the same simulator parameters, so the adapters are active in both passes (as the paper
    requires). The adapters' per-sample constants (``e_sim W_sim`` folded through W_down, alpha through W_up) are
    computed once here, not at every step. out = uncond + s * (cond - uncond).
    """

    def __init__(self, model: SimDiffModel, text_emb: torch.Tensor, *, phi: torch.Tensor | None = None,
                 alpha: float | None = None, guidance: float = MDM_GUIDANCE,
                 frame_mask: torch.Tensor | None = None) -> None:
        self.model = model
        self.guidance = check_guidance(guidance)
        self.alpha = model.default_alpha if alpha is None else check_alpha(alpha)
        batch = text_emb.shape[0]
        guided = self.guidance != 1.0  # s = 1 is the conditional prediction alone: skip the null pass
        self.text_emb = torch.cat((text_emb, text_emb)) if guided else text_emb
        drop = torch.zeros(self.text_emb.shape[0], dtype=torch.bool, device=text_emb.device)
        if guided:
            drop[batch:] = True
        self.text_drop = drop
        self.frame_mask = (torch.cat((frame_mask, frame_mask)) if guided and frame_mask is not None else frame_mask)
        self.sim_context = None
        if phi is not None and model.adapters is not None and self.alpha != 0.0:
            with torch.no_grad():
                self.sim_context = model.sim_context(torch.cat((phi, phi)) if guided else phi, self.alpha)
        elif phi is not None and model.adapters is None:
            raise ConfigError("phi: this model has no Sim Encoder (a backbone-only checkpoint); pass phi=None")
        self.batch = batch
        self.guided = guided

    def __call__(self, x_t: torch.Tensor, t: torch.Tensor | int) -> torch.Tensor:
        if not torch.is_tensor(t) or t.ndim == 0:
            t = torch.full((x_t.shape[0],), int(t), dtype=torch.long, device=x_t.device)
        if x_t.shape[0] != self.batch:
            raise ConfigError(f"x_t: the denoiser was built for batch {self.batch}, got {x_t.shape[0]}")
        x_in, t_in = (torch.cat((x_t, x_t)), torch.cat((t, t))) if self.guided else (x_t, t)
        out = self.model(x_in, t_in, self.text_emb, alpha=self.alpha, text_drop=self.text_drop,
                         frame_mask=self.frame_mask, sim_context=self.sim_context)
        if not self.guided:
            return out
        cond, uncond = out[: self.batch], out[self.batch:]
        return uncond + self.guidance * (cond - uncond)
