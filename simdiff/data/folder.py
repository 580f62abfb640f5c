"""The HumanML3D folder layout: reading and writing its files, with errors that name the file.

A dataset folder holds ``new_joints/<id>.npy`` (T,22,3), ``new_joint_vecs/<id>.npy`` (T,263), ``texts/<id>.txt``
(one ``caption#word/POS word/POS ...#start#end`` line per caption, seconds, ``0.0#0.0`` = whole clip),
``Mean.npy``/``Std.npy`` (263,), ``train.txt``/``val.txt``/``test.txt`` (one id per line). Our datasets add
``meta/<id>.json`` (how a library clip was made) and, for simulator-augmented data, ``phi/<id>.json``
(``{"gravity": g_z, "wind": [w_x, w_y], ...}`` in the stored clip's frame).
"""
from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Iterable, Iterator, Sequence

import numpy as np

from simdiff.errors import DatasetError
from simdiff.motion_value import FEATURE_DIM

SPLITS: tuple[str, ...] = ("train", "val", "test")
#: MDM's min_motion_len for HumanML3D: shorter clips are dropped by the loader (and never made by the library).
MIN_FRAMES = 40
JOINTS_DIR = "new_joints"
FEATURES_DIR = "new_joint_vecs"
TEXTS_DIR = "texts"
META_DIR = "meta"
PHI_DIR = "phi"


@dataclasses.dataclass(frozen=True)
class Caption:
    """One caption line: the sentence, its ``word/POS`` tokens, and its span in seconds (0, 0 = whole clip)."""

    text: str
    tokens: tuple[str, ...]
    start: float = 0.0
    end: float = 0.0

    @property
    def whole_clip(self) -> bool:
        return self.start == 0.0 and self.end == 0.0

    def to_line(self) -> str:
        return f"{self.text}#{' '.join(self.tokens)}#{self.start:.1f}#{self.end:.1f}"


def parse_caption_line(line: str, *, path: Path | str, lineno: int) -> Caption:
    """Parse one ``texts/<id>.txt`` line; a DatasetError names the file and line when a field is missing."""
    fields = line.strip().split("#")
    if len(fields) < 4:
        raise DatasetError(
            f"{path}:{lineno}: expected 'caption#word/POS ...#start#end' (4 '#'-separated fields), "
            f"got {len(fields)} field(s): {line.strip()[:80]!r}"
        )
    text, token_field, start_s, end_s = fields[0], fields[1], fields[2], fields[3]
    if not text.strip():
        raise DatasetError(f"{path}:{lineno}: empty caption")
    tokens = tuple(token_field.split())
    bad = [tok for tok in tokens if "/" not in tok]
    if bad:
        raise DatasetError(f"{path}:{lineno}: tokens must be word/POS, got {bad[0]!r}")
    try:
        start, end = float(start_s), float(end_s)
    except ValueError as exc:
        raise DatasetError(f"{path}:{lineno}: start/end must be seconds, got {start_s!r}#{end_s!r}") from exc
    # The official loader reads a NaN tag as 0.0 (whole clip).
    start = 0.0 if math.isnan(start) else start
    end = 0.0 if math.isnan(end) else end
    return Caption(text=text, tokens=tokens, start=start, end=end)


def read_captions(path: Path) -> list[Caption]:
    if not path.is_file():
        raise DatasetError(f"{path}: caption file missing")
    # utf-8-sig: an editor's byte-order mark would otherwise start the first caption's text
    lines = [ln for ln in path.read_text(encoding="utf-8-sig").splitlines() if ln.strip()]
    if not lines:
        raise DatasetError(f"{path}: caption file has no captions")
    return [parse_caption_line(ln, path=path, lineno=i + 1) for i, ln in enumerate(lines)]


def write_captions(path: Path, captions: Iterable[Caption]) -> None:
    write_text_atomic(path, "".join(c.to_line() + "\n" for c in captions))


def read_split(root: Path, split: str) -> list[str]:
    if split not in SPLITS and not (root / f"{split}.txt").is_file():
        raise DatasetError(f"split: expected one of {SPLITS} (or a <name>.txt in {root}), got {split!r}")
    path = root / f"{split}.txt"
    if not path.is_file():
        raise DatasetError(f"{path}: split file missing (a HumanML3D folder has train.txt, val.txt, test.txt)")
    return [ln.strip() for ln in path.read_text(encoding="utf-8").splitlines() if ln.strip()]


def write_split(root: Path, split: str, ids: Sequence[str]) -> None:
    write_text_atomic(root / f"{split}.txt", "".join(f"{i}\n" for i in ids))


def load_stats_files(root: Path) -> tuple[np.ndarray, np.ndarray]:
    """``Mean.npy`` and ``Std.npy`` of a dataset folder, checked: (263,) each, finite, Std > 0."""
    out = []
    for name in ("Mean.npy", "Std.npy"):
        path = root / name
        if not path.is_file():
            raise DatasetError(f"{path}: missing (a HumanML3D folder has Mean.npy and Std.npy)")
        try:
            arr = np.load(path).astype(np.float32)
        except (OSError, ValueError) as exc:
            raise DatasetError(f"{path}: not a readable .npy file ({exc})") from exc
        if arr.shape != (FEATURE_DIM,) or not np.isfinite(arr).all():
            raise DatasetError(f"{path}: expected {FEATURE_DIM} finite values, got shape {arr.shape}")
        out.append(arr)
    if (out[1] <= 0).any():
        raise DatasetError(f"{root / 'Std.npy'}: every entry must be > 0, index {int(np.argmin(out[1]))} is not")
    return out[0], out[1]


def load_features(path: Path) -> np.ndarray:
    """A (T,263) feature file, float32; DatasetError (naming it) if unreadable, misshapen or non-finite."""
    try:
        arr = np.load(path)
    except (OSError, ValueError, EOFError) as exc:
        raise DatasetError(f"{path}: not a readable .npy file ({exc})") from exc
    if arr.ndim != 2 or arr.shape[1] != FEATURE_DIM:
        raise DatasetError(f"{path}: expected shape (T, {FEATURE_DIM}), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise DatasetError(f"{path}: contains NaN or inf values")
    return arr.astype(np.float32, copy=False)


def read_json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{path}: not a readable JSON file ({exc})") from exc
    if not isinstance(data, dict):
        raise DatasetError(f"{path}: expected a JSON object, got {type(data).__name__}")
    return data


def read_phi(path: Path) -> np.ndarray:
    """``phi/<id>.json`` as (g_z, w_x, w_y) float32."""
    data = read_json(path)
    try:
        gravity = float(data["gravity"])
        wind = [float(w) for w in data["wind"]]
    except (KeyError, TypeError, ValueError) as exc:
        raise DatasetError(f"{path}: expected {{'gravity': number, 'wind': [w_x, w_y]}}, got {data!r}") from exc
    if len(wind) != 2 or not all(map(math.isfinite, [gravity, *wind])):
        raise DatasetError(f"{path}: expected finite gravity and two wind components, got {data!r}")
    return np.array([gravity, wind[0], wind[1]], dtype=np.float32)


def write_text_atomic(path: Path, text: str) -> None:
    """Write beside, then rename: an interrupted run never leaves a half-written file under the real name."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def write_json(path: Path, data: dict[str, Any]) -> None:
    write_text_atomic(path, json.dumps(data, indent=1, sort_keys=True) + "\n")


def write_npy(path: Path, array: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.npy")
    np.save(tmp, np.ascontiguousarray(array, dtype=np.float32))
    os.replace(tmp, path)


def check_new_folder(out: Path, what: str) -> None:
    """Refuse an ``out`` that exists and is not an empty folder: ``what`` (a command) writes a new one."""
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise DatasetError(f"out: {out} exists and is not empty; {what} writes a new folder")


@contextlib.contextmanager
def built_beside(out: Path, what: str, suffix: str) -> Iterator[Path]:
    """A temporary folder beside ``out`` (``.<name>.*<suffix>``) to write into; it is renamed to ``out`` when the
    block finishes and removed if it fails, so a failed run leaves nothing half-written under ``out``."""
    check_new_folder(out, what)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=suffix, dir=out.parent))
    try:
        yield tmp
        if out.is_dir():
            out.rmdir()  # empty (checked above)
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
