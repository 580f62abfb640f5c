"""Shared fixtures: the real data in ../shared (skipped with a clear message where it is absent)."""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"


def load_example(relative: str) -> ModuleType:
    """An example script of the repo (``examples/...py``) imported as a module, registered under its file's stem
    (dataclasses look their module up while the file executes)."""
    path = REPO / relative
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def shared_path(*parts: str) -> Path:
    """A path inside ../shared, or skip the test saying what is missing."""
    path = SHARED.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"shared data not found: {path} (tests read real data from ../shared beside the repo)")
    return path


@pytest.fixture
def shared() -> Path:
    return shared_path()


@pytest.fixture
def mocap_joints_dir() -> Path:
    return shared_path("mocap", "joints22")
