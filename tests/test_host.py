"""simdiff.host: the one-line machine description reports and benchmark entries carry."""
from __future__ import annotations

import os
from pathlib import Path

import torch

from simdiff import host


def test_describe_names_the_cpu_its_cores_and_whether_bf16_is_native():
    text = host.describe()
    assert text.startswith(host.cpu_model()) and f"{os.cpu_count()} cores" in text
    native = bool(torch.cpu._is_amx_tile_supported() or torch.cpu._is_avx512_bf16_supported())
    assert ("bf16 native" in text) == native and ("bf16 emulated" in text) == (not native)


def test_cpu_model_reads_cpuinfo_and_falls_back_without_it(monkeypatch):
    if Path("/proc/cpuinfo").exists():
        names = [line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                 if line.startswith("model name")]
        if names:
            assert host.cpu_model() == names[0]

    def unreadable(self, *args, **kwargs):
        raise OSError("no /proc here")

    monkeypatch.setattr(Path, "read_text", unreadable)
    assert host.cpu_model()  # platform's answer, never empty
