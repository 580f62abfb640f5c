"""The hot-folder daemon: turns every request dropped into DIR/incoming into done/<id>/ or failed/<id>.*, once.

Threads (the Maildir pattern): the watchdog observer's handler only enqueues hints (a file name, or "rescan");
one dispatcher thread drains them, debounces, claims, validates, fails what cannot run and recovers dead claims;
``workers`` threads run claimed jobs. Events are hints, never the truth: the dispatcher also scans incoming/ at
start-up, on ``EventsLostEvent`` and every ``rescan`` seconds, and only an atomic rename decides who owns a job.

A valid request is claimed only when a worker is free, so several daemons on one folder share the queue instead
of one hoarding it. The job itself is ``run_job(request, out_dir, progress)`` (production: ``simdiff.pipeline.run``),
whose ``progress`` calls are where status.json is refreshed and where shutdown or a lost claim interrupts it.
"""
from __future__ import annotations

import dataclasses
import logging
import os
import queue
import shutil
import stat as stat_mod
import threading
import time
import traceback
from pathlib import Path
from typing import Any, Callable

from watchdog.events import FileSystemEvent, FileSystemEventHandler
from watchdog.observers import Observer
from watchdog.observers.polling import PollingObserver

from simdiff.atomic_file import write_bytes_atomic, write_json_atomic
from simdiff.model_registry import offered_models
from simdiff.pipeline import Progress, Request, write_result
from watcher import claims
from watcher.claims import MAX_ATTEMPTS, Claim, Token
from watcher.layout import (REQUEST_SUFFIX, Layout, id_is_shortened, is_private_name, is_request_name,
                            job_id_of)
from watcher.mounts import network_fstype
from watcher.schema import MAX_REQUEST_BYTES, ParseError, RequestError, parse_json, parse_request, validate

log = logging.getLogger("simdiff.watch")

RunJob = Callable[[Request, Path, Progress], dict[str, Any]]
_RESCAN = object()  # hint: list incoming/ again (events were lost)
#: How long watchdog's inotify emitter may hold events behind a rename out of the watched folder (+ margin).
INOTIFY_MOVE_HOLD_S = 0.6
_STOP = object()
#: Seconds before a request whose claim the filesystem refused (processing/ not writable) is tried again.
CLAIM_RETRY_S = 5.0


@dataclasses.dataclass(frozen=True)
class Settings:
    """How one daemon watches DIR (the CLI flags of ``simdiff-watch``)."""

    root: Path
    workers: int = 1
    poll: bool | None = None  # None: poll only when DIR is on a network filesystem
    settle: float = 10.0  # an unparseable file is failed once unchanged this long
    stale: float = 30.0  # another host's claim is taken over once its heartbeat stopped this long
    stability: float = 0.5  # a parseable file is claimed once unchanged this long
    rescan: float = 15.0
    grace: float = 10.0  # on shutdown, running jobs may finish this long before they are requeued
    poll_interval: float = 1.0
    host_id: str | None = None
    models_dir: Path | None = None  # --models DIR: a request may name its models besides the bundled ones

    def __post_init__(self) -> None:
        if self.workers < 1:
            raise ValueError(f"Settings.workers: expected at least 1, got {self.workers}")
        for name in ("settle", "stale", "stability", "rescan", "grace", "poll_interval"):
            if getattr(self, name) < 0:
                raise ValueError(f"Settings.{name}: expected seconds >= 0, got {getattr(self, name)}")


class Cancelled(Exception):
    """Raised inside a job's progress call when the daemon shuts down: the job is requeued."""


class ClaimLost(Exception):
    """Raised inside a job's progress call when another daemon took the claim over (we looked dead)."""


@dataclasses.dataclass
class _Pending:
    signature: tuple[int, int, int] | None = None
    since: float = 0.0
    valid: bool | None = None  # parsed and schema-valid (needs a worker), False: refuse, None: not parsed yet
    parse_error: str | None = None


class _Hints(FileSystemEventHandler):
    """Watchdog handler: enqueue the names of files appearing in incoming/, nothing else."""

    def __init__(self, hints: "queue.SimpleQueue[Any]"):
        self._hints = hints

    def on_created(self, event: FileSystemEvent) -> None:
        if not event.is_directory:
            self._hints.put(os.path.basename(os.fsdecode(event.src_path)))

    on_modified = on_closed = on_created

    def on_moved(self, event: FileSystemEvent) -> None:
        self._hints.put(os.path.basename(os.fsdecode(event.dest_path)))

    def on_events_lost(self, event: FileSystemEvent) -> None:
        self._hints.put(_RESCAN)


class Daemon:
    """One hot-folder daemon. ``run()`` blocks until ``stop()`` (the CLI calls it from SIGINT/SIGTERM)."""

    def __init__(self, settings: Settings, run_job: RunJob):
        self.settings = settings
        self.layout = Layout.create(settings.root)
        self.token = Token.mine(settings.host_id)
        self._run_job = run_job
        self._hints: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self.handler = _Hints(self._hints)  # what the observer calls; public so a test can feed it events
        self._pending: dict[str, _Pending] = {}
        self._jobs: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._free = threading.Semaphore(settings.workers)
        self._owned: dict[str, Claim] = {}  # claim folder name -> claim, queued or running
        self._lost: set[str] = set()
        self._lock = threading.Lock()
        self._stopping = threading.Event()
        self._cancel = threading.Event()
        self._seen_claims: dict[str, tuple[int | None, float]] = {}
        # Terminal moves that the filesystem refused (failed/ or done/ not writable, a full disk), by claim folder
        # name. The claim stays in processing/ and heartbeated and the dispatcher retries the move, so a passing
        # fault neither kills the daemon nor strands the job until a restart.
        self._deferred: dict[str, _Deferred] = {}
        self._noted: set[str] = set()  # names in incoming/ that are not requests, logged once each
        # watchdog's inotify emitter holds an unmatched IN_MOVED_FROM for 0.5 s to pair it, and every later event
        # waits behind it; our own claim renames are such events, so right after one we list incoming/ ourselves.
        self._blind_until = 0.0
        self.counts = {"done": 0, "failed": 0, "requeued": 0, "taken_over": 0}

    # ---- lifecycle -------------------------------------------------------------------------------------------

    def run(self) -> None:
        s = self.settings
        log.info("watching %s as %s (%d worker(s), settle %gs, stale %gs)", self.layout.root, self.token,
                 s.workers, s.settle, s.stale)
        workers = [threading.Thread(target=self._worker, name=f"simdiff-worker-{i}", daemon=True)
                   for i in range(s.workers)]
        for w in workers:
            w.start()
        try:
            self._scan_claims()  # at once: claims of this host whose process is gone
        except OSError:  # the dispatcher's own scans retry it
            log.exception("cannot list processing/ at start-up")
        observer = self._start_observer()
        try:
            self._dispatch_loop()
        finally:
            observer.stop()
            self._shutdown(workers)
            self._retry_deferred(final=True)
            observer.join(timeout=5)
        log.info("stopped (%s)", ", ".join(f"{k} {v}" for k, v in self.counts.items()))

    def stop(self, force: bool = False) -> None:
        """Stop claiming; running jobs get ``grace`` seconds to finish (none with ``force``), then are requeued."""
        if force:
            self._cancel.set()
        self._stopping.set()
        self._hints.put(_STOP)

    def _start_observer(self) -> Any:
        poll = self.settings.poll
        if poll is None:
            fstype = network_fstype(self.layout.incoming)
            poll = fstype is not None
            if poll:
                log.info("%s is on a network filesystem (%s): polling it", self.layout.incoming, fstype)
        observer = PollingObserver(timeout=self.settings.poll_interval) if poll else Observer()
        observer.schedule(self.handler, str(self.layout.incoming), recursive=False)
        try:
            observer.start()
        except OSError as exc:  # e.g. inotify watch or instance limits reached
            log.warning("cannot watch %s natively (%s): polling instead", self.layout.incoming, exc)
            observer = PollingObserver(timeout=self.settings.poll_interval)
            observer.schedule(self.handler, str(self.layout.incoming), recursive=False)
            observer.start()
        return observer

    def _shutdown(self, workers: list[threading.Thread]) -> None:
        while True:  # claimed but not started: back to incoming at once
            try:
                item = self._jobs.get_nowait()
            except queue.Empty:
                break
            if item is not None:
                self._release(item[0], "shutdown")
                if item[2]:
                    self._free.release()
        for _ in workers:
            self._jobs.put(None)
        deadline = time.monotonic() + (0 if self._cancel.is_set() else self.settings.grace)
        self._join(workers, deadline)
        if any(w.is_alive() for w in workers):
            log.info("requeueing running jobs (grace of %gs over)", self.settings.grace)
            self._cancel.set()  # a job interrupts itself at its next progress call
            self._join(workers, time.monotonic() + 60)

    def _join(self, workers: list[threading.Thread], deadline: float) -> None:
        """Wait for the workers until ``deadline``, still heartbeating so no other daemon takes their jobs."""
        while any(w.is_alive() for w in workers) and time.monotonic() < deadline:
            self._beat()
            for w in workers:
                w.join(timeout=max(0.0, min(0.5, deadline - time.monotonic())))

    # ---- the dispatcher --------------------------------------------------------------------------------------

    def _dispatch_loop(self) -> None:
        s = self.settings
        beat_every = max(0.2, min(s.stale / 6, 5.0))
        claims_every = max(0.2, min(s.stale / 3, s.rescan))
        now = time.monotonic()
        due = {"beat": now + beat_every, "claims": now + claims_every, "rescan": now}  # incoming/ at once
        every = {"beat": beat_every, "claims": claims_every, "rescan": s.rescan}
        while not self._stopping.is_set():
            try:
                self._dispatch_once(due, every)
            except OSError:  # e.g. processing/ not writable: the queue on disk is intact, so log and go on
                log.exception("filesystem error in the dispatcher; going on in 1 s")
                self._stopping.wait(1.0)

    def _dispatch_once(self, due: dict[str, float], every: dict[str, float]) -> None:
        """One pass: the periodic duties that are due, the pending files, deferred moves, then wait for hints."""
        now = time.monotonic()
        for duty, run in (("beat", self._beat), ("claims", self._scan_claims), ("rescan", self._scan_incoming)):
            if now >= due[duty]:
                run()
                due[duty] = now + every[duty]
        if now < self._blind_until:
            self._scan_incoming()
        self._evaluate_pending()
        self._retry_deferred()
        with self._lock:
            retries = [d.due for d in self._deferred.values()]
        busy = self._pending or now < self._blind_until
        timeout = 0.1 if busy else max(0.0, min(*due.values(), *retries) - time.monotonic())
        self._drain_hints(timeout)

    def _drain_hints(self, timeout: float) -> None:
        try:
            hint = self._hints.get(timeout=timeout)
        except queue.Empty:
            return
        while True:
            if hint is _RESCAN:
                log.info("file events were lost: rescanning %s", self.layout.incoming)
                self._scan_incoming()
            elif isinstance(hint, str) and is_request_name(hint):
                self._pending.setdefault(hint, _Pending())
            elif isinstance(hint, str):
                self._note_ignored(hint)
            try:
                hint = self._hints.get_nowait()
            except queue.Empty:
                return

    def _scan_incoming(self) -> None:
        try:
            names = sorted(os.listdir(self.layout.incoming))
        except FileNotFoundError:
            self.layout.incoming.mkdir(parents=True, exist_ok=True)
            return
        for name in names:
            if is_request_name(name):
                self._pending.setdefault(name, _Pending())
            else:
                self._note_ignored(name)
        self._noted &= set(names)

    def _note_ignored(self, name: str) -> None:
        """Say once why a visible file is left alone (a producer writing ``job.JSON`` would otherwise wait
        forever); dotfiles and temporary names are a producer's own business and stay silent."""
        if name in self._noted or is_private_name(name):
            return
        self._noted.add(name)
        hint = " (the suffix is lower-case .json)" if name.lower().endswith(REQUEST_SUFFIX) else ""
        log.warning("incoming/%s is left alone: requests are files named <id>%s%s", name, REQUEST_SUFFIX, hint)

    def _evaluate_pending(self) -> None:
        now = time.monotonic()
        for name, p in list(self._pending.items()):
            if self._stopping.is_set():
                return
            if p.valid and not self._has_free_worker():
                continue  # stays ready; looked at again when a worker frees up
            path = self.layout.incoming / name
            try:
                st = os.lstat(path)
            except FileNotFoundError:
                del self._pending[name]  # claimed by another daemon, or withdrawn
                continue
            if not stat_mod.S_ISREG(st.st_mode):
                self._refuse_special(name, st)
                continue
            signature = (st.st_size, st.st_mtime_ns, st.st_ino)
            if signature != p.signature:
                self._pending[name] = _Pending(signature, now)
                continue
            age = now - p.since
            if age < self.settings.stability:
                continue
            if p.valid is None and p.parse_error is None:
                self._precheck(path, p)
            if p.parse_error is not None and age < self.settings.settle:
                continue  # maybe still being written: a slow writer is never failed
            if p.valid and not self._free.acquire(blocking=False):
                continue
            self._claim(name, holds_worker=bool(p.valid))

    def _has_free_worker(self) -> bool:
        if self._free.acquire(blocking=False):
            self._free.release()
            return True
        return False

    def _precheck(self, path: Path, p: _Pending) -> None:
        """Parse (and validate) a stable file before claiming it; the claimed bytes are checked again."""
        try:
            obj = parse_json(_read_request(path))
        except ParseError as exc:
            p.parse_error = str(exc)
            return
        except OSError as exc:
            p.parse_error = f"cannot read: {exc}"
            return
        p.valid = not validate(obj, self._models())

    def _claim(self, name: str, holds_worker: bool) -> None:
        job_id = job_id_of(name)
        try:
            claim = claims.claim_incoming(self.layout, name, job_id, self.token)
        except FileExistsError:  # this daemon is still running the previous job of that id
            claim = None
        except OSError as exc:  # processing/ refused the rename: the file stays in incoming/, tried again later
            if holds_worker:
                self._free.release()
            pending = self._pending.get(name) or _Pending()
            # looked at again once it has been "stable" for CLAIM_RETRY_S more (not twice a second, logging each)
            self._pending[name] = dataclasses.replace(pending, since=time.monotonic() + CLAIM_RETRY_S)
            log.error("%s: cannot claim it (%s); it stays in incoming/, tried again in %gs", job_id, exc,
                      CLAIM_RETRY_S)
            return
        if claim is None:
            if holds_worker:
                self._free.release()
            if not os.path.lexists(self.layout.incoming / name):
                self._pending.pop(name, None)
            return
        self._pending.pop(name, None)
        self._blind_until = time.monotonic() + INOTIFY_MOVE_HOLD_S
        log.info("%s: claimed", job_id)
        self._admit(claim, name, holds_worker)

    def _admit(self, claim: Claim, file_name: str | None, holds_worker: bool) -> None:
        """Validate the claimed bytes; queue the job for a worker or fail it with every error listed."""
        try:
            request = self._load_claimed(claim, file_name)
            if self.layout.done_dir(claim.job_id).exists() and not request.overwrite:
                raise RequestError(f"job {claim.job_id!r} is already done (done/{claim.job_id}/); set "
                                   '"overwrite": true to run it again', stage="duplicate")
        except RequestError as exc:
            self._fail(claim, exc.stage, exc, errors=exc.errors)
            if holds_worker:
                self._free.release()
            return
        # A file that looked invalid before the claim but is valid now runs too, over this daemon's worker count
        # (never blocking the dispatcher: it keeps the heartbeats going).
        holds_worker = holds_worker or self._free.acquire(blocking=False)
        with self._lock:
            self._owned[claim.path.name] = claim
        self._jobs.put((claim, request, holds_worker))

    def _load_claimed(self, claim: Claim, file_name: str | None) -> Request:
        if file_name is not None and id_is_shortened(file_name):
            raise RequestError(f"file name {file_name!r} is too long for a job id; use at most 128 bytes",
                               stage="name")
        try:
            data = _read_request(claim.request)
        except OSError as exc:
            raise RequestError(f"cannot read the request: {exc}", stage="read") from None
        return parse_request(data, claim.job_id, self._models())

    def _models(self) -> dict[str, Path]:
        """The models a request may name, listed afresh (a model added to --models DIR is accepted at once)."""
        return offered_models(self.settings.models_dir)

    def _refuse_special(self, name: str, st: os.stat_result) -> None:
        """Symlinks, folders, FIFOs... are never read or followed: moved to failed/ as they are."""
        kind = "a symbolic link" if stat_mod.S_ISLNK(st.st_mode) else (
            "a folder" if stat_mod.S_ISDIR(st.st_mode) else "not a regular file")
        job_id = job_id_of(name)
        try:
            claim = claims.claim_incoming(self.layout, name, job_id, self.token)
        except FileExistsError:
            return
        self._pending.pop(name, None)
        self._blind_until = time.monotonic() + INOTIFY_MOVE_HOLD_S
        if claim is not None:
            message = f"incoming/{name} is {kind}; requests must be regular files (links are never followed)"
            self._fail(claim, "read", RequestError(message, stage="read"))

    # ---- claims of others: heartbeats, dead and stale claimants -----------------------------------------------

    def _beat(self) -> None:
        with self._lock:
            owned = list(self._owned.items()) + [(k, d.claim) for k, d in self._deferred.items()]
        for key, claim in owned:
            if not claims.heartbeat(claim):
                log.warning("%s: claim lost (taken over by another daemon); abandoning it", claim.job_id)
                with self._lock:
                    self._lost.add(key)

    def _scan_claims(self) -> None:
        now = time.monotonic()
        seen = set()
        for claim in claims.list_claims(self.layout):
            token = Token.parse(claim.token)
            seen.add(claim.path.name)
            if token is None or claim.token == str(self.token):
                continue
            if token.host == self.token.host:
                stale = token.is_dead()
                why = f"its process {token.pid} on this host is gone"
            else:
                signature = claims.heartbeat_signature(claim)
                last = self._seen_claims.get(claim.path.name)
                if last is None or last[0] != signature:
                    self._seen_claims[claim.path.name] = (signature, now)
                    continue
                stale = now - last[1] >= self.settings.stale
                why = f"no heartbeat from host {token.host} for {now - last[1]:.0f}s"
            if stale and self._free.acquire(blocking=False):
                self._recover(claim, why)
        for name in list(self._seen_claims):
            if name not in seen:
                del self._seen_claims[name]

    def _recover(self, stale_claim: Claim, why: str) -> None:
        claim = claims.take_over(stale_claim, self.token)
        if claim is None:
            self._free.release()
            return
        self.counts["taken_over"] += 1
        attempts = int(claim.info().get("attempts", 2))
        if claims.committed_by(claim, self.layout):
            log.info("%s: claim of a dead daemon was already committed; cleaning up", claim.job_id)
            shutil.rmtree(claim.path, ignore_errors=True)
        elif not os.path.lexists(claim.request):
            log.info("%s: removing an unfinished claim that holds no request", claim.job_id)
            shutil.rmtree(claim.path, ignore_errors=True)
        elif attempts > MAX_ATTEMPTS:
            exc = RuntimeError(f"the daemon running job {claim.job_id!r} died {MAX_ATTEMPTS} times ({why}); "
                               f"giving up after {MAX_ATTEMPTS} attempts")
            self._fail(claim, "crashed", exc, attempts=MAX_ATTEMPTS)
        else:
            log.info("%s: requeued (%s), attempt %d/%d", claim.job_id, why, attempts, MAX_ATTEMPTS)
            claims.clear_outputs(claim)
            self._admit(claim, None, holds_worker=True)
            return
        self._free.release()

    # ---- workers -----------------------------------------------------------------------------------------------

    def _worker(self) -> None:
        while True:
            item = self._jobs.get()
            if item is None:
                return
            claim, request, holds_worker = item
            try:
                self._run_claim(claim, request)
            except Exception:  # never let one job kill a worker thread
                log.exception("%s: internal error while finishing the job", claim.job_id)
            finally:
                with self._lock:
                    self._owned.pop(claim.path.name, None)
                    self._lost.discard(claim.path.name)
                if holds_worker:
                    self._free.release()

    def _run_claim(self, claim: Claim, request: Request) -> None:
        if self._stopping.is_set():
            self._release(claim, "shutdown")
            return
        info = claim.info()
        attempt = int(info.get("attempts", 1))
        claims.clear_outputs(claim)
        claim.out.mkdir()
        write_bytes_atomic(claim.out / claims.REQUEST_FILE, claim.request.read_bytes())
        status = _Status(claim, attempt, self.token)
        status.update("starting", 0, 1, force=True)
        log.info("%s: running (attempt %d/%d)", claim.job_id, attempt, MAX_ATTEMPTS)
        start = time.perf_counter()

        def progress(stage: str, step: int, total: int) -> None:
            if claim.path.name in self._lost:
                raise ClaimLost(claim.job_id)
            if self._cancel.is_set():
                raise Cancelled(claim.job_id)
            status.update(stage, step, total)

        try:
            result = self._run_job(request, claim.out, progress)
        except Cancelled:
            self._release(claim, "shutdown")
            return
        except ClaimLost:
            return
        except Exception as exc:
            self._fail(claim, status.stage, exc, attempts=attempt)
            return
        if claim.path.name in self._lost:
            return
        status.update("commit", 0, 1, force=True)
        result = dict(result)
        result["job"] = {"id": claim.job_id, "claim": claim.token, "attempts": attempt, "host": self.token.host,
                         "pid": self.token.pid, "wall_s": time.perf_counter() - start}
        write_result(claim.out, result)
        outputs = len(result.get("outputs", []))
        self._attempt_move(claim, f"done/{claim.job_id}/",
                           lambda: self._commit(claim, request.overwrite, outputs, time.perf_counter() - start))

    def _commit(self, claim: Claim, overwrite: bool, outputs: int, wall_s: float) -> None:
        try:
            committed = claims.commit(claim, self.layout, overwrite)
        except FileNotFoundError:
            log.warning("%s: claim lost before the commit; another daemon redoes it", claim.job_id)
            return
        if not committed:
            self._fail(claim, "duplicate", RequestError(f"job {claim.job_id!r} was finished by another request "
                                                        "of the same id meanwhile", stage="duplicate"))
            return
        self.counts["done"] += 1
        log.info("%s: done in %.1fs -> done/%s/ (%d output file(s))", claim.job_id, wall_s, claim.job_id, outputs)

    # ---- terminal moves the filesystem refused: retried ---------------------------------------------------------

    def _attempt_move(self, claim: Claim, where: str, move: Callable[[], None], delay: float = 1.0) -> None:
        """Run ``move`` (a commit into done/ or a move into failed/, named by ``where``). On a filesystem error
        keep the claim (still heartbeated) and retry the move from the dispatcher after ``delay`` seconds, the
        delay doubling up to a minute."""
        try:
            move()
        except OSError as exc:
            with self._lock:
                self._deferred[claim.path.name] = _Deferred(claim, where, move, time.monotonic() + delay,
                                                            min(2 * delay, 60.0))
            log.error("%s: cannot move it to %s (%s); it stays in processing/, tried again in %gs",
                      claim.job_id, where, exc, delay)

    def _retry_deferred(self, final: bool = False) -> None:
        """Retry the deferred moves that are due (``final``: all of them, once, before the daemon exits)."""
        now = time.monotonic()
        with self._lock:
            items = [self._deferred.pop(k) for k, d in list(self._deferred.items()) if final or d.due <= now]
        for d in items:
            if not d.claim.path.is_dir():
                log.warning("%s: claim lost (taken over by another daemon) before the move to %s", d.claim.job_id,
                            d.where)
                continue
            log.info("%s: trying the move to %s again", d.claim.job_id, d.where)
            self._attempt_move(d.claim, d.where, d.move, d.delay)
            if final and d.claim.path.name in self._deferred:
                log.warning("%s: left in processing/ (the move to %s still fails); the next start runs it again",
                            d.claim.job_id, d.where)

    # ---- terminal moves ----------------------------------------------------------------------------------------

    def _fail(self, claim: Claim, stage: str, exc: BaseException, *, errors: list | None = None,
              attempts: int | None = None) -> None:
        error = {
            "id": claim.job_id,
            "stage": stage,
            "type": type(exc).__name__,
            "message": str(exc),
            "errors": errors or getattr(exc, "errors", None) or [],
            "traceback": _traceback_tail(exc) if not isinstance(exc, RequestError) else None,
            "attempts": attempts if attempts is not None else int(claim.info().get("attempts", 1)),
            "host": self.token.host,
            "failed_at": time.time(),
        }

        def move() -> None:
            claims.fail(claim, self.layout, error)
            self.counts["failed"] += 1
            log.info("%s: failed (%s): %s -> failed/%s.error.json", claim.job_id, stage, _one_line(str(exc)),
                     claim.job_id)

        self._attempt_move(claim, f"failed/{claim.job_id}.error.json", move)

    def _release(self, claim: Claim, why: str) -> None:
        try:
            released = claims.release(claim, self.layout)
        except OSError as exc:  # incoming/ refused it: the claim stays, and the next start recovers it
            log.error("%s: cannot requeue it to incoming/ (%s); left claimed in processing/", claim.job_id, exc)
            return
        if released:
            self.counts["requeued"] += 1
            log.info("%s: requeued to incoming/ (%s)", claim.job_id, why)
        else:  # a newer file of that id waits in incoming/: leave the claim for recovery after we exit
            log.warning("%s: left claimed (incoming/ already holds a newer file of that id)", claim.job_id)


@dataclasses.dataclass(frozen=True)
class _Deferred:
    """A terminal move to retry: ``move()`` into ``where``, next at ``due`` (monotonic), then ``delay`` later."""

    claim: Claim
    where: str
    move: Callable[[], None]
    due: float
    delay: float


class _Status:
    """status.json of a running job, rewritten atomically (at most every 0.25 s unless the stage changes)."""

    def __init__(self, claim: Claim, attempt: int, token: Token):
        self._claim, self._attempt, self._token = claim, attempt, token
        self._started = time.time()
        self._last = 0.0
        self.stage = "starting"

    def update(self, stage: str, step: int, total: int, force: bool = False) -> None:
        now = time.time()
        if not force and stage == self.stage and step < total and now - self._last < 0.25:
            return
        if stage != self.stage:
            log.info("%s: %s", self._claim.job_id, stage)
        self.stage, self._last = stage, now
        write_json_atomic(self._claim.status, {
            "id": self._claim.job_id, "stage": stage, "step": step, "total": total,
            "attempt": self._attempt, "max_attempts": MAX_ATTEMPTS, "claim": self._claim.token,
            "host": self._token.host, "pid": self._token.pid, "started_at": self._started, "updated_at": now,
            "elapsed_s": round(now - self._started, 3),
        }, durable=False)


def _read_request(path: Path) -> bytes:
    """At most MAX_REQUEST_BYTES + 1 bytes of a regular file, never following a symlink."""
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0))
    try:
        if not stat_mod.S_ISREG(os.fstat(fd).st_mode):
            raise OSError(f"{path.name} is not a regular file")
        chunks, size = [], 0
        while size <= MAX_REQUEST_BYTES:
            chunk = os.read(fd, MAX_REQUEST_BYTES + 1 - size)
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
        return b"".join(chunks)
    finally:
        os.close(fd)


def _traceback_tail(exc: BaseException, lines: int = 12) -> list[str]:
    text = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
    return text.rstrip().splitlines()[-lines:]


def _one_line(text: str, limit: int = 300) -> str:
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 3] + "..."
