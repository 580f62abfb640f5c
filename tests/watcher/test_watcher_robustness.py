"""Real ``simdiff-watch`` subprocesses (mocap job injected): crashes, kill -9, signals, several daemons and hosts."""
from __future__ import annotations

import collections
import json
import signal
import time
from pathlib import Path

import pytest

from tests.watcher.conftest import drop, ledger, listing, wait_for


def result(root: Path, job_id: str) -> dict | None:
    path = root / "done" / job_id / "result.json"
    return json.loads(path.read_text()) if path.exists() else None


def idle(root: Path) -> None:
    """Wait for processing/ to empty: a claim folder is removed just after its commit or failure."""
    wait_for(lambda: listing(root / "processing") == [], 10, "processing/ to be empty")


def running_status(root: Path, job_id: str, min_step: int = 1) -> dict | None:
    for path in (root / "processing").glob(f"{job_id}@*/status.json"):
        try:
            s = json.loads(path.read_text())
        except FileNotFoundError:
            return None
        if s["stage"] == "generate" and s["step"] >= min_step:
            return s
    return None


def test_kill9_mid_job_then_restart_completes_once(daemons, tmp_path: Path):
    slow = {"SIMDIFF_TEST_STEP_S": "0.3"}
    d = daemons("--settle", "1", env=slow)
    drop(d.root, "victim.json", {"prompt": "walk", "frames": 30})
    wait_for(lambda: running_status(d.root, "victim", 3), 15, "the job to be mid-sampling")
    d.kill9()
    claim = listing(d.root / "processing")
    assert len(claim) == 1 and claim[0].startswith("victim@")  # claimed, not lost, not done
    assert listing(d.root / "incoming") == [] and listing(d.root / "done") == []
    d2 = daemons("--settle", "1", env={"SIMDIFF_TEST_STEP_S": "0"})
    r = wait_for(lambda: result(d.root, "victim"), 15, "the restarted daemon to finish the job")
    assert r["job"]["attempts"] == 2
    assert listing(d.root / "done") == ["victim"]
    assert listing(d.root / "done" / "victim") == ["request.json", "result.json", "victim.npz"]
    idle(d.root)
    assert listing(d.root / "failed") == []
    assert ledger(tmp_path) == ["victim", "victim"]  # started twice (crash, retry), committed once
    assert "requeued" in d2.text() and "attempt 2/3" in d2.text()
    assert d2.stop() == 0


def test_poison_request_fails_after_three_attempts(daemons, tmp_path: Path):
    for attempt in range(3):
        d = daemons("--settle", "1", must_live=attempt == 0)  # a restart may die on the poison at once
        if attempt == 0:
            drop(d.root, "poison.json", {"prompt": "crash", "frames": 20})
            drop(d.root, "fine.json", {"prompt": "walk", "frames": 20})
        d.proc.wait(20)  # the job SIGKILLs its daemon
        assert d.proc.returncode == -signal.SIGKILL
    d = daemons("--settle", "1")
    err = wait_for(lambda: (d.root / "failed" / "poison.error.json").exists()
                   and json.loads((d.root / "failed" / "poison.error.json").read_text()), 15, "poison to fail")
    assert err["stage"] == "crashed" and err["attempts"] == 3 and "3 attempts" in err["message"]
    assert json.loads((d.root / "failed" / "poison.json").read_text())["prompt"] == "crash"
    wait_for(lambda: result(d.root, "fine"), 15, "the healthy job queued behind it")
    assert ledger(tmp_path).count("poison") == 3
    idle(d.root)


def test_sigterm_requeues_a_running_job_and_exits_cleanly(daemons):
    d = daemons("--settle", "1", "--grace", "0", env={"SIMDIFF_TEST_STEP_S": "0.5"})
    drop(d.root, "long.json", {"prompt": "walk", "frames": 20})
    wait_for(lambda: running_status(d.root, "long", 1), 15, "the job to be running")
    assert d.stop(timeout=20) == 0
    assert listing(d.root / "incoming") == ["long.json"]  # back in the queue, byte for byte
    assert listing(d.root / "processing") == [] and listing(d.root / "done") == []
    assert "requeued to incoming/ (shutdown)" in d.text()
    d2 = daemons("--settle", "1", env={"SIMDIFF_TEST_STEP_S": "0"})
    r = wait_for(lambda: result(d.root, "long"), 15, "the requeued job")
    assert r["job"]["attempts"] == 1  # a clean shutdown is not a failed attempt
    d2.stop()


@pytest.mark.slow
def test_sigint_lets_a_short_job_finish_within_grace(daemons):
    d = daemons("--settle", "1", "--grace", "20", env={"SIMDIFF_TEST_STEP_S": "0.2"})
    drop(d.root, "short.json", {"prompt": "walk", "frames": 20})
    wait_for(lambda: running_status(d.root, "short", 1), 15, "the job to be running")
    d.signal(signal.SIGINT)
    assert d.proc.wait(20) == 0
    assert result(d.root, "short") is not None and listing(d.root / "processing") == []


def test_two_daemons_on_one_folder_run_each_job_exactly_once(daemons, tmp_path: Path):
    env = {"SIMDIFF_TEST_STEP_S": "0.01"}
    a = daemons("--settle", "1", "--workers", "2", "--host-id", "host-a", env=env)
    b = daemons("--settle", "1", "--workers", "2", "--host-id", "host-b", "--poll", env=env)
    ids = [f"job{i:03d}" for i in range(40)]
    for job_id in ids:
        drop(a.root, f"{job_id}.json", {"prompt": "walk", "frames": 20, "seed": len(job_id)})
    wait_for(lambda: len(listing(a.root / "done")) == len(ids), 60, "every job done")
    assert listing(a.root / "done") == ids
    counts = collections.Counter(ledger(tmp_path))
    assert set(counts) == set(ids) and set(counts.values()) == {1}  # each ran once, none twice
    hosts = collections.Counter(result(a.root, j)["job"]["host"] for j in ids)
    assert set(hosts) == {"host-a", "host-b"}, hosts  # both did work: neither hoarded the queue
    assert a.stop() == 0 and b.stop() == 0
    assert listing(a.root / "processing") == [] and listing(a.root / "failed") == []


def test_stale_claim_of_another_host_is_taken_over_after_its_heartbeat_stops(daemons, tmp_path: Path):
    a = daemons("--settle", "1", "--host-id", "host-a", env={"SIMDIFF_TEST_STEP_S": "0.4"})
    drop(a.root, "orphan.json", {"prompt": "walk", "frames": 20})
    wait_for(lambda: running_status(a.root, "orphan", 2), 15, "host-a to be running it")
    a.kill9()
    # host-b cannot see host-a's processes: only the stopped heartbeat tells it the claim is dead.
    start = time.monotonic()
    b = daemons("--settle", "1", "--host-id", "host-b", "--stale", "2")
    r = wait_for(lambda: result(a.root, "orphan"), 20, "host-b to take over and finish")
    assert time.monotonic() - start >= 2.0
    assert r["job"]["host"] == "host-b" and r["job"]["attempts"] == 2
    assert "no heartbeat from host host-a" in b.text()
    idle(a.root)


@pytest.mark.slow
def test_a_live_slow_daemon_keeps_its_claim(daemons, tmp_path: Path):
    a = daemons("--settle", "1", "--host-id", "host-a", "--stale", "2", env={"SIMDIFF_TEST_STEP_S": "0.6"})
    drop(a.root, "steady.json", {"prompt": "walk", "frames": 20})
    wait_for(lambda: running_status(a.root, "steady", 1), 15, "host-a to be running it")
    b = daemons("--settle", "1", "--host-id", "host-b", "--stale", "2")
    r = wait_for(lambda: result(a.root, "steady"), 30, "the job")  # 6 s of work, 2 s stale limit
    assert ledger(tmp_path) == ["steady"]  # heartbeats kept host-b from stealing it
    assert r["job"]["attempts"] == 1 and r["job"]["host"] == "host-a"
    assert "requeued" not in b.text()
