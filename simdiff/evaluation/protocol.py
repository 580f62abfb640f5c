"""The paper's evaluation at small scale: what is generated, how much, and what is measured.

:func:`run_evaluation` (``simdiff-eval``) measures, on the test split of a HumanML3D-format folder (the built-in
library by default), with the bundled text-motion evaluator:

- Table 1: ground truth, the backbone (alpha = 0), PhysDiff (the backbone + physics projection at End4/Space1 or
  [60, 40, 20, 0]) and SimDiff (the model's default alpha, g = -9.81, no wind), each with ``ddpm1000`` and
  ``ddim50``: R-precision top-3, MM-Dist, FID, Diversity, penetration/floating/sliding (CLoSD) and the share of
  motions the physics controller tracks under Earth gravity;
- Table 2: SimDiff (ddim50) over the adapter scales of the paper's ablation;
- environment response (:mod:`.environment_response`): pelvis apex and flight time against gravity for jump
  prompts, drift against wind (same seed with and without wind), the unseen low-gravity + diagonal-wind case;
- inference time per sample at batch 1: backbone, SimDiff and PhysDiff side by side in one run.

Pairing: within a replication every method sees the same captions, crops and initial noise (the seed depends on
the replication and the chunk only), so differences between rows are the methods', not the draws'. Generation
runs in chunks of draws of similar length (each chunk at its longest draw, then cropped), which keeps the cost
near the draws' mean length instead of the 196-frame maximum.
"""
from __future__ import annotations

import concurrent.futures
import contextlib
import dataclasses
import functools
import json
import logging
import math
import os
import pickle
import platform
import re
import shutil
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch

from simdiff import host
from simdiff.errors import ConfigError, DatasetError, SimDiffError
from simdiff.evaluation import environment_response as er
from simdiff.evaluation import text_motion as tm
from simdiff.evaluation.physics_metrics import physics_metrics
from simdiff.evaluation.schedule import Schedule
from simdiff.physics.environment import EARTH_GRAVITY

log = logging.getLogger(__name__)

EARTH = EARTH_GRAVITY
#: Table 2's adapter scales (the paper's ablation).
SWEEP_ALPHAS: tuple[float, ...] = (0.01, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
#: Wind magnitudes of the drift plot, applied along x and along y in turn (N).
WINDS: tuple[float, ...] = (-10.0, -5.0, 5.0, 10.0)
#: The unseen combination: Moon gravity with a 10 N diagonal wind.
UNSEEN = (-1.62, (7.0711, 7.0711))
JUMP_PROMPTS: tuple[str, ...] = ("a person jumps in place twice.", "a person jumps forward twice.")
WIND_PROMPTS: tuple[str, ...] = ("a person jumps in place twice.", "a person walks forward.")
TIMING_PROMPT = "a person jumps forward."


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    """Sizes of one evaluation run; :meth:`full` took 59 min on 2 AVX2 cores with two workers (docs/evaluation.md),
    :meth:`quick` is the CI smoke size."""

    samples: int = 64  # text-motion samples per replication for ddim50 rows (a multiple of 32)
    replications: int = 3
    samplers: tuple[str, ...] = ("ddpm1000", "ddim50")
    ddpm_samples: int = 32  # ddpm1000 rows: one replication of this many (1000 network calls each)
    physdiff_samples: int = 32  # PhysDiff rows: 4 physics projections per sample
    tracked_samples: int = 8  # per row, projected once under Earth to judge "tracked"
    projection_mode: str = "fast"  # physics controller mode for PhysDiff and the tracked rate
    alphas: tuple[float, ...] = SWEEP_ALPHAS
    sweep_samples: int = 32
    gravities: tuple[float, ...] = er.GRAVITIES
    winds: tuple[float, ...] = WINDS
    response_seeds: int = 6
    jump_prompts: tuple[str, ...] = JUMP_PROMPTS
    wind_prompts: tuple[str, ...] = WIND_PROMPTS
    response_seconds: float = 4.0
    timing_repeats: int = 3
    timing_ddpm_steps: int = 20  # ddpm1000 time = this many real steps, scaled to 1000
    timing_seconds: float = 6.0
    # Torch and MuJoCo threads of the timing section; 0: every usable core. Each method gets the same cores: with
    # the network on --threads (1) and the projections on their mode's 2 rollout threads, PhysDiff had more.
    timing_threads: int = 0
    guidance: float | None = None  # classifier-free guidance; None: each model's own default (its checkpoint's)
    chunk: int = 8
    seed: int = 0
    split: str = "test"  # "val" to choose a default alpha without touching the test split
    first_sample: bool = True  # time the first sample in a fresh Python process
    # Not named ``quick``: a field of that name would take the ``quick`` classmethod below as its default.
    quick_mode: bool = False

    def __post_init__(self) -> None:
        problems = []
        for name in ("samples", "replications", "ddpm_samples", "physdiff_samples", "sweep_samples",
                     "response_seeds", "timing_repeats", "timing_ddpm_steps", "chunk"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                problems.append(f"{name}: expected an integer >= 1, got {value!r}")
        if isinstance(self.timing_threads, bool) or not isinstance(self.timing_threads, int) or self.timing_threads < 0:
            problems.append(f"timing_threads: expected an integer >= 0 (0: every core), got {self.timing_threads!r}")
        if self.guidance is not None and (isinstance(self.guidance, bool) or not isinstance(self.guidance, (int, float))
                                          or not math.isfinite(self.guidance)):
            problems.append(f"guidance: expected a finite number or None (each model's default), got {self.guidance!r}")
        if self.tracked_samples < 0:
            problems.append(f"tracked_samples: expected >= 0, got {self.tracked_samples!r}")
        if self.samples % tm.R_PRECISION_BATCH:
            problems.append(f"samples: R-precision needs multiples of {tm.R_PRECISION_BATCH}, got {self.samples}")
        bad = [s for s in self.samplers if s not in ("ddpm1000", "ddim50")]
        if bad or not self.samplers:
            problems.append(f"samplers: expected a subset of ddpm1000, ddim50, got {self.samplers!r}")
        if problems:
            raise ConfigError("; ".join(problems))

    @classmethod
    def full(cls, **overrides: Any) -> "EvalConfig":
        return cls(**overrides)

    @classmethod
    def quick(cls, **overrides: Any) -> "EvalConfig":
        """ddim50 only, one replication of 32, a few alphas, seeds and samples for the physics-heavy rows."""
        base = dict(samples=32, replications=1, samplers=("ddim50",), ddpm_samples=32, physdiff_samples=4,
                    tracked_samples=4, alphas=(0.1, 0.5, 1.0), sweep_samples=32, response_seeds=3,
                    jump_prompts=JUMP_PROMPTS[:1], wind_prompts=WIND_PROMPTS[:1], winds=(-10.0, 10.0),
                    timing_repeats=1, timing_ddpm_steps=5, quick_mode=True)
        return cls(**{**base, **overrides})


# ------------------------------------------------------------------------------------------- results

@dataclasses.dataclass
class Row:
    """One table row: a method, sampler and alpha, with the text-motion and physics metrics of its samples."""

    method: str  # "ground truth", "backbone", "physdiff", "simdiff"
    sampler: str | None
    alpha: float | None
    samples: int
    replications: int
    text: dict[str, tm.Estimate] | None  # r_precision_top3, mm_dist, fid, diversity (None: fewer than 32)
    physics: dict[str, float]  # penetration, floating, sliding (mm), skating_ratio
    tracked: float | None = None  # share tracked under Earth by the controller
    tracked_n: int = 0
    refused: int = 0  # motions the simulator would not take (not a rigid skeleton, teleport, ...)
    wall_s: float = 0.0
    note: str = ""
    variant: str | None = None  # a second model's rows: "categorical" (None: the evaluated model)


@dataclasses.dataclass
class EvalResults:
    config: EvalConfig
    model: dict[str, Any]
    data: dict[str, Any]
    table1: list[Row]
    table2: list[Row]
    response: dict[str, Any]
    timing: dict[str, Any]
    wall_s: dict[str, float]
    machine: dict[str, Any]
    categorical: dict[str, Any] | None = None  # the categorical variant whose Table 1 rows are beside (or None)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "EvalResults":
        """Back from ``results.json`` (to re-render a report without re-measuring)."""
        def row(d: dict[str, Any]) -> Row:
            text = None if d["text"] is None else {k: tm.Estimate(**v) for k, v in d["text"].items()}
            return Row(**{**d, "text": text})

        config = {k: tuple(v) if isinstance(v, list) else v for k, v in data["config"].items()}
        if "quick" in config:  # results.json written before the field was renamed
            config["quick_mode"] = bool(config.pop("quick"))
        return cls(EvalConfig(**config), data["model"], data["data"], [row(r) for r in data["table1"]],
                   [row(r) for r in data["table2"]], data["response"], data["timing"], data["wall_s"],
                   data["machine"], data.get("categorical"))


# ------------------------------------------------------------------------------------------- generation

@dataclasses.dataclass(frozen=True)
class Chunk:
    """Prompts sampled together in one batch (at the longest length, then cropped), and how."""

    prompts: tuple[str, ...]
    lengths: tuple[int, ...]
    sampler: str
    alpha: float
    seed: int
    gravity: float = EARTH
    wind: tuple[float, float] = (0.0, 0.0)
    physdiff: str | None = None  # a physics projection mode: sample with PhysDiff's projection
    variant: str | None = None  # which of the generator's models samples it (None: its main one)

    @property
    def key(self) -> tuple[Any, ...]:
        """What a plain chain and a PhysDiff chain must share to share their prefix (everything but ``physdiff``)."""
        return (self.prompts, self.lengths, self.sampler, self.alpha, self.seed, self.gravity, self.wind,
                self.variant)

    @property
    def cost(self) -> int:
        """Frames times batch: proportional to the network's work (longest first balances the workers)."""
        return max(self.lengths) * len(self.prompts)


@dataclasses.dataclass
class ChunkResult:
    """Raw (length_i, 263) features per prompt and what sampling them cost."""

    features: list[np.ndarray]
    wall_s: float  # this chunk's sampling seconds (with a shared prefix: including the prefix, as measured)
    projection_s: float = 0.0  # of which PhysDiff's projections
    projections: int = 0
    refused: int = 0  # projections the simulator refused (a malformed predicted x0; the model's x0 was kept)
    kept: tuple[Any, float] | None = None  # the plain chain at the first PhysDiff step and the seconds to get there
    shared_steps: int = 0  # a PhysDiff chunk: network steps taken over from a plain chunk's kept chain


class Generator:
    """Batched sampling of a loaded model for many prompts of different lengths (the evaluation's workhorse).

    ``workers``: a :class:`simdiff.evaluation.parallel.Workers` pool to run the jobs in (a job's result does not
    depend on where it runs); None runs them here. ``physics_threads``: MuJoCo rollout threads of the projections
    (None: the controller mode's own). ``variants``: other loaded models by name, for chunks that name one in
    :attr:`Chunk.variant` (each samples with its own network, schedule and feature statistics).
    """

    def __init__(self, loaded: Any, guidance: float | None = None, chunk: int = 8, *, workers: Any = None,
                 physics_threads: int | None = None, variants: dict[str, Any] | None = None) -> None:
        self.models: dict[str | None, Any] = {None: loaded, **(variants or {})}  # None: the main model
        self.guidance = guidance
        self.chunk = chunk
        self.workers = workers
        self.physics_threads = physics_threads
        self._steps: dict[str, int] = {}  # sampler name -> network steps (for scheduling priorities)
        self.projections = self.skipped_projections = 0  # PhysDiff projections run / refused, running totals

    def model(self, variant: str | None = None) -> Any:
        """The loaded model that samples chunks of ``variant``."""
        if variant not in self.models:
            raise ConfigError(f"variant {variant!r}: this generator has {sorted(map(str, self.models))}")
        return self.models[variant]

    def guidance_of(self, variant: str | None = None) -> float:
        """The guidance scale chunks of ``variant`` sample with: the one given, else that model's default."""
        return self.guidance if self.guidance is not None else self.model(variant).default_guidance

    def _make_sampler(self, name: str, variant: str | None = None) -> Any:
        from simdiff.diffusion import make_sampler

        return make_sampler(name, self.model(variant).checkpoint.config.schedule)

    @property
    def slots(self) -> int:
        """Jobs to keep in flight: one per worker process, or one here."""
        return self.workers.processes if self.workers is not None else 1

    def phi(self, batch: int, gravity: float, wind: Sequence[float], variant: str | None = None
            ) -> torch.Tensor | None:
        loaded = self.model(variant)
        if not loaded.has_adapters:
            return None
        if loaded.checkpoint.model.adapter_config.sim_encoder == "continuous":
            return torch.tensor([[gravity, wind[0], wind[1]]], dtype=torch.float32).repeat(batch, 1)
        return torch.zeros(batch, dtype=torch.long)  # the binary setting's one class

    def denoiser(self, prompts: Sequence[str], alpha: float, gravity: float = EARTH,
                 wind: Sequence[float] = (0.0, 0.0), variant: str | None = None):
        from simdiff.model.simdiff_model import CFGDenoiser

        loaded = self.model(variant)
        text = loaded.text_encoder.encode(list(prompts))
        phi = self.phi(len(prompts), gravity, wind, variant) if alpha != 0.0 else None
        return CFGDenoiser(loaded.checkpoint.model, text, phi=phi, alpha=alpha, guidance=self.guidance_of(variant))

    def sample_chunk(self, chunk: Chunk, keep: bool = False, start: tuple[Any, float] | None = None) -> ChunkResult:
        """Sample one chunk here. ``keep`` (a plain chunk): keep the chain at the first PhysDiff step in the
        result. ``start`` (a PhysDiff chunk): such a kept chain and its seconds, to go on from (the same result
        bit for bit, without the shared steps; the wall time still counts them, as measured when kept)."""
        from simdiff.diffusion import sample
        from simdiff.physdiff import physdiff_sample, projection_steps
        from simdiff.physics import Environment

        ckpt = self.model(chunk.variant).checkpoint
        mean, std = np.asarray(ckpt.mean, dtype=np.float64), np.asarray(ckpt.std, dtype=np.float64)
        frames = max(chunk.lengths)
        backbone = ckpt.model.backbone_config
        shape = (len(chunk.prompts), backbone.njoints, backbone.nfeats, frames)
        chain = self._make_sampler(chunk.sampler, chunk.variant)
        generator = torch.Generator().manual_seed(chunk.seed)
        first = max(projection_steps(chain))
        t0 = time.perf_counter()
        denoiser = self.denoiser(chunk.prompts, chunk.alpha, chunk.gravity, chunk.wind, chunk.variant)
        result = ChunkResult([], 0.0)
        if chunk.physdiff is None:
            states = {first: None} if keep else None
            marks: list[float] = []
            x = sample(denoiser, shape, chain, generator=generator, states=states,
                       progress=(lambda step, total: marks.append(time.perf_counter())) if keep else None)
            if states is not None and states[first] is not None:
                done = chain.num_steps - 1 - first  # steps run before the state was kept
                result.kept = (states[first], (marks[done - 1] if done else t0) - t0)
        else:
            env = Environment(gravity=chunk.gravity, wind=chunk.wind)
            x, hook = physdiff_sample(denoiser, shape, env, mean, std, chain, generator,
                                      lengths=list(chunk.lengths), mode=chunk.physdiff, project=self._project(),
                                      **({} if start is None else {"start": start[0]}))
            result.projection_s = hook.projection_seconds
            result.projections = len(hook.records)
            result.refused = sum(r.success is None for r in hook.records)
            result.shared_steps = 0 if start is None else chain.num_steps - 1 - start[0].index
        result.wall_s = time.perf_counter() - t0 + (0.0 if start is None else start[1])
        feats = x[:, :, 0, :].permute(0, 2, 1).numpy().astype(np.float64) * std + mean
        result.features = [feats[i, :n].astype(np.float32) for i, n in enumerate(chunk.lengths)]
        return result

    def _project(self) -> Callable[..., Any] | None:
        if self.physics_threads is None:
            return None
        return functools.partial(project_with_threads, threads=self.physics_threads)

    # ---------------------------------------------------------------------------------- jobs
    def run_job(self, job: tuple[str, tuple[Any, ...]]) -> Any:
        """Run one job here: ``("sample", (chunk, keep, start))`` -> :meth:`sample_chunk`; ``("track", (joints,
        mode, seed))`` -> :func:`track_one` on this generator's physics threads. Workers run the same."""
        kind, payload = job
        if kind == "sample":
            return self.sample_chunk(*payload)
        if kind == "track":
            joints, mode, seed = payload
            return track_one(joints, mode, seed, threads=self.physics_threads)
        raise ValueError(f"unknown job kind {kind!r}")

    def submit(self, job: tuple[str, tuple[Any, ...]], here: bool = False) -> concurrent.futures.Future:
        """Start ``job`` in the workers; with none (or ``here``) run it now and return it done."""
        if self.workers is not None and not here:
            return self.workers.submit(job)
        future: concurrent.futures.Future = concurrent.futures.Future()
        try:
            future.set_result(self.run_job(job))
        except Exception as exc:  # re-raised by future.result(), as a worker's would be
            future.set_exception(exc)
        return future

    def schedule(self, here: bool = False) -> Schedule:
        """An empty :class:`~simdiff.evaluation.schedule.Schedule` over this generator's workers (or here)."""
        return Schedule(functools.partial(self.submit, here=here), 1 if here else self.slots)

    def priority(self, chunk: Chunk, unlocks: bool = False) -> tuple[float, float]:
        """Scheduling priority of a chunk: first the plain chunks whose chain a PhysDiff chunk waits for (the
        critical path), then PhysDiff chunks (physics-bound, the largest jobs), then the other plain chunks;
        within each, the costliest first. Tracked-rate projections (:data:`TRACK_PRIORITY`) come last."""
        if chunk.physdiff is not None:
            return (2.0, float(sum(chunk.lengths)))
        if chunk.sampler not in self._steps:
            self._steps[chunk.sampler] = self._make_sampler(chunk.sampler).num_steps
        return (3.0 if unlocks else 1.0, float(self._steps[chunk.sampler] * chunk.cost))

    def sample_sets(self, sets: Sequence[Sequence[Chunk]], *, schedule: Schedule | None = None,
                    on_set: Callable[[int, list[ChunkResult]], Any] | None = None,
                    here: bool = False) -> list[list[ChunkResult]]:
        """Sample every chunk of ``sets`` (each a list of chunks); results per set, in chunk order.

        A PhysDiff chunk with a plain chunk of the same :attr:`Chunk.key` among these sets goes on from that
        chunk's chain, kept at the first projection step (the same result bit for bit, without repeating the
        shared steps; its wall time still counts them). ``on_set(i, results)`` is called as set ``i`` completes.
        With ``schedule`` the jobs join it and the caller runs it (with other jobs of its own); without, they run
        now, in the workers unless ``here``."""
        own = schedule is None
        schedule = self.schedule(here) if own else schedule
        results: list[list[Any]] = [[None] * len(s) for s in sets]
        left = [len(s) for s in sets]
        plain = {c.key for s in sets for c in s if c.physdiff is None}
        waiting: dict[tuple[Any, ...], list[tuple[int, int, Chunk]]] = {}  # key -> PhysDiff chunks waiting for it
        for i, s in enumerate(sets):
            for j, c in enumerate(s):
                if c.physdiff is not None and c.key in plain:
                    waiting.setdefault(c.key, []).append((i, j, c))

        def add(i: int, j: int, c: Chunk, start: tuple[Any, float] | None = None) -> None:
            keep = c.physdiff is None and c.key in waiting
            schedule.add(("sample", (c, keep, start)), self.priority(c, keep),
                         lambda r: done(i, j, c, r))

        def done(i: int, j: int, c: Chunk, r: ChunkResult) -> None:
            if c.physdiff is None:
                for wi, wj, wc in waiting.pop(c.key, []):
                    add(wi, wj, wc, r.kept)  # kept None (nothing to share): it runs whole
                r.kept = None
            self.projections += r.projections
            self.skipped_projections += r.refused
            results[i][j] = r
            left[i] -= 1
            if left[i] == 0 and on_set is not None:
                on_set(i, results[i])

        for i, s in enumerate(sets):
            for j, c in enumerate(s):
                if not (c.physdiff is not None and c.key in plain):
                    add(i, j, c)
        if own:
            schedule.run()
        return results

    def run_chunks(self, chunks: Sequence[Chunk], here: bool = False) -> list[ChunkResult]:
        """Sample ``chunks`` (in the workers when there are some, unless ``here``), results in order."""
        return self.sample_sets([list(chunks)], here=here)[0]

    def run_chunk(self, prompts: Sequence[str], lengths: Sequence[int], sampler: str, alpha: float, seed: int,
                  gravity: float = EARTH, wind: Sequence[float] = (0.0, 0.0),
                  physdiff: str | None = None) -> tuple[list[np.ndarray], float, float]:
        """Raw (length_i, 263) features for each prompt, the wall time and the PhysDiff projection seconds, sampled
        here, never in the workers (the timing section calls this). Projections the simulator refused are counted
        in ``self.skipped_projections``. ``physdiff``: a physics projection mode ("fast"/"quality") to sample with
        PhysDiff's projection at the paper's steps, under the same environment."""
        chunk = Chunk(tuple(prompts), tuple(int(n) for n in lengths), sampler, float(alpha), int(seed),
                      float(gravity), (float(wind[0]), float(wind[1])), physdiff)
        r, = self.run_chunks([chunk], here=True)
        return r.features, r.wall_s, r.projection_s

    def set_chunks(self, prompts: Sequence[str], lengths: Sequence[int], sampler: str, alpha: float, seed: int,
                   physdiff: str | None = None, variant: str | None = None
                   ) -> tuple[list[Chunk], list[np.ndarray]]:
        """The chunks of a set (draws of similar length together) and, per chunk, the input positions it holds."""
        order = np.argsort(np.asarray(lengths), kind="stable")
        chunks, where = [], []
        for c, first in enumerate(range(0, len(order), self.chunk)):
            idx = order[first: first + self.chunk]
            chunks.append(Chunk(tuple(prompts[i] for i in idx), tuple(int(lengths[i]) for i in idx), sampler,
                                float(alpha), seed * 1000 + c, physdiff=physdiff, variant=variant))
            where.append(idx)
        return chunks, where

    @staticmethod
    def in_input_order(where: Sequence[np.ndarray], results: Sequence[ChunkResult]) -> list[np.ndarray]:
        """A set's features back in the order of its prompts (``where`` from :meth:`set_chunks`)."""
        out: list[Any] = [None] * sum(len(idx) for idx in where)
        for idx, r in zip(where, results):
            for i, f in zip(idx, r.features):
                out[i] = f
        return out

    def run_set(self, prompts: Sequence[str], lengths: Sequence[int], sampler: str, alpha: float, seed: int,
                physdiff: str | None = None) -> tuple[list[np.ndarray], float]:
        """Like :meth:`run_chunk` for any number of prompts: chunks of similar length, results in input order,
        and the chunks' sampling seconds summed (with workers the chunks overlap in time)."""
        chunks, where = self.set_chunks(prompts, lengths, sampler, alpha, seed, physdiff)
        results = self.run_chunks(chunks)
        return self.in_input_order(where, results), sum(r.wall_s for r in results)


#: Scheduling priority of a tracked-rate projection (below every chunk: short jobs fill the end of a table).
TRACK_PRIORITY = 0.0


def project_with_threads(joints: Any, env: Any, mode: str = "quality", seed: int = 0, *, threads: int) -> Any:
    """:func:`simdiff.physics.project` in ``mode`` with ``threads`` rollout threads (the result does not depend
    on them): worker processes that share the cores use fewer each."""
    from simdiff.physics import MODES, project

    return project(joints, env, seed=seed, config=dataclasses.replace(MODES[mode], threads=threads))


def joints_of(features: Sequence[np.ndarray]) -> list[np.ndarray]:
    from simdiff.motion import features_to_joints

    return [np.asarray(features_to_joints(f), dtype=np.float32) for f in features]


# ------------------------------------------------------------------------------------------- metrics

def text_metrics(evaluator: Any, draws: Sequence[Any], features: Sequence[np.ndarray],
                 rng: np.random.Generator, real: Sequence[np.ndarray] | None = None) -> dict[str, float]:
    """R-precision top-3, MM-Dist, FID (against ``real``, default the draws' own motions) and Diversity."""
    text = evaluator.text_embeddings([d.caption.tokens for d in draws])
    gen = evaluator.motion_embeddings(list(features))
    ref = evaluator.motion_embeddings(list(real) if real is not None else [d.motion for d in draws])
    match = tm.matching_scores(text, gen)
    return {"r_precision_top3": match.r_precision[2], "mm_dist": match.mm_dist, "fid": tm.fid(ref, gen),
            "diversity": tm.diversity(gen, times=min(tm.DIVERSITY_TIMES, len(gen)), rng=rng)}


def track_one(joints: np.ndarray, mode: str, seed: int = 0, threads: int | None = None) -> bool | None:
    """Whether the controller tracks ``joints`` under Earth gravity; None: the simulator refused the motion."""
    from simdiff.physics import Environment, project

    try:
        if threads is None:
            return bool(project(joints, Environment(), mode=mode, seed=seed).tracked)
        return bool(project_with_threads(joints, Environment(), mode, seed, threads=threads).tracked)
    except SimDiffError as exc:  # e.g. not a rigid skeleton: the controller cannot even start
        log.info("tracked rate: motion refused by the simulator: %s", exc)
        return None


def tracked_rate(joints: Sequence[np.ndarray], mode: str, seed: int = 0,
                 workers: Any = None) -> tuple[float | None, int, int]:
    """(share tracked under Earth, motions tried, motions the simulator refused as malformed); the projections
    run in ``workers`` (a :class:`simdiff.evaluation.parallel.Workers`) when given."""
    if workers is not None:
        futures = [workers.submit(("track", (np.asarray(j), mode, seed))) for j in joints]
        return rate_of([f.result() for f in futures])
    return rate_of([track_one(j, mode, seed) for j in joints])


def rate_of(verdicts: Sequence[bool | None]) -> tuple[float | None, int, int]:
    """:func:`track_one` verdicts -> (share tracked, motions tried, motions refused); (None, 0, 0) for none."""
    if not verdicts:
        return None, 0, 0
    return sum(v is True for v in verdicts) / len(verdicts), len(verdicts), sum(v is None for v in verdicts)


def pooled_physics(joints: Sequence[np.ndarray]) -> dict[str, float]:
    m = physics_metrics(list(joints))
    return {k: m[k] for k in ("penetration", "floating", "sliding", "skating_ratio")}


# ------------------------------------------------------------------------------------------- the run

def _summaries(per_rep: list[dict[str, float]]) -> dict[str, tm.Estimate] | None:
    if not per_rep:
        return None
    return {k: tm.summarize([r[k] for r in per_rep]) for k in per_rep[0]}


class _Parts:
    """The finished parts of one evaluation (each table row, each section) in a folder, so that a run stopped
    part-way (a session's end, Ctrl-C) can go on where it stopped. Parts are pickles (exact: numpy scalars, NaN,
    float keys survive), each written beside and renamed, never half a file; ``run.json`` records what was being
    measured (configuration, model, data), and resuming with anything else is refused."""

    def __init__(self, folder: Path, fingerprint: dict[str, Any], resume: bool) -> None:
        from simdiff.data.folder import write_json

        self.folder = Path(folder)
        stamp = self.folder / "run.json"
        wanted = json.loads(json.dumps(fingerprint, default=str, sort_keys=True))
        if resume and self.folder.is_dir():
            found = json.loads(stamp.read_text()) if stamp.is_file() else None
            if found != wanted:
                raise ConfigError(f"resume: {self.folder} holds parts of another evaluation (other model, data or "
                                  f"sizes); delete it, or run without --resume to start again")
        else:
            shutil.rmtree(self.folder, ignore_errors=True)
        write_json(stamp, wanted)

    def _path(self, name: str) -> Path:
        return self.folder / (re.sub(r"[^A-Za-z0-9.=-]+", "_", name) + ".pkl")

    def get(self, name: str) -> Any:
        path = self._path(name)
        return pickle.loads(path.read_bytes()) if path.is_file() else None

    def put(self, name: str, value: Any) -> None:
        path = self._path(name)
        tmp = path.with_name(f".{path.name}.tmp")
        tmp.write_bytes(pickle.dumps(value))
        os.replace(tmp, path)


@dataclasses.dataclass(frozen=True)
class RowSpec:
    """What one table row measures: ``n`` draws x ``reps`` replications of a method (``physdiff``: with the
    physics projection), and whether its first samples' tracked rate is measured."""

    method: str  # "ground truth", "backbone", "physdiff", "simdiff"
    sampler: str | None
    alpha: float | None
    n: int
    reps: int
    physdiff: bool = False
    track: bool = True
    variant: str | None = None  # a second model's row (its name in the generator)

    @property
    def part(self) -> str:
        """Its name in the parts folder."""
        return (f"row {self.method}{'' if self.variant is None else ' ' + self.variant} {self.sampler} {self.alpha} "
                f"{self.n}x{self.reps}{' projected' if self.physdiff else ''}{'' if self.track else ' untracked'}")

    @property
    def label(self) -> str:
        variant = "" if self.variant is None else f" ({self.variant})"
        return f"{self.method}{variant} {self.sampler or ''} alpha={self.alpha}"


@dataclasses.dataclass
class _Sampled:
    """A row whose samples are all in: what its :class:`Row` needs, and the motions its tracked rate projects."""

    text: list[dict[str, float]]  # text metrics per replication
    physics: dict[str, float]
    tried: list[np.ndarray]
    wall_s: float
    projections: int
    refused: int


def evaluation_draws(windows: Any, seed: int, rep: int, n: int) -> list[Any]:
    """The evaluation's ``n`` captioned windows of replication ``rep`` (a :class:`CaptionedMotions`): every entry
    once in a seeded order before any repeats, each with a random caption and crop. Recipes that compare with a
    report's rows take their draws from here."""
    rng = np.random.default_rng([seed, rep])
    order = np.concatenate([rng.permutation(len(windows)) for _ in range(-(-n // len(windows)))])[:n]
    return windows.draws(rng, order)


#: The name of the categorical variant's rows and model in a run that has one.
CATEGORICAL = "categorical"


class _Run:
    def __init__(self, loaded: Any, data: Path, config: EvalConfig, evaluator: Any,
                 progress: Callable[[str], Any] | None, parts: "_Parts | None" = None, workers: Any = None,
                 categorical: Any = None) -> None:
        from simdiff.evaluation.t2m_dataset import CaptionedMotions

        self.parts = parts
        self.cfg = config
        self.loaded = loaded
        self.categorical = categorical
        self.workers = workers
        self.gen = Generator(loaded, config.guidance, config.chunk, workers=workers,
                             variants=None if categorical is None else {CATEGORICAL: categorical})
        self.ev = evaluator
        self.test = CaptionedMotions(data, config.split)
        self.progress = progress or (lambda msg: None)
        self.simdiff_alpha = loaded.default_alpha if loaded.has_adapters else None
        n_max = max(config.samples, config.ddpm_samples, config.physdiff_samples, config.sweep_samples)
        self.draws = [self._draws(r, n_max if r == 0 else config.samples) for r in range(config.replications)]

    def _draws(self, rep: int, n: int) -> list[Any]:
        return evaluation_draws(self.test, self.cfg.seed, rep, n)

    def _rows(self, specs: Sequence[RowSpec]) -> list[Row]:
        """Measure table rows together: every row's chunks and tracked-rate projections are jobs of one
        :class:`~simdiff.evaluation.schedule.Schedule`, so no worker waits for one row to end before the next
        starts (the same results as one row at a time: each job is a pure function of its inputs). A PhysDiff
        row goes on from the chains of the backbone row with the same draws. Each row is kept in the parts
        folder twice: once sampled (its metrics, and the motions its tracked rate needs) and once done; on
        resume a done row is taken as it is and a sampled one only runs its tracked-rate projections."""
        rows: list[Row | None] = [self.parts.get(s.part) if self.parts is not None else None for s in specs]
        for s, row in zip(specs, rows):
            if row is not None:
                self.progress(f"table: {s.label}: measured earlier, kept")
        todo = [i for i, row in enumerate(rows) if row is None]
        if not todo:
            return rows  # type: ignore[return-value]
        cfg, gen = self.cfg, self.gen
        schedule = gen.schedule()
        feats: dict[int, list[Any]] = {i: [None] * specs[i].reps for i in todo}
        chunk_results: dict[int, list[ChunkResult]] = {i: [] for i in todo}
        sets: list[list[Chunk]] = []
        owners: list[tuple[int, int, list[np.ndarray]]] = []  # per set: row, replication, positions per chunk
        earlier: dict[int, _Sampled] = {}
        for i in todo:
            s = specs[i]
            if self.parts is not None and (done := self.parts.get(s.part + " sampled")) is not None:
                self.progress(f"table: {s.label}: sampled earlier, kept")
                earlier[i] = done
                continue
            for r in range(s.reps):
                draws = self.draws[r][: s.n]
                if s.method == "ground truth":
                    feats[i][r] = [d.motion for d in draws]
                    continue
                chunks, where = gen.set_chunks([d.caption.text for d in draws], [d.length for d in draws],
                                               s.sampler, s.alpha, seed=cfg.seed * 100 + r,
                                               physdiff=cfg.projection_mode if s.physdiff else None,
                                               variant=s.variant)
                sets.append(chunks)
                owners.append((i, r, where))
        sets_left = {i: sum(o[0] == i for o in owners) for i in todo}

        def finish(i: int, m: _Sampled, verdicts: list[bool | None]) -> None:
            s = specs[i]
            notes = [] if s.n >= tm.R_PRECISION_BATCH else [f"text metrics need {tm.R_PRECISION_BATCH} samples, "
                                                            f"got {s.n}"]
            if s.physdiff:
                notes.append(f"{m.refused} of {m.projections} projections refused by the simulator (the model's "
                             "x0 kept there)")
            row = Row(s.method, s.sampler, s.alpha, s.n, s.reps, _summaries(m.text), m.physics, *rate_of(verdicts),
                      m.wall_s, "; ".join(notes), s.variant)
            rows[i] = row
            if self.parts is not None:
                self.parts.put(s.part, row)
            self.progress(f"table: {s.label}: done")

        def track(i: int, m: _Sampled) -> None:
            """Row ``i``'s tracked-rate projections into the schedule (the row is done when they are)."""
            verdicts: list[Any] = [None] * len(m.tried)
            left = [len(m.tried)]

            def verdict(k: int, v: bool | None) -> None:
                verdicts[k] = v
                left[0] -= 1
                if left[0] == 0:
                    finish(i, m, verdicts)

            for k, j in enumerate(m.tried):
                schedule.add(("track", (j, cfg.projection_mode, 0)), (TRACK_PRIORITY, float(len(j))),
                             functools.partial(verdict, k))
            if not m.tried:
                finish(i, m, [])

        def sampled(i: int) -> None:
            """Row ``i`` has all its samples: its metrics here, kept, then its tracked rate."""
            s = specs[i]
            per_rep, joints = [], []
            for r in range(s.reps):
                draws = self.draws[r][: s.n]
                real = [d.motion for d in self._draws(1000 + r, s.n)] if s.method == "ground truth" else None
                if s.n >= tm.R_PRECISION_BATCH:  # ground truth: against an independent draw of the same split
                    per_rep.append(text_metrics(self.ev, draws, feats[i][r], np.random.default_rng([cfg.seed, r, 7]),
                                                real))
                joints.append(joints_of(feats[i][r]))
            results = chunk_results[i]
            m = _Sampled(per_rep, pooled_physics([j for rep in joints for j in rep]),
                         joints[0][: cfg.tracked_samples] if s.track else [],
                         round(sum(r.wall_s for r in results), 2), sum(r.projections for r in results),
                         sum(r.refused for r in results))
            if self.parts is not None:
                self.parts.put(s.part + " sampled", m)
            self.progress(f"table: {s.label}: sampled")
            track(i, m)

        def set_done(x: int, results: list[ChunkResult]) -> None:
            i, r, where = owners[x]
            feats[i][r] = gen.in_input_order(where, results)
            chunk_results[i] += results
            sets_left[i] -= 1
            if sets_left[i] == 0:
                sampled(i)

        self.progress(f"table: {len(todo)} rows, {sum(map(len, sets))} chunks, in {gen.slots} process(es)")
        for i in todo:
            if i in earlier:
                track(i, earlier[i])
            elif sets_left[i] == 0:  # ground truth: nothing to sample
                sampled(i)
        gen.sample_sets(sets, schedule=schedule, on_set=set_done)
        schedule.run()
        return rows  # type: ignore[return-value]

    def table1(self) -> list[Row]:
        cfg = self.cfg
        specs = [RowSpec("ground truth", None, None, cfg.samples, cfg.replications)]
        for sampler in cfg.samplers:
            n, reps = (cfg.samples, cfg.replications) if sampler == "ddim50" else (cfg.ddpm_samples, 1)
            specs.append(RowSpec("backbone", sampler, 0.0, n, reps))
            specs.append(RowSpec("physdiff", sampler, 0.0, cfg.physdiff_samples, 1, physdiff=True))
            if self.simdiff_alpha is not None:
                specs.append(RowSpec("simdiff", sampler, self.simdiff_alpha, n, reps))
            if self.categorical is not None:  # the same draws and noise as every other row of this sampler
                specs.append(RowSpec("simdiff", sampler, self.categorical.default_alpha, n, reps,
                                     variant=CATEGORICAL))
        return self._rows(specs)

    def table2(self) -> list[Row]:
        if self.simdiff_alpha is None:
            return []
        n = self.cfg.sweep_samples
        return self._rows([RowSpec("backbone", "ddim50", 0.0, n, 1, track=False)]
                          + [RowSpec("simdiff", "ddim50", a, n, 1, track=False) for a in self.cfg.alphas])

    # ---------------------------------------------------------------------------------- environment response
    def _response_chunk(self, prompt: str, gravity: float, wind: Sequence[float]) -> Chunk:
        """One sample per response seed; the same noise for every (gravity, wind) of the same prompt."""
        frames = round(self.cfg.response_seconds * 20)
        n = self.cfg.response_seeds
        return Chunk((prompt,) * n, (frames,) * n, "ddim50", float(self.simdiff_alpha or 0.0), self.cfg.seed + 17,
                     float(gravity), (float(wind[0]), float(wind[1])))

    def _response_batches(self) -> dict[Chunk, list[np.ndarray]]:
        """The joints of every setting the response section reads, sampled in one go (in the workers if any)."""
        cfg = self.cfg
        calm = (0.0, 0.0)
        settings = [(p, g, calm) for p in cfg.jump_prompts for g in cfg.gravities]
        for p in cfg.wind_prompts:
            settings += [(p, EARTH, calm)] + [(p, EARTH, (w, 0.0) if axis == "x" else (0.0, w))
                                              for axis in ("x", "y") for w in cfg.winds]
        g, wind = UNSEEN
        settings += [(p, gg, ww) for p in cfg.jump_prompts[:1] for gg, ww in
                     ((EARTH, calm), (EARTH, wind), (g, wind), (g, calm))]
        chunks = list(dict.fromkeys(self._response_chunk(*s) for s in settings))  # a setting read twice: once
        self.progress(f"response: sampling {len(chunks)} settings x {cfg.response_seeds} seeds")
        return {c: joints_of(r.features) for c, r in zip(chunks, self.gen.run_chunks(chunks))}

    def response(self) -> dict[str, Any]:
        if self.simdiff_alpha is None:
            return {"skipped": "the model has no adapters: gravity and wind are not inputs"}
        if self.loaded.checkpoint.model.adapter_config.sim_encoder != "continuous":
            return {"skipped": "a categorical (binary setting) model: its one class is 'tracked under Earth', "
                               "gravity and wind are not inputs"}
        batches = self._response_batches()

        def batch(prompt: str, gravity: float, wind: Sequence[float]) -> list[np.ndarray]:
            return batches[self._response_chunk(prompt, gravity, wind)]

        cfg = self.cfg
        out: dict[str, Any] = {"alpha": self.simdiff_alpha, "seeds": cfg.response_seeds, "gravity": {}, "wind": {},
                               "unseen": {}}
        for prompt in cfg.jump_prompts:
            apex, flight = [], []
            for g in cfg.gravities:
                joints = batch(prompt, g, (0.0, 0.0))
                apex.append([er.pelvis_apex(j) for j in joints])
                flight.append([er.flight_time(j) for j in joints])
            apex_arr = np.asarray(apex)  # (gravities, seeds)
            abs_g = np.abs(cfg.gravities)
            rhos = [er.spearman_rho(abs_g, apex_arr[:, s]) for s in range(apex_arr.shape[1])]
            out["gravity"][prompt] = {"gravities": list(cfg.gravities), "apex": apex, "flight": flight,
                                      "rho_per_seed": rhos,
                                      "rho_of_mean": er.spearman_rho(abs_g, apex_arr.mean(axis=1))}
        for prompt in cfg.wind_prompts:
            calm = batch(prompt, EARTH, (0.0, 0.0))
            per_axis = {}
            for axis in ("x", "y"):
                drifts = []
                for w in cfg.winds:
                    wind = (w, 0.0) if axis == "x" else (0.0, w)
                    joints = batch(prompt, EARTH, wind)
                    # projected on +axis (not on the wind's own direction) so the plot shows the sign
                    drifts.append([er.wind_drift(j, c, (1.0, 0.0) if axis == "x" else (0.0, 1.0))
                                   for j, c in zip(joints, calm)])
                per_axis[axis] = {"winds": list(cfg.winds), "drift": drifts}
            strongest = max(abs(w) for w in cfg.winds)
            along = [d * np.sign(w) for axis in per_axis.values() for w, ds in zip(axis["winds"], axis["drift"])
                     if abs(w) == strongest for d in ds]
            out["wind"][prompt] = {**per_axis, "strongest": strongest, "sign_agreement": er.sign_agreement(along),
                                   "samples_at_strongest": len(along)}
        g, wind = UNSEEN
        for prompt in cfg.jump_prompts[:1]:
            # A 2 x 2 design: each effect is read with the other factor held fixed (the gravity effect at the
            # same wind, the wind effect at the same gravity), as the drift alone was before.
            earth = batch(prompt, EARTH, (0.0, 0.0))
            earth_wind = batch(prompt, EARTH, wind)
            combo = batch(prompt, g, wind)
            moon = batch(prompt, g, (0.0, 0.0))
            apex_gain = [er.pelvis_apex(c) - er.pelvis_apex(e) for c, e in zip(combo, earth_wind)]
            drift = [er.wind_drift(c, m, wind) for c, m in zip(combo, moon)]
            out["unseen"] = {"prompt": prompt, "gravity": g, "wind": list(wind), "apex_gain": apex_gain,
                             "apex_gain_vs_calm_earth": [er.pelvis_apex(c) - er.pelvis_apex(e)
                                                         for c, e in zip(combo, earth)],
                             "drift_along_wind": drift,
                             "both_effects": float(np.mean([a > 0 and d > 0 for a, d in zip(apex_gain, drift)])),
                             "trajectories": {"earth": [j[:, 0].tolist() for j in earth[:3]],
                                              "combo": [j[:, 0].tolist() for j in combo[:3]]}}
        return out

    # ---------------------------------------------------------------------------------- timing
    def timing(self) -> dict[str, Any]:
        """Seconds per sample at batch 1, every method in each repeat (order rotated), medians over repeats; every
        method here, on the same ``timing_threads`` cores (torch for the networks, MuJoCo for the projections)."""
        from simdiff.evaluation.parallel import usable_cores

        threads = self.cfg.timing_threads or usable_cores()
        before = torch.get_num_threads()
        torch.set_num_threads(threads)
        try:
            return self._timing(Generator(self.loaded, self.cfg.guidance, self.cfg.chunk, physics_threads=threads))
        finally:
            torch.set_num_threads(before)

    def _timing(self, gen: Generator) -> dict[str, Any]:
        cfg = self.cfg
        frames = round(cfg.timing_seconds * 20)
        k = cfg.timing_ddpm_steps
        alpha = self.simdiff_alpha
        runs: dict[str, list[float]] = {}
        projections: list[float] = []
        # The text encoder loads on first use, and with workers this process has not used it yet: load it now, or
        # the first method timed pays for it (with one repeat, --quick, that decided the ddim50 ratio).
        self.loaded.text_encoder.encode([TIMING_PROMPT])
        methods: list[tuple[str, str, float | None, bool]] = [("backbone", "ddim50", 0.0, False),
                                                              ("physdiff", "ddim50", 0.0, True),
                                                              ("backbone", f"ddpm:{k}", 0.0, False)]
        if alpha is not None:
            methods += [("simdiff", "ddim50", alpha, False), ("simdiff", f"ddpm:{k}", alpha, False)]
        for rep in range(cfg.timing_repeats):
            self.progress(f"timing: repeat {rep + 1}/{cfg.timing_repeats}")
            for m in methods[rep % len(methods):] + methods[: rep % len(methods)]:
                name, sampler, a, phys = m
                _, wall, proj = gen.run_chunk([TIMING_PROMPT], [frames], sampler, a, cfg.seed + rep,
                                              physdiff=cfg.projection_mode if phys else None)
                runs.setdefault(f"{name} {sampler}", []).append(wall)
                if phys:
                    projections.append(proj)
        med = {key: float(np.median(v)) for key, v in runs.items()}
        proj = float(np.median(projections))
        per_sample = {"ddim50": {"backbone": med["backbone ddim50"], "physdiff": med["physdiff ddim50"]},
                      "ddpm1000": {"backbone": med[f"backbone ddpm:{k}"] * 1000 / k}}
        # PhysDiff at ddpm1000 = the backbone's 1000 steps + its 4 projections (measured in the ddim50 runs).
        per_sample["ddpm1000"]["physdiff"] = per_sample["ddpm1000"]["backbone"] + proj
        if alpha is not None:
            per_sample["ddim50"]["simdiff"] = med["simdiff ddim50"]
            per_sample["ddpm1000"]["simdiff"] = med[f"simdiff ddpm:{k}"] * 1000 / k
        ratios = {}
        for sampler, t in per_sample.items():
            ratios[sampler] = {"physdiff/backbone": t["physdiff"] / t["backbone"]}
            if "simdiff" in t:
                ratios[sampler]["physdiff/simdiff"] = t["physdiff"] / t["simdiff"]
                ratios[sampler]["simdiff/backbone"] = t["simdiff"] / t["backbone"]
        return {"frames": frames, "prompt": TIMING_PROMPT, "repeats": cfg.timing_repeats, "ddpm_steps_timed": k,
                "projection_mode": cfg.projection_mode, "projection_s_per_sample": proj,
                "projections_refused": gen.skipped_projections, "raw_s": runs, "per_sample_s": per_sample,
                "ratios": ratios, "torch_threads": torch.get_num_threads(), "physics_threads": gen.physics_threads}


def first_sample_seconds(model: Any) -> float:
    """Wall seconds of a fresh Python process that imports simdiff and makes one 6 s ddim50 sample."""
    import subprocess
    import sys

    code = ("import sys, simdiff; simdiff.generate('a person jumps forward.', seconds=6.0, "
            "model=None if sys.argv[1] == '' else sys.argv[1])")
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", code, "" if model is None else str(model)], check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - start


def run_evaluation(model: Any = None, data: str | Path = "datasets/library", config: EvalConfig | None = None,
                   evaluator: Any = None, progress: Callable[[str], Any] | None = None,
                   parts: str | Path | None = None, resume: bool = False, workers: int = 1,
                   categorical: Any = None) -> EvalResults:
    """Run every measurement of the report for ``model`` (name, path or LoadedModel; None = bundled default).

    ``categorical``: a categorical (binary-setting) variant (name, path or LoadedModel) whose SimDiff rows go into
    Table 1 beside the model's, on the same draws and noise (the paper's Table 1 SimDiff is that setting). Only
    Table 1: it has no environment input to sweep or respond, and its network times as the model's does.

    ``workers``: processes to sample and project in (:mod:`.parallel`; each with this process's torch thread
    count); 1 does everything here. The results do not depend on it; the timing section always runs here, alone.

    ``parts``: a folder where each finished row and section is kept as it completes; with ``resume`` the parts
    already there (of the same configuration, model and data) are taken instead of measured again. The timing
    section is one part: its ratios are always measured side by side in one go.
    """
    _check_workers(workers)
    config = config or EvalConfig.full()
    loaded = _loaded(model)
    variant = None
    if categorical is not None:
        variant = _loaded(categorical)
        _check_categorical(loaded, variant)
    _check_data(data)
    if evaluator is None:
        from simdiff.evaluation.evaluator import load_evaluator

        evaluator = load_evaluator()
    store = None
    if parts is not None:
        fingerprint = {"config": dataclasses.asdict(config), "model": loaded.name, "meta": loaded.checkpoint.meta,
                       "data": str(data), "guidance": loaded.default_guidance if config.guidance is None else config.guidance}
        if variant is not None:  # only then: a one-model run's parts keep the fingerprint they always had
            fingerprint["categorical"] = {"model": variant.name, "meta": variant.checkpoint.meta}
        store = _Parts(Path(parts), fingerprint, resume)
    with _pool(loaded, config, workers, None if variant is None else {CATEGORICAL: variant}) as pool:
        results = _evaluate(loaded, model, Path(data), config, evaluator, progress, store, pool, variant)
    results.machine["workers"] = workers
    return results


def measure_response(model: Any = None, data: str | Path = "datasets/library", config: EvalConfig | None = None,
                     progress: Callable[[str], Any] | None = None, workers: int = 1) -> dict[str, Any]:
    """The report's environment-response section alone: pelvis apex against gravity, drift against wind, the
    unseen combination. The same prompts, seeds and noise as :func:`run_evaluation` with the same ``config``,
    so the numbers equal that report's; about a minute at full sizes with two workers, against the report's
    hour, for comparing adapter checkpoints (``examples/recipes/compare_response.py``)."""
    _check_workers(workers)
    _check_data(data)
    config = config or EvalConfig.full()
    loaded = _loaded(model)
    with _pool(loaded, config, workers) as pool:
        # The response reads no text-motion metric, so no evaluator is loaded.
        return _Run(loaded, Path(data), config, None, progress, workers=pool).response()


def _loaded(model: Any) -> Any:
    """A LoadedModel as it is, anything else (name, path, None) through ``load_model``."""
    from simdiff.generation import LoadedModel, load_model

    return model if isinstance(model, LoadedModel) else load_model(model)


def _check_data(data: str | Path) -> None:
    """The evaluation's dataset folder exists; the default one, the built-in library, is made by one command."""
    if not Path(data).is_dir():
        raise DatasetError(f"data: no such dataset folder {str(data)!r}; make the built-in library with "
                           f"`simdiff-dataset library --out {data}` (about a minute), or pass a HumanML3D-format "
                           f"folder (simdiff-eval --data)")


def _check_workers(workers: Any) -> None:
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"workers: expected an integer >= 1, got {workers!r}")


@contextlib.contextmanager
def _pool(loaded: Any, config: EvalConfig, workers: int, variants: dict[str, Any] | None = None) -> Any:
    """Worker processes for ``workers`` > 1 (each with this process's torch threads), closed on exit; None for 1."""
    if workers == 1:
        yield None
        return
    from simdiff.evaluation.parallel import Workers

    with Workers(loaded, config.guidance, config.chunk, workers, torch.get_num_threads(), variants=variants) as pool:
        yield pool


def _check_categorical(loaded: Any, variant: Any) -> None:
    """Refuse a ``categorical`` variant that is not one, or beside a model that already is."""
    def encoder(m: Any) -> str | None:
        return m.checkpoint.model.adapter_config.sim_encoder if m.has_adapters else None

    if encoder(variant) != "categorical":
        raise ConfigError(f"categorical: {variant.name} has "
                          f"{'no adapters' if encoder(variant) is None else encoder(variant) + ' adapters'}; "
                          "expected a categorical (binary-setting) model such as simdiff-small-binary")
    if encoder(loaded) == "categorical":
        raise ConfigError(f"categorical: the evaluated model {loaded.name} is itself categorical; its SimDiff rows "
                          "are that setting already")


def _model_info(loaded: Any) -> dict[str, Any]:
    ckpt = loaded.checkpoint
    return {"name": loaded.name, "kind": ckpt.kind, "has_adapters": loaded.has_adapters,
            "default_alpha": loaded.default_alpha, "default_guidance": loaded.default_guidance,
            "provisional": loaded.provisional, "backbone": ckpt.config.backbone.to_dict(),
            "adapters": ckpt.config.adapters.to_dict() if ckpt.config.adapters else None,
            "meta": ckpt.meta}


def _evaluate(loaded: Any, model: Any, data: Path, config: EvalConfig, evaluator: Any,
              progress: Callable[[str], Any] | None, store: "_Parts | None", pool: Any,
              categorical: Any = None) -> EvalResults:
    from simdiff.generation import LoadedModel

    run = _Run(loaded, data, config, evaluator, progress, store, pool, categorical)
    walls: dict[str, float] = {}

    def timed(name: str, fn: Callable[[], Any]) -> Any:
        if store is not None and (done := store.get(f"section {name}")) is not None:
            value, walls[name] = done
            log.info("%s measured earlier, kept", name)
            return value
        start = time.perf_counter()
        value = fn()
        walls[name] = round(time.perf_counter() - start, 1)
        log.info("%s done in %.1f s", name, walls[name])
        if store is not None:
            store.put(f"section {name}", (value, walls[name]))
        return value

    table1 = timed("table1", run.table1)
    table2 = timed("table2", run.table2)
    response = timed("response", run.response)
    timing = timed("timing", run.timing)
    if config.first_sample and not isinstance(model, LoadedModel):
        timing["first_sample_s"] = timed("first sample", lambda: first_sample_seconds(model))
    data_info = {"root": str(data), "split": config.split, "entries": len(run.test),
                 "evaluator": getattr(evaluator, "source", "bundled")}
    machine = {"platform": platform.platform(), "python": platform.python_version(), "torch": torch.__version__,
               "threads": torch.get_num_threads(), "gpu": torch.cuda.is_available(), "cpu": host.describe()}
    return EvalResults(config, _model_info(loaded), data_info, table1, table2, response, timing, walls, machine,
                       None if categorical is None else _model_info(categorical))
