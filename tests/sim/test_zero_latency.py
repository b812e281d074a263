"""Zero and very small inference latencies: every strategy finishes (issue 9, finding 7).

A chunk that arrives at the instant it was requested must not be re-requested at that same
instant (nothing in the cell has changed, so that would be an endless loop of zero-delay
inferences); the next request comes at the next EGM cycle. A watchdog turns a regression into
a failure instead of a hung suite.
"""

from __future__ import annotations

import signal
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from types import FrameType

import numpy as np
import pytest

from latsim.sim.path_policy import PathPolicy
from latsim.sim.runs import RunResult, run_rollout
from latsim.sim.scenario import Scenario

WATCHDOG_S = 60.0
"""Wall-clock bound of one short rollout (it takes about a second; generous for a busy CI)."""


class Hung(Exception):
    """The rollout did not return within the watchdog's time."""


@contextmanager
def watchdog(seconds: float) -> Iterator[None]:
    """Raise :class:`Hung` in the main thread if the block runs longer than *seconds*."""

    def expire(signum: int, frame: FrameType | None) -> None:
        raise Hung(f"still running after {seconds} s of wall time")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)


def short_rollout(smoke: Scenario, strategy: str, latency_ms: float) -> RunResult:
    short = replace(smoke, setup=replace(smoke.setup, timeout_s=0.5))
    policy = PathPolicy.insertion(short.task, 0.03, start=tuple(short.setup.start_tcp_m))
    with watchdog(WATCHDOG_S):
        return run_rollout(short, strategy, 0, policy, latency_ms=latency_ms, render_camera=False)


@pytest.mark.parametrize("latency_ms", [0.0, 1e-6, 0.5])
@pytest.mark.parametrize("strategy", ["be", "nae", "lae", "nae-paced"])
def test_tiny_latency_rollout_finishes(smoke: Scenario, strategy: str, latency_ms: float) -> None:
    result = short_rollout(smoke, strategy, latency_ms)
    assert result.outcome.reason in {"seated", "timeout"}
    assert result.outcome.end_s == pytest.approx(0.5, abs=0.013)
    assert result.metadata["inferences"] >= 1


@pytest.mark.parametrize("strategy", ["nae", "lae", "nae-paced"])
def test_zero_latency_back_to_back_is_one_inference_per_egm_cycle(
    smoke: Scenario, strategy: str
) -> None:
    table = short_rollout(smoke, strategy, 0.0).table
    inference = table[table["stream"] == "inference"]
    cycles = table[table["stream"] == "feedback"]["t"].to_numpy()
    starts = inference["t"].to_numpy()
    # the chunk arrives at the instant it is requested
    np.testing.assert_array_equal(inference["t_arrival"].to_numpy(), starts)
    # one request per EGM cycle from the first one on, each at a cycle instant
    first = int(np.searchsorted(cycles, starts[0]))
    np.testing.assert_array_equal(starts, cycles[first : first + len(starts)])
    assert len(starts) >= len(cycles) - first - 1


@pytest.mark.parametrize("strategy", ["nae", "lae"])
def test_positive_latency_still_requests_at_each_arrival(smoke: Scenario, strategy: str) -> None:
    # 5 ms is under one EGM cycle: back to back means the next request leaves at the
    # arrival instant, several per cycle, not at the next cycle
    table = short_rollout(smoke, strategy, 5.0).table
    inference = table[table["stream"] == "inference"]
    starts, arrivals = inference["t"].to_numpy(), inference["t_arrival"].to_numpy()
    np.testing.assert_array_equal(starts[1:], arrivals[:-1])
    np.testing.assert_allclose(arrivals - starts, 0.005, atol=1 / 3000)
