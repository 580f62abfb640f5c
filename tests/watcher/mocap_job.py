"""A small real job for testing the folder machinery without the model: it exports a real mocap clip.

``mocap_job(request, out_dir, progress)`` has ``simdiff.pipeline.run``'s signature. It loads a real 22-joint clip
(``$SIMDIFF_TEST_CLIP``), cuts ``request.frames`` frames starting at ``request.seed`` (wrapping), applies the
request's wind as a drift, and writes ``<name>.npz`` with numpy, reporting ``steps`` progress calls as a sampler
would (each taking ``$SIMDIFF_TEST_STEP_S`` seconds, so a test can kill the daemon mid-job). Every run appends
the job's name to ``$SIMDIFF_TEST_LEDGER`` (the exactly-once oracle); the prompt "crash" kills the whole daemon
with SIGKILL halfway through (a poison request).

Run as a script it is the daemon (``simdiff-watch``'s CLI) with this job injected: tests start it as a real
subprocess, send it real signals and kill -9 it.
"""
from __future__ import annotations

import os
import signal
import sys
import time
from pathlib import Path

import numpy as np

from simdiff.pipeline import file_digest, versions

STEPS = 10


def mocap_job(request, out_dir: Path, progress) -> dict:
    clip = np.load(os.environ["SIMDIFF_TEST_CLIP"]).astype(np.float32)
    step_s = float(os.environ.get("SIMDIFF_TEST_STEP_S", "0"))
    ledger = os.environ.get("SIMDIFF_TEST_LEDGER")
    if ledger:
        with open(ledger, "a") as fh:  # O_APPEND: lines from several daemons never interleave
            fh.write(request.name + "\n")
    for step in range(STEPS):
        progress("generate", step, STEPS)
        if request.prompt == "crash" and step == STEPS // 2:
            os.kill(os.getpid(), signal.SIGKILL)
        time.sleep(step_s)
    progress("generate", STEPS, STEPS)
    idx = (request.seed + np.arange(request.frames)) % clip.shape[0]
    joints = clip[idx].copy()
    t = np.arange(request.frames, dtype=np.float32)[:, None] / 20.0
    joints[..., 0] += 0.01 * request.wind[0] * t
    joints[..., 2] += 0.01 * request.wind[1] * t
    path = Path(out_dir) / f"{request.name}.npz"
    with open(path, "wb") as fh:
        np.savez(fh, joints=joints, text=np.array(request.prompt), gravity=np.float32(request.gravity))
    progress("export", 1, 1)
    return {"status": "done", "request": request.to_dict(),
            "outputs": [{"path": path.name, "format": "npz", **file_digest(path)}],
            "timings": {}, "versions": versions()}


if __name__ == "__main__":
    from watcher.cli import main

    raise SystemExit(main(sys.argv[1:], run_job=mocap_job))
