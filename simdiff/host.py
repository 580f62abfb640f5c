"""What machine a measurement ran on, in one line: timings are only comparable on the same CPU.

Sessions have run on different CPUs (an AMX-capable one and an AVX2-only AMD EPYC, where bf16 is emulated and
every step is slower), so reports and benchmark entries name the CPU, its core count and whether bf16 is native.
"""
from __future__ import annotations

import os
import platform
from pathlib import Path


def cpu_model() -> str:
    """The CPU's model name (Linux: /proc/cpuinfo), else what ``platform`` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def describe() -> str:
    """E.g. "AMD EPYC, 2 cores, bf16 emulated (no AMX / AVX512-BF16)"."""
    from simdiff.diffusion.sampling import native_bf16

    bf16 = "bf16 native" if native_bf16("cpu") else "bf16 emulated (no AMX / AVX512-BF16)"
    return f"{cpu_model()}, {os.cpu_count()} cores, {bf16}"
