"""The evaluation's work spread over worker processes, one model copy each.

Why processes: the evaluation's network is small (d 256, 4 layers), so torch's intra-op threads barely help it
(batch 8: 348 ms per CFG step on one thread, 334 on two, on a 2-core AVX2 CPU), while two single-threaded
processes each run at one thread's full speed. Physics projections do scale on rollout threads (a 6 s walk,
fast mode: 7.6 s on one, 4.7 s on two), so each worker projects on twice its share of the cores: when both
workers project at once the threads share the cores (on 2 cores 7.2 s each, against 6.4-7.3 s with one thread
each), and when only one does (the last job of a table) it also gets its idle neighbour's share. The work is
independent jobs (chunks of draws, single projections; :class:`~simdiff.evaluation.schedule.Schedule` picks the
order), each a pure function of its inputs, so where a job runs never changes its result: a run with workers
equals one without, bit for bit, when the torch thread count per process is the same (text embeddings included: :mod:`simdiff.text` encodes one prompt at a time for this).

Workers start by ``spawn`` (a fork of a process that already ran OpenMP or MuJoCo threads may hang) and receive
the loaded checkpoint itself, so a checkpoint with stats given at load time travels as loaded.
"""
from __future__ import annotations

import concurrent.futures
import multiprocessing
import os
from typing import Any

_GENERATOR: Any = None  # the worker's own Generator, built once by _start


def _start(name: str, checkpoint: Any, text_encoder_path: str | None, tokenizer_path: str | None,
           guidance: float | None, chunk: int, torch_threads: int, physics_threads: int,
           variants: dict[str, tuple[Any, ...]]) -> None:
    import torch  # already in: unpickling the checkpoint imported it (OMP settings come from the parent's env)

    from simdiff.evaluation.protocol import Generator
    from simdiff.generation import LoadedModel

    global _GENERATOR
    torch.set_num_threads(torch_threads)
    _GENERATOR = Generator(LoadedModel(name, checkpoint, text_encoder_path, tokenizer_path), guidance, chunk,
                           physics_threads=physics_threads,
                           variants={key: LoadedModel(*args) for key, args in variants.items()})


def _run(job: tuple[str, tuple[Any, ...]]) -> Any:
    return _GENERATOR.run_job(job)


def usable_cores() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def default_processes(torch_threads: int = 1) -> int:
    """One process per ``torch_threads`` usable cores (at least 1)."""
    return max(1, usable_cores() // max(1, torch_threads))


class Workers:
    """``processes`` worker processes, each with a :class:`~simdiff.evaluation.protocol.Generator` over the same
    loaded model (and ``variants``, other loaded models by name; ``torch_threads`` torch threads each; physics
    rollouts on twice a worker's share of the cores) that runs the jobs :meth:`submit` hands it. A context
    manager; :meth:`close` stops them."""

    def __init__(self, loaded: Any, guidance: float | None, chunk: int, processes: int, torch_threads: int = 1,
                 variants: dict[str, Any] | None = None) -> None:
        self.processes = processes
        self.physics_threads = min(usable_cores(), -(-2 * usable_cores() // processes))
        self._pool = concurrent.futures.ProcessPoolExecutor(
            processes, mp_context=multiprocessing.get_context("spawn"), initializer=_start,
            initargs=(loaded.name, loaded.checkpoint, loaded.text_encoder_path, loaded.tokenizer_path, guidance,
                      chunk, torch_threads, self.physics_threads,
                      {key: (m.name, m.checkpoint, m.text_encoder_path, m.tokenizer_path)
                       for key, m in (variants or {}).items()}))

    def submit(self, job: tuple[str, tuple[Any, ...]]) -> concurrent.futures.Future:
        """Start :meth:`~simdiff.evaluation.protocol.Generator.run_job` of ``job`` in a worker."""
        return self._pool.submit(_run, job)

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> "Workers":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
