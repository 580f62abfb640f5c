"""One request, start to finish: generate -> (verify in MuJoCo) -> export -> result. The single code path behind the
hot-folder daemon (``simdiff-watch``) and the batch CLI (``simdiff-export``).

``Request`` is built once at the boundary (``watcher.schema.parse_request`` validates the JSON and fills the
defaults) and trusted here. Importing this module is cheap and torch-free: the watcher imports it, and the model,
the simulator and the exporters load on the first ``run``.
"""
from __future__ import annotations

import dataclasses
import hashlib
import importlib.metadata
import logging
import platform
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from simdiff.atomic_file import write_json_atomic
from simdiff.errors import ExportError
from simdiff.skeleton import FPS

log = logging.getLogger(__name__)

#: ``progress(stage, step, total)``: stage is "generate", "verify" or "export"; step counts up to total.
Progress = Callable[[str, int, int], None]

FORMATS = ("usd", "usdc", "usdz", "bvh", "npz", "preview")
#: File suffix written for each format.
SUFFIXES = {"usd": ".usda", "usdc": ".usdc", "usdz": ".usdz", "bvh": ".bvh", "npz": ".npz", "preview": ".gif"}
#: BVH has no unit field: lengths are scaled instead.
BVH_SCALE = {"m": 1.0, "cm": 100.0}
#: A BVH whose joints lie further than this (mm) from the motion's gets a warning in result.json.
BVH_WARN_MM = 10.0
RESULT_NAME = "result.json"
RESULT_FORMAT_VERSION = 1


@dataclasses.dataclass(frozen=True)
class Request:
    """A validated request with every default filled in (see docs/hot-folder.md for the fields)."""

    prompt: str
    name: str
    gravity: float = -9.81
    wind: tuple[float, float] = (0.0, 0.0)
    alpha: float | None = None
    frames: int = 120
    seed: int = 0
    num_samples: int = 1
    sampler: str = "ddim50"
    guidance: float | None = None  # None: the model's default
    verify: bool = True
    export_simulated: bool = False
    formats: tuple[str, ...] = ("usd", "bvh", "npz")
    fps: int | None = None
    up_axis: str = "Y"
    units: str = "m"
    model: str | None = None
    overwrite: bool = False
    schema_version: int = 1

    @property
    def seconds(self) -> float:
        return self.frames / FPS

    def to_dict(self) -> dict[str, Any]:
        """The effective request as JSON (echoed into result.json)."""
        out = dataclasses.asdict(self)
        out["wind"] = list(self.wind)
        out["formats"] = list(self.formats)
        out["seconds"] = self.seconds
        return out


def output_stem(request: Request, sample: int, simulated: bool = False) -> str:
    """``<name>``, ``<name>_<k>`` when several samples, plus ``_sim`` for the simulated motion."""
    stem = request.name if request.num_samples == 1 else f"{request.name}_{sample}"
    return f"{stem}_sim" if simulated else stem


def file_digest(path: Path) -> dict[str, Any]:
    """Size and sha256 of a written file, for result.json."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return {"bytes": path.stat().st_size, "sha256": h.hexdigest()}


def versions() -> dict[str, str]:
    """Versions of what produced a result (read from package metadata: no import of torch here)."""
    out = {"python": platform.python_version()}
    for dist in ("simdiff", "torch", "numpy", "mujoco", "usd-core", "watchdog"):
        try:
            out[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            pass
    return out


def write_result(out_dir: Path, result: Mapping[str, Any]) -> Path:
    """Write ``result.json`` atomically; callers write it last, as the job's commit marker."""
    path = Path(out_dir) / RESULT_NAME
    write_json_atomic(path, _jsonable(result))
    return path


def warm_up(model: str | None = None, models_dir: Path | None = None, *, load_model: bool = True) -> None:
    """Import everything a job needs and (unless ``load_model=False``) load the model and its text encoder, so the
    first job does not pay for them; the model cache keeps them warm.

    Call it once, from one thread, before jobs run on several: CPython can hand a thread that imports a package
    another thread is still importing a half-initialised module (seen here as an ImportError inside generate).
    """
    import exporters.bvh  # noqa: F401  (the writers exporters loads lazily on first use)
    import exporters.npz  # noqa: F401
    import exporters.preview  # noqa: F401
    import exporters.usd  # noqa: F401
    import simdiff.evaluation  # noqa: F401
    import simdiff.model  # noqa: F401
    import simdiff.physics  # noqa: F401
    from simdiff import generation

    if load_model:  # and its text encoder, which loads on first use (5-8 s of the first job otherwise)
        generation.load_model(resolve_model(model, models_dir)).text_encoder


def resolve_model(model: str | None, models_dir: Path | None = None) -> str | Path | None:
    """A request's model name -> what ``load_model`` takes; the name is looked up, never used as a path."""
    if model is None:
        return None
    from simdiff.model_registry import find_model

    return find_model(model, models_dir)  # the bundled ones, then --models DIR (which wins a clash)


def run(request: Request, out_dir: Path, progress: Progress | None = None, *,
        models_dir: Path | None = None) -> dict[str, Any]:
    """Generate, optionally verify, and export ``request`` into ``out_dir``; return the result (not yet written).

    Output files are ``<name>[_<k>][_sim].<suffix>`` directly in ``out_dir``. The result lists each with its size
    and sha256, plus per-sample metrics and verification, timings and versions, and the request echoed.
    """
    progress = progress or _no_progress
    from simdiff.generation import generate

    progress("generate", 0, 1)
    t0 = time.perf_counter()
    motions = generate(
        request.prompt, gravity=request.gravity, wind=tuple(request.wind), alpha=request.alpha,
        seconds=request.seconds, seed=request.seed, num_samples=request.num_samples, sampler=request.sampler,
        guidance=request.guidance, model=resolve_model(request.model, models_dir),
        progress=lambda step, total: progress("generate", step, total),
    )
    generate_s = time.perf_counter() - t0
    log.info("%s: %d motion(s) of %d frames sampled in %.1fs", request.name, len(motions), request.frames, generate_s)
    return deliver(request, motions, out_dir, progress, generate_s=generate_s)


def deliver(request: Request, motions: Sequence[Any], out_dir: Path, progress: Progress | None = None, *,
            generate_s: float = 0.0) -> dict[str, Any]:
    """The part of ``run`` after generation: verify (when asked) and export ``motions``; return the result.

    Public so motions from elsewhere (a mocap clip, a PhysDiff sample) go through the same verification and export.
    """
    progress = progress or _no_progress
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {"generate_s": generate_s}
    start = time.perf_counter()
    if request.verify:
        samples, simulated = _verify(request, motions, progress)
    else:
        samples, simulated = [_sample_info(k, m) for k, m in enumerate(motions)], []
    timings["verify_s"] = time.perf_counter() - start

    t0 = time.perf_counter()
    jobs = [(k, m, False) for k, m in enumerate(motions)]
    if request.export_simulated:
        jobs += [(k, m, True) for k, m in simulated]
    outputs: list[dict[str, Any]] = []
    notes: list[str] = []  # what the export says about the files (a BVH that cannot hold the exact joints)
    total = len(jobs) * len(request.formats)
    for k, motion, is_sim in jobs:
        for fmt in request.formats:
            path = out_dir / (output_stem(request, k, is_sim) + SUFFIXES[fmt])
            _export(fmt, motion, path, request)
            output = {"path": path.name, "format": fmt, "sample": k,
                      "motion": "simulated" if is_sim else "generated", **file_digest(path)}
            if fmt == "bvh":
                output["max_joint_error_mm"] = error_mm = _bvh_error_mm(motion)
                if error_mm > BVH_WARN_MM:
                    notes.append(f"{path.name}: BVH bones keep one length, so its joints lie up to {error_mm:.0f} mm "
                                 "from the motion's, whose bones change length between frames; the USD and NPZ "
                                 "files hold the exact joints")
            outputs.append(output)
            progress("export", len(outputs), total)
    timings["export_s"] = time.perf_counter() - t0
    timings["total_s"] = generate_s + time.perf_counter() - start

    metrics = None
    if request.verify:
        metrics = {key: float(np.mean([s["metrics"][key] for s in samples])) for key in samples[0]["metrics"]}
    return {
        "result_version": RESULT_FORMAT_VERSION,
        "status": "done",
        "request": request.to_dict(),
        "outputs": outputs,
        "samples": samples,
        "metrics": metrics,
        "verification": _verification_summary(samples) if request.verify else None,
        # what the generator said about the request (an environment outside the trained ranges, say), once each
        "warnings": list(dict.fromkeys([*(w for m in motions for w in m.meta.get("warnings", ())), *notes])),
        "timings": timings,
        "versions": versions(),
    }


def _no_progress(stage: str, step: int, total: int) -> None:
    pass


def _sample_info(index: int, motion: Any) -> dict[str, Any]:
    return {"index": index, "frames": motion.num_frames, "seed": motion.seed, "meta": dict(motion.meta)}


def _verify(request: Request, motions: Sequence[Any], progress: Progress) -> tuple[list[dict], list[tuple]]:
    """Project each motion in MuJoCo under the request's environment; physics metrics of motion and replay.

    Returns per-sample info and ``(index, simulated Motion)`` for each sample the simulator could replay. A motion
    the simulator refuses (not a rigid skeleton: an untrained model's output) is reported as not verified rather
    than failing the job: the animation is still delivered, and the report says why it was not simulated.
    """
    from simdiff import physics
    from simdiff.errors import InvalidMotionError
    from simdiff.evaluation import physics_metrics

    env = physics.Environment(gravity=request.gravity, wind=tuple(request.wind))
    samples, simulated = [], []
    total = sum(m.num_frames for m in motions)  # progress in simulated frames, so a shutdown can stop a long one
    before = 0
    for k, motion in enumerate(motions):
        progress("verify", before, total)
        start, before = before, before + motion.num_frames
        info = _sample_info(k, motion)
        info["metrics"] = _plain_metrics(physics_metrics([np.asarray(motion.joints)]))
        try:
            projection = physics.project(motion.joints, env, seed=request.seed + k,
                                         progress=lambda done, _: progress("verify", start + done, total))
        except InvalidMotionError as exc:
            info["verification"] = {"success": False, "tracked": False, "simulated": False,
                                    "reason": f"not simulated: {exc}"}
            info["simulated_metrics"] = None
            samples.append(info)
            continue
        report = projection.to_dict()
        report.pop("joints", None)  # the simulated motion is an output file, not a JSON array
        report["simulated"] = True
        info["verification"] = report
        info["simulated_metrics"] = _plain_metrics(physics_metrics([np.asarray(projection.joints)]))
        simulated.append((k, motion.replace(joints=projection.joints, features=None, rotations=None, root=None,
                                            meta={**motion.meta, "simulated": True})))
        samples.append(info)
    progress("verify", total, total)
    return samples, simulated


def _plain_metrics(metrics: Mapping[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in _jsonable(metrics).items() if k != "per_clip"}


def _verification_summary(samples: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    reports = [s["verification"] for s in samples]
    success = [bool(r.get("success")) for r in reports]
    tracked = [bool(r.get("tracked")) for r in reports]
    n = len(reports)
    # The two verdicts answer different questions; a reader seeing "tracked" beside a 2 m error needs both said.
    summary = (f"{sum(tracked)} of {n} performed in MuJoCo without a fall, the pose within 0.5 m of the motion's "
               f"relative to the pelvis (tracked); {sum(success)} of {n} also kept every joint within 0.5 m of the "
               "motion's own path (success)")
    if sum(success) < sum(tracked):
        summary += (". Where only the pose was kept, the body went elsewhere (each sample's reason says from when): "
                    "under wind or a weaker gravity that is the environment at work, on Earth in still air a drift "
                    "of the controller")
    return {"success": all(success), "tracked": all(tracked), "success_rate": float(np.mean(success)),
            "tracked_rate": float(np.mean(tracked)), "summary": summary}


def _bvh_error_mm(motion: Any) -> float:
    from exporters.bvh import rigid_error

    return round(rigid_error(motion) * 1000, 2)


def _export(fmt: str, motion: Any, path: Path, request: Request) -> None:
    export_motion(fmt, motion, path, fps=request.fps, up_axis=request.up_axis, units=request.units)


def export_motion(fmt: str, motion: Any, path: Path, *, fps: int | None = None, up_axis: str = "Y",
                  units: str = "m") -> None:
    """Write ``motion`` in one of FORMATS with a request's export settings (also ``simdiff-project``'s)."""
    import exporters

    if fmt not in FORMATS:
        raise ExportError(f"request.formats: unknown format {fmt!r}; expected one of {', '.join(FORMATS)}")
    if fmt in ("usd", "usdc", "usdz"):  # the suffix picks the USD flavour
        exporters.write_usd(motion, path, fps=fps, up_axis=up_axis, units=units)
    elif fmt == "bvh":  # BVH is Y-up by convention: up_axis applies to USD only
        exporters.write_bvh(motion, path, fps=fps, scale=BVH_SCALE[units])
    elif fmt == "npz":  # NPZ keeps the motion's own frame and metres (its keys say so)
        exporters.write_npz(motion, path, fps=fps)
    else:
        exporters.write_preview(motion, path)


def _jsonable(obj: Any) -> Any:
    """numpy scalars/arrays, tuples and Paths -> plain JSON values (recursively)."""
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj
