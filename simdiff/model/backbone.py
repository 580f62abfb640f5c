"""The MDM text-to-motion backbone (transformer encoder, ``trans_enc``), state-dict compatible with the official model.

Shapes follow MDM: motions are ``[B, njoints, nfeats, T]`` (``[B, 263, 1, T]`` for HumanML3D), the encoder runs
sequence-first (``[T+1, B, d]``). The condition (text projection + timestep embedding) is ONE token prepended at
position 0 and dropped again at the output; the network predicts x0.

With the default :class:`BackboneConfig` the ``state_dict()`` keys and shapes are exactly the official
checkpoint's (``seqTransEncoder.layers.N.*`` from ``nn.TransformerEncoder``, the two ``.pe`` buffers). The encoder
layers are run by :func:`run_encoder_layer` rather than ``nn.TransformerEncoder.forward`` so that the Motion Adapters
can sit inside each layer and so that the backbone alone and SimDiff at alpha = 0 take the same arithmetic path
(bit-identical outputs); the fused fast path of ``nn.TransformerEncoder`` would not be.
"""
from __future__ import annotations

import math
from typing import Callable, Optional

import torch
from torch import nn

from simdiff.model.config import BackboneConfig

#: ``hook(h, layer_index, site) -> h`` applied after a sub-block; site is "attn" or "ff".
SubBlockHook = Callable[[torch.Tensor, int, str], torch.Tensor]
#: ``branch(x, layer_index, site) -> delta`` added to the residual sum beside a sub-block (or None).
ParallelBranch = Callable[[torch.Tensor, int, str], Optional[torch.Tensor]]


class PositionalEncoding(nn.Module):
    """Sinusoidal table ``pe`` [max_len, 1, d] (sin on even channels, cos on odd) plus dropout, as in MDM."""

    def __init__(self, d_model: int, dropout: float, max_len: int) -> None:
        super().__init__()
        self.dropout = nn.Dropout(p=dropout)
        position = torch.arange(max_len, dtype=torch.float32).unsqueeze(1)
        div_term = torch.exp(torch.arange(0, d_model, 2).float() * (-math.log(10000.0) / d_model))
        pe = torch.zeros(max_len, d_model)
        pe[:, 0::2] = torch.sin(position * div_term)
        pe[:, 1::2] = torch.cos(position * div_term)
        # Persistent, so the key appears in state_dict() as in the official checkpoint (loaders may drop it).
        self.register_buffer("pe", pe.unsqueeze(1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # x: [S, B, d]
        return self.dropout(x + self.pe[: x.shape[0]])


class TimestepEmbedder(nn.Module):
    """pe[t] -> Linear -> SiLU -> Linear, giving one [1, B, d] token. Shares the backbone's PositionalEncoding."""

    def __init__(self, latent_dim: int, sequence_pos_encoder: PositionalEncoding) -> None:
        super().__init__()
        self.sequence_pos_encoder = sequence_pos_encoder
        self.time_embed = nn.Sequential(nn.Linear(latent_dim, latent_dim), nn.SiLU(), nn.Linear(latent_dim, latent_dim))

    def forward(self, timesteps: torch.Tensor) -> torch.Tensor:  # [B] long -> [1, B, d]
        return self.time_embed(self.sequence_pos_encoder.pe[timesteps]).permute(1, 0, 2)


class InputProcess(nn.Module):
    def __init__(self, input_feats: int, latent_dim: int) -> None:
        super().__init__()
        self.poseEmbedding = nn.Linear(input_feats, latent_dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # [B, J, F, T] -> [T, B, d]
        bs, njoints, nfeats, nframes = x.shape
        return self.poseEmbedding(x.permute(3, 0, 1, 2).reshape(nframes, bs, njoints * nfeats))


class OutputProcess(nn.Module):
    def __init__(self, latent_dim: int, njoints: int, nfeats: int) -> None:
        super().__init__()
        self.njoints, self.nfeats = njoints, nfeats
        self.poseFinal = nn.Linear(latent_dim, njoints * nfeats)

    def forward(self, h: torch.Tensor) -> torch.Tensor:  # [T, B, d] -> [B, J, F, T]
        nframes, bs, _ = h.shape
        return self.poseFinal(h).reshape(nframes, bs, self.njoints, self.nfeats).permute(1, 2, 3, 0)


def run_encoder_layer(layer: nn.TransformerEncoderLayer, x: torch.Tensor, index: int,
                      padding_mask: torch.Tensor | None = None,
                      after: SubBlockHook | None = None, parallel: ParallelBranch | None = None) -> torch.Tensor:
    """One post-norm encoder layer, written out from the layer's own submodules.

    x: [S, B, d]. ``after`` transforms each sub-block's normalised output; ``parallel`` returns an extra term for
    the residual sum beside the sub-block. With neither this equals ``layer(x)`` (up to the fused kernel's rounding).
    """
    attn = layer.self_attn(x, x, x, key_padding_mask=padding_mask, need_weights=False)[0]
    residual = x + layer.dropout1(attn)
    if parallel is not None and (extra := parallel(x, index, "attn")) is not None:
        residual = residual + extra
    x = layer.norm1(residual)
    if after is not None:
        x = after(x, index, "attn")
    ff = layer.linear2(layer.dropout(layer.activation(layer.linear1(x))))
    residual = x + layer.dropout2(ff)
    if parallel is not None and (extra := parallel(x, index, "ff")) is not None:
        residual = residual + extra
    x = layer.norm2(residual)
    if after is not None:
        x = after(x, index, "ff")
    return x


class MDMBackbone(nn.Module):
    """The MDM network: ``forward(x_t, t, text_emb) -> x0`` for x_t [B, njoints, nfeats, T]."""

    def __init__(self, config: BackboneConfig | None = None) -> None:
        super().__init__()
        self.config = config = config or BackboneConfig()
        d = config.latent_dim
        self.input_process = InputProcess(config.njoints * config.nfeats, d)
        self.sequence_pos_encoder = PositionalEncoding(d, config.dropout, config.pos_embed_max_len)
        layer = nn.TransformerEncoderLayer(d_model=d, nhead=config.num_heads, dim_feedforward=config.ff_size,
                                           dropout=config.dropout, activation=config.activation)
        # enable_nested_tensor=False: we never call its forward, and it warns about post-norm layers otherwise.
        self.seqTransEncoder = nn.TransformerEncoder(layer, num_layers=config.num_layers, enable_nested_tensor=False)
        self.embed_timestep = TimestepEmbedder(d, self.sequence_pos_encoder)
        self.embed_text = nn.Linear(config.text_dim, d)
        self.output_process = OutputProcess(d, config.njoints, config.nfeats)

    @property
    def latent_dim(self) -> int:
        return self.config.latent_dim

    def mask_text(self, text_emb: torch.Tensor, drop: torch.Tensor | None = None) -> torch.Tensor:
        """Zero the text of the samples where ``drop`` ([B] bool) is set; in training also drop at random.

        A zero text vector is MDM's "null" text for classifier-free guidance.
        """
        keep = torch.ones(text_emb.shape[0], 1, device=text_emb.device, dtype=text_emb.dtype)
        if self.training and self.config.cond_mask_prob > 0:
            keep = keep * torch.bernoulli(torch.full_like(keep, 1.0 - self.config.cond_mask_prob))
        if drop is not None:
            keep = keep * (~drop.to(device=text_emb.device, dtype=torch.bool)).to(text_emb.dtype).unsqueeze(1)
        return text_emb * keep

    def embed(self, x: torch.Tensor, timesteps: torch.Tensor, text_emb: torch.Tensor,
              text_drop: torch.Tensor | None = None) -> torch.Tensor:
        """The input sequence [T+1, B, d]: condition token, then one token per frame, positions added."""
        cond = self.embed_timestep(timesteps) + self.embed_text(self.mask_text(text_emb, text_drop)).unsqueeze(0)
        return self.sequence_pos_encoder(torch.cat((cond, self.input_process(x)), dim=0))

    def padding_mask(self, frame_mask: torch.Tensor | None, nframes: int) -> torch.Tensor | None:
        """Key padding mask [B, T+1] (True = ignore) when ``mask_frames`` is on; the condition token is always kept."""
        if not self.config.mask_frames or frame_mask is None:
            return None
        valid = frame_mask.reshape(frame_mask.shape[0], -1)[:, :nframes].to(torch.bool)
        return torch.cat((torch.zeros_like(valid[:, :1]), ~valid), dim=1)

    def forward(self, x: torch.Tensor, timesteps: torch.Tensor, text_emb: torch.Tensor, *,
                text_drop: torch.Tensor | None = None, frame_mask: torch.Tensor | None = None,
                after: SubBlockHook | None = None, parallel: ParallelBranch | None = None) -> torch.Tensor:
        """x [B, njoints, nfeats, T], timesteps [B] long, text_emb [B, text_dim] -> predicted x0, same shape as x.

        text_drop: [B] bool, True = use the null text (the unconditional CFG pass). frame_mask: [B, 1, 1, T] bool
        (valid frames), used only when the config's ``mask_frames`` is on. ``after``/``parallel``: adapter hooks
        (see :func:`run_encoder_layer`).
        """
        h = self.embed(x, timesteps, text_emb, text_drop)
        mask = self.padding_mask(frame_mask, x.shape[-1])
        for i, layer in enumerate(self.seqTransEncoder.layers):
            h = run_encoder_layer(layer, h, i, mask, after, parallel)
        return self.output_process(h[1:])

