"""Configuration of the SimDiff network: the MDM backbone and the Sim Encoder + Motion Adapters.

Frozen dataclasses, built at the boundary (CLI, checkpoint loader) and written as JSON beside every checkpoint;
``from_dict`` refuses unknown keys so a checkpoint for another architecture fails loudly instead of half-loading.
The defaults are the official MDM HumanML3D configuration (FACTS.md section 2) and the paper's adapters
(FACTS.md section 3).
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping, TypeVar

from simdiff.errors import ConfigError

#: Size of the HumanML3D feature vector (one row per frame).
FEATURE_DIM = 263
#: Text encoders a backbone can be conditioned on, with their embedding sizes.
TEXT_ENCODER_DIMS: dict[str, int] = {"clip-vit-b32": 512, "all-minilm-l6-v2": 384}
SIM_ENCODER_KINDS: tuple[str, ...] = ("continuous", "categorical")
ADAPTER_PLACEMENTS: tuple[str, ...] = ("after", "parallel")
ACTIVATIONS: tuple[str, ...] = ("gelu", "relu")
#: MDM's (and the paper's) classifier-free guidance scale: the default of a checkpoint that names none.
MDM_GUIDANCE = 2.5

T = TypeVar("T")


def _check_int(owner: str, name: str, value: Any, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ConfigError(f"{owner}.{name}: expected an integer >= {minimum}, got {value!r}")


def _check_prob(owner: str, name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value < 1.0:
        raise ConfigError(f"{owner}.{name}: expected a number in [0, 1), got {value!r}")


def _check_choice(owner: str, name: str, value: Any, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ConfigError(f"{owner}.{name}: expected one of {', '.join(choices)}, got {value!r}")


def config_from_dict(cls: type[T], data: Mapping[str, Any]) -> T:
    """Build a config dataclass from a JSON dict, refusing keys the class does not have."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"{cls.__name__}: expected a JSON object, got {type(data).__name__}")
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - names)
    if unknown:
        raise ConfigError(f"{cls.__name__}: unknown keys {unknown}; allowed: {sorted(names)}")
    return cls(**data)  # type: ignore[call-arg]


@dataclasses.dataclass(frozen=True)
class BackboneConfig:
    """The MDM transformer encoder (``trans_enc``). Defaults = the official HumanML3D model.

    Attributes:
        text_encoder: name of the text encoder the text projection was trained on (a key of TEXT_ENCODER_DIMS);
            a checkpoint refuses to run with any other.
        text_dim: that encoder's embedding size (the input of ``embed_text``).
        mask_frames: attend only to valid frames (a later MDM option); off in the paper's model, which attends
            to zero-padded frames too.
        cond_mask_prob: probability of dropping the text during training (classifier-free guidance).
    """

    njoints: int = FEATURE_DIM
    nfeats: int = 1
    latent_dim: int = 512
    ff_size: int = 1024
    num_layers: int = 8
    num_heads: int = 4
    dropout: float = 0.1
    activation: str = "gelu"
    text_encoder: str = "clip-vit-b32"
    text_dim: int = 512
    cond_mask_prob: float = 0.1
    pos_embed_max_len: int = 5000
    mask_frames: bool = False

    def __post_init__(self) -> None:
        owner = "BackboneConfig"
        for name, minimum in (("njoints", 1), ("nfeats", 1), ("latent_dim", 2), ("ff_size", 1),
                              ("num_layers", 1), ("num_heads", 1), ("text_dim", 1), ("pos_embed_max_len", 2)):
            _check_int(owner, name, getattr(self, name), minimum)
        if self.latent_dim % 2 or self.latent_dim % self.num_heads:
            raise ConfigError(f"{owner}.latent_dim: must be even and divisible by num_heads={self.num_heads}, "
                              f"got {self.latent_dim}")
        _check_prob(owner, "dropout", self.dropout)
        _check_prob(owner, "cond_mask_prob", self.cond_mask_prob)
        _check_choice(owner, "activation", self.activation, ACTIVATIONS)
        if not isinstance(self.text_encoder, str) or not self.text_encoder:
            raise ConfigError(f"{owner}.text_encoder: expected an encoder name, got {self.text_encoder!r}")
        known = TEXT_ENCODER_DIMS.get(self.text_encoder)
        if known is not None and known != self.text_dim:
            raise ConfigError(f"{owner}.text_dim: {self.text_encoder} gives {known}-d embeddings, got {self.text_dim}")
        if not isinstance(self.mask_frames, bool):
            raise ConfigError(f"{owner}.mask_frames: expected true or false, got {self.mask_frames!r}")

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "BackboneConfig":
        return config_from_dict(cls, data)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class AdapterConfig:
    """The Sim Encoder and the Motion Adapters (paper appendix "Architecture Details").

    Attributes:
        sim_encoder: "continuous" ((g_z, w_x, w_y) -> Linear 3->64 -> Linear 64->sim_dim) or "categorical"
            (index -> Embedding 64 -> Linear 64->sim_dim).
        num_classes: categories of the categorical encoder (the paper's binary setting uses 1).
        sim_hidden: the 64-d middle layer of the Sim Encoder.
        sim_dim: size of e_sim (512 in the paper); None = the backbone's latent_dim.
        bottleneck: r of W_down/W_up; None = latent_dim // 2 (256 at d 512).
        placement: "after" applies h' = h + alpha*A(h) to each sub-block's (post-norm) output, as the appendix
            words it; "parallel" adds alpha*A(x) to the residual sum beside the sub-block, as the method text and
            figure word it. Either way alpha = 0 or a zero W_up leaves the backbone unchanged.
        phi_center, phi_scale: fixed affine map of (g_z, w_x, w_y) before the continuous encoder, so Earth with
            no wind enters as 0 and the randomisation ranges as about [-1, 1].
        default_alpha: the adapter scale generation uses when the caller gives none.
    """

    sim_encoder: str = "continuous"
    num_classes: int = 1
    sim_hidden: int = 64
    sim_dim: int | None = None
    bottleneck: int | None = None
    placement: str = "after"
    phi_center: tuple[float, float, float] = (-9.81, 0.0, 0.0)
    phi_scale: tuple[float, float, float] = (10.0, 10.0, 10.0)
    default_alpha: float = 1.0

    def __post_init__(self) -> None:
        owner = "AdapterConfig"
        _check_choice(owner, "sim_encoder", self.sim_encoder, SIM_ENCODER_KINDS)
        _check_choice(owner, "placement", self.placement, ADAPTER_PLACEMENTS)
        _check_int(owner, "num_classes", self.num_classes, 1)
        _check_int(owner, "sim_hidden", self.sim_hidden, 1)
        for name in ("sim_dim", "bottleneck"):
            if getattr(self, name) is not None:
                _check_int(owner, name, getattr(self, name), 1)
        for name in ("phi_center", "phi_scale"):
            value = tuple(float(v) for v in getattr(self, name))
            if len(value) != 3 or not all(math.isfinite(v) for v in value):
                raise ConfigError(f"{owner}.{name}: expected three finite numbers, got {getattr(self, name)!r}")
            object.__setattr__(self, name, value)
        if any(s == 0.0 for s in self.phi_scale):
            raise ConfigError(f"{owner}.phi_scale: entries must be non-zero, got {self.phi_scale!r}")
        check_alpha(self.default_alpha, f"{owner}.default_alpha")

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "AdapterConfig":
        return config_from_dict(cls, data)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def resolved_sim_dim(self, latent_dim: int) -> int:
        return self.sim_dim if self.sim_dim is not None else latent_dim

    def resolved_bottleneck(self, latent_dim: int) -> int:
        return self.bottleneck if self.bottleneck is not None else max(1, latent_dim // 2)


#: Classifier-free guidance scales accepted anywhere (0: unconditional, 1: conditional alone); the request
#: schema's bounds are the same (tests/model/test_config.py).
GUIDANCE_RANGE = (0.0, 20.0)


def check_guidance(guidance: Any, field: str = "guidance") -> float:
    """A classifier-free guidance scale in GUIDANCE_RANGE (1: the conditional prediction alone), or a ConfigError."""
    lo, hi = GUIDANCE_RANGE
    if (isinstance(guidance, bool) or not isinstance(guidance, (int, float)) or not math.isfinite(guidance)
            or not lo <= guidance <= hi):
        raise ConfigError(f"{field}: expected a number from {lo:g} to {hi:g}, got {guidance!r}")
    return float(guidance)


def check_alpha(alpha: Any, field: str = "alpha") -> float:
    """A finite, non-negative adapter scale, or a ConfigError naming ``field``."""
    if isinstance(alpha, bool) or not isinstance(alpha, (int, float)) or not math.isfinite(alpha) or alpha < 0:
        raise ConfigError(f"{field}: expected a finite number >= 0, got {alpha!r}")
    return float(alpha)
