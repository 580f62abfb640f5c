"""Hot-folder test helpers: real daemons as subprocesses, atomic and slow producers, waiting on the filesystem."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Callable

import pytest

from tests.conftest import shared_path

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
CLIP = ("mocap", "joints22", "cmu_02_01_joints22.npy")


def wait_for(predicate: Callable[[], Any], timeout: float, what: str, every: float = 0.05) -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(every)
    raise AssertionError(f"timed out after {timeout:.0f}s waiting for {what}")


def drop(root: Path, name: str, content: Any) -> Path:
    """What a well-behaved producer does: write a dot-temp name, then rename into incoming/."""
    data = content if isinstance(content, bytes) else json.dumps(content).encode()
    tmp = root / "incoming" / f".{name}.tmp"
    tmp.write_bytes(data)
    final = root / "incoming" / name
    os.rename(tmp, final)
    return final


def listing(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir()) if folder.exists() else []


class DaemonProcess:
    """``tests/watcher/mocap_job.py`` (the real simdiff-watch CLI with the mocap job) as a subprocess; with
    ``real=True`` the production ``simdiff-watch`` itself (``simdiff.pipeline.run``)."""

    def __init__(self, root: Path, *args: str, env: dict[str, str] | None = None, log: Path | None = None,
                 real: bool = False, must_live: bool = True):
        self.root = root
        self.log = log or root.parent / f"daemon-{time.monotonic_ns()}.log"
        full_env = {**os.environ, **(env or {})}
        full_env["PYTHONPATH"] = os.pathsep.join([str(REPO), full_env.get("PYTHONPATH", "")])
        self._fh = open(self.log, "wb")
        self.proc = subprocess.Popen(
            [sys.executable, *(["-m", "watcher.cli"] if real else [str(HERE / "mocap_job.py")]), "--dir", str(root),
             *args],
            stdout=self._fh, stderr=subprocess.STDOUT, env=full_env, cwd=REPO)
        wait_for(lambda: "watching" in self.text() or self.proc.poll() is not None, 30, "the daemon to start")
        assert self.proc.poll() is None or (not must_live and "watching" in self.text()), self.text()

    def text(self) -> str:
        return self.log.read_text(errors="replace") if self.log.exists() else ""

    def signal(self, signum: int) -> None:
        self.proc.send_signal(signum)

    def kill9(self) -> None:
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(10)

    def stop(self, timeout: float = 30) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(timeout)
        finally:
            self._fh.close()

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)
        self._fh.close()


@pytest.fixture
def clip_env(tmp_path: Path) -> dict[str, str]:
    """Environment for the mocap job: the real clip and a ledger each run appends one line to."""
    return {"SIMDIFF_TEST_CLIP": str(shared_path(*CLIP)), "SIMDIFF_TEST_LEDGER": str(tmp_path / "ledger.txt")}


@pytest.fixture
def daemons(tmp_path: Path, clip_env: dict[str, str]):
    """Start daemons on ``tmp_path/hot`` with ``start(*args, env=...)``; all are stopped (or killed) at teardown."""
    started: list[DaemonProcess] = []
    root = tmp_path / "hot"

    def start(*args: str, env: dict[str, str] | None = None, real: bool = False,
              must_live: bool = True) -> DaemonProcess:
        d = DaemonProcess(root, *args, env={**clip_env, **(env or {})}, real=real, must_live=must_live)
        started.append(d)
        return d

    start.root = root  # type: ignore[attr-defined]
    yield start
    for d in started:
        d.close()


def ledger(tmp_path: Path) -> list[str]:
    """Job ids in the order the mocap job started running them (one line per run, duplicates included)."""
    path = tmp_path / "ledger.txt"
    return path.read_text().split() if path.exists() else []


@pytest.fixture(scope="session")
def tiny_models(tmp_path_factory) -> Path:
    """A --models folder holding the tiny untrained checkpoint ``tiny-test``."""
    from tests.watcher.tiny_model import write_tiny_model

    return write_tiny_model(tmp_path_factory.mktemp("models"), shared_path("humanml3d"))
