"""200 requests dropped at once into the production ``simdiff-watch`` (real pipeline, tiny checkpoint, verify off,
1 s motions): valid, invalid, garbage, empty and slowly written, under inotify and under polling."""
from __future__ import annotations

from pathlib import Path

import pytest

from tests.watcher.flood import check_flood, drop_flood
from tests.watcher.tiny_model import NAME

FAST = {"model": NAME, "verify": False, "frames": 20, "sampler": "ddim:5", "formats": ["bvh"]}


@pytest.mark.parametrize("observer", ["inotify", pytest.param("polling", marks=pytest.mark.slow)])
def test_200_mixed_requests_each_end_up_done_or_failed_exactly_once(daemons, tiny_models: Path, observer):
    args = ["--settle", "3", "--workers", "2", "--models", str(tiny_models), "--no-warm"]
    d = daemons(*args, *(["--poll"] if observer == "polling" else []), real=True)
    flood = drop_flood(d.root / "incoming", FAST, n=200)
    check_flood(d.root, flood, timeout=120, output_suffix=".bvh")
    assert d.stop() == 0
    text = d.text()
    assert text.count(": claimed") == 200 and text.count(": running (attempt 1/3)") == len(flood.valid)
    assert "Traceback" not in text and "internal error" not in text
