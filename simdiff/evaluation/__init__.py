"""Evaluation: physical plausibility (numpy) and text-motion metrics (T2M protocol).

Kept light: importing the package loads numpy and scipy only. ``physics_metrics`` is the function (re-exported
here eagerly so the package attribute is always the function, never the submodule of the same name); the
evaluator and anything that needs torch are imported from their own submodules on first use.
"""
from simdiff.evaluation.physics_metrics import physics_metrics

__all__ = ["physics_metrics"]
