"""``augment(src, out, config)``: the simulator-augmented dataset SimDiff trains on.

Every source clip (HumanML3D layout: the built-in library or HumanML3D itself) is replayed by the physics
projection in its canonical frame under one environment (``binary``: Earth, no wind) or ``conditions``
environments (``diverse``: g_z ~ U[-20,-1] with no wind, or w_x or w_y ~ U[-10,10] N with g = -9.81, one parameter
changed at a time, as in the paper; ``vary`` narrows which, to add data where a model is thin, e.g. wind on walks). A rollout is kept when it is ``tracked`` (no fall, root-relative error
within limits; the global ``success`` would reject the very drift and flight the data must teach) and its
d_L2 <= ``dl2_max`` on Mean/Std-normalised features (``dl2_space="raw"`` uses raw features).

Kept rollouts are written in the same folder layout, re-canonicalised by the official feature pipeline, with
the source's captions and a ``phi/<id>.json``; the wind in phi is turned by the same yaw as the clip, so it
always refers to the stored clip's frame. Work units (clip, condition) are grouped in shards and run in a local
process pool or on Ray; each finished unit leaves a record in ``progress/``, so an interrupted run resumes where
it stopped, and each unit's seed depends only on (seed, clip id, condition index), so results do not depend on
scheduling. Mean/Std are the source's: the frozen backbone keeps the statistics it was trained with. A run with
``seed`` other than 0 names its clips ``<id>_s<seed>_<k>`` (seed 0: ``<id>_<k>``), so two runs over the same source
clips (another seed, other environments) merge without a clash.
"""
from __future__ import annotations

import dataclasses
import json
import logging
import os
import shutil
import time
import zlib
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any, Iterable, Iterator

import numpy as np
from tqdm import tqdm

from simdiff.data import folder
from simdiff.errors import ConfigError, DatasetError, InvalidMotionError
from simdiff.physics.environment import EARTH_GRAVITY, GRAVITY_RANGE as _GRAVITY, WIND_RANGE as _WIND
from simdiff.skeleton import FPS

log = logging.getLogger(__name__)

SETTINGS = ("binary", "diverse")
EARTH = EARTH_GRAVITY  # the binary setting's one environment
GRAVITY_RANGE = _GRAVITY[0]  # the paper's sampling ranges: the environment's documented ones
WIND_RANGE = _WIND[0]
GRAVITY_BINS = (-20.0, -15.0, -10.0, -5.0, -1.0)
WIND_BINS = (-10.0, -5.0, 0.0, 5.0, 10.0)
LOW_KEEP_RATE = 0.5  # bins keeping fewer rollouts than this are flagged in the summary
PROGRESS_DIR = "progress"
#: The parameters the diverse setting changes, one per environment (the paper's three, in this order).
VARIED = ("gravity", "wind_x", "wind_y")


@dataclasses.dataclass(frozen=True)
class AugmentConfig:
    setting: str = "binary"
    conditions: int = 30  # environments per clip (diverse only)
    mode: str = "quality"  # physics projection mode
    dl2_space: str = "normalised"
    dl2_max: float = 7.0
    seed: int = 0
    splits: tuple[str, ...] | None = None  # source splits to augment (None: train, val, test)
    limit: int | None = None  # first N source clips only
    families: tuple[str, ...] | None = None  # only clips of these families (meta/<id>.json "family")
    per_family: int | None = None  # the first N clips (by id) of each family per split, before max_seconds
    max_seconds: float | None = None  # skip source clips longer than this
    shard_size: int = 4  # work units per task
    vary: tuple[str, ...] = VARIED  # diverse: the parameters an environment may change (each equally likely)
    retime_flights: bool = False  # project(..., retime_flights=True): flights as long as a weaker gravity makes them

    def __post_init__(self) -> None:
        problems = []
        if self.setting not in SETTINGS:
            problems.append(f"setting: expected one of {SETTINGS}, got {self.setting!r}")
        if self.mode not in ("fast", "quality"):
            problems.append(f"mode: expected 'fast' or 'quality', got {self.mode!r}")
        if self.dl2_space not in ("normalised", "raw"):
            problems.append(f"dl2_space: expected 'normalised' or 'raw', got {self.dl2_space!r}")
        if not self.conditions >= 1:
            problems.append(f"conditions: expected >= 1, got {self.conditions}")
        if not self.dl2_max > 0:
            problems.append(f"dl2_max: expected > 0, got {self.dl2_max}")
        if self.shard_size < 1:
            problems.append(f"shard_size: expected >= 1, got {self.shard_size}")
        if self.families is not None and not self.families:
            problems.append("families: expected at least one family name (or None for every clip)")
        if self.limit is not None and self.limit < 1:
            problems.append(f"limit: expected >= 1 (or None for every clip), got {self.limit}")
        if self.per_family is not None and self.per_family < 1:
            problems.append(f"per_family: expected >= 1, got {self.per_family}")
        if self.max_seconds is not None and not self.max_seconds > 0:
            problems.append(f"max_seconds: expected > 0, got {self.max_seconds}")
        if not self.vary or len(set(self.vary)) != len(self.vary) or not set(self.vary) <= set(VARIED):
            problems.append(f"vary: expected distinct names among {', '.join(VARIED)}, got {list(self.vary)}")
        elif self.setting == "binary" and tuple(self.vary) != VARIED:
            problems.append("vary: the binary setting varies nothing (Earth, no wind); use --setting diverse")
        if problems:
            raise ConfigError("; ".join(problems))

    @property
    def per_clip(self) -> int:
        return 1 if self.setting == "binary" else self.conditions


@dataclasses.dataclass(frozen=True)
class Unit:
    """One rollout to run: source clip, condition index, environment and seed."""

    source_id: str
    k: int
    gravity: float
    wind: tuple[float, float]
    seed: int
    varied: str  # "earth", "gravity", "wind_x" or "wind_y"
    series: int = 0  # the run's seed: a run with another seed names its clips apart

    @property
    def out_id(self) -> str:
        base = self.source_id if self.series == 0 else f"{self.source_id}_s{self.series}"
        return base if self.varied == "earth" else f"{base}_{self.k:02d}"

    @property
    def env_bin(self) -> str:
        if self.varied == "earth":
            return "earth"
        value, edges = (self.gravity, GRAVITY_BINS) if self.varied == "gravity" else (
            self.wind[0] if self.varied == "wind_x" else self.wind[1], WIND_BINS)
        i = int(np.clip(np.searchsorted(edges, value, side="right") - 1, 0, len(edges) - 2))
        return f"{self.varied}[{edges[i]:g},{edges[i + 1]:g})"


def sample_units(source_id: str, cfg: AugmentConfig) -> list[Unit]:
    """The environments of one clip: deterministic in (seed, clip id), one parameter changed at a time."""
    key = zlib.crc32(source_id.encode())
    units = []
    for k in range(cfg.per_clip):
        rng = np.random.default_rng([cfg.seed, key, k])
        seed = int(rng.integers(2**31))
        if cfg.setting == "binary":
            units.append(Unit(source_id, k, EARTH, (0.0, 0.0), seed, "earth", cfg.seed))
            continue
        varied = cfg.vary[int(rng.integers(len(cfg.vary)))]  # the default draws as it always has
        if varied == "gravity":
            units.append(Unit(source_id, k, round(float(rng.uniform(*GRAVITY_RANGE)), 4), (0.0, 0.0), seed, varied,
                              cfg.seed))
        else:
            w = round(float(rng.uniform(*WIND_RANGE)), 4)
            units.append(Unit(source_id, k, EARTH, (w, 0.0) if varied == "wind_x" else (0.0, w), seed, varied,
                              cfg.seed))
    return units


def canonical_yaw(before: np.ndarray, after: np.ndarray) -> float:
    """Yaw (radians about +Y) that turned frame 0 of ``before`` into frame 0 of ``after`` (both (T,22,3))."""
    from simdiff.skeleton import FACE_JOINTS

    r_hip, l_hip, r_sh, l_sh = FACE_JOINTS

    def across(j: np.ndarray) -> np.ndarray:
        a = j[0, r_hip] - j[0, l_hip] + j[0, r_sh] - j[0, l_sh]
        return np.array([a[0], a[2]])

    a, b = across(before), across(after)
    # a rotation about +Y by theta maps (x, z) -> (x cos + z sin, -x sin + z cos)
    return float(np.arctan2(a[1] * b[0] - a[0] * b[1], a[0] * b[0] + a[1] * b[1]))


def rotate_wind(wind: tuple[float, float], yaw: float) -> tuple[float, float]:
    """Wind (w_x along +X, w_y along +Z) turned about +Y by ``yaw``, like the clip it belongs to."""
    c, s = np.cos(yaw), np.sin(yaw)
    return (float(c * wind[0] + s * wind[1]), float(-s * wind[0] + c * wind[1]))


def _load_source_joints(src: Path, clip_id: str) -> np.ndarray:
    from simdiff.motion import features_to_joints

    path = src / folder.JOINTS_DIR / f"{clip_id}.npy"
    if path.is_file():
        joints = np.load(path).astype(np.float32)
    else:  # a HumanML3D copy without new_joints: recover them from the features
        joints = features_to_joints(folder.load_features(src / folder.FEATURES_DIR / f"{clip_id}.npy"))
    if joints.ndim != 3 or joints.shape[1:] != (22, 3) or not np.isfinite(joints).all():
        raise DatasetError(f"{path}: expected finite (T, 22, 3) joints, got shape {joints.shape}")
    return joints


def run_unit(src: Path, out: Path, unit: Unit, cfg: AugmentConfig, family: str) -> dict[str, Any]:
    """Simulate one unit, write its files when kept, and record the outcome in ``progress/``."""
    from simdiff.motion import canonicalize, features_to_joints, joints_to_features
    from simdiff.physics import Environment, project

    start = time.perf_counter()
    record: dict[str, Any] = {"unit": unit.out_id, "source_id": unit.source_id, "family": family, "bin": unit.env_bin,
                              "mode": cfg.mode, "kept": False}
    try:
        joints = canonicalize(_load_source_joints(src, unit.source_id))
        stats = folder.load_stats_files(src) if cfg.dl2_space == "normalised" else None
        env = Environment(gravity=unit.gravity, wind=unit.wind)
        proj = project(joints, env, mode=cfg.mode, seed=unit.seed, stats=stats, retime_flights=cfg.retime_flights)
        record.update(tracked=proj.tracked, success=proj.success, d_l2=proj.d_l2, reason=proj.reason,
                      mpjpe_rootrel_mm=proj.mpjpe_rootrel_mm)
        keep = bool(proj.tracked and proj.d_l2 is not None and proj.d_l2 <= cfg.dl2_max)
        if keep:
            feats = joints_to_features(proj.joints)
            stored = features_to_joints(feats)
            yaw = canonical_yaw(proj.joints, stored)
            wind = rotate_wind(unit.wind, yaw)
            folder.write_npy(out / folder.JOINTS_DIR / f"{unit.out_id}.npy", stored)
            folder.write_npy(out / folder.FEATURES_DIR / f"{unit.out_id}.npy", feats)
            captions = (src / folder.TEXTS_DIR / f"{unit.source_id}.txt").read_text(encoding="utf-8")
            folder.write_text_atomic(out / folder.TEXTS_DIR / f"{unit.out_id}.txt", captions)
            folder.write_json(out / folder.PHI_DIR / f"{unit.out_id}.json", {
                "gravity": unit.gravity, "wind": [round(wind[0], 6), round(wind[1], 6)], "setting": cfg.setting,
                "source_id": unit.source_id, "d_l2": proj.d_l2, "d_l2_space": cfg.dl2_space, "seed": unit.seed,
                "varied": unit.varied, "mode": cfg.mode, "tracked": proj.tracked, "success": proj.success,
                "wind_source_frame": list(unit.wind), "yaw": yaw, "retimed_s": proj.retimed_s,
            })
        record["kept"] = keep
    # A corrupt source clip (unreadable, or joints the simulator refuses: teleports, broken bones): counted, never fatal.
    except (DatasetError, InvalidMotionError) as exc:
        record.update(error=str(exc), reason=f"corrupt source clip: {exc}")
    record["wall_s"] = time.perf_counter() - start
    folder.write_json(out / PROGRESS_DIR / f"{unit.out_id}.json", record)
    return record


def run_shard(src: str, out: str, units: list[Unit], cfg: AugmentConfig, families: dict[str, str]) -> list[dict[str, Any]]:
    """A task for the pool or for Ray: run a few units in sequence."""
    return [run_unit(Path(src), Path(out), u, cfg, families.get(u.source_id, "unknown")) for u in units]


@dataclasses.dataclass
class AugmentSummary:
    setting: str
    mode: str
    units: int
    kept: int
    filtered: int
    errors: int
    resumed: int
    wall_s: float
    sim_s: float
    per_family: dict[str, dict[str, int]]
    per_bin: dict[str, dict[str, int]]
    low_bins: list[str]
    seconds_per_clip: float
    kept_per_hour: float

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def table(self) -> str:
        """Markdown: keep rate per family and per environment bin (bins under 50% flagged)."""
        lines = ["| group | kept | filtered | keep rate |", "|---|---:|---:|---:|"]
        for title, groups in (("family", self.per_family), ("env", self.per_bin)):
            for name, c in sorted(groups.items()):
                total = c["kept"] + c["filtered"]
                rate = c["kept"] / total if total else 0.0
                flag = " **(< 50%)**" if title == "env" and name in self.low_bins else ""
                lines.append(f"| {title}: {name}{flag} | {c['kept']} | {c['filtered']} | {rate:.0%} |")
        return "\n".join(lines)


def _summarise(records: list[dict[str, Any]], cfg: AugmentConfig, resumed: int, wall: float) -> AugmentSummary:
    def count(key: str) -> dict[str, dict[str, int]]:
        out: dict[str, dict[str, int]] = {}
        for r in records:
            c = out.setdefault(r[key], {"kept": 0, "filtered": 0})
            c["kept" if r["kept"] else "filtered"] += 1
        return out

    per_bin = count("bin")
    low = sorted(b for b, c in per_bin.items() if c["kept"] < LOW_KEEP_RATE * (c["kept"] + c["filtered"]))
    kept = sum(r["kept"] for r in records)
    sim = sum(r["wall_s"] for r in records)
    return AugmentSummary(
        setting=cfg.setting, mode=cfg.mode, units=len(records), kept=kept, filtered=len(records) - kept,
        errors=sum("error" in r for r in records), resumed=resumed, wall_s=round(wall, 2), sim_s=round(sim, 2),
        per_family=count("family"), per_bin=per_bin, low_bins=low,
        seconds_per_clip=round(sim / max(len(records), 1), 3),
        kept_per_hour=round(kept / sim * 3600, 1) if sim > 0 else 0.0,
    )


def select_sources(src: Path, cfg: AugmentConfig) -> dict[str, list[str]]:
    """The source clip ids per split that ``cfg`` augments (splits, families, per_family, max_seconds, limit)."""
    src = Path(src)
    splits = cfg.splits or folder.SPLITS
    ids = {s: folder.read_split(src, s) for s in splits}
    if cfg.families is not None or cfg.per_family is not None:
        ids = {s: _by_family(src, v, cfg) for s, v in ids.items()}
    if cfg.max_seconds is not None:
        ids = {s: [i for i in v if _seconds(src, i) <= cfg.max_seconds] for s, v in ids.items()}
    if cfg.limit is not None:
        left = cfg.limit
        for s in splits:
            ids[s], left = ids[s][: max(left, 0)], left - len(ids[s])
    return ids


def _by_family(src: Path, ids: list[str], cfg: AugmentConfig) -> list[str]:
    """``ids`` restricted to ``cfg.families`` and to the first ``cfg.per_family`` clips (by id) of each."""
    families = _families(src, ids)
    if len(families) < len(ids):
        missing = next(i for i in ids if i not in families)
        raise DatasetError(f"{src / folder.META_DIR / (missing + '.json')}: missing; selecting by family needs "
                           "each clip's meta file (the built-in library writes them)")
    if cfg.families is not None:
        known = set(families.values())
        unknown = sorted(set(cfg.families) - known)
        if unknown:
            raise DatasetError(f"families: {', '.join(unknown)} not in {src} (it has {', '.join(sorted(known))})")
    taken: dict[str, int] = {}
    out = []
    for clip_id in sorted(ids):
        family = families[clip_id]
        if cfg.families is not None and family not in cfg.families:
            continue
        if cfg.per_family is not None and taken.get(family, 0) >= cfg.per_family:
            continue
        taken[family] = taken.get(family, 0) + 1
        out.append(clip_id)
    return out


def _seconds(src: Path, clip_id: str) -> float:
    """Duration of a source clip from its array's shape (memory-mapped: nothing is read)."""
    for sub in (folder.JOINTS_DIR, folder.FEATURES_DIR):
        path = src / sub / f"{clip_id}.npy"
        if path.is_file():
            frames = np.load(path, mmap_mode="r").shape[0] + (1 if sub == folder.FEATURES_DIR else 0)
            return (frames - 1) / FPS
    raise DatasetError(f"{src}: no {folder.JOINTS_DIR}/ or {folder.FEATURES_DIR}/ file for clip {clip_id}")


def _families(src: Path, ids: Iterable[str]) -> dict[str, str]:
    out = {}
    for clip_id in ids:
        meta = src / folder.META_DIR / f"{clip_id}.json"
        if meta.is_file():
            try:
                out[clip_id] = str(folder.read_json(meta).get("family", "unknown"))
            except DatasetError:
                out[clip_id] = "unknown"
    return out


def _shards(units: list[Unit], size: int) -> Iterator[list[Unit]]:
    for i in range(0, len(units), size):
        yield units[i : i + size]


def augment(src: str | Path, out: str | Path, cfg: AugmentConfig, *, workers: int | None = None,
            ray_address: str | None = None, progress: bool = True) -> AugmentSummary:
    """Build (or resume) the augmented dataset ``out`` from ``src``; returns the summary (also ``out/augment.json``)."""
    src, out = Path(src), Path(out)
    if not src.is_dir():
        raise DatasetError(f"src: dataset folder {src} does not exist")
    for sub in (folder.TEXTS_DIR,):
        if not (src / sub).is_dir():
            raise DatasetError(f"{src / sub}: missing (a HumanML3D folder has {sub}/)")
    if not (src / folder.JOINTS_DIR).is_dir() and not (src / folder.FEATURES_DIR).is_dir():
        raise DatasetError(f"{src}: needs new_joints/ or new_joint_vecs/")
    folder.load_stats_files(src)  # fail now, not in every worker
    split_ids = select_sources(src, cfg)
    all_ids = [i for ids in split_ids.values() for i in ids]
    families = _families(src, all_ids)
    out.mkdir(parents=True, exist_ok=True)
    settings_file = out / "augment_config.json"
    wanted = dataclasses.asdict(cfg)
    # a folder started before a field existed ran with that field's default
    started = {**json.loads(json.dumps(dataclasses.asdict(AugmentConfig()))), **json.loads(settings_file.read_text())
               } if settings_file.is_file() else None
    if started is not None and started != json.loads(json.dumps(wanted)):
        raise ConfigError(f"{settings_file}: {out} was started with other settings; use a new --out or the same options")
    folder.write_json(settings_file, wanted)
    units = [u for i in all_ids for u in sample_units(i, cfg)]
    records, todo = [], []
    for u in units:
        done = out / PROGRESS_DIR / f"{u.out_id}.json"
        if done.is_file():
            try:
                records.append(folder.read_json(done))
                continue
            except DatasetError:
                pass  # a damaged record: run the unit again
        todo.append(u)
    resumed = len(records)
    start = time.perf_counter()
    bar = tqdm(total=len(units), initial=resumed, desc=f"augment {cfg.setting}/{cfg.mode}", unit="rollout",
               disable=not progress)
    shards = list(_shards(todo, cfg.shard_size))

    def finished(batch: list[dict[str, Any]]) -> None:
        records.extend(batch)
        kept = sum(r["kept"] for r in records)
        bar.set_postfix(kept=f"{kept}/{len(records)}")
        bar.update(len(batch))

    if ray_address is not None:
        _run_on_ray(ray_address, str(src), str(out), shards, cfg, families, finished)
    elif shards:
        workers = workers or max(1, min(os.cpu_count() or 1, len(shards)))
        if workers == 1:
            for shard in shards:
                finished(run_shard(str(src), str(out), shard, cfg, families))
        else:
            import multiprocessing

            with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
                futures = [pool.submit(run_shard, str(src), str(out), s, cfg, families) for s in shards]
                for fut in as_completed(futures):
                    finished(fut.result())
    bar.close()
    _write_index(src, out, split_ids, records)
    summary = _summarise(records, cfg, resumed, time.perf_counter() - start)
    folder.write_json(out / "augment.json", summary.to_dict())
    log.info("augment: kept %d of %d rollouts (%.1f s per rollout, %.0f kept per hour); bins under 50%%: %s",
             summary.kept, summary.units, summary.seconds_per_clip, summary.kept_per_hour, summary.low_bins or "none")
    return summary


def _run_on_ray(address: str, src: str, out: str, shards: list[list[Unit]], cfg: AugmentConfig,
                families: dict[str, str], finished: Any) -> None:
    try:
        import ray
    except ImportError as exc:
        from simdiff.errors import MissingAssetError

        raise MissingAssetError('--ray needs Ray: pip install "simdiff[ray]" (or "ray[default]")') from exc
    started_here = not ray.is_initialized()
    if started_here:
        ray.init(address=None if address == "local" else address, include_dashboard=False, log_to_driver=False)
    task = ray.remote(run_shard)
    pending = [task.remote(src, out, s, cfg, families) for s in shards]
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            finished(ray.get(done[0]))
    finally:
        if started_here:
            ray.shutdown()


def _write_index(src: Path, out: Path, split_ids: dict[str, list[str]], records: list[dict[str, Any]]) -> None:
    """Split files (each rollout in its source's split) and the source's Mean/Std."""
    kept_by_source: dict[str, list[str]] = {}
    for r in records:
        if r["kept"]:
            kept_by_source.setdefault(r["source_id"], []).append(r["unit"])
    for split in folder.SPLITS:
        ids = sorted(u for s in split_ids.get(split, []) for u in kept_by_source.get(s, []))
        folder.write_split(out, split, ids)
    for name in ("Mean.npy", "Std.npy"):
        shutil.copyfile(src / name, out / name)
