"""The evaluation's worker processes against one process: the same work, side by side, the same results.

``python -m bench eval_workers [--samples 32] [--sampler ddim50] [--workers N] [--tracked 8] [--threads 1]``

With the bundled model on the test split of ``datasets/library`` (the evaluation's first replication of draws):
sample ``--samples`` draws in chunks of 8 (a Table 1 / Table 2 row's sampling) and project the first
``--tracked`` of them under Earth in fast mode (a row's tracked rate), once in this process (``simdiff-eval
--workers 1``) and once in a pool of ``--workers`` spawned processes (default one per core). A chunk's result
is a pure function of its inputs, so the two runs must agree bit for bit; that is checked. Pool start-up (spawn,
imports, a model copy per worker) is timed on its own: a full evaluation pays it once.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from simdiff.evaluation.parallel import Workers, default_processes
from simdiff.evaluation.protocol import EvalConfig, Generator, _Run, joints_of, tracked_rate
from simdiff.generation import load_model


def run(argv: list[str]) -> str:
    p = argparse.ArgumentParser(prog="python -m bench eval_workers")
    p.add_argument("--samples", type=int, default=32)
    p.add_argument("--sampler", default="ddim50")
    p.add_argument("--workers", type=int, default=default_processes(1))
    p.add_argument("--tracked", type=int, default=8)
    p.add_argument("--threads", type=int, default=1, help="torch threads per process")
    p.add_argument("--data", default="datasets/library")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    loaded = load_model()
    draws = _Run(loaded, Path(args.data), EvalConfig.quick(), None, None).draws[0][: args.samples]
    prompts, lengths = [d.caption.text for d in draws], [d.length for d in draws]

    def work(gen: Generator, workers: Workers | None) -> tuple[list[np.ndarray], float, float, float | None]:
        start = time.perf_counter()
        feats, _ = gen.run_set(prompts, lengths, args.sampler, 0.0, seed=0)
        sampled = time.perf_counter()
        rate, _, _ = tracked_rate(joints_of(feats)[: args.tracked], "fast", workers=workers)
        return feats, sampled - start, time.perf_counter() - sampled, rate

    here = work(Generator(loaded), None)
    start = time.perf_counter()
    with Workers(loaded, 2.5, 8, args.workers, args.threads) as pool:
        Generator(loaded, workers=pool).run_set(prompts[:1], [20], "ddim:2", 0.0, seed=0)  # workers up and loaded
        startup = time.perf_counter() - start
        there = work(Generator(loaded, workers=pool), pool)
    same = all(np.array_equal(a, b) for a, b in zip(here[0], there[0])) and here[3] == there[3]
    lines = [f"{args.samples} test draws, {args.sampler}, chunks of 8 (mean length {np.mean(lengths):.0f} frames), "
             f"then the tracked rate of the first {args.tracked} (fast mode); torch {args.threads} thread(s) per "
             "process.", "",
             "| | one process | " + f"{args.workers} worker processes | speed-up |", "|---|---:|---:|---:|",
             f"| sampling (s) | {here[1]:.1f} | {there[1]:.1f} | {here[1] / there[1]:.2f}x |",
             f"| tracked-rate projections (s) | {here[2]:.1f} | {there[2]:.1f} | {here[2] / there[2]:.2f}x |",
             "", f"Pool start-up (once per evaluation): {startup:.1f} s. Same samples and tracked rate bit for bit: "
             f"**{'yes' if same else 'NO'}** (tracked {here[3]} / {there[3]})."]
    return "\n".join(lines)
