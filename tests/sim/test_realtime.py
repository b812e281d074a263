"""Rollouts in wall time: the same trace as in virtual time, paced at one second per second."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pandas as pd
import pytest

from latsim.cli import main
from latsim.clock import ManualClock
from latsim.sim.path_policy import PathPolicy
from latsim.sim.realtime import REALTIME_FACTOR, RealtimeMonitor, realtime_environment
from latsim.sim.runs import run_rollout
from latsim.sim.scenario import Scenario
from latsim.trace import read_trace

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


def test_the_monitor_counts_cycles_that_start_more_than_a_sample_late() -> None:
    clock = ManualClock(100.0)
    env = realtime_environment()
    assert env.factor == REALTIME_FACTOR == 1 / 3000
    assert not env.strict
    monitor = RealtimeMonitor(env, 0.012, clock=clock)
    monitor.start()  # simulated 0 s is wall 100 s
    monitor.cycle(0.0)
    clock.set(100.012 + 0.0119)
    monitor.cycle(0.012)  # 11.9 ms late: not late
    clock.set(100.024 + 0.0121)
    monitor.cycle(0.024)  # 12.1 ms late: late
    clock.set(100.0365)
    monitor.cycle(0.036)  # caught up to 0.5 ms
    clock.set(102.0)
    report = monitor.report(1.99)
    assert (report.cycles, report.late_cycles) == (4, 1)
    assert report.max_lateness_s == pytest.approx(0.0121)
    assert report.wall_s == pytest.approx(2.0)
    assert report.factor == pytest.approx(0.995)
    assert "1 of 4 EGM cycles late" in report.summary()


def quick(smoke: Scenario) -> tuple[Scenario, PathPolicy]:
    """A rollout that seats the stud in about 2 s: started near the notch, a fast path."""
    start = (-0.02, 0.0, 0.01)
    scenario = replace(smoke, setup=replace(smoke.setup, start_tcp_m=start, timeout_s=4.0))
    return scenario, PathPolicy.insertion(scenario.task, 0.1, start=start)


@pytest.mark.wallclock
def test_a_realtime_rollout_keeps_pace_and_gives_the_same_trace(smoke: Scenario) -> None:
    scenario, policy = quick(smoke)
    virtual = run_rollout(scenario, "lae", 0, policy, latency_ms=100)
    scenario, policy = quick(smoke)
    paced = run_rollout(scenario, "lae", 0, policy, latency_ms=100, realtime=True)
    assert paced.outcome.success, paced.outcome
    pd.testing.assert_frame_equal(paced.table, virtual.table, check_exact=True)
    report = paced.realtime
    assert report is not None
    assert report.simulated_s == paced.outcome.end_s > 1.5
    assert report.factor == pytest.approx(1.0, abs=0.02)
    assert report.cycles == len(paced.table[paced.table["stream"] == "feedback"])
    assert paced.metadata["realtime_factor"] == report.factor
    assert paced.metadata["late_cycles"] == report.late_cycles
    assert virtual.realtime is None
    assert "realtime_factor" not in virtual.metadata


@pytest.mark.wallclock
def test_rollout_realtime_flag_prints_the_factor_and_late_cycles(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scenario = tmp_path / "short.toml"
    scenario.write_text(f'extends = "{SCENARIOS / "smoke.toml"}"\n[setup]\ntimeout_s = 0.6\n')
    out = tmp_path / "rt.parquet"
    argv = ["rollout", str(scenario), "--strategy", "lae", "--policy", "path", "--out", str(out)]
    assert main([*argv, "--realtime", "--no-camera"]) == 0
    printed = capsys.readouterr().out.splitlines()
    assert printed[0].startswith("failed (timeout): ended at 0.60 s")
    assert printed[1].startswith("real-time factor ")
    assert "EGM cycles late (started > 12 ms after their time" in printed[1]
    factor = float(printed[1].split()[2])
    assert factor == pytest.approx(1.0, abs=0.05)
    assert read_trace(out).metadata["late_cycles"] >= 0
