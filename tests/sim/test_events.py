"""latsim.sim.events: callbacks on the SimPy queue in the order processes would run."""

from __future__ import annotations

from collections.abc import Callable, Generator
from typing import Any

import pytest
import simpy
from hypothesis import given, settings
from hypothesis import strategies as st

from latsim.sim.events import call_again, call_later, call_now

Log = list[tuple[int, str]]


def _with_processes(periods: list[int], spawn_at: dict[str, int], delay: int, until: int) -> Log:
    """Periodic loops and, started from inside one, one-shot tasks: as SimPy processes."""
    env, log = simpy.Environment(), []

    def task(name: str) -> Generator[simpy.Event, Any, None]:
        log.append((int(env.now), f"{name} start"))
        yield env.timeout(delay)
        log.append((int(env.now), f"{name} end"))

    def loop(index: int, period: int) -> Generator[simpy.Event, Any, None]:
        while True:
            log.append((int(env.now), f"loop{index}"))
            for name, tick in spawn_at.items():
                if index == 0 and tick == env.now:
                    env.process(task(name))
            yield env.timeout(period)

    for index, period in enumerate(periods):
        env.process(loop(index, period))
    env.run(until=until)
    return log


def _with_callbacks(periods: list[int], spawn_at: dict[str, int], delay: int, until: int) -> Log:
    """The same with call_now / call_later / call_again."""
    env, log = simpy.Environment(), []

    def task(name: str) -> Callable[[simpy.Event], None]:
        def start(_: simpy.Event) -> None:
            log.append((int(env.now), f"{name} start"))
            call_later(env, delay, lambda _: log.append((int(env.now), f"{name} end")))

        return start

    def loop(index: int, period: int) -> Callable[[simpy.Event], None]:
        def step(event: simpy.Event) -> None:
            log.append((int(env.now), f"loop{index}"))
            for name, tick in spawn_at.items():
                if index == 0 and tick == env.now:
                    call_now(env, task(name))
            call_again(event, period, step)

        return step

    for index, period in enumerate(periods):
        call_now(env, loop(index, period))
    env.run(until=until)
    return log


@settings(max_examples=80, deadline=None)
@given(
    periods=st.lists(st.integers(1, 7), min_size=1, max_size=3),
    spawns=st.lists(st.integers(0, 30), max_size=4),
    delay=st.integers(0, 9),
)
def test_callbacks_run_in_the_order_processes_run(
    periods: list[int], spawns: list[int], delay: int
) -> None:
    spawn_at = {f"task{i}": tick for i, tick in enumerate(spawns)}
    expected = _with_processes(periods, spawn_at, delay, 40)
    assert _with_callbacks(periods, spawn_at, delay, 40) == expected
    assert expected  # the loops ran


def test_call_later_carries_a_value_and_call_again_refuses_a_queued_event() -> None:
    env, seen = simpy.Environment(), []
    event = call_later(env, 3, lambda e: seen.append((env.now, e.value)), value="chunk")
    with pytest.raises(AssertionError, match="still queued"):
        call_again(event, 1, lambda _: None)
    env.run()
    assert seen == [(3, "chunk")]
    with pytest.raises(ValueError, match="Negative delay"):
        call_again(event, -1, lambda _: None)
