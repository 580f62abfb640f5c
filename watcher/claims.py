"""Claims: who runs which job, made safe against races, crashes and other hosts by atomic renames.

A claim is a folder ``processing/<id>@<token>/`` holding ``request.json`` (the request moved out of incoming/),
``claim.json`` (attempts, the tokens of every claimant so far; its mtime is the heartbeat), ``status.json`` and
``out/`` (the outputs being written). The token ``<host>.<pid>.<start>`` names the claimant: a host id, a pid and
that process's start time (so a reused pid is not mistaken for the claimant).

Every transition is one ``rename`` (exactly one of several racing daemons wins it):

    claim     incoming/<id>.json           -> processing/<id>@<token>/request.json
    take over processing/<id>@<old>/       -> processing/<id>@<new>/      (a dead or stale claimant)
    commit    processing/<id>@<token>/out/ -> done/<id>/                  (result.json already inside)
    fail      processing/<id>@<token>/request.json -> failed/<id>.json    (error file moved there first)
    release   processing/<id>@<token>/request.json -> incoming/<id>.json  (clean shutdown)

On NFS a rename whose reply was lost can report ENOENT although it happened; the destination carries our token,
so checking for it tells the two apart.
"""
from __future__ import annotations

import dataclasses
import errno
import json
import logging
import os
import re
import shutil
import socket
import time
from pathlib import Path
from typing import Any

from simdiff.atomic_file import fsync_dir, write_json_atomic
from watcher.layout import Layout

log = logging.getLogger(__name__)

#: A job is run at most this many times; a claimant dying on the last attempt sends it to failed/.
MAX_ATTEMPTS = 3
SEPARATOR = "@"
CLAIM_FILE = "claim.json"
REQUEST_FILE = "request.json"
STATUS_FILE = "status.json"
OUT_DIR = "out"


def _clean_host(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9-]", "-", text).strip("-")[:48] or "host"


def default_host_id() -> str:
    """``$SIMDIFF_HOST_ID``, else this machine's /etc/machine-id (12 hex digits), else its host name."""
    env = os.environ.get("SIMDIFF_HOST_ID")
    if env:
        return _clean_host(env)
    try:
        machine = Path("/etc/machine-id").read_text().strip()
        if machine:
            return _clean_host(machine[:12])
    except OSError:
        pass
    return _clean_host(socket.gethostname())


def process_start(pid: int) -> int | None:
    """Start time of ``pid`` in clock ticks since boot (Linux /proc), or None when it is not running (a zombie
    counts as not running: a supervisor that has not reaped the crashed daemon must not keep its claims alive)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        if not Path("/proc/self/stat").exists():  # no /proc: fall back to "does the pid exist"
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                return None
            except PermissionError:
                return 0
            return 0
        return None
    # The command name (field 2) may hold spaces and parentheses: split after its closing parenthesis.
    fields = stat[stat.rindex(")") + 2:].split()
    if fields[0] in ("Z", "X"):  # field 3, the state: a zombie (dead, not yet reaped by its parent) or dead
        return None
    return int(fields[19])  # field 22 overall: starttime


@dataclasses.dataclass(frozen=True)
class Token:
    """Who holds a claim: host id, pid and that process's start time."""

    host: str
    pid: int
    start: int

    def __str__(self) -> str:
        return f"{self.host}.{self.pid}.{self.start}"

    @classmethod
    def parse(cls, text: str) -> "Token | None":
        parts = text.rsplit(".", 2)
        if len(parts) != 3 or not parts[1].isdigit() or not parts[2].isdigit():
            return None
        return cls(parts[0], int(parts[1]), int(parts[2]))

    @classmethod
    def mine(cls, host_id: str | None = None) -> "Token":
        pid = os.getpid()
        return cls(_clean_host(host_id) if host_id else default_host_id(), pid, process_start(pid) or 0)

    def is_dead(self) -> bool:
        """True when this token's process is certainly gone (only meaningful on its own host)."""
        start = process_start(self.pid)
        return start is None or (start != 0 and self.start != 0 and start != self.start)


@dataclasses.dataclass(frozen=True)
class Claim:
    """One claim folder, ``processing/<job_id>@<token>/``."""

    job_id: str
    token: str
    path: Path

    @property
    def request(self) -> Path:
        return self.path / REQUEST_FILE

    @property
    def info_file(self) -> Path:
        return self.path / CLAIM_FILE

    @property
    def status(self) -> Path:
        return self.path / STATUS_FILE

    @property
    def out(self) -> Path:
        return self.path / OUT_DIR

    def info(self) -> dict[str, Any]:
        """claim.json (attempts, history); an empty dict when it is missing or torn."""
        try:
            return json.loads(self.info_file.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return {}

    def write_info(self, info: dict[str, Any]) -> None:
        write_json_atomic(self.info_file, info)


def claim_name(job_id: str, token: Token | str) -> str:
    return f"{job_id}{SEPARATOR}{token}"


def parse_claim_name(name: str) -> tuple[str, str] | None:
    """``<id>@<token>`` -> (id, token); None for anything else (temporary files, strays)."""
    job_id, sep, token = name.rpartition(SEPARATOR)
    if not sep or not job_id or name.startswith(".") or Token.parse(token) is None:
        return None
    return job_id, token


def list_claims(layout: Layout) -> list[Claim]:
    out = []
    try:
        names = os.listdir(layout.processing)
    except FileNotFoundError:
        return []
    for name in sorted(names):
        parsed = parse_claim_name(name)
        if parsed:
            out.append(Claim(parsed[0], parsed[1], layout.processing / name))
    return out


def _rename(src: Path, dst: Path) -> bool:
    """Rename; True if it happened (also when NFS lost the reply), False if someone else moved ``src`` first."""
    try:
        os.rename(src, dst)
        return True
    except FileNotFoundError:
        return dst.exists() and not src.exists()  # only our rename can have created dst: its name is ours
    except OSError as exc:
        if exc.errno in (errno.ENOTEMPTY, errno.EEXIST):
            return False
        raise


def claim_incoming(layout: Layout, file_name: str, job_id: str, token: Token) -> Claim | None:
    """Claim ``incoming/<file_name>``; None when another daemon claimed it first (or it vanished)."""
    claim = Claim(job_id, str(token), layout.processing / claim_name(job_id, token))
    claim.path.mkdir()
    claim.write_info({"id": job_id, "attempts": 1, "history": [str(token)], "claimed_at": time.time()})
    if _rename(layout.incoming / file_name, claim.request):
        fsync_dir(layout.incoming)
        return claim
    shutil.rmtree(claim.path, ignore_errors=True)
    return None


def take_over(claim: Claim, token: Token) -> Claim | None:
    """Take a dead or stale claim by renaming its folder to our token; None when another daemon won."""
    mine = Claim(claim.job_id, str(token), claim.path.with_name(claim_name(claim.job_id, token)))
    if not _rename(claim.path, mine.path):
        return None
    info = mine.info()
    info.setdefault("id", claim.job_id)
    info["history"] = [*info.get("history", [claim.token]), str(token)]
    info["attempts"] = int(info.get("attempts", 1)) + 1
    info["taken_over_at"] = time.time()
    mine.write_info(info)
    return mine


def heartbeat(claim: Claim) -> bool:
    """Touch claim.json; False when the claim is no longer ours (taken over because we looked dead)."""
    try:
        os.utime(claim.info_file)
        return True
    except FileNotFoundError:
        return False


def heartbeat_signature(claim: Claim) -> int | None:
    """What changes when the claimant is alive: claim.json's mtime (the folder's while claim.json is missing)."""
    for path in (claim.info_file, claim.path):
        try:
            return path.stat().st_mtime_ns
        except FileNotFoundError:
            continue
    return None


def clear_outputs(claim: Claim) -> None:
    """Remove what an earlier attempt left behind, before a retry."""
    shutil.rmtree(claim.out, ignore_errors=True)
    claim.status.unlink(missing_ok=True)


def commit(claim: Claim, layout: Layout, overwrite: bool) -> bool:
    """Move ``out/`` (result.json written last inside it) to ``done/<id>/``; False if done/<id> already exists.

    With ``overwrite`` an existing done/<id> is first moved aside into the claim and removed afterwards.
    Raises ``FileNotFoundError`` when the claim was taken over meanwhile (its folder has another name now).
    """
    target = layout.done_dir(claim.job_id)
    old = claim.path / "replaced"
    if overwrite and target.exists():
        _rename(target, old)
    if not target.exists():  # an older failed submission of this id is superseded: never in done/ and failed/
        for stale in (layout.failed_request(claim.job_id), layout.failed_error(claim.job_id)):
            try:
                stale.unlink()
            except (FileNotFoundError, NotADirectoryError):  # none there (or no failed/ folder to hold one)
                pass
    try:
        os.rename(claim.out, target)
    except OSError as exc:
        if exc.errno in (errno.ENOTEMPTY, errno.EEXIST):
            return False
        if not (exc.errno == errno.ENOENT and _result_claim(target) == claim.token):
            raise  # ENOENT without our result in done/: the claim was taken over meanwhile
        # else NFS lost the reply of our own rename
    fsync_dir(layout.done)
    shutil.rmtree(claim.path, ignore_errors=True)
    return True


def fail(claim: Claim, layout: Layout, error: dict[str, Any]) -> None:
    """Move the request to failed/<id>.json with failed/<id>.error.json beside it, then drop the claim."""
    error_tmp = claim.path / "error.json"
    write_json_atomic(error_tmp, error)
    os.replace(error_tmp, layout.failed_error(claim.job_id))
    if os.path.lexists(claim.request):
        os.replace(claim.request, layout.failed_request(claim.job_id))
    fsync_dir(layout.failed)
    shutil.rmtree(claim.path, ignore_errors=True)


def release(claim: Claim, layout: Layout, file_name: str | None = None) -> bool:
    """Put the request back into incoming/ (clean shutdown); False when a new file of that name is already there."""
    target = layout.incoming / (file_name or f"{claim.job_id}.json")
    try:
        os.link(claim.request, target)  # no-clobber: a newer submission with the same id must not be lost
    except FileExistsError:
        return False
    except OSError as exc:
        if exc.errno not in (errno.EPERM, errno.ENOTSUP, errno.EXDEV, errno.EOPNOTSUPP):
            raise
        if target.exists():  # no hard links on this share: check-then-rename
            return False
        os.rename(claim.request, target)
    else:
        claim.request.unlink()
    fsync_dir(layout.incoming)
    shutil.rmtree(claim.path, ignore_errors=True)
    return True


def _result_claim(done_dir: Path) -> str | None:
    """The claim token recorded in done_dir/result.json, if any."""
    try:
        result = json.loads((done_dir / "result.json").read_text(encoding="utf-8"))
        return result.get("job", {}).get("claim")
    except (OSError, ValueError, AttributeError):
        return None


def committed_by(claim: Claim, layout: Layout) -> bool:
    """True when done/<id>/result.json was written by one of this claim's attempts (crash after the commit)."""
    token = _result_claim(layout.done_dir(claim.job_id))
    return token is not None and token in claim.info().get("history", [claim.token])
