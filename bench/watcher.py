"""``python -m bench watcher``: the hot folder's pickup latency, throughput and idle cost, on real daemons.

Everything runs the production ``simdiff-watch`` (``python -m watcher.cli``) as a subprocess on a temporary folder:

- pickup latency: a request renamed into incoming/ -> the daemon's claim (the file leaves incoming/), one request
  at a time on an idle daemon, under inotify and under polling;
- jobs per hour for a typical request (6 s, ddim50, USD + BVH + NPZ), verification off and on, plus the
  per-stage timings the result files report; verification off is also run with OpenMP spin-waiting, side by side;
- the idle daemon's CPU (share of one core over ``--idle`` seconds, model loaded) and resident memory.

Options: --jobs N (per throughput run, default 3), --pickups N (default 20), --idle S (default 10),
--model NAME and --models DIR (default: the bundled model), --no-verify-run (skip the verify-on run).
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TYPICAL = {"prompt": "a person walks forward and jumps", "seconds": 6, "sampler": "ddim50",
           "formats": ["usd", "bvh", "npz"]}
CLK_TCK = os.sysconf("SC_CLK_TCK")


class Daemon:
    def __init__(self, root: Path, *args: str, env: dict[str, str] | None = None):
        self.root = root
        self.log = open(root.parent / f"{root.name}.log", "wb")
        env = {**os.environ, "PYTHONPATH": str(REPO), **(env or {})}
        self.proc = subprocess.Popen([sys.executable, "-m", "watcher.cli", "--dir", str(root), *args],
                                     stdout=self.log, stderr=subprocess.STDOUT, env=env, cwd=REPO)
        _wait(lambda: (root / "incoming").is_dir(), 60, "daemon start")
        time.sleep(0.5)

    def cpu_seconds(self) -> float:
        fields = Path(f"/proc/{self.proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / CLK_TCK

    def rss_mib(self) -> float:
        for line in Path(f"/proc/{self.proc.pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
        return float("nan")

    def stop(self) -> None:
        self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(60)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        self.log.close()


def _wait(pred, timeout: float, what: str, every: float = 0.001):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = pred()
        if value:
            return value
        time.sleep(every)
    raise TimeoutError(f"benchmark timed out waiting for {what}")


def _drop(root: Path, job_id: str, request: dict) -> float:
    tmp = root / "incoming" / f".{job_id}.json.tmp"
    tmp.write_text(json.dumps(request))
    final = root / "incoming" / f"{job_id}.json"
    t = time.perf_counter()
    os.rename(tmp, final)
    return t


def _result(root: Path, job_id: str) -> dict | None:
    path = root / "done" / job_id / "result.json"
    if path.exists():
        return json.loads(path.read_text())
    if (root / "failed" / f"{job_id}.error.json").exists():
        raise RuntimeError(f"job {job_id} failed: {(root / 'failed' / f'{job_id}.error.json').read_text()}")
    return None


def pickup(tmp: Path, poll: bool, n: int, daemon_args: list[str], model: dict) -> list[float]:
    """Seconds from the rename into incoming/ to the claim, for ``n`` small requests dropped one at a time."""
    root = tmp / ("pickup-poll" if poll else "pickup-inotify")
    d = Daemon(root, *daemon_args, *(["--poll"] if poll else []))
    request = {"prompt": "a person walks", "frames": 20, "sampler": "ddim:2", "verify": False, "formats": ["bvh"],
               **model}
    latencies = []
    try:
        for i in range(n):
            t0 = _drop(root, f"p{i}", request)
            _wait(lambda: not (root / "incoming" / f"p{i}.json").exists(), 30, "the claim")
            latencies.append(time.perf_counter() - t0)
            _wait(lambda: _result(root, f"p{i}"), 300, "the job", every=0.01)
    finally:
        d.stop()
    return latencies


def throughput(tmp: Path, verify: bool, jobs: int, daemon_args: list[str], model: dict, idle_s: float,
               env: dict[str, str] | None = None) -> dict:
    """Jobs per hour for ``jobs`` typical requests dropped at once (after one warm-up job); idle cost first."""
    root = tmp / f"throughput-verify-{'on' if verify else 'off'}{'-' + '-'.join(env.values()) if env else ''}"
    d = Daemon(root, *daemon_args, env=env)
    request = {**TYPICAL, "verify": verify, **model}
    out: dict = {}
    try:
        # One warm-up job (model, text encoder, first-call costs), then the timed batch.
        _drop(root, "warm", request)
        _wait(lambda: _result(root, "warm"), 1800, "the warm-up job", every=0.05)
        if idle_s > 0:
            time.sleep(1.0)
            cpu0, t0 = d.cpu_seconds(), time.perf_counter()
            time.sleep(idle_s)
            out["idle_cpu_pct"] = 100 * (d.cpu_seconds() - cpu0) / (time.perf_counter() - t0)
            out["rss_mib"] = d.rss_mib()
        start = time.perf_counter()
        for i in range(jobs):
            _drop(root, f"j{i}", {**request, "seed": i})
        results = [_wait(lambda i=i: _result(root, f"j{i}"), 3600, f"job j{i}", every=0.05) for i in range(jobs)]
        wall = time.perf_counter() - start
    finally:
        d.stop()
    out["jobs_per_hour"] = 3600 * jobs / wall
    out["job_s"] = wall / jobs
    for key in ("generate_s", "verify_s", "export_s"):
        out[key] = statistics.mean(r["timings"][key] for r in results)
    out["model"] = results[0]["samples"][0]["meta"].get("model")
    return out


def run(argv: list[str]) -> str:
    p = argparse.ArgumentParser(prog="python -m bench watcher")
    p.add_argument("--jobs", type=int, default=3)
    p.add_argument("--pickups", type=int, default=20)
    p.add_argument("--idle", type=float, default=10.0)
    p.add_argument("--model", default=None)
    p.add_argument("--models", type=Path, default=None)
    p.add_argument("--no-verify-run", dest="verify_run", action="store_false")
    args = p.parse_args(argv)
    daemon_args = ["--models", str(args.models)] if args.models else []
    model = {"model": args.model} if args.model else {}

    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="simdiff-bench-watch-") as folder:
        tmp = Path(folder)
        lat_i = pickup(tmp, False, args.pickups, [*daemon_args, "--no-warm"], model)
        lat_p = pickup(tmp, True, args.pickups, [*daemon_args, "--no-warm"], model)
        off = throughput(tmp, False, args.jobs, daemon_args, model, args.idle)
        spin = throughput(tmp, False, args.jobs, daemon_args, model, 0, env={"OMP_WAIT_POLICY": "ACTIVE"})
        on = throughput(tmp, True, args.jobs, daemon_args, model, 0) if args.verify_run else None

    def ms(values: list[float]) -> str:
        values = sorted(values)
        return (f"median {1000 * statistics.median(values):.0f} ms, p90 {1000 * values[int(0.9 * (len(values) - 1))]:.0f}"
                f" ms, max {1000 * values[-1]:.0f} ms")

    lines = [
        f"Production `simdiff-watch` subprocesses on a local temporary folder; {os.cpu_count()} CPUs; model "
        f"`{off['model']}`; load average {load_before:.1f} before, {os.getloadavg()[0]:.1f} after (other work on "
        "the machine slows torch a lot: compare runs at similar load). The claim waits for the 0.5 s stability "
        "debounce by design; polling adds up to its 1 s interval.",
        "",
        "| measure | value |",
        "|---|---|",
        f"| pickup latency, inotify ({len(lat_i)} requests, rename -> claim) | {ms(lat_i)} |",
        f"| pickup latency, polling ({len(lat_p)} requests) | {ms(lat_p)} |",
        f"| typical request (6 s, ddim50, USD+BVH+NPZ), verify off | {off['jobs_per_hour']:.0f} jobs/hour "
        f"({off['job_s']:.1f} s/job: generate {off['generate_s']:.1f} s, export {off['export_s']:.1f} s) |",
    ]
    lines.append(f"| same, OpenMP spin-waiting (`OMP_WAIT_POLICY=ACTIVE`; the CLIs default to PASSIVE) | "
                 f"{spin['jobs_per_hour']:.0f} jobs/hour ({spin['job_s']:.1f} s/job: generate {spin['generate_s']:.1f} s)"
                 f"; {spin['job_s'] / off['job_s']:.2f}x the time per job of PASSIVE |")
    if on is not None:
        lines.append(f"| typical request, verify on | {on['jobs_per_hour']:.0f} jobs/hour ({on['job_s']:.1f} s/job: "
                     f"generate {on['generate_s']:.1f} s, verify {on['verify_s']:.1f} s, export {on['export_s']:.1f} s) |")
    lines += [
        f"| idle daemon CPU (model loaded, inotify, {args.idle:.0f} s) | {off['idle_cpu_pct']:.2f} % of one core |",
        f"| idle daemon resident memory (model loaded) | {off['rss_mib']:.0f} MiB |",
    ]
    return "\n".join(lines) + "\n"

