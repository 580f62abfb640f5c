"""``simdiff-watch``: run the hot-folder daemon on DIR until SIGINT/SIGTERM."""
from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
from pathlib import Path
from typing import Sequence

from watcher.daemon import Daemon, RunJob, Settings

EPILOG = """\
folders (created when missing):
  DIR/incoming/    drop <id>.json here (write .<id>.json.tmp, then rename it)
  DIR/processing/  running jobs: <id>@<claim>/status.json tells stage and progress
  DIR/done/<id>/   request.json, the outputs, result.json (written last)
  DIR/failed/      <id>.json (your request, unchanged) and <id>.error.json (why)

examples:
  simdiff-watch --dir /jobs/simdiff
  simdiff-watch --dir /mnt/share/simdiff --poll --workers 2 --models /opt/simdiff/models
  printf '{"prompt": "a person jumps forward", "gravity": -1.62}' > /jobs/simdiff/incoming/.jump.json.tmp \\
    && mv /jobs/simdiff/incoming/.jump.json.tmp /jobs/simdiff/incoming/jump.json

See docs/hot-folder.md for the request fields and their defaults.
"""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="simdiff-watch", description="Watch a hot folder and turn every request dropped into it into "
        "USD/BVH/NPZ animation, exactly once.", epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--dir", required=True, type=Path, help="the hot folder (incoming/, processing/, done/, failed/)")
    p.add_argument("--poll", action="store_true", default=None,
                   help="poll instead of inotify (default: automatic, polling on NFS/SMB and other network mounts)")
    p.add_argument("--workers", type=int, default=1, metavar="N", help="jobs run at once (default 1)")
    p.add_argument("--settle", type=float, default=10.0, metavar="S",
                   help="fail a file that is not valid JSON only once unchanged this long (default 10)")
    p.add_argument("--stale", type=float, default=30.0, metavar="S",
                   help="take over another host's claim once its heartbeat stopped this long (default 30)")
    p.add_argument("--models", type=Path, default=None, metavar="DIR",
                   help="extra folder of models a request may name (besides the bundled ones)")
    p.add_argument("--rescan", type=float, default=15.0, metavar="S",
                   help="list incoming/ again this often, whatever the events said (default 15)")
    p.add_argument("--grace", type=float, default=10.0, metavar="S",
                   help="on SIGINT/SIGTERM let running jobs finish this long, then requeue them (default 10)")
    p.add_argument("--host-id", default=None,
                   help="this machine's id in claim tokens (default $SIMDIFF_HOST_ID or /etc/machine-id)")
    p.add_argument("--no-warm", dest="warm", action="store_false",
                   help="do not load the default model at start-up (the first job loads the model it names)")
    p.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    return p


def main(argv: Sequence[str] | None = None, run_job: RunJob | None = None) -> int:
    """Entry point; ``run_job`` replaces ``simdiff.pipeline.run`` (tests and benchmarks inject small real jobs)."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    # Before torch loads: under any CPU contention (other jobs, --workers > 1, MuJoCo beside sampling) OpenMP's
    # spin-waiting made DDIM-50 sampling 5-20x slower on the 2-core machine (1.7 s vs 10-28 s); passive waiting
    # did not (python -m bench watcher compares both). An explicit setting in the environment wins.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    if args.workers < 1:
        print(f"simdiff-watch: --workers must be at least 1, got {args.workers}", file=sys.stderr)
        return 2
    if args.models is not None and not args.models.is_dir():
        print(f"simdiff-watch: --models {args.models} is not a folder", file=sys.stderr)
        return 2
    if run_job is None:
        run_job = _production_job(args.models, args.warm)
    settings = Settings(root=args.dir, workers=args.workers, poll=args.poll, settle=args.settle, stale=args.stale,
                        rescan=args.rescan, grace=args.grace, host_id=args.host_id, models_dir=args.models)
    daemon = Daemon(settings, run_job)
    signals = {"count": 0}

    def on_signal(signum: int, _frame: object) -> None:
        signals["count"] += 1
        logging.getLogger("simdiff.watch").info("%s: %s", signal.Signals(signum).name,
                                                "stopping" if signals["count"] == 1 else "requeueing now")
        daemon.stop(force=signals["count"] > 1)

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    daemon.run()
    return 0


def _production_job(models_dir: Path | None, load_model: bool) -> RunJob:
    """``simdiff.pipeline.run`` behind a warm-up in the background: pickup starts at once, and jobs wait until
    the pipeline's modules are imported (from that one thread) and, unless --no-warm, the model is loaded."""
    from simdiff import pipeline

    ready = threading.Event()

    def warm() -> None:
        try:
            pipeline.warm_up(None, models_dir, load_model=load_model)
        except Exception as exc:  # a missing model fails each job with its own clear error; keep watching
            logging.getLogger("simdiff.watch").warning("warm-up failed: %s", exc)
        finally:
            ready.set()

    threading.Thread(target=warm, name="simdiff-warm-up", daemon=True).start()

    def run_job(request, out_dir, progress):
        ready.wait()
        return pipeline.run(request, out_dir, progress, models_dir=models_dir)

    return run_job


if __name__ == "__main__":
    raise SystemExit(main())
