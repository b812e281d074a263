"""Clocks: one protocol, three implementations.

Everything in latsim that needs the time takes it as an argument (``now``); only the
drivers at the edge (the SimPy model, the real-time runner, tests) own a clock and read it.

- :class:`SimClock` reads a SimPy environment's virtual time, kept in integer ticks of
  1/3000 s (:mod:`latsim.ticks`), and returns it in seconds.
- :class:`WallClock` reads :func:`time.monotonic`, optionally shifted by an offset.
- :class:`ManualClock` is set or advanced by hand and refuses to go backwards.
- :class:`ScaledWallClock` is real time sped up by a constant factor, shared by the threads
  of a wall-clock test so that a run of a few simulated seconds takes less wall time.
"""

from __future__ import annotations

import time
from typing import Protocol, final, runtime_checkable

from latsim.errors import ConfigError, TimeWentBackwards
from latsim.ticks import TICKS_PER_SECOND


@runtime_checkable
class Clock(Protocol):
    """A source of time in seconds on one monotonic timeline."""

    def now(self) -> float:
        """Return the current time in seconds."""
        ...

    def seconds_until(self, deadline: float) -> float:
        """Return how many real seconds a driver must wait to reach *deadline* (>= 0)."""
        ...


class SimEnvironment(Protocol):
    """What :class:`SimClock` reads of a SimPy environment (``simpy.Environment`` or
    ``simpy.rt.RealtimeEnvironment``; no SimPy import is needed here)."""

    @property
    def now(self) -> float:
        """The environment's time in its own unit."""
        ...


@final
class SimClock:
    """Virtual time of a SimPy environment, in seconds.

    :param env: the environment; its time unit is one tick.
    :param ticks_per_second: ticks per second of the environment's time (the simulated
        cell's 3000; 1 for an environment that counts seconds).

    Waiting costs no real time in a plain environment; in a real-time environment
    (anything with a ``factor``, wall seconds per tick, as ``simpy.rt.RealtimeEnvironment``)
    :meth:`seconds_until` is the wall time the environment will take to get there.
    """

    __slots__ = ("_env", "_tps")

    def __init__(self, env: SimEnvironment, ticks_per_second: float = TICKS_PER_SECOND) -> None:
        if not ticks_per_second > 0:
            raise ConfigError(f"SimClock ticks_per_second must be > 0, got {ticks_per_second!r}")
        self._env = env
        self._tps = ticks_per_second

    @property
    def env(self) -> SimEnvironment:
        """The environment whose time this clock reads."""
        return self._env

    def now(self) -> float:
        return self._env.now / self._tps

    def seconds_until(self, deadline: float) -> float:
        factor = getattr(self._env, "factor", None)
        if factor is None:
            return 0.0
        return max(0.0, (deadline * self._tps - self._env.now) * float(factor))


@final
class WallClock:
    """Real monotonic time, ``time.monotonic() + offset``.

    :param offset: added to every reading; a nonzero offset makes code that compares
        against ``time.monotonic()`` directly fail fast instead of working by accident.
    """

    __slots__ = ("_offset",)

    def __init__(self, offset: float = 0.0) -> None:
        self._offset = float(offset)

    def now(self) -> float:
        return time.monotonic() + self._offset

    def seconds_until(self, deadline: float) -> float:
        return max(0.0, deadline - self.now())


@final
class ManualClock:
    """A clock that moves only when told to; for tests and offline replay.

    :param start: the initial time in seconds.
    """

    __slots__ = ("_now",)

    def __init__(self, start: float = 0.0) -> None:
        self._now = float(start)

    def now(self) -> float:
        return self._now

    def seconds_until(self, deadline: float) -> float:
        return max(0.0, deadline - self._now)

    def set(self, t: float) -> None:
        """Jump to time *t*; raises :class:`TimeWentBackwards` if *t* is earlier than now."""
        if t < self._now:
            raise TimeWentBackwards(
                f"ManualClock.set expected a time >= {self._now!r} s, got {t!r} s"
            )
        self._now = float(t)

    def advance(self, dt: float) -> float:
        """Move forward by *dt* >= 0 seconds and return the new time."""
        if dt < 0:
            raise TimeWentBackwards(f"ManualClock.advance expected dt >= 0 s, got {dt!r} s")
        self._now += float(dt)
        return self._now


@final
class ScaledWallClock:
    """Wall time sped up by *scale*: ``(time.monotonic() - start) * scale + origin``.

    Every thread that reads one instance sees one timeline, so a real-time driver and its
    peer (the EGM runner and the virtual controller) can run *scale* times faster than real
    time with real sockets and threads. ``seconds_until`` converts back to wall seconds.

    :param scale: clock seconds per wall second (> 0; 1 is real time).
    :param origin: the reading at construction.
    :raises ConfigError: if *scale* is not a finite number > 0.
    """

    __slots__ = ("_origin", "_scale", "_start")

    def __init__(self, scale: float = 1.0, origin: float = 0.0) -> None:
        if not (isinstance(scale, int | float) and 0.0 < scale < float("inf")):
            raise ConfigError(f"ScaledWallClock scale must be a finite number > 0, got {scale!r}")
        self._scale = float(scale)
        self._origin = float(origin)
        self._start = time.monotonic()

    @property
    def scale(self) -> float:
        """Clock seconds per wall second."""
        return self._scale

    def now(self) -> float:
        return (time.monotonic() - self._start) * self._scale + self._origin

    def seconds_until(self, deadline: float) -> float:
        return max(0.0, (deadline - self.now()) / self._scale)
