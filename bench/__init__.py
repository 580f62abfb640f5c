"""Benchmarks: ``python -m bench NAME`` runs ``bench/NAME.py`` and records its figures in ``bench/RESULTS.md``.

A benchmark module defines ``run(argv: list[str]) -> str``: it measures (side by side in one run, as ratios where
timings are compared, since these machines are noisy) and returns a Markdown section of its figures.
"""
