"""SimDiff's Sim Encoder and Motion Adapters (paper section "Simulator-Constrained Diffusion Model for Diverse
Environments" and appendix "Architecture Details").

    e_sim = SimEncoder(phi)                                   once per sample
    s     = e_sim W_sim                                       once per sample and adapter ([B, d], not per frame)
    h'    = h + alpha * W_up SiLU(W_down(h + s))              per token

W_down is linear, so W_down(h + s) + b_down = W_down h + c with c = W_down s + b_down, one [B, r] bias per sample;
alpha scales W_up and b_up alike. Both constants depend only on phi and alpha, so :meth:`MotionAdapters.sim_context`
folds them once (``CFGDenoiser``: once per sampling chain) and each token then costs
``h + (alpha W_up) SiLU(W_down h + c) + alpha b_up``: the same function up to float rounding, without the
per-token ``h + s`` and ``alpha *`` passes over [S, B, d]. The parameters (and state-dict keys) are unchanged.

W_up (weight and bias) starts at zero, so a fresh SimDiff model computes exactly its backbone's function (the
folded W_up is alpha * 0 = 0 as well).
"""
from __future__ import annotations

import dataclasses

import torch
import torch.nn.functional as F
from torch import nn

from simdiff.errors import ConfigError
from simdiff.model.config import AdapterConfig

#: Sub-blocks of an encoder layer that carry an adapter, in order.
ADAPTER_SITES: tuple[str, str] = ("attn", "ff")


class SimEncoder(nn.Module):
    """Simulator parameters -> e_sim [B, sim_dim].

    continuous: phi [B, 3] float (g_z, w_x, w_y) -> fixed affine normalisation -> Linear 3->64 -> Linear 64->sim_dim.
    categorical: phi [B] long (environment class) -> Embedding(num_classes, 64) -> Linear 64->sim_dim.
    The paper names no activation between the two layers; none is used (the adapters add the non-linearity).
    """

    def __init__(self, config: AdapterConfig, sim_dim: int) -> None:
        super().__init__()
        self.kind = config.sim_encoder
        self.num_classes = config.num_classes
        if self.kind == "continuous":
            self.embed = nn.Linear(3, config.sim_hidden)
            self.register_buffer("phi_center", torch.tensor(config.phi_center, dtype=torch.float32), persistent=False)
            self.register_buffer("phi_scale", torch.tensor(config.phi_scale, dtype=torch.float32), persistent=False)
        else:
            self.embed = nn.Embedding(config.num_classes, config.sim_hidden)
        self.proj = nn.Linear(config.sim_hidden, sim_dim)

    def forward(self, phi: torch.Tensor) -> torch.Tensor:
        if self.kind == "continuous":
            if phi.ndim != 2 or phi.shape[1] != 3 or not phi.is_floating_point():
                raise ConfigError(f"phi: the continuous Sim Encoder expects a float tensor [B, 3] (g_z, w_x, w_y), "
                                  f"got {phi.dtype} {tuple(phi.shape)}")
            return self.proj(self.embed((phi - self.phi_center) / self.phi_scale))
        if phi.ndim != 1 or phi.is_floating_point():
            raise ConfigError(f"phi: the categorical Sim Encoder expects class indices, a long tensor [B], "
                              f"got {phi.dtype} {tuple(phi.shape)}")
        if phi.numel() and (int(phi.min()) < 0 or int(phi.max()) >= self.num_classes):
            raise ConfigError(f"phi: class indices must lie in [0, {self.num_classes}), got {phi.tolist()}")
        return self.proj(self.embed(phi))


@dataclasses.dataclass(frozen=True)
class FoldedAdapter:
    """One adapter's constants for a batch of phi and one alpha: ``down_bias`` [1, B, r] = W_down s + b_down,
    ``up_weight`` = alpha W_up, ``up_bias`` = alpha b_up."""

    down_bias: torch.Tensor
    up_weight: torch.Tensor
    up_bias: torch.Tensor


@dataclasses.dataclass(frozen=True)
class SimContext:
    """Every adapter's :class:`FoldedAdapter` ([layer][site]), folded for ``alpha``; depends only on phi and alpha,
    so a sampler computes it once for all its diffusion steps."""

    alpha: float
    layers: tuple[dict[str, FoldedAdapter], ...]


class MotionAdapter(nn.Module):
    """One bottleneck adapter: ``delta(h, s) = W_up SiLU(W_down(h + s))``; the model adds ``alpha * delta``,
    computed as :meth:`scaled_delta` with the per-sample constants folded (:meth:`fold`)."""

    def __init__(self, latent_dim: int, bottleneck: int, sim_dim: int) -> None:
        super().__init__()
        self.sim = nn.Linear(sim_dim, latent_dim)      # W_sim
        self.down = nn.Linear(latent_dim, bottleneck)  # W_down
        self.up = nn.Linear(bottleneck, latent_dim)    # W_up
        nn.init.zeros_(self.up.weight)
        nn.init.zeros_(self.up.bias)

    def project_sim(self, e_sim: torch.Tensor) -> torch.Tensor:
        """e_sim [B, sim_dim] -> [1, B, d], broadcast over the sequence (computed once per sample, not per frame)."""
        return self.sim(e_sim).unsqueeze(0)

    def delta(self, h: torch.Tensor, sim_proj: torch.Tensor) -> torch.Tensor:  # h [S, B, d]
        """The paper's formula term by term (the reference :meth:`scaled_delta` is tested and timed against)."""
        return self.up(F.silu(self.down(h + sim_proj)))

    def fold(self, sim_proj: torch.Tensor, alpha: float) -> FoldedAdapter:
        """The constants of :meth:`scaled_delta` for ``sim_proj`` [1, B, d] (:meth:`project_sim`) and ``alpha``."""
        return FoldedAdapter(self.down(sim_proj), alpha * self.up.weight, alpha * self.up.bias)

    def scaled_delta(self, h: torch.Tensor, folded: FoldedAdapter) -> torch.Tensor:  # h [S, B, d]
        """``alpha * delta(h, s)``, up to float rounding, with W_down s and alpha folded into constants."""
        z = F.linear(h, self.down.weight)
        # under autocast z is bf16: add the fp32 bias in z's dtype, as the unfolded Linear adds its bias
        return F.linear(F.silu(z + folded.down_bias.to(z.dtype)), folded.up_weight, folded.up_bias)


class MotionAdapters(nn.Module):
    """Two adapters per encoder layer (after self-attention, after feed-forward) plus the Sim Encoder."""

    def __init__(self, config: AdapterConfig, latent_dim: int, num_layers: int) -> None:
        super().__init__()
        self.config = config
        sim_dim = config.resolved_sim_dim(latent_dim)
        bottleneck = config.resolved_bottleneck(latent_dim)
        self.sim_encoder = SimEncoder(config, sim_dim)
        self.layers = nn.ModuleList(
            nn.ModuleDict({site: MotionAdapter(latent_dim, bottleneck, sim_dim) for site in ADAPTER_SITES})
            for _ in range(num_layers)
        )

    @property
    def num_adapters(self) -> int:
        return len(self.layers) * len(ADAPTER_SITES)

    def sim_projections(self, phi: torch.Tensor) -> list[dict[str, torch.Tensor]]:
        """Every adapter's ``e_sim W_sim`` for a batch of simulator parameters: [layer][site] -> [1, B, d]."""
        e_sim = self.sim_encoder(phi)
        return [{site: adapter.project_sim(e_sim) for site, adapter in layer.items()} for layer in self.layers]

    def sim_context(self, phi: torch.Tensor, alpha: float) -> SimContext:
        """Every adapter's folded constants for a batch of simulator parameters and an adapter scale."""
        projections = self.sim_projections(phi)
        return SimContext(float(alpha), tuple(
            {site: adapter.fold(projections[i][site], alpha) for site, adapter in layer.items()}
            for i, layer in enumerate(self.layers)))
