"""Integer simulation ticks at 3 kHz, so periods of 4 ms, 12 ms and 1/60 s never drift.

``1/60 s`` has no exact binary floating-point value, so a clock that adds periods drifts and
two processes with commensurate periods stop meeting. At 3000 ticks per second every period
of the simulated cell is a whole number of ticks (reference/plant-model.md §4): 4 ms = 12,
12 ms = 36, 1/60 s = 50, 82 ms = 246, 100 ms = 300, 225 ms = 675. The F/T sensor's internal
rate (paper, "Force/torque": 3000 Hz) is one tick.

Times in seconds are converted once, at the edge, and checked; arithmetic then happens on
integers and is converted back with :func:`ticks_to_seconds`.
"""

from __future__ import annotations

import math
from typing import Final

from latsim.errors import ConfigError

TICKS_PER_SECOND: Final[int] = 3000
"""Tick rate of the simulated cell (Hz)."""

TICK_S: Final[float] = 1.0 / TICKS_PER_SECOND
"""Length of one tick (s)."""

_TOLERANCE_TICKS: Final[float] = 1e-6
"""A time within this many ticks of a tick is that tick (absorbs float error in ``n * dt``)."""


def ticks_to_seconds(ticks: int) -> float:
    """Time in seconds of tick *ticks* (``ticks / 3000``, correctly rounded).

    :param ticks: a tick count.
    """
    return ticks / TICKS_PER_SECOND


def seconds_to_ticks(seconds: float, *, what: str = "time") -> int:
    """The tick count of *seconds*, which must lie on the 3 kHz grid.

    :param seconds: a time or duration in seconds.
    :param what: name of the quantity, used in the error message.
    :raises ConfigError: if *seconds* is not finite or not a whole number of ticks.
    """
    exact = _checked_ticks(seconds, what)
    nearest = round(exact)
    if abs(exact - nearest) > _TOLERANCE_TICKS:
        raise ConfigError(
            f"{what} must be a whole number of 1/{TICKS_PER_SECOND} s ticks, "
            f"got {seconds!r} s = {exact!r} ticks"
        )
    return int(nearest)


def floor_ticks(seconds: float, *, what: str = "time") -> int:
    """The last tick at or before *seconds* (a time just below a tick by float error counts).

    :param seconds: a time in seconds.
    :param what: name of the quantity, used in the error message.
    :raises ConfigError: if *seconds* is not finite.
    """
    return math.floor(_checked_ticks(seconds, what) + _TOLERANCE_TICKS)


def ceil_ticks(seconds: float, *, what: str = "time") -> int:
    """The first tick at or after *seconds* (a time just above a tick by float error counts).

    :param seconds: a time in seconds.
    :param what: name of the quantity, used in the error message.
    :raises ConfigError: if *seconds* is not finite.
    """
    return math.ceil(_checked_ticks(seconds, what) - _TOLERANCE_TICKS)


def whole_multiple(period_s: float, base_s: float, *, what: str) -> int:
    """How many *base_s* periods make *period_s*; it must be a whole number >= 0.

    Used for "SampleRate takes multiples of 4 ms" and "the pipeline delay is a whole number
    of controller cycles".

    :param period_s: the longer period (s), >= 0.
    :param base_s: the base period (s), > 0.
    :param what: name of the quantity, used in the error message.
    :raises ConfigError: if either is not finite, *base_s* <= 0, *period_s* < 0, or the
        ratio is not a whole number.
    """
    if not (math.isfinite(period_s) and math.isfinite(base_s)) or base_s <= 0.0:
        raise ConfigError(
            f"{what}: expected a finite period >= 0 over a finite base > 0, "
            f"got {period_s!r} s over {base_s!r} s"
        )
    if period_s < 0.0:
        raise ConfigError(f"{what} must be >= 0 s, got {period_s!r} s")
    ratio = period_s / base_s
    nearest = round(ratio)
    if abs(ratio - nearest) > 1e-9 * max(1.0, abs(ratio)):
        raise ConfigError(
            f"{what} must be a whole multiple of {base_s!r} s, got {period_s!r} s "
            f"({ratio!r} periods)"
        )
    return int(nearest)


def _checked_ticks(seconds: float, what: str) -> float:
    value = float(seconds)
    if not math.isfinite(value):
        raise ConfigError(f"{what} must be a finite time in seconds, got {seconds!r}")
    return value * TICKS_PER_SECOND
