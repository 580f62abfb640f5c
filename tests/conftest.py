"""Shared fixtures: the real data in ../shared (skipped with a clear message where it is absent)."""
from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"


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
