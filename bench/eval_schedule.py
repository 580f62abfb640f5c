"""Table rows measured one at a time against all rows in one schedule: the same work, side by side, the same rows.

``python -m bench eval_schedule [--samples 32] [--physdiff 8] [--tracked 8] [--sampler ddim50] [--workers N]``

With the bundled model on the test split of ``datasets/library``: Table 1's rows (ground truth, backbone, PhysDiff,
SimDiff) at these sizes, one replication, in one pool of ``--workers`` spawned processes, measured twice: row after
row, each row's chunks and then its tracked-rate projections (how ``simdiff-eval`` ran until 2026-12-17: a
worker idles while the other finishes a row's last job), and as one :class:`simdiff.evaluation.schedule.Schedule`
of every row's jobs (how it runs now). Each job is a pure function of its inputs, so the rows must be equal,
apart from their measured seconds; that is checked.
"""
from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import torch

from simdiff.evaluation.evaluator import load_evaluator
from simdiff.evaluation.parallel import Workers, default_processes
from simdiff.evaluation.protocol import EvalConfig, Generator, RowSpec, _Run
from simdiff.generation import load_model


def run(argv: list[str]) -> str:
    p = argparse.ArgumentParser(prog="python -m bench eval_schedule")
    p.add_argument("--samples", type=int, default=32, help="draws per backbone / SimDiff row (a multiple of 32)")
    p.add_argument("--physdiff", type=int, default=8, help="draws of the PhysDiff row")
    p.add_argument("--tracked", type=int, default=8)
    p.add_argument("--sampler", default="ddim50", choices=("ddim50", "ddpm1000"))
    p.add_argument("--workers", type=int, default=default_processes(1))
    p.add_argument("--data", default="datasets/library")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    loaded = load_model()
    config = EvalConfig.full(samples=args.samples, replications=1, samplers=(args.sampler,),
                             ddpm_samples=args.samples, physdiff_samples=args.physdiff,
                             tracked_samples=args.tracked)
    n = args.samples
    specs = [RowSpec("ground truth", None, None, n, 1), RowSpec("backbone", args.sampler, 0.0, n, 1),
             RowSpec("physdiff", args.sampler, 0.0, args.physdiff, 1, physdiff=True),
             RowSpec("simdiff", args.sampler, loaded.default_alpha, n, 1)]
    evaluator = load_evaluator()
    with Workers(loaded, config.guidance, config.chunk, args.workers, 1) as pool:
        Generator(loaded, workers=pool).run_set(["a person walks."], [20], "ddim:2", 0.0, seed=0)  # workers up
        table = _Run(loaded, Path(args.data), config, evaluator, None, workers=pool)
        start = time.perf_counter()
        one_by_one = [row for spec in specs for row in table._rows([spec])]
        sequential = time.perf_counter() - start
        start = time.perf_counter()
        together = table._rows(specs)
        scheduled = time.perf_counter() - start
    same = all(dataclasses.replace(a, wall_s=0.0) == dataclasses.replace(b, wall_s=0.0)
               for a, b in zip(one_by_one, together))
    busy = sum(r.wall_s for r in together)
    lines = [f"Table 1 rows at {args.sampler}: ground truth, backbone and SimDiff ({n} draws each), PhysDiff "
             f"({args.physdiff} draws, fast projections), the tracked rate of each row's first {args.tracked}; "
             f"{args.workers} worker processes, 1 torch thread each, one pool for both runs.", "",
             "| | rows one at a time | one schedule | speed-up |", "|---|---:|---:|---:|",
             f"| wall (s) | {sequential:.1f} | {scheduled:.1f} | {sequential / scheduled:.2f}x |", "",
             f"Chunks' own sampling seconds (both runs alike): {busy:.0f} s, i.e. {busy / args.workers:.0f} s of "
             f"wall on {args.workers} workers before any tracked-rate projection. Same rows: "
             f"**{'yes' if same else 'NO'}**."]
    return "\n".join(lines)
