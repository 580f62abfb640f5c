"""``python -m bench [NAME] [ARGS...]``: run one benchmark, print its figures, append them dated to RESULTS.md."""
from __future__ import annotations

import datetime
import importlib
import pkgutil
import platform
import sys
import time
from pathlib import Path

import bench
from simdiff import host

RESULTS = Path(__file__).with_name("RESULTS.md")
HEADER = "# Benchmark results\n\nAppended by `python -m bench NAME`; newest last. Each entry says when, where and how it ran.\n"


def available() -> list[str]:
    return sorted(m.name for m in pkgutil.iter_modules(bench.__path__) if not m.name.startswith("_"))


def main(argv: list[str]) -> int:
    names = available()
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__.strip())
        print("benchmarks: " + ", ".join(names))
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in names:
        print(f"unknown benchmark {name!r}; available: {', '.join(names)}", file=sys.stderr)
        return 2
    module = importlib.import_module(f"bench.{name}")
    start = time.perf_counter()
    body = module.run(rest).rstrip() + "\n"
    wall = time.perf_counter() - start
    stamp = datetime.datetime.now().strftime("%Y-%m-%d %H:%M")
    where = (f"{platform.machine()}, {host.describe()}, {platform.python_version()}, "
             f"args {' '.join(rest) or '(none)'}, {wall:.0f} s")
    section = f"\n## {name} — {stamp}\n\n_{where}_\n\n{body}"
    print(section)
    if not RESULTS.exists():
        RESULTS.write_text(HEADER)
    with RESULTS.open("a") as fh:
        fh.write(section)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
