"""Argument types and argv handling the command-line tools share."""
from __future__ import annotations

import argparse
import re
from typing import Iterable, Sequence

#: A token that is a value though it starts with "-": a negative number or pair ("-10,0", "-1e1", "-.5", "-inf").
_NEGATIVE_VALUE = re.compile(r"-(\d|\.\d|inf|nan)", re.IGNORECASE)


def attach_negative_values(argv: Sequence[str], options: Iterable[str]) -> list[str]:
    """``argv`` with each of ``options`` that is followed by a negative value joined to it (``--wind=-10,0``).

    argparse takes a token starting with "-" for an option unless it is a plain negative number like "-1.62", so
    ``--wind -10,0`` or ``--gravity -1e1`` stopped with "expected one argument", a misleading message for an
    everyday request (a wind from the right, a gravity in another notation).
    """
    wanted, out = set(options), []
    tokens = list(argv)
    i = 0
    while i < len(tokens):
        if tokens[i] in wanted and i + 1 < len(tokens) and _NEGATIVE_VALUE.match(tokens[i + 1]):
            out.append(f"{tokens[i]}={tokens[i + 1]}")
            i += 2
        else:
            out.append(tokens[i])
            i += 1
    return out


def wind_pair(text: str) -> tuple[float, float]:
    """"WX,WY" -> (w_x, w_y); an argparse type (its error names the value)."""
    parts = text.split(",")
    try:
        if len(parts) == 2:
            return float(parts[0]), float(parts[1])
    except ValueError:
        pass
    raise argparse.ArgumentTypeError(f"expected two numbers WX,WY, got {text!r}")


def seed_value(text: str) -> int:
    """An argparse type for --seed: an integer in [0, simdiff.seeds.MAX_SEED]."""
    from simdiff.errors import ConfigError
    from simdiff.seeds import MAX_SEED, check_seed

    try:
        return check_seed(int(text))
    except (ValueError, ConfigError):
        raise argparse.ArgumentTypeError(f"expected an integer from 0 to {MAX_SEED}, got {text!r}") from None


def positive_int(text: str) -> int:
    """An argparse type: an integer >= 1 (threads, workers, counts)."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return value
