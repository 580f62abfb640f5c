"""``simdiff-export``: run requests without a daemon (the hot folder's code path: ``simdiff.pipeline.run``).

Each job writes ``OUT/<id>/`` exactly like the daemon's ``done/<id>/``: request.json, the outputs, result.json
(written last). Inputs are request files, folders of them, or JSON Lines files; flags build a request from scratch
(``--prompt``) or override fields of every request read.
"""
from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import logging
import os
import re
import shutil
import sys
import time
from pathlib import Path
from typing import Any, Sequence

from simdiff.atomic_file import write_bytes_atomic
from simdiff.cli.arguments import attach_negative_values, seed_value, wind_pair

EPILOG = """\
examples:
  simdiff-export --prompt "a person jumps forward" --gravity -1.62
  simdiff-export --prompt "a person walks" --wind 0,-8 --seconds 4 --seed 3 --formats usd,bvh --out shots
  simdiff-export examples/requests/moon_jump.json examples/requests/windy_walk.json
  simdiff-export examples/requests/ --no-verify          # every *.json in a folder, verification off
  simdiff-export batch.jsonl --out /tmp/simdiff-out      # one request per line; ids <stem>-<line> or "name"

Fields and defaults: docs/hot-folder.md. Exit status: 0 when every job is done, 1 when any failed, 2 for usage.
"""

#: Options whose value may start with "-" (``--wind -10,0``, ``--gravity -1e1``).
NEGATIVE_OPTIONS = ("--gravity", "--wind", "--alpha", "--seconds", "--seed")


@dataclasses.dataclass
class Job:
    """One request to run: its id, the JSON object (None when unreadable) and where it came from."""

    job_id: str
    source: str
    obj: Any = None
    data: bytes = b""
    error: str | None = None
    status: str = "pending"
    folder: Path | None = None
    seconds: float = 0.0
    outputs: int = 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="simdiff-export", description="Generate motion for requests and export "
                                "USD/BVH/NPZ, without a hot folder.", epilog=EPILOG,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("inputs", nargs="*", type=Path, metavar="REQUEST.json | DIR | FILE.jsonl")
    g = p.add_argument_group("request fields (override those of every input request)")
    g.add_argument("--prompt")
    g.add_argument("--gravity", type=float, help="g_z in m/s^2, negative pulls down (default -9.81)")
    g.add_argument("--wind", type=lambda text: list(wind_pair(text)), metavar="WX,WY",
                   help="wind in N per body segment along +X (left) and +Z (facing) of the first frame "
                        "(default 0,0)")
    g.add_argument("--alpha", type=float, help="Motion Adapter scale (default: the model's)")
    g.add_argument("--seconds", type=float, help="length, at most 9.8 (default 6)")
    g.add_argument("--seed", type=seed_value)
    g.add_argument("--num-samples", type=int, dest="num_samples")
    g.add_argument("--sampler", help="ddim50, ddpm1000, ddim:<spec> or ddpm:<spec>")
    g.add_argument("--formats", type=lambda s: [f.strip() for f in s.split(",") if f.strip()],
                   help="comma-separated: usd, usdc, usdz, bvh, npz, preview (default usd,bvh,npz)")
    g.add_argument("--verify", action=argparse.BooleanOptionalAction, default=None,
                   help="replay in MuJoCo and report (default on); --no-verify also drops a request's simulated "
                        "exports, which need the replay")
    g.add_argument("--name", help="output base name (one request only)")
    g.add_argument("--model", help="a bundled model name or one in --models")
    g.add_argument("--overwrite", action="store_true", default=None, help="replace an existing OUT/<id>/")
    p.add_argument("--models", type=Path, metavar="DIR", help="extra folder of models")
    p.add_argument("--out", type=Path, default=Path("simdiff-out"), help="output folder (default ./simdiff-out)")
    p.add_argument("--log-level", default="WARNING", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    return p


def _slug(text: str) -> str:
    """A job id from a prompt: its ASCII words, or for a prompt with none (non-Latin script) "request-" and a digest
    of it, so that two such prompts do not collide on one id."""
    slug = re.sub(r"[^A-Za-z0-9]+", "-", text).strip("-").lower()[:48]
    return slug or f"request-{hashlib.sha256(text.encode('utf-8')).hexdigest()[:8]}"


def collect(inputs: Sequence[Path]) -> list[Job]:
    """Jobs from request files, folders (their *.json, sorted; dotfiles skipped) and .jsonl files."""
    from watcher.layout import is_request_name
    from watcher.schema import ParseError, parse_json

    jobs: list[Job] = []

    def add(job_id: str, source: str, data: bytes) -> None:
        job = Job(job_id, source, data=data)
        try:
            job.obj = parse_json(data)
        except ParseError as exc:
            job.error = str(exc)
        jobs.append(job)

    for path in inputs:
        if path.is_dir():
            for child in sorted(path.iterdir()):
                if child.is_file() and is_request_name(child.name):
                    add(child.stem, str(child), child.read_bytes())
        elif path.suffix == ".jsonl":
            for n, line in enumerate(path.read_bytes().splitlines(), start=1):
                if line.strip():
                    add(f"{path.stem}-{n}", f"{path}:{n}", line)
        elif path.is_file():
            add(path.stem, str(path), path.read_bytes())
        else:
            jobs.append(Job(path.stem or str(path), str(path), error=f"{path}: no such file or folder"))
    for job in jobs:  # a request's own name is the nicer id
        if isinstance(job.obj, dict) and isinstance(job.obj.get("name"), str):
            job.job_id = job.obj["name"]
    return jobs


def overrides(args: argparse.Namespace) -> dict[str, Any]:
    fields = ("prompt", "gravity", "wind", "alpha", "seconds", "seed", "num_samples", "sampler", "formats",
              "verify", "name", "model", "overwrite")
    return {f: getattr(args, f) for f in fields if getattr(args, f) is not None}


def run_job(job: Job, out_root: Path, models_dir: Path | None, progress) -> None:
    """Validate, run and commit one job into ``out_root/<id>/`` (a hidden partial folder renamed at the end)."""
    from simdiff import pipeline
    from simdiff.model_registry import offered_models
    from watcher.schema import RequestError, build_request

    start = time.perf_counter()
    try:
        if job.error:
            raise RequestError(job.error, stage="parse")
        request = build_request(job.obj, job.job_id, offered_models(models_dir))
        final = out_root / job.job_id
        if final.exists() and not request.overwrite:
            raise RequestError(f"{final} already exists; pass --overwrite (or \"overwrite\": true) to replace it",
                               stage="duplicate")
        partial = out_root / f".{job.job_id}.partial"
        shutil.rmtree(partial, ignore_errors=True)
        partial.mkdir(parents=True)
        write_bytes_atomic(partial / "request.json", json.dumps(job.obj, indent=2).encode() + b"\n")
        result = pipeline.run(request, partial, progress, models_dir=models_dir)
        result["job"] = {"id": job.job_id, "source": job.source, "wall_s": time.perf_counter() - start}
        pipeline.write_result(partial, result)
        if final.exists():
            shutil.rmtree(final)
        partial.rename(final)
        job.status, job.folder, job.outputs = "done", final, len(result["outputs"])
    except RequestError as exc:
        job.status, job.error = "failed", "; ".join(f"{e['path']}: {e['message']}" for e in exc.errors)
    except Exception as exc:  # one broken job must not stop the batch; the summary says what happened
        logging.getLogger("simdiff.export").debug("job %s failed", job.job_id, exc_info=True)
        job.status, job.error = "failed", f"{type(exc).__name__}: {exc}"
    job.seconds = time.perf_counter() - start


def summary(jobs: Sequence[Job]) -> str:
    rows = [("job", "status", "time", "files", "folder / error")]
    for j in jobs:
        rows.append((j.job_id, j.status, f"{j.seconds:.1f}s", str(j.outputs) if j.status == "done" else "-",
                     str(j.folder) if j.folder else (j.error or "")))
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r[:4], widths)) + "  " + r[4] for r in rows]
    lines.insert(1, "-" * min(100, len(lines[0]) + 10))
    done = sum(j.status == "done" for j in jobs)
    lines.append(f"{done} done, {len(jobs) - done} failed")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser().parse_args(attach_negative_values(argv, NEGATIVE_OPTIONS))
    if args.out.exists() and not args.out.is_dir():
        print(f"simdiff-export: --out {args.out} is a file, not a folder", file=sys.stderr)
        return 2
    logging.basicConfig(level=args.log_level, format="%(levelname)s %(name)s: %(message)s")
    # Before torch loads: under any CPU contention (other jobs, --workers > 1, MuJoCo beside sampling) OpenMP's
    # spin-waiting made DDIM-50 sampling 5-20x slower on the 2-core machine (1.7 s vs 10-28 s); passive waiting
    # did not (python -m bench watcher compares both). An explicit setting in the environment wins.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    extra = overrides(args)
    if args.inputs:
        jobs = collect(args.inputs)
    elif "prompt" in extra:
        jobs = [Job(extra.get("name") or _slug(extra["prompt"]), "command line", obj={})]
    else:
        print("simdiff-export: give request files, a folder or a .jsonl file, or --prompt", file=sys.stderr)
        return 2
    if not jobs:
        print(f"simdiff-export: no requests found in {', '.join(map(str, args.inputs))}", file=sys.stderr)
        return 2
    if "name" in extra and len(jobs) > 1:
        print("simdiff-export: --name needs exactly one request", file=sys.stderr)
        return 2
    seen: set[str] = set()
    for job in jobs:
        if isinstance(job.obj, dict):
            if extra.get("verify") is False and job.obj.get("export_simulated"):
                # --no-verify was asked for the whole batch: a request's simulated exports go with its verification
                logging.getLogger("simdiff.export").warning("%s: --no-verify: no simulated exports", job.job_id)
                job.obj = {**job.obj, "export_simulated": False}
            job.obj = {**job.obj, **extra}
        if job.job_id in seen:
            job.error = f"job id {job.job_id!r} appears twice in this batch"
        seen.add(job.job_id)

    from tqdm import tqdm

    args.out.mkdir(parents=True, exist_ok=True)
    with tqdm(total=len(jobs), unit="job", desc="simdiff-export", file=sys.stderr) as bar:
        for job in jobs:
            bar.set_postfix_str(job.job_id)

            def progress(stage: str, step: int, total: int, _id=job.job_id) -> None:
                bar.set_postfix_str(f"{_id}: {stage} {step}/{total}", refresh=False)

            run_job(job, args.out, args.models, progress)
            if job.folder:
                tqdm.write(f"{job.job_id}: {job.folder}", file=sys.stderr)
            bar.update(1)
    print(summary(jobs))
    return 0 if all(j.status == "done" for j in jobs) else 1


if __name__ == "__main__":
    raise SystemExit(main())
