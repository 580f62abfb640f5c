"""PhysDiff, the paper's speed and quality baseline: physics projection inside the diffusion sampler.

At chosen steps the predicted clean motion x0 is replaced by its physics projection P_phi(x0): normalised features
-> joints (:func:`simdiff.motion.features_to_joints`) -> simulated under the environment
(:func:`simdiff.physics.project`) -> features again (:func:`simdiff.motion.joints_to_features`) -> normalised.
It plugs into :func:`simdiff.diffusion.sample` as its ``x0_hook``. Steps are respaced indices (0 = the last step):
``ddim50`` projects at End4/Space1, its last four steps (indices 3, 2, 1, 0); ``ddpm1000`` at [60, 40, 20, 0]
(the paper's re-implementation; no residual forces). Any other sampler defaults to End4/Space1.

Frames: the representation drops the last frame (T joints give T-1 features), so the projected joints get one
frame appended by constant-velocity extrapolation before re-encoding, keeping T feature frames. Frames past a
sample's length are left as the model predicted them. By default the simulated motion is used whether or not the
humanoid stayed up (that is what the projection says is physical, as in PhysDiff); ``require_tracked=True`` keeps the
model's x0 instead where the rollout lost the motion. Each projection's report is kept in ``records``.
"""
from __future__ import annotations

import dataclasses
import logging
import time
from typing import Any, Callable, Sequence

import numpy as np
import torch

from simdiff.diffusion import Sampler, make_sampler, sample
from simdiff.errors import ConfigError, SimDiffError

log = logging.getLogger(__name__)

#: Projection steps (respaced indices) of the paper's PhysDiff baseline, per named sampler.
PROJECTION_STEPS: dict[str, tuple[int, ...]] = {"ddim50": (3, 2, 1, 0), "ddpm1000": (60, 40, 20, 0)}
#: End4/Space1: the last four steps, consecutive.
END4_SPACE1: tuple[int, ...] = (3, 2, 1, 0)


def projection_steps(sampler: str | Sampler) -> tuple[int, ...]:
    """The steps PhysDiff projects at for ``sampler`` (the paper's for ddim50 and ddpm1000, else End4/Space1)."""
    name = sampler if isinstance(sampler, str) else sampler.name
    return PROJECTION_STEPS.get(name, END4_SPACE1)


@dataclasses.dataclass
class ProjectionRecord:
    """One projection of one sample at one step."""

    index: int
    t: int
    sample: int
    success: bool | None
    tracked: bool | None
    reason: str
    wall_s: float


class PhysicsProjectionHook:
    """``x0_hook(x0, index, t)`` that returns P_phi(x0) at ``steps`` and None elsewhere.

    x0 is MDM's layout [B, 263, 1, T] of normalised features; ``mean``/``std`` ([263]) undo the normalisation;
    ``lengths`` ([B], default T) are the valid frames of each sample. ``project`` is the projection operator,
    ``project(joints, env, mode=, seed=) -> result with .joints, .success, .tracked, .reason``
    (default :func:`simdiff.physics.project`). By default (PhysDiff's way) the rollout replaces x0 even where the
    humanoid fell; ``require_tracked=True`` keeps the model's x0 for a rollout that lost the motion.
    """

    def __init__(self, env: Any, mean: Any, std: Any, steps: Sequence[int], *, lengths: Sequence[int] | None = None,
                 mode: str = "quality", seed: int = 0, require_tracked: bool = False,
                 project: Callable[..., Any] | None = None) -> None:
        if project is None:  # imported here: MuJoCo loads only when PhysDiff is used
            from simdiff.physics import project
        self.env = env
        self.mean = np.asarray(mean, dtype=np.float32).reshape(-1)
        self.std = np.asarray(std, dtype=np.float32).reshape(-1)
        if self.mean.shape != self.std.shape:
            raise ConfigError(f"PhysDiff stats: mean has shape {self.mean.shape}, std {self.std.shape}")
        self.steps = frozenset(int(s) for s in steps)
        self.lengths = None if lengths is None else [int(n) for n in lengths]
        self.mode = mode
        self.seed = seed
        self.require_tracked = require_tracked
        self.project = project
        self.records: list[ProjectionRecord] = []

    @property
    def projection_seconds(self) -> float:
        return sum(r.wall_s for r in self.records)

    def __call__(self, x0: torch.Tensor, index: int, t: int) -> torch.Tensor | None:
        if index not in self.steps:
            return None
        batch, dim, nfeats, frames = x0.shape
        if dim != self.mean.shape[0] or nfeats != 1:
            raise ConfigError(f"PhysDiff x0: expected [B, {self.mean.shape[0]}, 1, T], got {tuple(x0.shape)}")
        lengths = self.lengths or [frames] * batch
        if len(lengths) != batch:
            raise ConfigError(f"PhysDiff lengths: got {len(lengths)} lengths for a batch of {batch}")
        features = x0[:, :, 0, :].permute(0, 2, 1).detach().cpu().numpy() * self.std + self.mean  # [B, T, 263]
        out = x0.clone()  # what is not projected stays bit for bit as the model predicted it
        for b, n in enumerate(lengths):
            projected = self._project_one(features[b, :n], index, t, b)
            if projected is not None:
                out[b, :, 0, :n] = torch.from_numpy((projected - self.mean) / self.std).to(x0).T
        return out

    def _project_one(self, features: np.ndarray, index: int, t: int, b: int) -> np.ndarray | None:
        from simdiff.motion import features_to_joints, joints_to_features

        start = time.perf_counter()
        try:
            joints = features_to_joints(features)
            result = self.project(joints, self.env, mode=self.mode, seed=self.seed)
            simulated = np.asarray(result.joints, dtype=np.float32)
            # One extrapolated frame so re-encoding gives back as many feature frames as came in.
            extended = np.concatenate([simulated, 2 * simulated[-1:] - simulated[-2:-1]])
            projected = joints_to_features(extended)
        except SimDiffError as exc:  # e.g. a predicted motion the simulator refuses: keep the model's x0
            log.warning("PhysDiff step %d (t=%d) sample %d: projection skipped: %s", index, t, b, exc)
            self.records.append(ProjectionRecord(index, t, b, None, None, f"skipped: {exc}",
                                                 time.perf_counter() - start))
            return None
        self.records.append(ProjectionRecord(index, t, b, bool(result.success), bool(result.tracked),
                                             str(result.reason), time.perf_counter() - start))
        if self.require_tracked and not result.tracked:
            return None
        return projected


def physdiff_sample(denoiser: Callable[[torch.Tensor, torch.Tensor], torch.Tensor], shape: Sequence[int], env: Any,
                    mean: Any, std: Any, sampler: str | Sampler = "ddim50",
                    generator: torch.Generator | None = None, *, lengths: Sequence[int] | None = None,
                    steps: Sequence[int] | None = None, mode: str = "quality", seed: int = 0,
                    require_tracked: bool = False, progress: Callable[[int, int], Any] | None = None,
                    project: Callable[..., Any] | None = None,
                    **sample_kwargs: Any) -> tuple[torch.Tensor, PhysicsProjectionHook]:
    """Sample with PhysDiff's projection at ``steps`` (default :func:`projection_steps`); returns the final
    normalised sample and the hook (its ``records`` and ``projection_seconds`` report each projection).
    ``project``: the projection operator (default :func:`simdiff.physics.project`; see the hook).
    ``sample_kwargs`` go to :func:`simdiff.diffusion.sample`; its ``start`` may be a state of the plain chain at an
    index no lower than any projection step (the two chains are the same until the first projection)."""
    if not isinstance(sampler, Sampler):
        sampler = make_sampler(sampler)
    steps = projection_steps(sampler) if steps is None else tuple(steps)
    bad = [s for s in steps if not 0 <= int(s) < sampler.num_steps]
    if bad:
        raise ConfigError(f"PhysDiff steps: {bad} are not steps of {sampler.name!r} (0..{sampler.num_steps - 1})")
    start = sample_kwargs.get("start")
    if start is not None and any(int(s) > start.index for s in steps):
        raise ConfigError(f"PhysDiff start: a chain state at index {start.index} skips the projection steps "
                          f"{sorted(int(s) for s in steps if int(s) > start.index)}")
    hook = PhysicsProjectionHook(env, mean, std, steps, lengths=lengths, mode=mode, seed=seed,
                                 require_tracked=require_tracked, project=project)
    out = sample(denoiser, shape, sampler, generator, progress=progress, x0_hook=hook, **sample_kwargs)
    return out, hook
