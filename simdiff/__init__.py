"""SimDiff: physically plausible text-to-motion with gravity and wind, delivered to animation pipelines.

``import simdiff`` stays light (numpy only): ``simdiff.generate`` loads torch and the model on first use.
"""
from __future__ import annotations

from typing import Any

from simdiff.motion_value import Motion

__version__ = "0.1.0"

__all__ = ["Motion", "generate", "__version__"]


def __getattr__(name: str) -> Any:
    # Lazy so that exporters and the watcher can import simdiff.Motion without paying for torch.
    if name == "generate":
        from simdiff.generation import generate

        return generate
    raise AttributeError(f"module 'simdiff' has no attribute {name!r}")
