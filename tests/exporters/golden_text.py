"""Golden-file comparison for text formats: tokens must match exactly, numbers to a tolerance.

Set SIMDIFF_UPDATE_GOLDEN=1 to rewrite the golden files (then review the diff before committing it).
"""
from __future__ import annotations

import os
import re
from pathlib import Path

GOLDEN = Path(__file__).with_name("golden")
_NUMBER = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")
_SPLIT = re.compile(r"[\s(),\[\]]+")


def assert_matches_golden(text: str, name: str, *, tolerance: float = 2e-6) -> None:
    path = GOLDEN / name
    if os.environ.get("SIMDIFF_UPDATE_GOLDEN") == "1":
        path.write_text(text)
    golden = path.read_text()
    got, want = [t for t in _SPLIT.split(text) if t], [t for t in _SPLIT.split(golden) if t]
    assert len(got) == len(want), f"{name}: {len(got)} tokens, golden has {len(want)}"
    for i, (a, b) in enumerate(zip(got, want)):
        if _NUMBER.match(a) and _NUMBER.match(b):
            assert abs(float(a) - float(b)) <= tolerance, f"{name}: token {i}: {a} != {b}"
        else:
            assert a == b, f"{name}: token {i}: {a!r} != {b!r}"
