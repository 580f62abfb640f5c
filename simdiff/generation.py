"""``simdiff.generate``: a prompt plus gravity and wind -> a list of :class:`simdiff.Motion`.

    >>> import simdiff
    >>> [motion] = simdiff.generate("a person jumps forward", gravity=-1.62, seconds=4.0, seed=1)
    >>> motion.joints.shape
    (80, 22, 3)

Models: ``model=None`` is the bundled default; a name from :func:`available_models`; a path to a checkpoint file
(SimDiff full or adapter-only, or an official MDM file, which needs ``stats_dir`` and a CLIP folder), or a folder
holding ``model.pt``; or a :class:`LoadedModel`. Loading is cached per path.

Determinism: the seed fixes the initial noise and every sampler draw, and the physics parameters never consume
randomness, so two calls that differ only in gravity or wind start from the same noise.
"""
from __future__ import annotations

import dataclasses
import functools
import logging
import math
import os
import threading
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch

from simdiff.errors import ConfigError, InvalidEnvironmentError, MissingAssetError
from simdiff.model_registry import DEFAULT_MODEL, MODEL_FILE, MODELS_DIR, available_models  # noqa: F401 (API)
from simdiff.motion_value import Motion
from simdiff.skeleton import FPS, MAX_FRAMES

log = logging.getLogger(__name__)

DEFAULT_SECONDS = 6.0  # MDM's default motion length


@dataclasses.dataclass(eq=False)
class LoadedModel:
    """A checkpoint ready to sample: network, stats, schedule; the text encoder loads on first use."""

    name: str
    checkpoint: Any  # simdiff.model.Checkpoint (typed loosely so importing this module stays torch-light)
    text_encoder_path: str | None = None
    tokenizer_path: str | None = None
    _text_encoder: Any = dataclasses.field(default=None, repr=False)
    _caption_index: Any = dataclasses.field(default=False, repr=False)  # False: not looked for yet
    _lock: threading.Lock = dataclasses.field(default_factory=threading.Lock, repr=False)

    @property
    def default_alpha(self) -> float:
        return self.checkpoint.model.default_alpha

    @property
    def default_guidance(self) -> float:
        return self.checkpoint.config.default_guidance

    @property
    def has_adapters(self) -> bool:
        return self.checkpoint.model.adapters is not None

    @property
    def provisional(self) -> bool:
        return bool(self.checkpoint.meta.get("provisional", False))

    @property
    def text_encoder(self):
        """The encoder the checkpoint was trained with (CLIP needs a local folder: MissingAssetError otherwise)."""
        with self._lock:
            if self._text_encoder is None:
                from simdiff.text import load_text_encoder

                self._text_encoder = load_text_encoder(self.checkpoint.text_encoder, self.text_encoder_path,
                                                       self.tokenizer_path)
            return self._text_encoder

    @property
    def caption_index(self):
        """The training captions beside the checkpoint (or beside its backbone, for an adapter-only file) as a
        :class:`simdiff.prompt_coverage.CaptionIndex`, or None when there are none for this text encoder."""
        from simdiff.prompt_coverage import CAPTIONS_FILE, CaptionIndex

        with self._lock:
            if self._caption_index is False:
                folders = [Path(self.checkpoint.path).parent]
                if self.checkpoint.backbone_path is not None:
                    folders.append(Path(self.checkpoint.backbone_path).parent)
                found = next((f / CAPTIONS_FILE for f in folders if (f / CAPTIONS_FILE).is_file()), None)
                index = None if found is None else CaptionIndex.load(found)
                if index is not None and index.text_encoder != self.checkpoint.text_encoder:
                    log.warning("%s: %s embeds captions with %s, the model encodes prompts with %s; not used",
                                self.name, found, index.text_encoder, self.checkpoint.text_encoder)
                    index = None
                self._caption_index = index
            return self._caption_index


def _resolve(name_or_path: str | os.PathLike | None) -> tuple[str, Path]:
    if name_or_path is None:
        name_or_path = DEFAULT_MODEL
    models = available_models()
    if isinstance(name_or_path, str) and name_or_path in models:
        return name_or_path, models[name_or_path]
    path = Path(name_or_path)
    if path.is_dir():
        path = path / MODEL_FILE
    if not path.is_file():
        raise MissingAssetError(f"model: {str(name_or_path)!r} is neither a bundled model "
                                f"({', '.join(models) or 'none installed'}) nor an existing checkpoint file")
    return (path.parent.name if path.name == MODEL_FILE else path.stem), path.resolve()


def load_model(name_or_path: str | os.PathLike | None = None, *, stats_dir: str | os.PathLike | None = None,
               text_encoder_path: str | os.PathLike | None = None,
               tokenizer_path: str | os.PathLike | None = None) -> LoadedModel:
    """Load (once; cached per file) a model by bundled name or checkpoint path; None = the default model.

    stats_dir: folder with Mean.npy/Std.npy for a checkpoint that carries no stats (an official MDM file); without
    it, such a checkpoint takes the Mean.npy/Std.npy beside it (so a ``--models`` folder can hold one).
    text_encoder_path: the local CLIP ViT-B/32 folder (or OpenAI's ViT-B-32.pt) for CLIP-conditioned checkpoints.
    tokenizer_path: CLIP's tokenizer folder (vocab.json + merges.txt) when it is not beside ``text_encoder_path``.
    """
    name, path = _resolve(name_or_path)
    stamp = path.stat()  # a rewritten checkpoint (training went on) is loaded afresh
    return _load_cached(name, str(path), (stamp.st_mtime_ns, stamp.st_size),
                        None if stats_dir is None else str(Path(stats_dir).resolve()),
                        None if text_encoder_path is None else str(text_encoder_path),
                        None if tokenizer_path is None else str(tokenizer_path))


@functools.lru_cache(maxsize=8)
def _load_cached(name: str, path: str, stamp: tuple[int, int], stats_dir: str | None,
                 text_encoder_path: str | None, tokenizer_path: str | None) -> LoadedModel:
    from simdiff.model.checkpoint import load_checkpoint

    ckpt = load_checkpoint(path)
    beside = Path(path).parent
    if stats_dir is None and ckpt.mean is None and (beside / "Mean.npy").is_file() and (beside / "Std.npy").is_file():
        stats_dir = str(beside)  # a model folder with an official MDM file and HumanML3D's stats beside it
    if stats_dir is not None:
        from simdiff.data.folder import load_stats_files

        mean, std = load_stats_files(Path(stats_dir))
        ckpt = dataclasses.replace(ckpt, mean=mean, std=std)
    if ckpt.mean is None:
        raise MissingAssetError(f"model: {path} carries no normalisation stats; put the Mean.npy and Std.npy it was "
                                "trained with (HumanML3D's for an official MDM file) beside it, or pass stats_dir= "
                                "(simdiff-eval --stats-dir) a folder holding them")
    log.info("loaded model %s from %s (%s, text encoder %s)", name, path, ckpt.kind, ckpt.text_encoder)
    return LoadedModel(name, ckpt, text_encoder_path, tokenizer_path)


def seconds_to_frames(seconds: Any) -> int:
    """round(seconds * 20) frames, 2..196 (9.8 s), or a ConfigError naming ``seconds``."""
    if isinstance(seconds, bool) or not isinstance(seconds, (int, float)) or not math.isfinite(seconds):
        raise ConfigError(f"seconds: expected a finite number, got {seconds!r}")
    frames = round(seconds * FPS)
    if frames < 2 or frames > MAX_FRAMES:
        raise ConfigError(f"seconds: {seconds!r} s gives {frames} frames at {FPS} fps; expected 2..{MAX_FRAMES} "
                          f"frames ({2 / FPS:g} s to {MAX_FRAMES / FPS:g} s)")
    return frames


def _check_physics(gravity: Any, wind: Any) -> tuple[float, tuple[float, float]]:
    if isinstance(gravity, bool) or not isinstance(gravity, (int, float, np.floating, np.integer)) \
            or not math.isfinite(gravity):
        raise InvalidEnvironmentError(f"gravity: expected a finite number (m/s^2, negative pulls down), got {gravity!r}")
    try:
        w = tuple(float(v) for v in wind)
    except (TypeError, ValueError):
        w = ()
    if len(w) != 2 or not all(math.isfinite(v) for v in w) or any(isinstance(v, bool) for v in wind):
        raise InvalidEnvironmentError(f"wind: expected two finite numbers (w_x, w_y) in N, got {wind!r}")
    return float(gravity), (w[0], w[1])


def environment_warnings(gravity: float, wind: Sequence[float], *, alpha: float = 1.0,
                         has_adapters: bool = True) -> list[str]:
    """Why an accepted gravity and wind may not give what was asked: each one outside the ranges SimDiff's adapters
    are trained on (the paper's, which are the simulator's documented ranges; the model extrapolates there), or
    an environment other than Earth's for a sample with no adapter at work (alpha 0, or a backbone-only model).
    One sentence each; empty when there is nothing to say."""
    from simdiff.physics.environment import EARTH_GRAVITY, GRAVITY_RANGE, WIND_RANGE

    (g_lo, g_hi), (w_lo, w_hi) = GRAVITY_RANGE[0], WIND_RANGE[0]
    out = []
    if not g_lo <= gravity <= g_hi:
        out.append(f"gravity {gravity:g} m/s^2 is outside the range the adapters are trained on [{g_lo:g}, {g_hi:g}]: "
                   "the model extrapolates there, so its response to gravity is not measured")
    for axis, value in zip(("w_x", "w_y"), wind):
        if not w_lo <= value <= w_hi:
            out.append(f"wind {axis} {value:g} N is outside the range the adapters are trained on [{w_lo:g}, "
                       f"{w_hi:g}]: the model extrapolates there, so its response to wind is not measured")
    if (gravity != EARTH_GRAVITY or tuple(wind) != (0.0, 0.0)) and (not has_adapters or alpha == 0.0):
        why = "the model has no adapters" if not has_adapters else "alpha 0 is the backbone alone"
        out = [f"{why}: gravity and wind do not change the motion (gravity {gravity:g}, wind {list(wind)} were "
               "asked for)"]
    return out


def _check_earth_only(name: str, gravity: float, wind: tuple[float, float]) -> None:
    """A categorical (binary setting) model knows one environment, Earth in still air: asking it for another
    would silently return an Earth motion, so that is refused."""
    from simdiff.physics.environment import EARTH_GRAVITY

    if gravity != EARTH_GRAVITY or wind != (0.0, 0.0):
        raise InvalidEnvironmentError(
            f"gravity/wind: {name} is a binary-setting model (trained on motions tracked under Earth gravity in "
            f"still air; gravity and wind are not its inputs), so it only makes gravity {EARTH_GRAVITY} with wind "
            f"(0, 0); got gravity {gravity} and wind {list(wind)}; use a continuous model such as simdiff-small "
            f"for other environments")


def _check_count(value: Any, field: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ConfigError(f"{field}: expected an integer >= {minimum}, got {value!r}")
    return int(value)


def generate(prompt: str, gravity: float = -9.81, wind: Sequence[float] = (0.0, 0.0), alpha: float | None = None,
             seconds: float = DEFAULT_SECONDS, seed: int = 0, num_samples: int = 1, sampler: str = "ddim50",
             guidance: float | None = None, model: str | os.PathLike | LoadedModel | None = None,
             progress: Callable[[int, int], Any] | None = None, *, precision: str = "fp32") -> list[Motion]:
    """Sample ``num_samples`` motions for ``prompt`` under gravity g_z and wind (w_x, w_y).

    alpha: adapter scale (None = the checkpoint's default; 0 = the backbone alone). seconds: round(s * 20)
    frames, at most 196. sampler: "ddim50" (the paper's DDIM-50), "ddpm1000", "ddim:<spec>" or "ddpm:<spec>".
    guidance: classifier-free guidance scale (None = the checkpoint's default, chosen for the model; MDM's 2.5 for a
    checkpoint that names none). progress(step, total) after each step.
    Each Motion carries joints (via the HumanML3D representation), the de-normalised 263-d features, fps 20,
    and the request's text, gravity, wind, alpha and seed; ``meta`` names the model, sampler and sample index.
    """
    from simdiff.diffusion import make_sampler, parse_sampler_name, sample
    from simdiff.diffusion.sampling import resolve_precision
    from simdiff.model.config import check_alpha, check_guidance
    from simdiff.motion import features_to_joints
    from simdiff.seeds import check_seed
    from simdiff.text import check_prompt

    prompt = check_prompt(prompt)
    g, w = _check_physics(gravity, wind)
    frames = seconds_to_frames(seconds)
    seed = check_seed(seed)
    num_samples = _check_count(num_samples, "num_samples", 1)
    if guidance is not None:
        guidance = check_guidance(guidance)
    parse_sampler_name(sampler)  # a bad name fails before any model is loaded
    loaded = model if isinstance(model, LoadedModel) else load_model(model)
    ckpt = loaded.checkpoint
    alpha_used = loaded.default_alpha if alpha is None else check_alpha(alpha)
    guidance = loaded.default_guidance if guidance is None else guidance
    if not loaded.has_adapters and alpha_used != 0.0:
        if alpha is not None:
            raise ConfigError(f"alpha: {loaded.name} is a backbone-only model (no adapters); use alpha=None or 0")
        alpha_used = 0.0
    chain = make_sampler(sampler, ckpt.config.schedule)
    warnings = environment_warnings(g, w, alpha=alpha_used, has_adapters=loaded.has_adapters)
    for text in warnings:  # said before sampling, which can take minutes
        log.warning("%r: %s", prompt, text)

    from simdiff.model.simdiff_model import CFGDenoiser
    from simdiff.prompt_coverage import coverage_warning

    net = ckpt.model
    text = loaded.text_encoder.encode([prompt])
    index = loaded.caption_index
    if index is not None and (unknown := coverage_warning(prompt, text[0].float().numpy(), index, loaded.name)):
        log.warning("%r: %s", prompt, unknown)
        warnings.append(unknown)
    text = text.repeat(num_samples, 1)
    phi = None
    if loaded.has_adapters:
        if net.adapter_config.sim_encoder == "continuous":
            phi = torch.tensor([[g, w[0], w[1]]], dtype=torch.float32).repeat(num_samples, 1)
        else:  # the paper's binary setting: one class, "tracked in the simulator"; gravity and wind are not inputs
            _check_earth_only(loaded.name, g, w)
            phi = torch.zeros(num_samples, dtype=torch.long)
    denoiser = CFGDenoiser(net, text, phi=phi, alpha=alpha_used, guidance=guidance)
    generator = torch.Generator().manual_seed(seed)
    shape = (num_samples, net.backbone_config.njoints, net.backbone_config.nfeats, frames)
    precision = resolve_precision(precision, "cpu", "precision")  # the model runs on the CPU here
    start = time.perf_counter()
    x = sample(denoiser, shape, chain, generator=generator, progress=progress, precision=precision)
    wall = time.perf_counter() - start
    features = x[:, :, 0, :].permute(0, 2, 1).numpy().astype(np.float64) * ckpt.std + ckpt.mean  # [N, T, 263]
    features = features.astype(np.float32)
    joints = features_to_joints(features)
    meta = {"model": loaded.name, "sampler": sampler, "guidance": float(guidance), "frames": frames,
            "precision": precision, "provisional": loaded.provisional, "sampling_wall_s": round(wall, 3)}
    if warnings:
        meta["warnings"] = warnings
    return [Motion(joints=joints[i], fps=FPS, features=features[i], text=prompt, gravity=g, wind=w, alpha=alpha_used,
                   seed=seed, meta={**meta, "sample_index": i, "num_samples": num_samples})
            for i in range(num_samples)]
