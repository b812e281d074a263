"""Callbacks on the SimPy queue, for the cell's periodic loops and each inference.

A SimPy process costs a generator, an ``Initialize`` event to start it, a resume per event
it waits for and an event when it ends. The cell's loops only ever wait for their own next
instant, so they run as callbacks of one event each instead, rescheduled in place: the same
events at the same instants, queued in the same order (a process's start is an ``URGENT``
event at the current time, as :func:`call_now` schedules; its ``yield env.timeout(d)`` a
``NORMAL`` one ``d`` later, scheduled when the step that yields it runs, as
:func:`call_again` and :func:`call_later` schedule), so every run's trace is unchanged.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import simpy
from simpy.events import NORMAL, URGENT

Callback = Callable[[simpy.Event], None]
"""Called with the event being processed."""


class _Call(simpy.Event):
    """An event processed at the current time before every ``NORMAL`` event of that time,
    as SimPy's ``Initialize`` starts a process (the same fields, set the same way)."""

    def __init__(self, env: simpy.Environment, callback: Callback) -> None:
        self.env = env
        self.callbacks = [callback]
        self._value = None
        self._ok = True
        env.schedule(self, URGENT)


def call_now(env: simpy.Environment, callback: Callback) -> simpy.Event:
    """Call *callback* at the current time, where ``env.process`` would start a process."""
    return _Call(env, callback)


def call_later(
    env: simpy.Environment, delay: int, callback: Callback, value: Any = None
) -> simpy.Event:
    """Call *callback* *delay* ticks from now, where a process's ``yield env.timeout(delay)``
    would resume it; the event carries *value*."""
    timeout = simpy.Timeout(env, delay, value)
    timeout.callbacks.append(callback)
    return timeout


def call_again(event: simpy.Event, delay: int, callback: Callback) -> None:
    """Schedule *event*, being processed now (this is its callback), *delay* ticks from now
    with *callback*: a periodic loop's next step, without a new event.

    :raises ValueError: the delay is negative (as ``env.timeout`` raises).
    """
    if delay < 0:
        raise ValueError(f"Negative delay {delay}")
    assert event.processed, "call_again: the event is still queued"
    event.callbacks = [callback]
    event.env.schedule(event, NORMAL, delay)


__all__ = ["Callback", "call_again", "call_later", "call_now"]
