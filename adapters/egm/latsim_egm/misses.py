"""Who missed a cycle: the runner, or the virtual controller's own timing (sans-IO).

A real IRC5 sends one EgmRobot per sample on a hardware clock, so the sensor has one full
period from a sample's send to the next sample to have its reply in the controller's
queue. The virtual controller is a Python process that sleeps: it can wake late, send a
sample late, and then read the next sample's queue less than a period after that send.
Counting every "no reply found" as the runner's miss would charge the runner with the
virtual controller's jitter. :class:`MissClassifier` separates the two.

Per sample *k* whose EgmRobot left at ``sent_k``, the *reply* to it is the first EgmSensor
that arrived in the controller's socket after ``sent_k`` (arrival: the kernel's receive
timestamp). The runner's deadline is ``sent_k + period`` (what a hardware clock gives it).

- ``runner`` miss: no reply arrived by the deadline (late, superseded or never sent).
- ``controller`` miss: the reply was in time, but the controller read sample *k + 1*'s queue
  before it arrived (it woke late for *k*, sent it late, and read *k + 1* on time: a
  catch-up pair), so it found no reply.
- otherwise ``answered`` (a reply late against the deadline is a runner miss even when the
  controller, waking late itself, still found it: a real controller would not have).

Approximation: the protocol does not say which EgmRobot an EgmSensor answers, so a late
reply to *k - 1* arriving just after ``sent_k`` is taken as the reply to *k* (*k - 1* is then
already a runner miss).

No socket and no clock: the caller passes times, all on one clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

RUNNER = "runner"
CONTROLLER = "controller"
ANSWERED = "answered"


@dataclass(frozen=True, slots=True)
class SampleOutcome:
    """One classified sample.

    :param index: the sample's number *k*.
    :param sent: when its EgmRobot left.
    :param reply: when the first datagram after it arrived (``None``: none before the
        classification was due).
    :param next_read: when the controller read the next sample's queue.
    :param cause: :data:`ANSWERED`, :data:`RUNNER` or :data:`CONTROLLER`.
    """

    index: int
    sent: float
    reply: float | None
    next_read: float
    cause: str


@dataclass
class MissCounts:
    """Classified samples by outcome (mutable counters)."""

    answered: int = 0
    runner: int = 0
    controller: int = 0

    def add(self, cause: str) -> None:
        """Count one outcome."""
        setattr(self, cause, getattr(self, cause) + 1)


class MissClassifier:
    """Classify each sent sample once its reply deadline and the next read have passed.

    Call :meth:`sent` when a sample's EgmRobot leaves, :meth:`arrived` for every EgmSensor
    read (with its arrival time, in any order within one read), and :meth:`read` when the
    controller reads its queue for the next sample (before its :meth:`sent`). Samples are
    classified in order as soon as both the next read and the deadline are behind the
    newest information (:meth:`flush` at the end classifies the rest).

    :param period_s: the sample period (the runner's budget per sample).
    """

    def __init__(self, period_s: float) -> None:
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f"period_s must be > 0, got {period_s!r}")
        self.period_s = period_s
        self.counts = MissCounts()
        self.outcomes: list[SampleOutcome] = []
        """Every classified sample (misses and answered), in order."""
        self._pending: list[tuple[int, float, float | None, float | None]] = []
        self._arrivals: list[float] = []
        self._index = 0

    def sent(self, at: float) -> None:
        """The next sample's EgmRobot left at *at*."""
        self._pending.append((self._index, at, None, None))
        self._index += 1

    def arrived(self, at: float) -> None:
        """An EgmSensor arrived in the socket at *at* (kernel timestamp)."""
        self._arrivals.append(at)

    def read(self, at: float) -> None:
        """The controller read its queue at *at* for a new sample."""
        self._arrivals.sort()
        pending = self._pending
        for i, (k, sent, reply, next_read) in enumerate(pending):
            if reply is None:
                reply = next((a for a in self._arrivals if a > sent), None)
            if next_read is None:
                next_read = at
            pending[i] = (k, sent, reply, next_read)
        self._arrivals = [a for a in self._arrivals if pending and a > pending[-1][1]]
        self._classify(at, final=False)

    def flush(self) -> None:
        """Classify every sample still open (at the end of a run)."""
        self._classify(math.inf, final=True)

    def _classify(self, now: float, *, final: bool) -> None:
        pending = self._pending
        done = 0
        for k, sent, reply, next_read in pending:
            if next_read is None:
                break  # the next sample's queue has not been read yet
            deadline = sent + self.period_s
            if reply is None and not final and now <= deadline:
                break  # it may still arrive in time
            if reply is None or reply > deadline:
                cause = RUNNER
            elif next_read < reply:
                cause = CONTROLLER
            else:
                cause = ANSWERED
            self.counts.add(cause)
            self.outcomes.append(SampleOutcome(k, sent, reply, next_read, cause))
            done += 1
        del pending[:done]


__all__ = [
    "ANSWERED",
    "CONTROLLER",
    "RUNNER",
    "MissClassifier",
    "MissCounts",
    "SampleOutcome",
]
