"""Keeping the EGM reply path quick between cycles: caches warmed before each sample, the
garbage collector run after the reply.

Both serve :class:`~latsim_egm.runner.EgmRunner`'s loop and change nothing it sends: the
warm-up works on a scratch session, the collector only moves collections in time.
"""

from __future__ import annotations

import gc

from latsim_egm.codec import RobotWare
from latsim_egm.session import EgmSession, Feedback

WARM_UP_LEAD_S = 0.0006
"""How long before the next EgmRobot is due the reply path is warmed (s, on the clock)."""

_LONGEST_PERIOD_S = 0.1
"""Gaps between feedback longer than this are not taken as the sample period."""


class ReplyPathWarmUp:
    """Decode and answer the last EgmRobot again, on a scratch session, just before the
    next one is due, so the real one finds the codec's code and data in the caches.

    Between samples the loop sleeps, and on a virtual machine its vCPU halts and the host
    runs other work there: the same receive + command then took 285 us p50 after a 12 ms
    sleep against 40 us back to back, and 134 us when this warm-up ran 0.3 ms before it
    (measured offline on a 2-vCPU VM). The scratch session is new each time and
    thrown away, so the run's session, counters and replies are untouched; nothing is sent.
    The next sample is expected one period (the last gap between feedback) after the last.

    :param robotware: the wire format of the run's session.
    :param active: ``False``: never warm (:meth:`due` is always ``None``).
    :param lead_s: how long before the expected sample to warm.
    """

    def __init__(self, robotware: RobotWare, active: bool, lead_s: float = WARM_UP_LEAD_S) -> None:
        self._robotware = robotware
        self._active = active
        self._lead = lead_s
        self._last_rx: float | None = None
        self._period: float | None = None
        self._due: float | None = None
        self.warm_ups = 0
        """Warm-ups run so far."""

    @property
    def due(self) -> float | None:
        """When to warm next (clock time), or ``None`` (done for this sample, or no period
        known yet)."""
        return self._due

    def on_feedback(self, t_rx: float) -> None:
        """A feedback arrived at *t_rx*: plan the warm-up before the next one."""
        last = self._last_rx
        if last is not None and 0.0 < t_rx - last < _LONGEST_PERIOD_S:
            self._period = t_rx - last
        self._last_rx = t_rx
        period = self._period
        self._due = t_rx + period - self._lead if self._active and period is not None else None

    def run(self, data: bytes | None, now: float) -> None:
        """Warm on *data* (the last EgmRobot's bytes) at *now*; once per sample. A loop that
        woke more than half the lead late does not warm: the sample is about to arrive, and
        it would wait in the socket behind the warm-up."""
        due, self._due = self._due, None
        if data is None or (due is not None and now - due > 0.5 * self._lead):
            return
        scratch = EgmSession(self._robotware)
        if isinstance(scratch.receive(data, now), Feedback):
            scratch.command(now, None, None)
        self.warm_ups += 1


class GcBetweenCycles:
    """Python's cyclic garbage collector moved off the reply path, for one run.

    Automatic collection runs wherever an allocation crosses the threshold, the reply path
    included, and a full collection of a process that has imported pandas and pyarrow
    takes tens of ms (one per ~10 s run was seen inside the loop at 4 ms). During the run
    the collector is disabled and everything alive at the start is frozen
    (:func:`gc.freeze`: never scanned again); after each reply, once as many allocations
    as the automatic threshold have accumulated, the young generation is collected (every
    tenth time the middle one too), the way automatic collection would, but between
    cycles. The oldest generation is not collected during the run (what the loop keeps,
    the trace's rows, is alive anyway). :meth:`stop` restores the collector.

    :param active: ``False``: change nothing (the automatic collector runs).
    """

    def __init__(self, active: bool) -> None:
        self._active = active
        self._was_enabled = gc.isenabled()
        self._threshold = max(1, gc.get_threshold()[0])
        self._collections = 0
        if active:
            gc.freeze()
            gc.disable()

    def after_reply(self) -> None:
        """Collect the young generation if it is due (call just after a reply)."""
        if self._active and gc.get_count()[0] >= self._threshold:
            self._collections += 1
            gc.collect(1 if self._collections % 10 == 0 else 0)

    def stop(self) -> None:
        """The collector as it was before the run."""
        if self._active:
            self._active = False
            gc.unfreeze()
            if self._was_enabled:
                gc.enable()


__all__ = ["WARM_UP_LEAD_S", "GcBetweenCycles", "ReplyPathWarmUp"]
