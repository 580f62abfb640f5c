"""A list scheduler: jobs run a few at a time, the ready job of highest priority next.

The evaluation's work is many independent jobs of very different sizes (a 1000-step chunk of draws, a PhysDiff
chunk with 32 physics projections, one 7 s projection for the tracked rate), some of which become ready only when
another finishes (a PhysDiff chunk goes on from a plain chunk's chain; a row's tracked projections need its
samples). Keeping exactly ``slots`` jobs in flight and choosing the next one here, rather than queueing everything
in the process pool, lets a job that becomes ready late still run before the small ones, so the workers stay busy
to the end and the last jobs to finish are short ones (largest first, on a critical-path-first order the caller
gives as priorities).
"""
from __future__ import annotations

import concurrent.futures
import heapq
import itertools
from typing import Any, Callable


class Schedule:
    """``submit(job) -> Future`` runs one job (in worker processes, or here and already done); :meth:`add` queues
    a job with a priority (higher first; ties in the order added) and a ``done(result)`` callback, which may add
    more jobs; :meth:`run` returns when every job, including those added on the way, has finished. Callbacks run
    in this thread, one at a time, in the order their jobs were started."""

    def __init__(self, submit: Callable[[Any], concurrent.futures.Future], slots: int) -> None:
        if slots < 1:
            raise ValueError(f"slots: expected >= 1, got {slots}")
        self._submit = submit
        self.slots = slots
        self._ready: list[tuple[tuple[float, ...], int, Any, Callable[[Any], None]]] = []
        self._order = itertools.count()

    def add(self, job: Any, priority: tuple[float, ...], done: Callable[[Any], None]) -> None:
        heapq.heappush(self._ready, (tuple(-p for p in priority), next(self._order), job, done))

    def __len__(self) -> int:
        return len(self._ready)

    def run(self) -> None:
        running: dict[concurrent.futures.Future, tuple[int, Callable[[Any], None]]] = {}
        started = itertools.count()
        while self._ready or running:
            while self._ready and len(running) < self.slots:
                _, _, job, done = heapq.heappop(self._ready)
                running[self._submit(job)] = (next(started), done)
            finished, _ = concurrent.futures.wait(running, return_when=concurrent.futures.FIRST_COMPLETED)
            for future in sorted(finished, key=lambda f: running[f][0]):
                _, done = running.pop(future)
                done(future.result())  # a job's exception stops the run here
