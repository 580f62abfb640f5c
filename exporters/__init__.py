"""Exporters: write a ``simdiff.Motion`` as USD (UsdSkel), BVH, NPZ or a preview. They never import the model.

Each format is one module with ``write(motion, path, *, <keyword-only options>) -> Path``; the writers are
re-exported here as ``write_usd``, ``write_bvh``, ``write_npz`` and ``write_preview``, loaded on first use so that
``import exporters`` stays cheap (no pxr, Pillow or torch until a writer is called).
"""
from __future__ import annotations

import importlib
from typing import Any

_WRITERS = {"write_usd": "usd", "write_bvh": "bvh", "write_npz": "npz", "write_preview": "preview"}

__all__ = list(_WRITERS)


def __getattr__(name: str) -> Any:
    if name in _WRITERS:
        return importlib.import_module(f"exporters.{_WRITERS[name]}").write
    raise AttributeError(f"module 'exporters' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(list(globals()) + __all__)
