"""Issue 11 item 3: a crash ends at a protective stop and counts as failed; the trace flags
F/T saturation; the true peak contact force is reported beside the measured one."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from latsim.metrics import metrics_from_trace, metrics_row
from latsim.sim.path_policy import PathPolicy
from latsim.sim.runs import run_rollout
from latsim.sim.scenario import Scenario, load
from latsim.trace import read_trace

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
PRESS_DEPTH_M = 0.020
"""The crash: the path slides 20 mm below the notch floor (the unit's axial stroke is 10 mm),
as the runs of issue 11 commanded 12-24 mm into the floor and were counted as seated."""


def _crash(scenario: Scenario, tmp_path: Path, name: str) -> Path:
    policy = PathPolicy.insertion(
        scenario.task, 0.02, start=tuple(scenario.setup.start_tcp_m), press_depth_m=PRESS_DEPTH_M
    )
    result = run_rollout(scenario, "be", 0, policy, latency_ms=100.0, render_camera=False)
    path = tmp_path / f"{name}.parquet"
    result.write(path)
    return path


@pytest.fixture(scope="module")
def smoke() -> Scenario:
    return load(SCENARIOS / "smoke.toml")


@pytest.fixture(scope="module")
def stopped(smoke: Scenario, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _crash(smoke, tmp_path_factory.mktemp("stop"), "stopped")


@pytest.fixture(scope="module")
def unprotected(smoke: Scenario, tmp_path_factory: pytest.TempPathFactory) -> Path:
    scenario = replace(smoke, safety=replace(smoke.safety, enabled=False))
    return _crash(scenario, tmp_path_factory.mktemp("unprotected"), "unprotected")


def test_driving_the_stud_into_the_floor_ends_in_a_protective_stop_and_fails(
    stopped: Path,
) -> None:
    trace = read_trace(stopped)
    meta = trace.metadata
    assert meta["success"] is False
    assert meta["reason"] == "protective-stop"
    assert meta["completion_s"] is None
    stop = meta["protective_stop"]
    # pressed straight down, the unit's axial stroke runs out first (215 N of its spring
    # and the 49 N weight, well below the F/T's 990 N)
    assert stop["cause"] == "opr-z"
    assert abs(stop["value"]) >= abs(stop["limit"])
    assert meta["end_s"] == stop["t_s"]
    # the robot stands still from the stop: nothing is measured after it
    assert trace.stream("feedback")["t"].max() == stop["t_s"]
    assert trace.stream("wrench")["t"].max() <= stop["t_s"]
    row = metrics_row(metrics_from_trace(trace))
    assert row["success"] is False
    assert row["reason"] == "protective-stop"


def test_without_the_stop_the_same_crash_saturates_the_ft_which_the_trace_flags(
    unprotected: Path,
) -> None:
    trace = read_trace(unprotected)
    wrench = trace.stream("wrench")
    flags = wrench["saturated"]
    assert flags.notna().all()
    assert set(flags) <= {True, False}
    saturated = flags.to_numpy(dtype=bool)
    assert saturated.any()
    assert not saturated.all()
    m = metrics_from_trace(trace)
    # the F/T clips at its range: the measured peak cannot exceed |(330, 330, 990)| N, the
    # true contact force, from the contact model, does
    assert m.peak_force_n <= float(np.linalg.norm([330.0, 330.0, 990.0])) + 1.0
    assert m.peak_contact_force_n > 1.5 * m.peak_force_n
    assert trace.metadata["reason"] != "protective-stop"
    assert trace.metadata["protective_stop"] is None
