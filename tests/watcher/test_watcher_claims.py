"""Claims on a real filesystem: racing claimants, dead and stale owners, commit, fail and release."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from watcher import claims
from watcher.claims import Token
from watcher.layout import Layout, is_request_name, job_id_of
from watcher.mounts import mount_of, network_fstype


@pytest.fixture
def layout(tmp_path: Path) -> Layout:
    return Layout.create(tmp_path / "hot")


def put(layout: Layout, job_id: str, body: bytes = b'{"prompt": "walk"}') -> None:
    (layout.incoming / f"{job_id}.json").write_bytes(body)


def test_layout_creates_the_four_folders(tmp_path: Path):
    layout = Layout.create(tmp_path / "a" / "b")
    assert sorted(p.name for p in layout.root.iterdir()) == ["done", "failed", "incoming", "processing"]


@pytest.mark.parametrize("name, ok", [
    ("ok1.json", True), ("shot.v2.json", True), (".ok1.json", False), (".ok1.json.tmp", False),
    ("ok1.json.tmp", False), ("ok1.json~", False), ("ok1.json.part", False), ("ok1.txt", False), (".json", False),
    ("README", False), ("ok1.json.crdownload", False),
])
def test_request_names(name, ok):
    assert is_request_name(name) is ok


def test_over_long_ids_are_shortened_deterministically():
    name = "x" * 300 + ".json"
    short = job_id_of(name)
    assert short == job_id_of(name) and len(short.encode()) < 128 and short != "x" * 300
    assert job_id_of("ok1.json") == "ok1"


def test_token_round_trip_and_own_process_alive():
    me = Token.mine("render-07.example.com")
    assert me.host == "render-07-example-com" and me.pid == os.getpid() and me.start > 0
    assert Token.parse(str(me)) == me
    assert not me.is_dead()
    assert Token(me.host, me.pid, me.start + 1).is_dead()  # same pid, other start time: a reused pid


def test_dead_process_is_detected():
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    token = Token("h", child.pid, claims.process_start(child.pid))
    assert not token.is_dead()
    child.kill()
    child.wait()
    assert token.is_dead()


def test_a_killed_daemon_its_parent_has_not_reaped_is_dead():
    """A zombie keeps its /proc entry and start time until its parent waits for it; it holds no claim."""
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    token = Token("h", child.pid, claims.process_start(child.pid))
    child.kill()
    deadline = time.monotonic() + 10
    while Path(f"/proc/{child.pid}/stat").read_text().split(")")[-1].split()[0] != "Z":
        assert time.monotonic() < deadline, "the child never became a zombie"
        time.sleep(0.01)
    try:
        assert token.is_dead()
    finally:
        child.wait()


def test_exactly_one_of_many_racing_claimants_wins(layout: Layout):
    for round_ in range(20):
        put(layout, f"job{round_}")
    tokens = [Token(f"host{i}", 1000 + i, 1) for i in range(8)]
    wins: list[tuple[str, str]] = []
    barrier = threading.Barrier(len(tokens))

    def claimant(token: Token) -> None:
        barrier.wait()
        for round_ in range(20):
            c = claims.claim_incoming(layout, f"job{round_}.json", f"job{round_}", token)
            if c is not None:
                wins.append((c.job_id, c.token))

    threads = [threading.Thread(target=claimant, args=(t,)) for t in tokens]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(j for j, _ in wins) == sorted(f"job{r}" for r in range(20))  # each exactly once
    assert os.listdir(layout.incoming) == []
    held = claims.list_claims(layout)
    assert sorted((c.job_id, c.token) for c in held) == sorted(wins)  # losers left nothing behind
    for c in held:
        assert c.request.read_bytes() == b'{"prompt": "walk"}'
        assert c.info()["attempts"] == 1


def test_take_over_has_one_winner_and_counts_attempts(layout: Layout):
    put(layout, "j")
    dead = claims.claim_incoming(layout, "j.json", "j", Token("gone", 1, 1))
    (dead.out).mkdir()
    (dead.out / "partial.npz").write_bytes(b"half")
    results = []
    barrier = threading.Barrier(4)

    def rescuer(i: int) -> None:
        barrier.wait()
        results.append(claims.take_over(dead, Token(f"r{i}", 10 + i, 1)))

    threads = [threading.Thread(target=rescuer, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    winners = [r for r in results if r is not None]
    assert len(winners) == 1
    mine = winners[0]
    info = mine.info()
    assert info["attempts"] == 2 and info["history"][0] == str(Token("gone", 1, 1))
    assert info["history"][1] == mine.token
    claims.clear_outputs(mine)
    assert not mine.out.exists() and mine.request.exists()
    assert not claims.heartbeat(dead)  # the old owner learns it lost the claim
    assert claims.heartbeat(mine)


def test_commit_moves_outputs_and_never_replaces_a_done_job(layout: Layout):
    token = Token("h", os.getpid(), 1)
    put(layout, "a")
    c = claims.claim_incoming(layout, "a.json", "a", token)
    c.out.mkdir()
    (c.out / "a.npz").write_bytes(b"data")
    (c.out / "result.json").write_text(json.dumps({"job": {"claim": c.token}}))
    assert claims.commit(c, layout, overwrite=False)
    assert sorted(os.listdir(layout.done / "a")) == ["a.npz", "result.json"]
    assert os.listdir(layout.processing) == []
    put(layout, "a", b'{"prompt": "again"}')
    c2 = claims.claim_incoming(layout, "a.json", "a", token)
    c2.out.mkdir()
    (c2.out / "other.npz").write_bytes(b"x")
    assert not claims.commit(c2, layout, overwrite=False)
    assert sorted(os.listdir(layout.done / "a")) == ["a.npz", "result.json"]
    assert claims.commit(c2, layout, overwrite=True)
    assert os.listdir(layout.done / "a") == ["other.npz"]
    assert os.listdir(layout.processing) == []


def test_commit_after_takeover_raises_and_leaves_the_new_owner_alone(layout: Layout):
    put(layout, "a")
    old = claims.claim_incoming(layout, "a.json", "a", Token("slow", 1, 1))
    old.out.mkdir()
    new = claims.take_over(old, Token("fast", 2, 2))
    with pytest.raises(FileNotFoundError):
        claims.commit(old, layout, overwrite=False)
    assert new.path.exists() and not (layout.done / "a").exists()


def test_committed_by_tells_a_crash_after_commit_from_a_duplicate(layout: Layout):
    put(layout, "a")
    c = claims.claim_incoming(layout, "a.json", "a", Token("h", 1, 1))
    (layout.done / "a").mkdir()
    (layout.done / "a" / "result.json").write_text(json.dumps({"job": {"claim": "other.2.2"}}))
    assert not claims.committed_by(c, layout)
    (layout.done / "a" / "result.json").write_text(json.dumps({"job": {"claim": c.token}}))
    assert claims.committed_by(c, layout)


def test_fail_keeps_the_request_byte_for_byte(layout: Layout):
    body = b'{"prompt": "walk",   "gravity": 5}\r\n'
    put(layout, "bad", body)
    c = claims.claim_incoming(layout, "bad.json", "bad", Token("h", 1, 1))
    claims.fail(c, layout, {"stage": "schema", "errors": [{"path": "$.gravity", "message": "too big"}]})
    assert (layout.failed / "bad.json").read_bytes() == body
    assert json.loads((layout.failed / "bad.error.json").read_text())["errors"][0]["path"] == "$.gravity"
    assert os.listdir(layout.processing) == []


def test_release_puts_the_request_back_without_clobbering(layout: Layout):
    put(layout, "r", b"first")
    c = claims.claim_incoming(layout, "r.json", "r", Token("h", 1, 1))
    put(layout, "r", b"newer")
    assert not claims.release(c, layout)
    assert (layout.incoming / "r.json").read_bytes() == b"newer" and c.request.read_bytes() == b"first"
    (layout.incoming / "r.json").unlink()
    assert claims.release(c, layout)
    assert (layout.incoming / "r.json").read_bytes() == b"first" and os.listdir(layout.processing) == []


MOUNTS = """\
/dev/sda1 / ext4 rw,relatime 0 0
server:/export/jobs /mnt/jobs nfs4 rw,vers=4.2 0 0
//nas/share /mnt/nas\\040box cifs rw 0 0
/dev/sdb1 /mnt/jobs/local ext4 rw 0 0
tmpfs /tmp tmpfs rw 0 0
"""


@pytest.mark.parametrize("path, fstype", [
    ("/mnt/jobs/simdiff", "nfs4"), ("/mnt/nas box/hot", "cifs"), ("/mnt/jobs/local/hot", None),
    ("/home/me/hot", None), ("/mnt/jobsx", None), ("/tmp/hot", None),
])
def test_network_mounts_are_detected_from_proc_mounts(path, fstype):
    assert network_fstype(Path(path), MOUNTS) == fstype


def test_real_proc_mounts_is_read(tmp_path: Path):
    found = mount_of(tmp_path)
    if found is None:
        pytest.skip("no /proc/mounts on this system")
    assert os.path.realpath(tmp_path).startswith(found[0])


def test_watcher_and_pipeline_import_without_torch():
    code = ("import sys, watcher.cli, watcher.daemon, watcher.schema, simdiff.pipeline, simdiff.cli.export; "
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('torch', 'simdiff.model') "
            "or m in ('simdiff.generation', 'simdiff.model')); print(bad); sys.exit(1 if bad else 0)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
