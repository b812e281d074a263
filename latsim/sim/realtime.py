"""Running the simulated cell in wall time, and how well it kept up.

``simpy.rt.RealtimeEnvironment`` holds every event back until its wall time. The cell's
time unit is a tick (1/3000 s), so real time, one simulated second per wall second, is a
SimPy ``factor`` of 1/3000 wall seconds per tick. It runs not strict: an event processed
late is processed anyway and the environment catches up, so the run is the same event
sequence as in virtual time (the same trace), only paced.

:class:`RealtimeMonitor` measures the pacing on a wall :class:`~latsim.clock.Clock`:

- the **real-time factor** is the simulated duration of the run over the wall time it
  took, from the start of :meth:`~latsim.sim.cell.Cell.run` to its end (1.0: kept pace;
  the environment never runs ahead of wall time, so a value above 1 means only rounding);
- an EGM cycle is **late** when its processing starts more than one EGM sample period
  (12 ms on the paper's cell, ``controller.sample_rate_s``) after its wall time, that is
  ``start + t_cycle``: the virtual controller would then have seen a whole cycle without
  an answer.
"""

from __future__ import annotations

from dataclasses import dataclass

import simpy.rt

from latsim.clock import Clock, WallClock
from latsim.ticks import TICKS_PER_SECOND

REALTIME_FACTOR = 1.0 / TICKS_PER_SECOND
"""Wall seconds per tick for real time (SimPy's ``factor``)."""


def realtime_environment() -> simpy.rt.RealtimeEnvironment:
    """A SimPy environment paced at one simulated second per wall second, not strict."""
    return simpy.rt.RealtimeEnvironment(factor=REALTIME_FACTOR, strict=False)


@dataclass(frozen=True, slots=True)
class RealtimeReport:
    """How a run in wall time kept pace.

    :param simulated_s: simulated duration of the run (s).
    :param wall_s: wall time it took (s).
    :param cycles: EGM cycles processed.
    :param late_cycles: cycles whose processing started more than *late_after_s* late.
    :param late_after_s: the lateness that makes a cycle late (one EGM sample period).
    :param max_lateness_s: the largest lateness of a cycle (s).
    """

    simulated_s: float
    wall_s: float
    cycles: int
    late_cycles: int
    late_after_s: float
    max_lateness_s: float

    @property
    def factor(self) -> float:
        """The real-time factor achieved: simulated over wall time (1.0 is real time)."""
        return self.simulated_s / self.wall_s if self.wall_s > 0 else float("inf")

    def summary(self) -> str:
        """One line for a person."""
        return (
            f"real-time factor {self.factor:.4f} ({self.simulated_s:.2f} s simulated in "
            f"{self.wall_s:.2f} s), {self.late_cycles} of {self.cycles} EGM cycles late "
            f"(started > {1000 * self.late_after_s:g} ms after their time; worst "
            f"{1000 * self.max_lateness_s:.1f} ms)"
        )


class RealtimeMonitor:
    """Measures the pacing of one run in a real-time environment.

    :param env: the environment the run is paced by (its clock is restarted at
        :meth:`start`).
    :param late_after_s: lateness above which an EGM cycle counts as late.
    :param clock: wall clock (default :class:`~latsim.clock.WallClock`).
    """

    def __init__(
        self,
        env: simpy.rt.RealtimeEnvironment,
        late_after_s: float,
        clock: Clock | None = None,
    ) -> None:
        self._env = env
        self._late_after_s = late_after_s
        self._clock = WallClock() if clock is None else clock
        self._start = 0.0
        self._cycles = 0
        self._late = 0
        self._worst = 0.0

    def start(self) -> None:
        """The run starts now: simulated time 0 is this wall instant."""
        self._env.sync()
        self._start = self._clock.now()

    def cycle(self, now: float) -> None:
        """An EGM cycle at simulated time *now* (s) starts being processed."""
        lateness = self._clock.now() - (self._start + now)
        self._cycles += 1
        self._worst = max(self._worst, lateness)
        if lateness > self._late_after_s:
            self._late += 1

    def report(self, simulated_s: float) -> RealtimeReport:
        """The pacing of the run so far, which has simulated *simulated_s* seconds."""
        return RealtimeReport(
            simulated_s=simulated_s,
            wall_s=self._clock.now() - self._start,
            cycles=self._cycles,
            late_cycles=self._late,
            late_after_s=self._late_after_s,
            max_lateness_s=self._worst,
        )


__all__ = ["REALTIME_FACTOR", "RealtimeMonitor", "RealtimeReport", "realtime_environment"]
