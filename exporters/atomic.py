"""Atomic output files: every exporter writes a temporary name in the target folder, then renames it.

A hot-folder consumer (or an animator double-clicking a file) therefore sees either no file or a complete one.
Libraries such as pxr, numpy and Pillow write by file name and pick the format from the extension, so this
helper hands out a temporary *path* that keeps the final suffix (``.walk.123-140.tmp.usda``); it is a dotfile so
scanners ignore it, and it is removed if the writer raises.
"""
from __future__ import annotations

import contextlib
import os
import threading
from pathlib import Path
from typing import Iterator

from simdiff.atomic_file import fsync_dir
from simdiff.errors import ExportError


def check_output_path(path: str | os.PathLike, suffixes: tuple[str, ...]) -> Path:
    """Validate an output path before any work: allowed suffix, existing writable folder, not a folder itself."""
    try:
        path = Path(path)
    except TypeError as exc:
        raise ExportError(f"path: expected a str or os.PathLike, got {type(path).__name__}") from exc
    suffix = "".join(path.suffixes[-1:]).lower()
    if suffix not in suffixes:
        raise ExportError(f"path {str(path)!r}: expected a file ending in one of {', '.join(suffixes)}, got {suffix or 'no suffix'!r}")
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise ExportError(f"path {str(path)!r}: output folder {str(folder)!r} does not exist")
    if path.is_dir():
        raise ExportError(f"path {str(path)!r}: is a folder, expected a file name")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ExportError(f"path {str(path)!r}: output folder {str(folder)!r} is not writable")
    return path


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success fsync it and rename it over ``path``.

    On any exception the temporary file is deleted and ``path`` is left as it was (absent or the old file).
    """
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}-{threading.get_ident()}.tmp{path.suffix}")
    try:
        yield tmp
        if not tmp.is_file():
            raise ExportError(f"path {str(path)!r}: the writer produced no file")
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except PermissionError as exc:
        raise ExportError(f"path {str(path)!r}: permission denied while writing ({exc})") from exc
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
    fsync_dir(path.parent)
