"""The daemon in-process (real observers, real files, the mocap job): debouncing, events, refusals, results."""
from __future__ import annotations

import hashlib
import json
import os
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from watchdog.events import EventsLostEvent

from tests.watcher.conftest import drop, ledger, listing, wait_for
from tests.watcher.mocap_job import mocap_job
from watcher.daemon import Daemon, Settings

OBSERVERS = {"inotify": False, "polling": True}


class Running:
    def __init__(self, root: Path, job=mocap_job, **settings):
        settings.setdefault("settle", 1.5)
        settings.setdefault("poll_interval", 0.2)
        self.daemon = Daemon(Settings(root=root, **settings), job)
        self.thread = threading.Thread(target=self.daemon.run, daemon=True)
        self.thread.start()
        self.root = root

    def stop(self) -> None:
        self.daemon.stop()
        self.thread.join(20)
        assert not self.thread.is_alive()


@pytest.fixture
def run_daemon(tmp_path: Path, clip_env, monkeypatch):
    for key, value in clip_env.items():
        monkeypatch.setenv(key, value)
    started: list[Running] = []

    def start(**settings) -> Running:
        r = Running(tmp_path / "hot", **settings)
        started.append(r)
        return r

    yield start
    for r in started:
        if r.thread.is_alive():
            r.stop()


def done(root: Path, job_id: str) -> bool:
    return (root / "done" / job_id / "result.json").exists()


def failed(root: Path, job_id: str) -> dict | None:
    path = root / "failed" / f"{job_id}.error.json"
    return json.loads(path.read_text()) if path.exists() else None


@pytest.mark.parametrize("observer", OBSERVERS)
def test_dropped_request_is_done_with_a_complete_result(run_daemon, observer):
    d = run_daemon(poll=OBSERVERS[observer], rescan=1000)
    body = json.dumps({"prompt": "walk", "frames": 30, "wind": [2, 0], "seed": 3}).encode()
    drop(d.root, "ok1.json", body)  # a moved event (tmp -> final)
    (d.root / "incoming" / "ok2.json").write_text('{"prompt": "walk", "frames": 25}')  # a created event
    wait_for(lambda: done(d.root, "ok1") and done(d.root, "ok2"), 15, "both jobs done")
    out = d.root / "done" / "ok1"
    assert listing(out) == ["ok1.npz", "request.json", "result.json"]
    assert (out / "request.json").read_bytes() == body
    result = json.loads((out / "result.json").read_text())
    entry = result["outputs"][0]
    data = (out / entry["path"]).read_bytes()
    assert entry["bytes"] == len(data) and entry["sha256"] == hashlib.sha256(data).hexdigest()
    assert result["request"]["wind"] == [2.0, 0.0] and result["request"]["frames"] == 30
    assert result["job"]["id"] == "ok1" and result["job"]["attempts"] == 1
    assert np.load(out / "ok1.npz")["joints"].shape == (30, 22, 3)
    wait_for(lambda: listing(d.root / "processing") == [], 5, "the claims to be removed after the commit")
    assert listing(d.root / "incoming") == []
    d.stop()


def test_slow_writer_is_never_failed(run_daemon):
    d = run_daemon(settle=2.0)
    path = d.root / "incoming" / "slow.json"
    text = json.dumps({"prompt": "a person walks slowly", "frames": 20})
    with open(path, "w") as fh:  # in place, in 4 pieces over 3.2 s: each pause outlasts the 0.5 s debounce
        for k in range(4):
            fh.write(text[k * len(text) // 4:(k + 1) * len(text) // 4])
            fh.flush()
            time.sleep(0.8)
    assert failed(d.root, "slow") is None
    wait_for(lambda: done(d.root, "slow"), 10, "the slowly written job")
    assert failed(d.root, "slow") is None


def test_unparseable_file_waits_for_settle_then_fails_with_reason(run_daemon):
    d = run_daemon(settle=1.5)
    start = time.monotonic()
    (d.root / "incoming" / "junk.json").write_bytes(b'{"prompt": "walk", ')
    err = wait_for(lambda: failed(d.root, "junk"), 10, "junk to fail")
    assert time.monotonic() - start >= 1.5
    assert err["stage"] == "parse" and "not valid JSON" in err["message"]
    assert (d.root / "failed" / "junk.json").read_bytes() == b'{"prompt": "walk", '


def test_invalid_request_fails_at_once_with_every_error(run_daemon):
    d = run_daemon(settle=30)
    drop(d.root, "bad.json", {"prompt": "walk", "gravity": 4, "wind": [0], "name": "../escape"})
    err = wait_for(lambda: failed(d.root, "bad"), 5, "bad to fail (no settle wait for parseable files)")
    assert err["stage"] == "schema" and err["type"] == "RequestError"
    assert [e["path"] for e in err["errors"]] == ["$.gravity", "$.name", "$.wind"]
    assert not (d.root.parent / "escape").exists()


def test_events_lost_triggers_a_rescan(run_daemon):
    d = run_daemon(poll=True, poll_interval=1000, rescan=1000)  # neither polling nor rescans would see it
    time.sleep(0.3)
    drop(d.root, "lost.json", {"prompt": "walk", "frames": 20})
    time.sleep(1.0)
    assert not done(d.root, "lost")
    d.daemon.handler.dispatch(EventsLostEvent(str(d.root / "incoming")))
    wait_for(lambda: done(d.root, "lost"), 10, "the job found by the rescan")


def test_periodic_rescan_finds_what_events_missed(run_daemon):
    d = run_daemon(poll=True, poll_interval=1000, rescan=0.5)
    time.sleep(0.3)
    drop(d.root, "missed.json", {"prompt": "walk", "frames": 20})
    wait_for(lambda: done(d.root, "missed"), 10, "the job found by the periodic rescan")


def test_dotfiles_temp_names_and_other_files_are_left_alone(run_daemon, caplog):
    d = run_daemon(settle=0.5)
    names = [".hidden.json", "partial.json.tmp", "copy.json.part", "notes.txt", ".x.json.tmp", "shot.JSON"]
    with caplog.at_level("WARNING", logger="simdiff.watch"):
        for name in names:
            (d.root / "incoming" / name).write_text('{"prompt": "walk"}')
        (d.root / "incoming" / "sub").mkdir()
        drop(d.root, "real.json", {"prompt": "walk", "frames": 20})
        wait_for(lambda: done(d.root, "real"), 10, "the real job")
        time.sleep(1.0)
        d.daemon._scan_incoming()  # a rescan says nothing new
    assert listing(d.root / "incoming") == sorted([*names, "sub"])
    assert listing(d.root / "failed") == []
    said = [r.getMessage() for r in caplog.records if "is left alone" in r.getMessage()]
    # what a producer may have meant as a request is named once each; dotfiles and temporary names stay silent
    assert sorted(m.split()[0] for m in said) == ["incoming/notes.txt", "incoming/shot.JSON", "incoming/sub"]
    assert "lower-case .json" in next(m for m in said if "shot.JSON" in m)


def test_symlinks_fifos_and_folders_are_refused_and_never_followed(run_daemon, tmp_path: Path):
    outside = tmp_path / "outside.json"
    outside.write_text('{"prompt": "walk", "frames": 20}')
    d = run_daemon(settle=0.5)
    os.symlink(outside, d.root / "incoming" / "link.json")
    os.mkfifo(d.root / "incoming" / "pipe.json")  # reading it would block the daemon forever
    (d.root / "incoming" / "folder.json").mkdir()
    for job in ("link", "pipe", "folder"):
        err = wait_for(lambda: failed(d.root, job), 10, f"{job} to be refused")
        assert err["stage"] == "read" and "regular file" in err["message"]
    assert outside.read_text() == '{"prompt": "walk", "frames": 20}'
    assert os.path.islink(d.root / "failed" / "link.json")  # moved as it is, target untouched
    wait_for(lambda: listing(d.root / "processing") == [], 5, "the claims to be dropped")
    assert listing(d.root / "done") == []


def test_huge_and_deeply_nested_files_are_refused(run_daemon):
    d = run_daemon(settle=0.8)
    (d.root / "incoming" / "huge.json").write_bytes(b'{"prompt": "' + b"x" * 5_000_000 + b'"}')
    (d.root / "incoming" / "deep.json").write_bytes(b"[" * 50_000 + b"]" * 50_000)
    (d.root / "incoming" / "nested.json").write_bytes(b'{"prompt": "w", "a": ' + b'{"b": ' * 20 + b"1" + b"}" * 21)
    assert "bytes" in wait_for(lambda: failed(d.root, "huge"), 10, "huge")["message"]
    assert wait_for(lambda: failed(d.root, "deep"), 10, "deep")["stage"] == "parse"
    nested = wait_for(lambda: failed(d.root, "nested"), 10, "nested")
    assert nested["stage"] == "schema" and "'a' was unexpected" in nested["errors"][0]["message"]


def test_done_job_is_refused_as_duplicate_unless_overwrite(run_daemon):
    d = run_daemon()
    drop(d.root, "dup.json", {"prompt": "walk", "frames": 20})
    wait_for(lambda: done(d.root, "dup"), 10, "first run")
    first = (d.root / "done" / "dup" / "result.json").read_bytes()
    drop(d.root, "dup.json", {"prompt": "walk", "frames": 21})
    err = wait_for(lambda: failed(d.root, "dup"), 10, "the duplicate to be refused")
    assert err["stage"] == "duplicate" and "overwrite" in err["message"]
    assert (d.root / "done" / "dup" / "result.json").read_bytes() == first
    drop(d.root, "dup.json", {"prompt": "walk", "frames": 22, "overwrite": True})
    wait_for(lambda: json.loads((d.root / "done" / "dup" / "result.json").read_text())["request"]["frames"] == 22,
             10, "the overwrite")
    assert failed(d.root, "dup") is None  # the stale failure of that id is superseded
    assert listing(d.root / "done") == ["dup"]


def test_job_error_goes_to_failed_with_stage_and_traceback(run_daemon):
    def broken_job(request, out_dir, progress):
        progress("generate", 1, 10)
        (Path(out_dir) / "partial.npz").write_bytes(b"half")
        raise ValueError("sampler exploded at step 1")

    d = run_daemon(job=broken_job)
    drop(d.root, "boom.json", {"prompt": "walk"})
    err = wait_for(lambda: failed(d.root, "boom"), 10, "boom to fail")
    assert (err["stage"], err["type"], err["attempts"]) == ("generate", "ValueError", 1)
    assert "sampler exploded" in err["message"] and any("broken_job" in line for line in err["traceback"])
    wait_for(lambda: listing(d.root / "processing") == [], 5, "the claim to be dropped after the error file")
    assert listing(d.root / "done") == []


def test_status_json_reports_stage_and_progress_while_running(run_daemon, monkeypatch):
    monkeypatch.setenv("SIMDIFF_TEST_STEP_S", "0.3")
    d = run_daemon()
    drop(d.root, "slowjob.json", {"prompt": "walk", "frames": 20})

    def status():
        for claim in (d.root / "processing").glob("slowjob@*/status.json"):
            try:
                s = json.loads(claim.read_text())  # never torn: it is replaced atomically
            except FileNotFoundError:
                return None
            return s if s["stage"] == "generate" and s["step"] >= 3 else None
        return None

    s = wait_for(status, 10, "a status.json in the middle of sampling")
    assert s["total"] == 10 and s["attempt"] == 1 and s["id"] == "slowjob"
    wait_for(lambda: done(d.root, "slowjob"), 15, "the job")
    wait_for(lambda: listing(d.root / "processing") == [], 5, "the claim to be removed after the commit")


@pytest.mark.slow
def test_several_workers_run_jobs_at_once(run_daemon, monkeypatch):
    monkeypatch.setenv("SIMDIFF_TEST_STEP_S", "0.1")
    d = run_daemon(workers=3)
    for i in range(6):
        drop(d.root, f"w{i}.json", {"prompt": "walk", "frames": 20})

    def sampling_at_once() -> int:
        n = 0
        for path in (d.root / "processing").glob("*/status.json"):
            try:
                n += json.loads(path.read_text())["stage"] == "generate"
            except (FileNotFoundError, ValueError):
                pass
        return n >= 3

    wait_for(sampling_at_once, 20, "three jobs sampling at the same time", every=0.02)
    wait_for(lambda: all(done(d.root, f"w{i}") for i in range(6)), 30, "six jobs")
    # a result is published before its claim is dropped (claims.commit): wait for the claims, as above
    wait_for(lambda: listing(d.root / "processing") == [], 5, "the claims to be removed after the commits")


def _dead_token(host: str):
    import subprocess
    import sys

    from watcher.claims import Token, process_start

    child = subprocess.Popen([sys.executable, "-c", "pass"])
    start = process_start(child.pid) or 1
    child.wait()
    return Token(host, child.pid, start)


def test_crash_after_commit_is_cleaned_up_not_rerun(run_daemon, tmp_path: Path):
    from watcher import claims
    from watcher.claims import Token
    from watcher.layout import Layout

    layout = Layout.create(tmp_path / "hot")
    dead = _dead_token(Token.mine().host)  # this host, process gone: recovered at start-up
    (layout.incoming / "late.json").write_text('{"prompt": "walk"}')
    claim = claims.claim_incoming(layout, "late.json", "late", dead)
    (layout.incoming / "stray.json").write_text('{"prompt": "walk"}')
    stray = claims.claim_incoming(layout, "stray.json", "stray", _dead_token(Token.mine().host))
    stray.request.unlink()  # died between creating its claim and moving the request in
    (layout.done / "late").mkdir()
    (layout.done / "late" / "result.json").write_text(json.dumps({"job": {"claim": claim.token}}))
    d = run_daemon()
    wait_for(lambda: listing(d.root / "processing") == [], 10, "both dead claims to be cleaned up")
    assert ledger(tmp_path) == []  # nothing ran again
    assert listing(d.root / "done") == ["late"] and listing(d.root / "failed") == []


def test_unknown_model_is_refused_when_accepted_and_user_models_are_accepted(run_daemon, tmp_path: Path):
    """The model a request names is checked against the bundled models and --models DIR before it is queued: an
    unknown name fails at once (stage schema, the request kept byte for byte), as other invalid requests do."""
    models = tmp_path / "models"
    (models / "user-model").mkdir(parents=True)
    (models / "user-model" / "model.pt").write_bytes(b"a user's checkpoint (only its existence matters here)")
    (models / "half-copied").mkdir()  # a folder without model.pt offers no model
    ran: list[str] = []

    def job(request, out_dir, progress):
        ran.append(request.name)
        return mocap_job(request, out_dir, progress)

    d = run_daemon(job=job, settle=30, models_dir=models)
    body = json.dumps({"prompt": "walk", "frames": 20, "model": "nope"}).encode()
    drop(d.root, "unknown.json", body)
    drop(d.root, "half.json", {"prompt": "walk", "frames": 20, "model": "half-copied"})
    drop(d.root, "user.json", {"prompt": "walk", "frames": 20, "model": "user-model"})
    drop(d.root, "plain.json", {"prompt": "walk", "frames": 20})
    err = wait_for(lambda: failed(d.root, "unknown"), 5, "the unknown model to be refused (no settle wait)")
    assert (err["stage"], err["type"]) == ("schema", "RequestError")
    [e] = err["errors"]
    assert e["path"] == "$.model" and "'nope'" in e["message"]
    assert "user-model" in e["message"] and "simdiff-small" in e["message"] and "half-copied" not in e["message"]
    assert (d.root / "failed" / "unknown.json").read_bytes() == body
    assert failed(d.root, "half")["errors"][0]["path"] == "$.model"
    wait_for(lambda: done(d.root, "user") and done(d.root, "plain"), 15, "the valid jobs done")
    assert sorted(ran) == ["plain", "user"]  # the refused ones never reached the job
    (models / "half-copied" / "model.pt").write_bytes(b"copy finished")
    drop(d.root, "half.json", {"prompt": "walk", "frames": 20, "model": "half-copied"})
    wait_for(lambda: done(d.root, "half"), 15, "the model added to --models DIR to be accepted")
    # the result is published before the claim is dropped (claims.commit), so the claim may outlive it briefly
    wait_for(lambda: listing(d.root / "processing") == [], 5, "the claim to be removed after the commit")
    assert failed(d.root, "half") is None


def _block(folder: Path) -> Path:
    """Make ``folder`` refuse every move into it, as a folder without write permission or a full disk would: a
    regular file takes its place (root ignores permissions, a file refuses everyone). Returns where it went."""
    aside = folder.with_name(folder.name + ".aside")
    folder.rename(aside)
    folder.write_text("in the way")
    return aside


def _unblock(folder: Path, aside: Path) -> None:
    folder.unlink()
    aside.rename(folder)


def test_an_unwritable_failed_folder_delays_the_failure_and_never_stops_the_daemon(run_daemon):
    d = run_daemon()
    aside = _block(d.root / "failed")
    drop(d.root, "bad.json", {"prompt": "walk", "gravity": 4})
    wait_for(lambda: listing(d.root / "processing") != [], 5, "bad to be claimed")
    time.sleep(1.5)  # a move into failed/ was refused, and retried
    assert d.thread.is_alive() and listing(d.root / "processing") != []
    drop(d.root, "good.json", {"prompt": "walk"})  # the queue goes on meanwhile
    wait_for(lambda: done(d.root, "good"), 30, "good to be done while failed/ refuses moves")
    _unblock(d.root / "failed", aside)
    err = wait_for(lambda: failed(d.root, "bad"), 10, "bad to reach failed/ once it is writable again")
    assert err["stage"] == "schema" and [e["path"] for e in err["errors"]] == ["$.gravity"]
    wait_for(lambda: listing(d.root / "processing") == [], 5, "the claim to be dropped")


def test_a_refused_commit_keeps_the_outputs_and_lands_them_once_done_is_writable(run_daemon, tmp_path: Path):
    d = run_daemon()
    aside = _block(d.root / "done")
    drop(d.root, "walk.json", {"prompt": "walk"})
    claim = wait_for(lambda: next((p for p in (d.root / "processing").iterdir() if (p / "out" / "result.json")
                                   .exists()), None), 30, "the job to finish into its claim")
    time.sleep(1.5)  # the commit was refused, and retried
    assert d.thread.is_alive() and claim.is_dir() and failed(d.root, "walk") is None
    _unblock(d.root / "done", aside)
    wait_for(lambda: done(d.root, "walk"), 10, "the outputs to land in done/ once it is writable again")
    assert ledger(tmp_path) == ["walk"]  # committed as it was, not run again
    wait_for(lambda: listing(d.root / "processing") == [], 5, "the claim to be dropped")


def test_a_shutdown_stops_a_running_verification_and_requeues_the_job(run_daemon):
    """The real verification stage (MuJoCo replaying a 9.2 s mocap hop, 10-20 s of wall) is interrupted at its
    next replan, not after it: the job is back in incoming/ within the grace period."""
    from simdiff import Motion, pipeline
    from tests.conftest import shared_path

    def verifying_job(request, out_dir, progress):
        hop = np.load(shared_path("mocap", "joints22", "cmu_131_03_joints22.npy")).astype(np.float32)
        return pipeline.deliver(request, [Motion(hop, text=request.prompt, seed=request.seed)], out_dir, progress)

    d = run_daemon(job=verifying_job, grace=0.5)
    drop(d.root, "hop.json", {"prompt": "a person hops", "formats": ["npz"]})
    wait_for(lambda: any(json.loads(p.read_text()).get("stage") == "verify" and json.loads(p.read_text())["step"] > 0
                         for p in (d.root / "processing").glob("*/status.json")), 60, "the verification to run")
    start = time.monotonic()
    d.stop()
    assert time.monotonic() - start < 4
    assert listing(d.root / "incoming") == ["hop.json"] and listing(d.root / "processing") == []
    assert listing(d.root / "done") == []


def test_a_refused_claim_leaves_the_request_in_incoming_until_processing_takes_it(run_daemon, monkeypatch):
    import watcher.daemon as daemon_module

    monkeypatch.setattr(daemon_module, "CLAIM_RETRY_S", 0.5)
    d = run_daemon()
    aside = _block(d.root / "processing")
    drop(d.root, "walk.json", {"prompt": "walk"})
    time.sleep(2.0)  # claims refused, and retried
    assert d.thread.is_alive() and listing(d.root / "incoming") == ["walk.json"]
    _unblock(d.root / "processing", aside)
    wait_for(lambda: done(d.root, "walk"), 30, "walk to be done once processing/ takes claims again")
