"""``Environment``: the physical parameters phi = (gravity, wind) a motion is simulated under, validated once.

Physics frame (the project's convention): ``gravity`` is g_z, the vertical component in m/s^2, acting along -Y of
the motion frame when negative; ``wind = (w_x, w_y)`` in newtons pushes along +X (the body's left at frame 0) and
+Z (the initial facing direction) of the clip's canonical frame. How the wind force is spread over the body is
decided in :mod:`simdiff.physics.wind`.

Ranges. Documented (the SimDiff paper's training ranges): g_z in [-20, -1] m/s^2, each wind component in
[-10, 10] N, friction in [0.3, 2]. Values outside those but still physical are accepted with a warning (the
controller was not tuned there); absurd values are refused with :class:`InvalidEnvironmentError`.
"""
from __future__ import annotations

import dataclasses
import logging
import math
from typing import Any

from simdiff.errors import InvalidEnvironmentError
from simdiff.skeleton import FPS

log = logging.getLogger(__name__)

EARTH_GRAVITY = -9.81

#: (documented range, accepted range) per parameter; outside the first warns, outside the second refuses.
GRAVITY_RANGE = ((-20.0, -1.0), (-100.0, 0.0))
WIND_RANGE = ((-10.0, 10.0), (-100.0, 100.0))
FRICTION_RANGE = ((0.3, 2.0), (0.01, 10.0))
#: Simulation steps must tile a 20 fps frame exactly; 1/60 is the coarsest step that still tracks contacts.
TIMESTEP_RANGE = (1.0 / 2000.0, 1.0 / 60.0)


def _number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) and not hasattr(value, "__float__"):
        raise InvalidEnvironmentError(f"Environment.{name}: expected a number, got {value!r}")
    try:
        out = float(value)
    except (TypeError, ValueError) as exc:
        raise InvalidEnvironmentError(f"Environment.{name}: expected a number, got {value!r}") from exc
    if not math.isfinite(out):
        raise InvalidEnvironmentError(f"Environment.{name}: expected a finite number, got {value!r}")
    return out


def _check_range(name: str, value: float, ranges: tuple[tuple[float, float], tuple[float, float]], unit: str) -> None:
    (lo, hi), (hard_lo, hard_hi) = ranges
    if not hard_lo <= value <= hard_hi:
        raise InvalidEnvironmentError(
            f"Environment.{name}: {value:g} {unit} is outside what the simulator accepts [{hard_lo:g}, {hard_hi:g}] "
            f"(documented range [{lo:g}, {hi:g}])"
        )
    if not lo <= value <= hi:
        log.warning("Environment.%s = %g %s is outside the documented range [%g, %g]; the controller was not tuned "
                    "there", name, value, unit, lo, hi)


@dataclasses.dataclass(frozen=True)
class Environment:
    """Gravity g_z (m/s^2, negative = down), wind (w_x, w_y) in N, ground friction, simulation step (s)."""

    gravity: float = EARTH_GRAVITY
    wind: tuple[float, float] = (0.0, 0.0)
    friction: float = 1.0
    timestep: float = 1.0 / 120.0

    def __post_init__(self) -> None:
        gravity = _number("gravity", self.gravity)
        if gravity == 0.0:  # before the range check, which would warn about a value it then refuses
            raise InvalidEnvironmentError("Environment.gravity: 0 m/s^2 leaves nothing to stand on; use a value < 0")
        _check_range("gravity", gravity, GRAVITY_RANGE, "m/s^2")
        try:
            wind = tuple(self.wind)
        except TypeError as exc:
            raise InvalidEnvironmentError(f"Environment.wind: expected two numbers (w_x, w_y), got {self.wind!r}") from exc
        if len(wind) != 2:
            raise InvalidEnvironmentError(f"Environment.wind: expected two numbers (w_x, w_y), got {self.wind!r}")
        wind = tuple(_number(f"wind[{i}]", w) for i, w in enumerate(wind))
        for i, w in enumerate(wind):
            _check_range(f"wind[{i}]", w, WIND_RANGE, "N")
        friction = _number("friction", self.friction)
        _check_range("friction", friction, FRICTION_RANGE, "")
        timestep = _number("timestep", self.timestep)
        lo, hi = TIMESTEP_RANGE
        if not lo <= timestep <= hi + 1e-12:
            raise InvalidEnvironmentError(
                f"Environment.timestep: expected a step in [{lo:.5g}, {hi:.5g}] s, got {timestep:.5g}")
        steps = 1.0 / (FPS * timestep)
        if abs(steps - round(steps)) > 1e-6:
            raise InvalidEnvironmentError(
                f"Environment.timestep: 1/{FPS} s must be a whole number of steps, got {timestep:.6g} s "
                f"({steps:.3f} steps per frame); use e.g. 1/120 or 1/240")
        object.__setattr__(self, "gravity", gravity)
        object.__setattr__(self, "wind", wind)
        object.__setattr__(self, "friction", friction)
        object.__setattr__(self, "timestep", timestep)

    @property
    def steps_per_frame(self) -> int:
        """Simulation steps per 20 fps motion frame."""
        return int(round(1.0 / (FPS * self.timestep)))

    @property
    def gravity_ratio(self) -> float:
        """|g_z| relative to Earth's, the factor the controller scales its effort limits with."""
        return abs(self.gravity) / abs(EARTH_GRAVITY)

    @property
    def recorded(self) -> bool:
        """Earth's gravity in still air, as every recording was made: there ``success`` (the global path kept) is
        the verdict; anywhere else ``tracked`` is, since the path is meant to change."""
        return self.gravity == EARTH_GRAVITY and not any(self.wind)

    def performed(self, success: bool, tracked: bool) -> bool:
        """Whether a projection performed the motion by the verdict that applies here (see ``recorded``)."""
        return bool(success if self.recorded else tracked)

    def to_dict(self) -> dict[str, Any]:
        return {"gravity": self.gravity, "wind": list(self.wind), "friction": self.friction, "timestep": self.timestep}
