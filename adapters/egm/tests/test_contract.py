"""Contract tests of the runner on loopback against the virtual controller (real sockets and
threads, one shared scaled wall clock), and the protocol contracts against a real controller
when ``LATSIM_EGM_ROBOT=HOST:PORT`` names the address the controller sends to.

Every socket operation has a timeout and every run a duration, so nothing here can hang.
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from latsim.chunk import ActionChunk
from latsim.clock import ScaledWallClock, WallClock
from latsim.metrics.trace_metrics import metrics_from_trace
from latsim.policy import Observation, Policy
from latsim.sim.cell import plant_params
from latsim.sim.path_policy import PathPolicy
from latsim.sim.scenario import Scenario, load
from latsim.trace import read_trace

from latsim_egm.codec import RobotWare
from latsim_egm.runner import EgmRunner, RunnerConfig, RunnerResult
from latsim_egm.safety import SafetyLimits
from latsim_egm.session import EgmSession
from latsim_egm.transport import EgmServer, parse_address
from latsim_egm.virtual_controller import Faults, VirtualController

pytestmark = pytest.mark.wallclock

SCENARIO = Path(__file__).resolve().parents[3] / "scenarios" / "smoke.toml"
SCALE = 4.0
ROBOT = os.environ.get("LATSIM_EGM_ROBOT")


@pytest.fixture(scope="module")
def scenario() -> Scenario:
    return load(SCENARIO)


@dataclass
class Run:
    result: RunnerResult
    controller: VirtualController | None
    wall_s: float

    def stream(self, name: str) -> pd.DataFrame:
        table = self.result.table
        return table[table["stream"] == name].dropna(axis=1, how="all")


def run_virtual(
    scenario: Scenario,
    *,
    faults: Faults | None = None,
    scale: float = SCALE,
    strategy: str = "lae",
    duration_s: float = 30.0,
    robotware: RobotWare = RobotWare.RW7,
    latency_s: float = 0.3,
    watchdog_s: float = 0.25,
    **config: Any,
) -> Run:
    """One runner against one virtual controller, both on one scaled wall clock."""
    clock = ScaledWallClock(scale)
    server = EgmServer(EgmSession(robotware), ("127.0.0.1", 0), clock)
    controller = VirtualController(
        server.address,
        plant_params(scenario),
        clock,
        robotware=robotware,
        faults=faults or Faults(),
    )
    policy = PathPolicy.insertion(scenario.task, 0.02, start=tuple(scenario.setup.start_tcp_m))
    runner_config = RunnerConfig(
        strategy,
        inference_latency_s=latency_s,
        duration_s=duration_s,
        watchdog_s=watchdog_s,
        **config,
    )
    runner = EgmRunner(server, scenario, policy, runner_config, clock)
    runner.prepare()  # the inference process's start-up before the controller's first sample
    thread = threading.Thread(target=controller.run, args=(duration_s + 1.0,), daemon=True)
    started = time.monotonic()
    thread.start()
    try:
        result = runner.run()
    finally:
        controller.stop.set()
        thread.join(10.0)
        server.close()
    assert not thread.is_alive()
    return Run(result, controller, time.monotonic() - started)


def assert_reply_contract(run: Run) -> None:
    """One reply per answered EgmRobot, seqno 0, 1, 2, ... and every feedback accounted for."""
    meta = run.result.metadata
    stats = meta["egm_stats"]
    replies = run.stream("reply")
    assert stats["replies"] == len(replies) > 0
    assert replies["in_reply_to"].is_unique
    assert np.array_equal(replies["seqno"].to_numpy(), np.arange(len(replies)))
    assert stats["replies"] + meta["superseded"] == stats["accepted"]
    assert stats["repeated_replies"] == 0
    assert stats["internal_errors"] == 0
    controller = run.controller
    if controller is not None:
        vc = controller.stats
        assert vc.reply_seqno_jumps == 0
        assert vc.reply_seqno_backwards == 0
        # loopback loses nothing: the controller read every reply (the last may be in flight)
        assert stats["replies"] - 2 <= vc.received - vc.malformed <= stats["replies"]


@pytest.fixture(scope="module")
def clean_run(scenario: Scenario) -> Run:
    return run_virtual(scenario)


def test_lae_path_run_seats_and_metrics_read_the_trace(clean_run: Run, tmp_path: Path) -> None:
    meta = clean_run.result.metadata
    assert meta["success"]
    assert meta["reason"] == "seated"
    assert clean_run.controller is not None
    assert clean_run.controller.stats.seated_at is not None
    assert meta["completion_s"] is not None
    assert meta["onset_s"] is not None
    assert meta["inferences"] > 10
    path = tmp_path / "egm.parquet"
    clean_run.result.write(str(path))
    metrics = metrics_from_trace(read_trace(path))
    assert metrics.success
    assert metrics.strategy == "lae"
    assert 5.0 < metrics.task_duration_s < 30.0
    # the seat is pressed: the measured force reached the runner
    assert metrics.peak_force_n > 10.0


def test_one_reply_per_egmrobot_with_seqno_plus_one(clean_run: Run) -> None:
    assert_reply_contract(clean_run)
    assert clean_run.result.metadata["egm_stats"]["gaps"] == 0


def test_lossy_reordering_duplicating_link_still_seats(scenario: Scenario) -> None:
    faults = Faults(drop=0.2, duplicate=0.05, reorder=0.05, jitter_s=0.002, garbage=0.02)
    run = run_virtual(scenario, faults=faults)
    meta, stats = run.result.metadata, run.result.metadata["egm_stats"]
    assert meta["success"], meta
    assert stats["gaps"] > 0
    assert stats["duplicates"] > 0
    assert stats["reordered"] > 0
    assert stats["malformed"] > 0
    assert_reply_contract(run)


def _intervals(faults: pd.DataFrame, kind: str) -> list[tuple[float, float]]:
    rows = faults[faults["fault"] == kind]
    starts = rows[rows["active"].astype(bool)]["t"].tolist()
    ends = rows[~rows["active"].astype(bool)]["t"].tolist()
    return list(zip(starts, ends, strict=False))


def test_silence_faults_holds_and_recovers_and_motors_off_is_never_commanded(
    scenario: Scenario,
) -> None:
    silence, motors_off = (3.0, 2.0), (7.0, 1.0)
    run = run_virtual(scenario, faults=Faults(silences=(silence,), motors_off=(motors_off,)))
    meta = run.result.metadata
    assert meta["success"], meta
    # the watchdog faulted during the silence and cleared when messages resumed
    faults = run.stream("fault")
    covering = [
        (a, b)
        for a, b in _intervals(faults, "controller-silent")
        if silence[0] <= a <= silence[0] + 0.25 + 0.3 and b >= silence[0] + silence[1] - 0.1
    ]
    assert len(covering) == 1, faults
    recovered_at = covering[0][1]
    replies = run.stream("reply")
    during = replies[(replies["t"] > covering[0][0]) & (replies["t"] < recovered_at)]
    assert during.empty
    first_after = replies[replies["t"] >= recovered_at].iloc[0]
    assert first_after["safety"] == "resync"
    assert bool(first_after["hold"])
    feedback = run.stream("feedback")
    answered = feedback.set_index("seqno").loc[int(first_after["in_reply_to"])]
    assert (first_after["x"], first_after["y"], first_after["z"]) == pytest.approx(
        (answered["x"], answered["y"], answered["z"]), abs=1e-9
    )
    # motors off: every reply to a motors-off EgmRobot holds the fed-back pose
    off = feedback[~feedback["motors_on"].astype(bool)]
    assert len(off) > 40
    assert_never_commanded_through(run)
    controller = run.controller
    assert controller is not None
    assert controller.stats.ignored_not_allowed > 40
    assert_reply_contract(run)


def assert_never_commanded_through(run: Run) -> int:
    """Every reply to an EgmRobot that reports motors off, RAPID stopped or MCI not running
    holds the fed-back pose of that EgmRobot (never the executor's target); the virtual
    controller confirms it never got anything else while motion was not allowed. Returns
    how many such EgmRobot there were (0 on a controller that never stopped)."""
    feedback, replies = run.stream("feedback"), run.stream("reply")
    stopped = feedback[~feedback["motion_allowed"].astype(bool)]
    if stopped.empty:
        return 0
    answered = replies.set_index("in_reply_to")
    answered = answered.loc[answered.index.intersection(stopped["seqno"].to_numpy())]
    assert len(answered) >= len(stopped) - 1  # the last may have ended the run unanswered
    assert (answered["safety"] == "motion-not-allowed").all()
    assert answered["hold"].astype(bool).all()
    fed_back = stopped.set_index("seqno").loc[answered.index]
    assert np.allclose(
        answered[["x", "y", "z"]].to_numpy(), fed_back[["x", "y", "z"]].to_numpy(), atol=1e-9
    )
    controller = run.controller
    if controller is not None:
        blocked = [c for c in controller.received if not c.motion_allowed and c.position]
        assert blocked
        # what arrived while stopped is the robot's own (fed-back) pose, one sample old
        assert max(math.dist(c.position, c.held_position) for c in blocked if c.position) < 0.004
    return len(stopped)


def test_rapid_stopped_is_held_never_commanded_through_and_the_run_resumes(
    scenario: Scenario,
) -> None:
    run = run_virtual(scenario, faults=Faults(rapid_stopped=((4.0, 1.5),)), duration_s=40.0)
    meta = run.result.metadata
    assert meta["success"], meta
    feedback = run.stream("feedback")
    stopped = feedback[~feedback["motion_allowed"].astype(bool)]
    # 1.5 s of 12 ms samples (125) reported as RAPID stopped, motors on; fewer are answered
    # when a loaded machine makes the controller late and the runner drains a backlog
    assert 20 <= assert_never_commanded_through(run) <= 130
    assert stopped["motors_on"].astype(bool).all()
    controller = run.controller
    assert controller is not None
    assert controller.stats.ignored_not_allowed > 20
    # the robot stood still while stopped: after the pipeline drained (0.5 s) it moved less
    # than 2 mm, where the run moves by centimetres per second (the virtual controller stops
    # through its own dynamics, its reference its position of a pipeline delay ago, which
    # pulls it back by up to a millimetre; a real one ramps down)
    late = stopped[stopped["t"] > stopped["t"].iloc[0] + 0.5]
    assert np.ptp(late[["x", "y", "z"]].to_numpy(), axis=0).max() < 2e-3
    assert_reply_contract(run)


def test_the_force_limit_stops_and_holds_for_the_rest_of_the_run(scenario: Scenario) -> None:
    limit = 60.0  # under the seat's press (the clean run peaks above 100 N)
    run = run_virtual(scenario, duration_s=30.0, limits=SafetyLimits(force_limit_n=limit))
    meta = run.result.metadata
    assert not meta["success"]
    assert meta["reason"] == "duration"
    faults = run.stream("fault")
    tripped = faults[faults["fault"] == "force-limit"]
    assert len(tripped) == 1
    t_trip = float(tripped["t"].iloc[0])
    wrench = run.stream("wrench")
    at_trip = wrench[wrench["t"] == t_trip].iloc[0]
    assert math.hypot(at_trip["fx"], at_trip["fy"], at_trip["fz"]) > limit
    before = wrench[wrench["t"] < t_trip]
    assert (np.hypot(np.hypot(before["fx"], before["fy"]), before["fz"]) <= limit).all()
    # from the trip on, every reply holds the pose the controller fed back
    replies, feedback = run.stream("reply"), run.stream("feedback")
    after = replies[replies["t"] >= t_trip]
    assert len(after) > 100
    assert (after["safety"] == "force-limit").all()
    assert after["hold"].astype(bool).all()
    answered = feedback.set_index("seqno").loc[after["in_reply_to"].to_numpy()]
    assert np.allclose(after[["x", "y", "z"]].to_numpy(), answered[["x", "y", "z"]].to_numpy())
    # and the robot stopped: after the pipeline has drained it moves less than 2 mm for the
    # rest of the run (see the RAPID-stopped test)
    still = feedback[feedback["t"] > t_trip + 1.0]
    assert np.ptp(still[["x", "y", "z"]].to_numpy(), axis=0).max() < 2e-3
    assert meta["safety_counts"]["force-limit"] == len(after)
    assert_reply_contract(run)


def test_speed_feedforward_sends_the_interpolation_slope_and_still_seats(
    scenario: Scenario,
) -> None:
    run = run_virtual(scenario, speed_feedforward=True)
    meta = run.result.metadata
    assert meta["success"], meta
    assert meta["speed_feedforward"]
    speeds = run.stream("reply")["speed_ref"]
    assert speeds.notna().all()
    assert 0.005 < speeds.max() <= SafetyLimits().max_speed_m_per_s + 1e-12
    assert (speeds == 0.0).any()  # holds (session start, stale buffer) send zero
    assert_reply_contract(run)


def test_real_time_scale_1_rw6_short_run(scenario: Scenario) -> None:
    run = run_virtual(scenario, scale=1.0, duration_s=1.5, robotware=RobotWare.RW6)
    meta = run.result.metadata
    assert meta["reason"] == "duration"
    assert not meta["success"]
    assert meta["egm_stats"]["schema_mismatches"] == 0
    assert meta["egm_stats"]["accepted"] > 100  # 1.5 s at 12 ms
    assert_reply_contract(run)
    assert run.wall_s < 5.0


class HoldPolicy:
    """Zero actions: every chunk holds the observed pose (safe on a real robot)."""

    obs_horizon = 1
    pred_horizon = 16
    dt = 0.1

    def predict(self, history: Sequence[Observation]) -> ActionChunk:
        observation = history[-1]
        actions = np.zeros((self.pred_horizon, observation.anchor.shape[0]))
        return ActionChunk(observation.t_obs, self.dt, observation.anchor, actions)


@pytest.mark.robot
@pytest.mark.skipif(ROBOT is None, reason="set LATSIM_EGM_ROBOT=HOST:PORT to run on a controller")
def test_real_controller_reply_contract(scenario: Scenario) -> None:
    """On a real IRC5 running EGMRunPose towards HOST:PORT: hold for 5 s, one reply per
    EgmRobot, seqno +1. (Seating and fault injection need the virtual controller.)"""
    assert ROBOT is not None
    policy: Policy = HoldPolicy()
    clock = WallClock()
    with EgmServer(
        EgmSession(RobotWare.parse(os.environ.get("LATSIM_EGM_ROBOTWARE", "7"))),
        parse_address(ROBOT, "LATSIM_EGM_ROBOT"),
        clock,
    ) as server:
        runner = EgmRunner(
            server,
            scenario,
            policy,
            RunnerConfig("lae", duration_s=5.0, stop_when_seated=False),
            clock,
        )
        result = runner.run()
    run = Run(result, None, 0.0)
    assert_reply_contract(run)
    # motors off / RAPID stopped reported during the run (e.g. the operator pressed stop)
    # were held, never commanded through; vacuous if the controller never stopped
    assert_never_commanded_through(run)


@pytest.mark.robot
@pytest.mark.skipif(ROBOT is None, reason="set LATSIM_EGM_ROBOT=HOST:PORT to run on a controller")
def test_real_controller_force_limit_holds(scenario: Scenario) -> None:
    """The force limit on a real controller: a limit below the force it reports at rest
    (measuredForce shows the raw sensor, tool weight included, when force control is off)
    latches at once, and every reply then holds the fed-back pose."""
    assert ROBOT is not None
    clock = WallClock()
    limits = SafetyLimits(force_limit_n=1e-3)
    with EgmServer(
        EgmSession(RobotWare.parse(os.environ.get("LATSIM_EGM_ROBOTWARE", "7"))),
        parse_address(ROBOT, "LATSIM_EGM_ROBOT"),
        clock,
    ) as server:
        runner = EgmRunner(
            server,
            scenario,
            HoldPolicy(),
            RunnerConfig("lae", duration_s=3.0, stop_when_seated=False, limits=limits),
            clock,
        )
        result = runner.run()
    run = Run(result, None, 0.0)
    wrench = run.stream("wrench")
    if not (np.hypot(np.hypot(wrench["fx"], wrench["fy"]), wrench["fz"]) > 1e-3).any():
        pytest.skip("the controller reports no measuredForce (no force sensor configured)")
    replies = run.stream("reply")
    tripped = run.stream("fault")
    t_trip = float(tripped[tripped["fault"] == "force-limit"]["t"].iloc[0])
    after = replies[replies["t"] >= t_trip]
    assert (after["hold"].astype(bool)).all()
    assert after["safety"].isin(["force-limit", "motion-not-allowed"]).all()
    assert_reply_contract(run)
