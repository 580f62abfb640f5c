"""200 requests at once into a real daemon subprocess (the mocap job), under inotify and under polling."""
from __future__ import annotations

import collections
from pathlib import Path

import pytest

from tests.watcher.conftest import ledger
from tests.watcher.flood import check_flood, drop_flood


@pytest.mark.parametrize("observer", [
    "inotify", pytest.param("polling", marks=pytest.mark.slow)])
def test_200_mixed_requests_each_end_up_done_or_failed_exactly_once(daemons, tmp_path: Path, observer):
    args = ["--settle", "3", "--workers", "2"] + (["--poll"] if observer == "polling" else [])
    d = daemons(*args)
    flood = drop_flood(d.root / "incoming", {"frames": 20}, n=200)
    check_flood(d.root, flood, timeout=90, output_suffix=".npz")
    runs = collections.Counter(ledger(tmp_path))
    assert sum(runs.values()) == len(flood.valid) and set(runs.values()) == {1}
    assert d.stop() == 0
    text = d.text()
    assert text.count(": claimed") == 200 and "Traceback" not in text
