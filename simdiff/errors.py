"""The project's exception types. Each names the argument or file and what was wrong with it.

They subclass the builtin a caller would expect (``ValueError`` for bad values, ``FileNotFoundError`` for
missing files), so ``except ValueError`` keeps working for code that does not know our types.
"""
from __future__ import annotations


class SimDiffError(Exception):
    """Base class of every error SimDiff raises on purpose."""


class InvalidMotionError(SimDiffError, ValueError):
    """A motion array has the wrong shape, too few frames, or non-finite values."""


class MocapFormatError(SimDiffError, ValueError):
    """A motion file (BVH, NPY, NPZ, results.npy) is malformed, truncated or cannot be mapped."""


class InvalidEnvironmentError(SimDiffError, ValueError):
    """Gravity, wind or friction outside what the simulator accepts."""


class ConfigError(SimDiffError, ValueError):
    """A configuration, sampler name, checkpoint or request parameter is not valid."""


class CheckpointError(SimDiffError, ValueError):
    """A checkpoint does not match the model it is loaded into (keys, shapes, encoder)."""


class MissingAssetError(SimDiffError, FileNotFoundError):
    """A file the user must supply (CLIP weights, SMPL model, MDM checkpoint, T2M evaluator) is missing."""


class DatasetError(SimDiffError, ValueError):
    """A dataset folder or one of its files is missing or malformed."""


class ExportError(SimDiffError, ValueError):
    """An exporter was given an option or output path it cannot use."""
