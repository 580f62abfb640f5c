"""Checkpoints: the official MDM format (read), and SimDiff's own (read and write).

Official MDM: ``model000475000.pt`` (a plain state dict, or ``{'model': sd, 'model_avg': sd}`` with EMA) and an
``args.json`` beside it. :func:`load_mdm_checkpoint` reads args.json leniently and the state dict strictly:
``clip_model.*`` and ``*.pe`` keys are ignored, anything else missing, unexpected or misshapen is refused.

SimDiff's own: one ``.pt`` file (loaded with ``weights_only=True``) plus the same configuration as readable JSON
beside it (``<stem>.json``). Two kinds:

- ``full``: backbone and (optional) adapters, with the normalisation stats the model was trained on;
- ``adapters``: Sim Encoder + Motion Adapters only, naming the backbone file they were trained on (path relative to
  the adapter file, the backbone's format and its SHA-256), so the frozen backbone is stored once.

Both record the text encoder; loading with another encoder is refused.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch

from simdiff.diffusion.schedule import ScheduleConfig
from simdiff.errors import CheckpointError, ConfigError, MissingAssetError
from simdiff.model.backbone import MDMBackbone
from simdiff.model.config import FEATURE_DIM, MDM_GUIDANCE, AdapterConfig, BackboneConfig, check_guidance
from simdiff.model.simdiff_model import SimDiffModel
from simdiff.skeleton import MAX_FRAMES

log = logging.getLogger(__name__)

FORMAT = "simdiff-checkpoint"
FORMAT_VERSION = 1
KINDS = ("full", "adapters")
BACKBONE_FORMATS = ("simdiff", "mdm")

#: args.json keys that shape the network or its schedule; every other key is logged and ignored.
MDM_ARGS_USED = ("arch", "latent_dim", "layers", "cond_mask_prob", "dataset", "noise_schedule", "diffusion_steps",
                 "sigma_small", "clip_version", "text_encoder_type", "pos_embed_max_len", "mask_frames", "use_ema")
MDM_DATASET_FEATURES = {"humanml": 263, "kit": 251}


# ------------------------------------------------------------------------------------------ official MDM files

@dataclasses.dataclass(frozen=True)
class MDMArgs:
    """What an official args.json says about the network and schedule."""

    backbone: BackboneConfig
    schedule: ScheduleConfig
    use_ema: bool = False
    ignored: tuple[str, ...] = ()


def read_mdm_args(checkpoint_path: str | os.PathLike) -> MDMArgs:
    """Read ``args.json`` beside an official checkpoint (official defaults where it or a key is absent)."""
    path = Path(checkpoint_path).with_name("args.json")
    args: dict[str, Any] = {}
    if path.is_file():
        try:
            args = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise CheckpointError(f"{path}: not readable JSON ({exc})") from exc
        if not isinstance(args, dict):
            raise CheckpointError(f"{path}: expected a JSON object, got {type(args).__name__}")
    else:
        log.warning("%s: no args.json beside the checkpoint; assuming the official HumanML3D configuration", path)
    ignored = tuple(sorted(k for k in args if k not in MDM_ARGS_USED))
    if ignored:
        log.info("%s: ignoring keys that do not shape the network: %s", path, ", ".join(ignored))
    arch = args.get("arch", "trans_enc")
    if arch != "trans_enc":
        raise CheckpointError(f"{path}: arch {arch!r} is not supported; only the transformer encoder 'trans_enc'")
    dataset = args.get("dataset", "humanml")
    if dataset not in MDM_DATASET_FEATURES:
        raise CheckpointError(f"{path}: dataset {dataset!r} is not supported; expected one of "
                              f"{', '.join(MDM_DATASET_FEATURES)}")
    encoder_type = args.get("text_encoder_type", "clip")
    clip_version = args.get("clip_version", "ViT-B/32")
    if encoder_type != "clip" or clip_version != "ViT-B/32":
        raise CheckpointError(f"{path}: text encoder {encoder_type!r} {clip_version!r} is not supported; "
                              "expected CLIP 'ViT-B/32'")
    if args.get("sigma_small", True) is not True:
        log.warning("%s: sigma_small=false (learned/large variance); SimDiff samples with the fixed-small variance",
                    path)
    try:
        backbone = BackboneConfig(
            njoints=MDM_DATASET_FEATURES[dataset],
            latent_dim=int(args.get("latent_dim", 512)),
            num_layers=int(args.get("layers", 8)),
            cond_mask_prob=float(args.get("cond_mask_prob", 0.1)),
            pos_embed_max_len=int(args.get("pos_embed_max_len", 5000)),
            mask_frames=bool(args.get("mask_frames", False)),
            text_encoder="clip-vit-b32",
            text_dim=512,
        )
        schedule = ScheduleConfig(num_timesteps=int(args.get("diffusion_steps", 1000)),
                                  noise_schedule=str(args.get("noise_schedule", "cosine")))
    except (ConfigError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{path}: {exc}") from exc
    return MDMArgs(backbone, schedule, bool(args.get("use_ema", False)), ignored)


def _torch_load(path: Path) -> Any:
    if path.is_dir():
        raise MissingAssetError(f"checkpoint: {path} is a folder with no model.pt")
    if not path.is_file():
        raise MissingAssetError(f"checkpoint: {path} does not exist")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # pickle errors, truncated zip, unsafe globals: all mean "not a checkpoint we read"
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(exc).__name__}: {exc})") from exc


def _ignored_key(key: str) -> bool:
    return key.startswith("clip_model.") or key.endswith(".pe")


def check_state_dict(module: torch.nn.Module, state: Mapping[str, Any], source: str) -> dict[str, torch.Tensor]:
    """The entries of ``state`` that ``module`` takes, or a CheckpointError listing every mismatch.

    ``clip_model.*`` and ``*.pe`` entries are ignored on both sides (the text encoder is not part of the
    backbone; the positional tables are recomputed).
    """
    if not isinstance(state, Mapping) or not all(isinstance(k, str) for k in state):
        raise CheckpointError(f"{source}: expected a state dict (names -> tensors), got {type(state).__name__}")
    expected = {k: v for k, v in module.state_dict().items() if not _ignored_key(k)}
    given = {k: v for k, v in state.items() if not _ignored_key(k)}
    problems = []
    missing = sorted(set(expected) - set(given))
    unexpected = sorted(set(given) - set(expected))
    if missing:
        problems.append(f"missing {len(missing)} key(s): {', '.join(missing[:8])}{' ...' if len(missing) > 8 else ''}")
    if unexpected:
        problems.append(f"unexpected {len(unexpected)} key(s): "
                        f"{', '.join(unexpected[:8])}{' ...' if len(unexpected) > 8 else ''}")
    for key in sorted(set(expected) & set(given)):
        value = given[key]
        if not torch.is_tensor(value):
            problems.append(f"{key}: expected a tensor, got {type(value).__name__}")
        elif tuple(value.shape) != tuple(expected[key].shape):
            problems.append(f"{key}: shape {tuple(value.shape)}, the model has {tuple(expected[key].shape)}")
    if problems:
        raise CheckpointError(f"{source}: does not match the model: " + "; ".join(problems))
    return given


def _load_checked(module: torch.nn.Module, state: Mapping[str, Any], source: str) -> None:
    given = check_state_dict(module, state, source)
    result = module.load_state_dict(given, strict=False)
    assert all(_ignored_key(k) for k in result.missing_keys) and not result.unexpected_keys, result


def load_mdm_checkpoint(path: str | os.PathLike, *, use_ema: bool | None = None) -> MDMBackbone:
    """An official MDM checkpoint as an :class:`MDMBackbone` (eval mode). Needs no CLIP weights.

    use_ema: take ``model_avg`` when the file has one (default: what args.json's ``use_ema`` says).
    Sampling with it needs the CLIP ViT-B/32 text encoder (``simdiff.text``), which the user must supply.
    """
    path = Path(path)
    args = read_mdm_args(path)
    raw = _torch_load(path)
    if isinstance(raw, Mapping) and "model" in raw and isinstance(raw["model"], Mapping):
        want_ema = args.use_ema if use_ema is None else use_ema
        state = raw["model_avg"] if want_ema and isinstance(raw.get("model_avg"), Mapping) else raw["model"]
    else:
        state = raw
    backbone = MDMBackbone(args.backbone)
    _load_checked(backbone, state, str(path))
    return backbone.eval()


# ------------------------------------------------------------------------------------------ SimDiff's own files

@dataclasses.dataclass(frozen=True)
class ModelConfig:
    """Everything needed to rebuild and run a checkpoint (written as JSON beside it).

    ``default_guidance``: the classifier-free guidance scale generation uses when the caller gives none, chosen
    for the model like its default alpha (MDM's 2.5 where nobody chose; files written before it existed read so).
    """

    backbone: BackboneConfig = BackboneConfig()
    adapters: AdapterConfig | None = None
    schedule: ScheduleConfig = ScheduleConfig()
    default_guidance: float = MDM_GUIDANCE

    def __post_init__(self) -> None:
        object.__setattr__(self, "default_guidance", check_guidance(self.default_guidance,
                                                                    "ModelConfig.default_guidance"))
        # The one sinusoid table serves both frame positions and timesteps (as in MDM).
        need = max(self.schedule.num_timesteps, MAX_FRAMES + 1)
        if self.backbone.pos_embed_max_len < need:
            raise ConfigError(f"BackboneConfig.pos_embed_max_len: {self.backbone.pos_embed_max_len} is too short for "
                              f"{self.schedule.num_timesteps} diffusion steps and {MAX_FRAMES} + 1 positions; "
                              f"need >= {need}")

    def to_dict(self) -> dict[str, Any]:
        return {"backbone": self.backbone.to_dict(),
                "adapters": None if self.adapters is None else self.adapters.to_dict(),
                "schedule": dataclasses.asdict(self.schedule), "default_guidance": self.default_guidance}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "ModelConfig":
        if not isinstance(data, Mapping):
            raise ConfigError(f"ModelConfig: expected a JSON object, got {type(data).__name__}")
        unknown = sorted(set(data) - {"backbone", "adapters", "schedule", "default_guidance"})
        if unknown:
            raise ConfigError(f"ModelConfig: unknown keys {unknown}")
        adapters = data.get("adapters")
        schedule = data.get("schedule", {})
        try:
            schedule_cfg = ScheduleConfig(**schedule)
        except TypeError as exc:
            raise ConfigError(f"ModelConfig.schedule: {exc}") from exc
        return cls(BackboneConfig.from_dict(data.get("backbone", {})),
                   None if adapters is None else AdapterConfig.from_dict(adapters), schedule_cfg,
                   data.get("default_guidance", MDM_GUIDANCE))


@dataclasses.dataclass(frozen=True)
class Checkpoint:
    """A loaded SimDiff checkpoint: the model (eval mode) and what generation needs beside it."""

    model: SimDiffModel
    config: ModelConfig
    mean: np.ndarray | None
    std: np.ndarray | None
    path: Path
    kind: str
    meta: Mapping[str, Any]
    backbone_path: Path | None = None  # the backbone file an adapter-only checkpoint was loaded on

    @property
    def text_encoder(self) -> str:
        return self.config.backbone.text_encoder


def sidecar_json(path: str | os.PathLike) -> Path:
    return Path(path).with_suffix(".json")


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _check_stats(mean: Any, std: Any) -> tuple[torch.Tensor, torch.Tensor]:
    m = torch.as_tensor(np.asarray(mean, dtype=np.float32))
    s = torch.as_tensor(np.asarray(std, dtype=np.float32))
    if m.shape != (FEATURE_DIM,) or s.shape != (FEATURE_DIM,) or not (s > 0).all():
        raise ConfigError(f"stats: expected mean and std of shape ({FEATURE_DIM},) with std > 0, "
                          f"got {tuple(m.shape)} and {tuple(s.shape)}")
    return m, s


def save_checkpoint(path: str | os.PathLike, model: SimDiffModel, *, kind: str = "full",
                    schedule: ScheduleConfig | None = None, stats: tuple[Any, Any] | None = None,
                    backbone_path: str | os.PathLike | None = None, meta: Mapping[str, Any] | None = None,
                    default_guidance: float = MDM_GUIDANCE) -> Path:
    """Write ``model`` as a SimDiff checkpoint (``.pt``) and its config JSON beside it; returns the .pt path.

    kind "adapters" stores only the Sim Encoder and adapters and needs ``backbone_path`` (a SimDiff full file or
    an official MDM file), whose SHA-256 is recorded so a changed backbone is refused at load time.
    The write is atomic (temporary name, then rename).
    """
    if kind not in KINDS:
        raise ConfigError(f"kind: expected one of {', '.join(KINDS)}, got {kind!r}")
    path = Path(path)
    config = ModelConfig(model.backbone_config, model.adapter_config, schedule or ScheduleConfig(), default_guidance)
    payload: dict[str, Any] = {"format": FORMAT, "version": FORMAT_VERSION, "kind": kind,
                               "config_json": json.dumps(config.to_dict()),
                               "meta_json": json.dumps(dict(meta or {}))}
    if stats is not None:
        payload["mean"], payload["std"] = _check_stats(*stats)
    side: dict[str, Any] = {"format": FORMAT, "version": FORMAT_VERSION, "kind": kind, "config": config.to_dict(),
                            "meta": dict(meta or {})}
    if kind == "full":
        # The .pe tables are recomputed on construction; leaving them out saves 2 x 5000 x d floats.
        payload["state_dict"] = {k: v.detach().cpu() for k, v in model.state_dict().items() if not _ignored_key(k)}
    else:
        if model.adapters is None:
            raise ConfigError("kind: 'adapters' needs a model with a Sim Encoder and Motion Adapters")
        if backbone_path is None:
            raise ConfigError("backbone_path: an adapter-only checkpoint must name the backbone file it was trained on")
        backbone_file = Path(backbone_path).resolve()
        if not backbone_file.is_file():
            raise MissingAssetError(f"backbone_path: {backbone_file} does not exist")
        fmt = "simdiff" if _is_simdiff_file(backbone_file) else "mdm"
        ref = {"path": os.path.relpath(backbone_file, path.resolve().parent), "format": fmt,
               "sha256": file_sha256(backbone_file)}
        payload["backbone_json"] = json.dumps(ref)
        side["backbone"] = ref
        payload["state_dict"] = {f"adapters.{k}": v.detach().cpu() for k, v in model.adapters.state_dict().items()}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(payload, tmp)
    os.replace(tmp, path)
    tmp_json = sidecar_json(path).with_name(sidecar_json(path).name + ".tmp")
    tmp_json.write_text(json.dumps(side, indent=2) + "\n")
    os.replace(tmp_json, sidecar_json(path))
    return path


def _is_simdiff_file(path: Path) -> bool:
    raw = _torch_load(path)
    return isinstance(raw, Mapping) and raw.get("format") == FORMAT


def load_checkpoint(path: str | os.PathLike, *, backbone_path: str | os.PathLike | None = None,
                    text_encoder: str | None = None, verify_backbone: bool = True) -> Checkpoint:
    """Load a SimDiff checkpoint (either kind) or an official MDM file (as a backbone-only model).

    text_encoder: the encoder the caller will condition with; a checkpoint trained on another is refused.
    backbone_path: override the backbone an adapter-only file names (its SHA-256 is still checked unless
    ``verify_backbone`` is False).
    """
    path = Path(path)
    if path.is_dir() and (path / "model.pt").is_file():  # a run's or a model's folder
        path = path / "model.pt"
    raw = _torch_load(path)
    if not (isinstance(raw, Mapping) and raw.get("format") == FORMAT):
        backbone = load_mdm_checkpoint(path)
        model = SimDiffModel(backbone.config)
        model.backbone = backbone
        ckpt = Checkpoint(model.eval(), ModelConfig(backbone.config, None, read_mdm_args(path).schedule),
                          None, None, path, "mdm", {})
        _check_encoder(ckpt, text_encoder)
        return ckpt
    if raw.get("version") != FORMAT_VERSION or raw.get("kind") not in KINDS:
        raise CheckpointError(f"{path}: SimDiff checkpoint version {raw.get('version')!r} kind {raw.get('kind')!r}; "
                              f"this code reads version {FORMAT_VERSION}, kinds {', '.join(KINDS)}")
    try:
        config = ModelConfig.from_dict(json.loads(raw["config_json"]))
        meta = json.loads(raw.get("meta_json", "{}"))
    except (KeyError, json.JSONDecodeError, ConfigError) as exc:
        raise CheckpointError(f"{path}: bad embedded config ({exc})") from exc
    mean = raw["mean"].numpy() if "mean" in raw else None
    std = raw["std"].numpy() if "std" in raw else None
    model = SimDiffModel(config.backbone, config.adapters)
    state = raw.get("state_dict")
    base_path = None
    if raw["kind"] == "full":
        _load_checked(model, state, str(path))
    else:
        if config.adapters is None:
            raise CheckpointError(f"{path}: an adapter-only checkpoint without an adapter config")
        base = _load_named_backbone(path, json.loads(raw["backbone_json"]), backbone_path, verify_backbone)
        if base.model.backbone_config != config.backbone:
            raise CheckpointError(f"{path}: the adapters were trained on a backbone with config "
                                  f"{config.backbone.to_dict()}, but {base.path} has {base.config.backbone.to_dict()}")
        model.backbone = base.model.backbone
        adapters = {k[len("adapters."):]: v for k, v in (state or {}).items() if k.startswith("adapters.")}
        if state is None or len(adapters) != len(state):
            raise CheckpointError(f"{path}: an adapter-only checkpoint must hold only adapters.* entries")
        _load_checked(model.adapters, adapters, str(path))  # type: ignore[arg-type]
        if mean is None and base.mean is not None:
            mean, std = base.mean, base.std
        base_path = base.path
    ckpt = Checkpoint(model.eval(), config, mean, std, path, raw["kind"], meta, base_path)
    _check_encoder(ckpt, text_encoder)
    return ckpt


def _load_named_backbone(adapter_path: Path, ref: Mapping[str, Any], override: str | os.PathLike | None,
                         verify: bool) -> Checkpoint:
    file = Path(override) if override is not None else (adapter_path.resolve().parent / ref["path"])
    if not file.is_file():
        raise MissingAssetError(f"{adapter_path}: its backbone {file} is missing (pass backbone_path=...)")
    if verify and file_sha256(file) != ref.get("sha256"):
        raise CheckpointError(f"{adapter_path}: backbone {file} is not the file the adapters were trained on "
                              f"(SHA-256 differs); pass verify_backbone=False to use it anyway")
    base = load_checkpoint(file)
    if base.kind == "adapters":
        raise CheckpointError(f"{adapter_path}: its backbone {file} is itself an adapter-only file")
    return base


def _check_encoder(ckpt: Checkpoint, text_encoder: str | None) -> None:
    if text_encoder is not None and text_encoder != ckpt.text_encoder:
        raise CheckpointError(f"text_encoder: {ckpt.path} was trained with the {ckpt.text_encoder!r} text encoder, "
                              f"not {text_encoder!r}")
