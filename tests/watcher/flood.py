"""200 requests dropped at once into a hot folder: valid, invalid, garbage, empty and slowly written.

``drop_flood`` writes them (the slow writers on threads) and returns what each file is; ``check_flood`` waits
until the daemon has settled everything and checks the outcome file by file.
"""
from __future__ import annotations

import dataclasses
import json
import os
import random
import threading
import time
from pathlib import Path

from tests.watcher.conftest import listing, wait_for


@dataclasses.dataclass
class Flood:
    valid: dict[str, bytes]  # job id -> bytes (ends in done/)
    refused: dict[str, tuple[bytes, str]]  # job id -> (bytes, expected stage) (ends in failed/)
    writers: list[threading.Thread]


def _valid(rng: random.Random, i: int, base: dict) -> dict:
    req = {**base, "prompt": rng.choice(["a person walks forward", "a person jumps", "someone waves"]),
           "seed": i, "gravity": rng.choice([-9.81, -1.62, -3.7]), "wind": [rng.uniform(-5, 5), 0.0]}
    if i % 3 == 0:
        req["name"] = f"shot_{i:03d}"
    return req


INVALID = [
    ({"prompt": "walk", "gravity": 12}, "schema"),
    ({"prompt": "walk", "name": "../../../etc/owned"}, "schema"),
    ({"prompt": "walk", "model": "../../secrets"}, "schema"),
    ({"prompt": "walk", "num_samples": 100000}, "schema"),
    ({"prompt": "walk", "seconds": 3600}, "schema"),
    ({"gravity": -9.81}, "schema"),
    ({"prompt": "walk", "formats": ["fbx"]}, "schema"),
    ({"prompt": "walk", "unknown_field": 1}, "schema"),
    ([1, 2, 3], "schema"),
]
GARBAGE = [b'{"prompt": "walk", ', b"\x00\x01\x02\xff" * 10, b"not json at all", b'{"prompt": NaN}',
           b"[" * 40000, b'{"a": 1} trailing']


def drop_flood(incoming: Path, base: dict, n: int = 200, seed: int = 0, slow_s: float = 2.0) -> Flood:
    """Write ``n`` request files at once; slow writers take ``slow_s`` seconds, in pieces, in place."""
    rng = random.Random(seed)
    valid: dict[str, bytes] = {}
    refused: dict[str, tuple[bytes, str]] = {}
    slow: dict[str, bytes] = {}
    for i in range(n):
        job_id = f"r{i:03d}"
        kind = i % 10
        if kind in (0, 1, 2, 3, 4):
            data = json.dumps(_valid(rng, i, base)).encode()
            valid[job_id] = data
            tmp = incoming / f".{job_id}.json.tmp"
            tmp.write_bytes(data)
            os.rename(tmp, incoming / f"{job_id}.json")
        elif kind in (5, 6):
            obj, stage = INVALID[i % len(INVALID)]
            data = json.dumps(obj).encode()
            refused[job_id] = (data, stage)
            (incoming / f"{job_id}.json").write_bytes(data)
        elif kind == 7:
            data = GARBAGE[i % len(GARBAGE)]
            refused[job_id] = (data, "parse")
            (incoming / f"{job_id}.json").write_bytes(data)
        elif kind == 8:
            refused[job_id] = (b"", "parse")
            (incoming / f"{job_id}.json").write_bytes(b"")
        else:
            data = json.dumps(_valid(rng, i, base), indent=2).encode()
            valid[job_id] = data
            slow[job_id] = data

    def write_slowly(path: Path, data: bytes) -> None:
        pieces = 5
        with open(path, "wb") as fh:
            for k in range(pieces):
                fh.write(data[k * len(data) // pieces:(k + 1) * len(data) // pieces])
                fh.flush()
                time.sleep(slow_s / pieces)

    writers = [threading.Thread(target=write_slowly, args=(incoming / f"{j}.json", d)) for j, d in slow.items()]
    for w in writers:
        w.start()
    return Flood(valid, refused, writers)


def check_flood(root: Path, flood: Flood, timeout: float, output_suffix: str) -> None:
    for w in flood.writers:
        w.join()
    total = len(flood.valid) + len(flood.refused)

    def settled() -> bool:
        n_done = len(listing(root / "done"))
        n_failed = len([p for p in listing(root / "failed") if p.endswith(".error.json")])
        return not listing(root / "incoming") and not listing(root / "processing") and n_done + n_failed == total

    wait_for(settled, timeout, f"{total} requests to be done or failed", every=0.2)
    assert listing(root / "done") == sorted(flood.valid)
    for job_id, data in flood.valid.items():
        folder = root / "done" / job_id
        assert (folder / "request.json").read_bytes() == data
        result = json.loads((folder / "result.json").read_text())
        assert result["job"]["id"] == job_id and result["job"]["attempts"] == 1
        name = result["request"]["name"]
        assert name == (json.loads(data).get("name") or job_id)
        files = [p for p in listing(folder) if p not in ("request.json", "result.json")]
        assert files and all(f.startswith(name) for f in files) and any(f.endswith(output_suffix) for f in files)
        assert sorted(o["path"] for o in result["outputs"]) == sorted(files)
    expected_failed = sorted([f"{j}.json" for j in flood.refused] + [f"{j}.error.json" for j in flood.refused])
    assert listing(root / "failed") == expected_failed
    for job_id, (data, stage) in flood.refused.items():
        assert (root / "failed" / f"{job_id}.json").read_bytes() == data  # byte for byte
        err = json.loads((root / "failed" / f"{job_id}.error.json").read_text())
        assert err["stage"] == stage, (job_id, data[:60], err)
        assert err["message"] and err["errors"] and all(e["path"].startswith("$") for e in err["errors"])
    assert not (root.parent / "etc").exists() and not (root / "etc").exists()
