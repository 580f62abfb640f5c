"""Evaluation: physical plausibility (numpy) and text-motion metrics (T2M protocol).

Kept light: importing the package loads numpy and scipy only. ``physics_metrics`` is the function (re-exported
here eagerly so the package attribute is always the function, never the submodule of the same name); the
evaluator and anything that needs torch are imported from their own submodules on first use.
"""
from typing import Any

from simdiff.evaluation.physics_metrics import physics_metrics

__all__ = ["physics_metrics", "load_evaluator", "TextMotionEvaluator", "EvaluatorFiles", "train_evaluator"]

# Text-motion evaluator names, imported on first use (they load torch).
_LAZY = {"load_evaluator": "evaluator", "TextMotionEvaluator": "evaluator", "EvaluatorFiles": "evaluator",
         "train_evaluator": "train_evaluator"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f"simdiff.evaluation.{_LAZY[name]}"), name)
    raise AttributeError(f"module 'simdiff.evaluation' has no attribute {name!r}")
