from __future__ import annotations

import time

import pytest
import simpy
import simpy.rt

from latsim.clock import Clock, ManualClock, SimClock, WallClock
from latsim.errors import ConfigError, LatsimError, TimeWentBackwards
from latsim.ticks import TICKS_PER_SECOND


def test_manual_clock_moves_only_forward(manual_clock: ManualClock) -> None:
    assert manual_clock.now() == 0.0
    assert manual_clock.advance(0.25) == 0.25
    manual_clock.set(1.0)
    assert manual_clock.now() == 1.0
    assert manual_clock.seconds_until(1.5) == 0.5
    assert manual_clock.seconds_until(0.5) == 0.0
    with pytest.raises(TimeWentBackwards, match=r"expected a time >= 1.0"):
        manual_clock.set(0.999)
    with pytest.raises(TimeWentBackwards, match=r"dt >= 0"):
        manual_clock.advance(-1e-9)
    assert manual_clock.now() == 1.0


def test_time_went_backwards_is_a_latsim_value_error() -> None:
    assert issubclass(TimeWentBackwards, LatsimError)
    assert issubclass(TimeWentBackwards, ValueError)


def test_sim_clock_reads_environment_ticks_in_seconds() -> None:
    # The simulated cell's environment counts ticks of 1/3000 s; the clock says seconds.
    env = simpy.Environment(initial_time=6000)
    clock = SimClock(env)
    seen: list[float] = []

    def proc() -> simpy.events.ProcessGenerator:
        yield env.timeout(36)  # one 12 ms EGM sample
        seen.append(clock.now())

    env.process(proc())
    env.run()
    assert seen == [6036 / TICKS_PER_SECOND]
    assert seen[0] == pytest.approx(2.012, abs=1e-15)
    assert clock.seconds_until(100.0) == 0.0
    assert clock.env is env


def test_sim_clock_in_seconds_and_its_rate_is_checked() -> None:
    env = simpy.Environment(initial_time=2.5)
    assert SimClock(env, ticks_per_second=1).now() == 2.5
    with pytest.raises(ConfigError, match="ticks_per_second must be > 0"):
        SimClock(env, ticks_per_second=0)


def test_sim_clock_of_a_realtime_environment_waits_in_wall_seconds() -> None:
    env = simpy.rt.RealtimeEnvironment(initial_time=3000, factor=1 / 3000, strict=False)
    clock = SimClock(env)
    assert clock.now() == 1.0
    assert clock.seconds_until(1.25) == pytest.approx(0.25)
    assert clock.seconds_until(0.5) == 0.0
    fast = simpy.rt.RealtimeEnvironment(initial_time=0, factor=1 / 30000, strict=False)
    assert SimClock(fast).seconds_until(1.0) == pytest.approx(0.1)  # 10x real time


@pytest.mark.wallclock
def test_wall_clock_is_monotonic_and_offset() -> None:
    clock = WallClock(offset=1000.0)
    a = clock.now()
    b = clock.now()
    assert 1000.0 <= a <= b
    assert clock.seconds_until(a - 1.0) == 0.0


def test_all_clocks_satisfy_the_protocol() -> None:
    for clock in (ManualClock(), WallClock(), SimClock(simpy.Environment())):
        assert isinstance(clock, Clock)


@pytest.mark.wallclock
def test_scaled_wall_clock_runs_scale_times_faster_and_waits_in_wall_seconds() -> None:
    from latsim.clock import ScaledWallClock

    clock = ScaledWallClock(4.0, origin=10.0)
    assert isinstance(clock, Clock)
    t0 = clock.now()
    assert 10.0 <= t0 < 10.5
    assert clock.seconds_until(t0 + 4.0) == pytest.approx(1.0, abs=0.05)
    assert clock.seconds_until(t0 - 1.0) == 0.0
    wall0 = time.monotonic()
    time.sleep(0.05)
    elapsed = clock.now() - t0
    assert elapsed == pytest.approx(4.0 * (time.monotonic() - wall0), abs=0.02)


@pytest.mark.parametrize("scale", [0.0, -1.0, float("inf"), float("nan")])
def test_scaled_wall_clock_rejects_a_bad_scale(scale: float) -> None:
    from latsim.clock import ScaledWallClock

    with pytest.raises(ConfigError, match="scale"):
        ScaledWallClock(scale)
