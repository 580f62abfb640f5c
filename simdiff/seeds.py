"""One rule for a seed at every entry point (``generate``, ``project``, the CLIs, the hot folder's request schema):
an integer in [0, 2^32 - 1]. torch and numpy generators, JSON and the NPZ's int64 field all hold it, where a larger
one failed inside torch or in the NPZ writer after the work was done."""
from __future__ import annotations

from typing import Any

import numpy as np

from simdiff.errors import ConfigError

MAX_SEED = 2 ** 32 - 1  # the request schema's "maximum" is the same number (tests/test_seeds.py)


def check_seed(value: Any, field: str = "seed") -> int:
    """``value`` as an int if it is an integer in [0, MAX_SEED], else a ConfigError naming ``field``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 <= value <= MAX_SEED:
        raise ConfigError(f"{field}: expected an integer from 0 to {MAX_SEED}, got {value!r}")
    return int(value)
