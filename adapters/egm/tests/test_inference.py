"""The runner's inference workers: the policy in a child process (the default) or a thread.

Failures must reach the runner as a clear :class:`InferenceFailed` (a LatsimError), never a
hang: a policy directory that does not load (named in the message), a child that dies
mid-run (its exit code; the run faults and holds), and no inference process outlives the
runner, also when the run is interrupted. Loopback, port 0, one shared scaled wall clock,
as the contract tests.
"""

from __future__ import annotations

import gc
import os
import signal
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pytest
from latsim.chunk import ActionChunk
from latsim.clock import ScaledWallClock, WallClock
from latsim.errors import LatsimError
from latsim.policy import Observation
from latsim.sim.cell import plant_params
from latsim.sim.path_policy import PathPolicy
from latsim.sim.scenario import Scenario, load

from latsim_egm.cli import main
from latsim_egm.codec import RobotWare
from latsim_egm.inference import (
    InferenceFailed,
    PolicyDirectory,
    PolicySource,
    ProcessWorker,
    WorkerKind,
)
from latsim_egm.runner import EgmMeasurements, EgmRunner, RunnerConfig, RunnerResult
from latsim_egm.session import EgmSession
from latsim_egm.transport import EgmServer
from latsim_egm.virtual_controller import VirtualController

pytestmark = pytest.mark.wallclock

SCENARIO = Path(__file__).resolve().parents[3] / "scenarios" / "smoke.toml"


@pytest.fixture(scope="module")
def scenario() -> Scenario:
    return load(SCENARIO)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie still answers kill(0): it has exited but was not reaped
    stat = Path(f"/proc/{pid}/stat")
    return not (stat.exists() and stat.read_text().split()[2] == "Z")


def test_a_policy_directory_that_does_not_load_is_a_clear_error_naming_it(
    scenario: Scenario, tmp_path: Path
) -> None:
    bad = tmp_path / "no-policy-here"
    bad.mkdir()
    clock = WallClock()
    with EgmServer(EgmSession(RobotWare.RW7), ("127.0.0.1", 0), clock) as server:
        runner = EgmRunner(server, scenario, PolicyDirectory(str(bad)), RunnerConfig("lae"), clock)
        with pytest.raises(InferenceFailed, match=f"--policy {bad}: the policy failed to load"):
            runner.run()
    assert isinstance(InferenceFailed("x"), LatsimError)


def test_the_cli_reports_a_bad_policy_directory_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "empty"
    bad.mkdir()
    code = main(
        ["run", "--listen", "127.0.0.1:0", "--strategy", "lae", "--policy", str(bad),
         "--scenario", str(SCENARIO), "--out", str(tmp_path / "x.parquet")]
    )  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert err[-1].startswith(f"latsim-egm: error: --policy {bad}: the policy failed to load")
    assert "policy.json" in err[-1]


class Unpicklable:
    """A policy the child cannot receive (a lambda attribute)."""

    obs_horizon = 1
    pred_horizon = 4
    dt = 0.1

    def __init__(self) -> None:
        self.f = lambda: None

    def predict(self, history: Sequence[Observation]) -> ActionChunk:  # pragma: no cover
        raise AssertionError


def test_a_policy_that_cannot_reach_the_child_is_a_clear_error() -> None:
    worker = ProcessWorker(Unpicklable(), WallClock())
    with pytest.raises(InferenceFailed, match="--inference-worker thread"):
        worker.start()
    worker.close()


def _exit(code: int, _blob: bytes) -> None:
    os._exit(code)


class DiesOnArrival:
    """Kills the inference process that unpickles it (after 1 MB of payload)."""

    def __reduce__(self) -> tuple[object, tuple[int, bytes]]:
        return (_exit, (3, bytes(1 << 20)))


def test_a_child_that_dies_while_starting_is_a_clear_error_not_a_hang() -> None:
    worker = ProcessWorker(DiesOnArrival(), WallClock())  # type: ignore[arg-type]
    with pytest.raises(InferenceFailed, match=r"DiesOnArrival died \(exit code 3\)"):
        worker.start()
    assert worker.pid is None  # closed and reaped


class Raising:
    """Fails at its first prediction."""

    obs_horizon = 1
    pred_horizon = 4
    dt = 0.1

    def predict(self, history: Sequence[Observation]) -> ActionChunk:
        raise ValueError("the k-NN index is corrupt")


def _run(
    scenario: Scenario,
    policy: PolicySource,
    *,
    duration_s: float,
    during: Callable[[EgmRunner], None] | None = None,
    worker: WorkerKind = "process",
    measurements: EgmMeasurements | None = None,
) -> tuple[EgmRunner, RunnerResult | BaseException]:
    """One runner (started, then run) against a virtual controller on a 4x clock; *during*
    (runner -> None) runs in a thread once the runner serves. Returns the runner and the
    result or the exception ``run`` raised."""
    clock = ScaledWallClock(4.0)
    server = EgmServer(EgmSession(RobotWare.RW7), ("127.0.0.1", 0), clock)
    controller = VirtualController(server.address, plant_params(scenario), clock)
    config = RunnerConfig(
        "lae",
        inference_latency_s=0.1,
        duration_s=duration_s,
        stop_when_seated=False,
        inference_worker=worker,
    )
    runner = EgmRunner(server, scenario, policy, config, clock, measurements=measurements)
    runner.prepare()
    thread = threading.Thread(target=controller.run, args=(duration_s + 1.0,), daemon=True)
    thread.start()
    helper = None
    if during is not None:
        helper = threading.Thread(target=during, args=(runner,), daemon=True)
        helper.start()
    outcome: RunnerResult | BaseException
    try:
        outcome = runner.run()
    except BaseException as exc:  # the test inspects it
        outcome = exc
    finally:
        controller.stop.set()
        thread.join(10.0)
        server.close()
        if helper is not None:
            helper.join(10.0)
    return runner, outcome


def _path_policy(scenario: Scenario) -> PathPolicy:
    return PathPolicy.insertion(scenario.task, 0.02, start=tuple(scenario.setup.start_tcp_m))


def test_a_killed_inference_process_faults_the_run_which_holds_and_leaves_no_orphan(
    scenario: Scenario,
) -> None:
    pids: list[int] = []

    def kill_mid_run(runner: EgmRunner) -> None:
        time.sleep(1.0)  # 4 s of the run: inferences have arrived
        pid = runner.worker_pid
        assert pid is not None
        pids.append(pid)
        os.kill(pid, signal.SIGKILL)

    _, result = _run(scenario, _path_policy(scenario), duration_s=8.0, during=kill_mid_run)
    assert isinstance(result, RunnerResult), result
    assert result.error is not None
    assert "died (exit code -9: killed by SIGKILL)" in str(result.error)
    meta = result.metadata
    assert meta["reason"] == "inference-failed"
    assert meta["inference_worker"] == "process"
    assert not meta["success"]
    assert meta["inferences"] > 3  # it ran before it was killed
    table = result.table
    faults = table[table["stream"] == "fault"]
    died = faults[faults["fault"] == "inference"]
    assert len(died) == 1
    assert "SIGKILL" in died["detail"].iloc[0]
    t_fault = float(died["t"].iloc[0])
    # from the fault on, the runner kept answering, every reply holding the fed-back pose
    replies = table[table["stream"] == "reply"]
    feedback = table[table["stream"] == "feedback"].set_index("seqno")
    after = replies[replies["t"] >= t_fault]
    assert len(after) > 50
    assert (after["safety"] == "inference-failed").all()
    assert after["hold"].astype(bool).all()
    answered = feedback.loc[after["in_reply_to"].to_numpy()]
    assert np.allclose(after[["x", "y", "z"]].to_numpy(), answered[["x", "y", "z"]].to_numpy())
    assert not _alive(pids[0])


@pytest.mark.parametrize("worker", ["process", "thread"])
def test_a_policy_that_raises_faults_the_run_with_its_message(
    scenario: Scenario, worker: WorkerKind
) -> None:
    _, result = _run(scenario, Raising(), duration_s=3.0, worker=worker)
    assert isinstance(result, RunnerResult), result
    assert result.metadata["reason"] == "inference-failed"
    message = str(result.error)
    assert f"raised in the inference {worker}" in message
    assert "ValueError: the k-NN index is corrupt" in message
    replies = result.table[result.table["stream"] == "reply"]
    assert (replies["safety"] == "inference-failed").any()


class InterruptAfter(EgmMeasurements):
    """Raises KeyboardInterrupt (Ctrl-C) in the EGM loop at the *n*-th feedback."""

    def __init__(self, n: int) -> None:
        super().__init__()
        self._left = n

    def push(
        self, stream: str, t_capture: float, t_receive: float, value: tuple[float, ...]
    ) -> None:
        if stream == "pose":
            self._left -= 1
            if self._left == 0:
                raise KeyboardInterrupt
        super().push(stream, t_capture, t_receive, value)


@pytest.mark.parametrize("ending", ["stopped", "interrupted"])
def test_no_inference_process_outlives_the_runner(scenario: Scenario, ending: str) -> None:
    seen: list[int] = []

    def watch(runner: EgmRunner) -> None:
        time.sleep(0.3)
        pid = runner.worker_pid
        assert pid is not None
        seen.append(pid)
        # Ctrl-C on a terminal reaches the whole process group: the child ignores it
        os.kill(pid, signal.SIGINT)
        if ending == "stopped":
            time.sleep(0.5)
            runner.stop.set()

    measurements = InterruptAfter(400) if ending == "interrupted" else None
    runner, outcome = _run(
        scenario, _path_policy(scenario), duration_s=30.0, during=watch, measurements=measurements
    )
    if ending == "interrupted":
        assert isinstance(outcome, KeyboardInterrupt)
    else:
        assert isinstance(outcome, RunnerResult), outcome
        assert outcome.metadata["reason"] == "stopped"
        assert outcome.error is None  # SIGINT did not kill it
    assert seen
    assert not _alive(seen[0])
    assert runner.worker_pid is None


def test_the_thread_worker_still_serves(scenario: Scenario) -> None:
    _, result = _run(scenario, _path_policy(scenario), duration_s=3.0, worker="thread")
    assert isinstance(result, RunnerResult), result
    meta = result.metadata
    assert meta["inference_worker"] == "thread"
    assert meta["reason"] == "duration"
    assert meta["inferences"] > 3
    assert result.error is None


def _young_collections() -> int:
    return sum(s["collections"] for s in gc.get_stats()[:2])


class GcState(EgmMeasurements):
    """Records the garbage collector's state at every feedback (inside the EGM loop)."""

    def __init__(self) -> None:
        super().__init__()
        self.seen: set[tuple[bool, bool]] = set()
        self.young: list[int] = []
        self.kept: list[object] = []

    def push(
        self, stream: str, t_capture: float, t_receive: float, value: tuple[float, ...]
    ) -> None:
        self.seen.add((gc.isenabled(), gc.get_freeze_count() > 0))
        self.young.append(_young_collections())
        self.kept.append([[] for _ in range(50)])  # allocations that make collections due
        super().push(stream, t_capture, t_receive, value)


def test_the_garbage_collector_runs_between_cycles_and_is_restored(scenario: Scenario) -> None:
    assert gc.isenabled()
    state = GcState()
    _, result = _run(scenario, _path_policy(scenario), duration_s=3.0, measurements=state)
    assert isinstance(result, RunnerResult), result
    # in the loop: automatic collection off, the start-up's objects frozen ...
    assert state.seen == {(False, True)}
    # ... and the young generations still collected, between cycles
    assert state.young[-1] > state.young[0]
    # afterwards the collector is as it was
    assert gc.isenabled()
    assert gc.get_freeze_count() == 0


class ReportsBlasThreads:
    """Answers every observation with the BLAS thread counts threadpoolctl sees in its process
    (the first action's first element: the largest)."""

    obs_horizon = 1
    pred_horizon = 2
    dt = 0.1

    def predict(self, history: Sequence[Observation]) -> ActionChunk:
        from threadpoolctl import threadpool_info  # type: ignore[import-untyped]

        counts = [int(i["num_threads"]) for i in threadpool_info() if i["user_api"] == "blas"]
        actions = np.zeros((2, 3))
        actions[0, 0] = max(counts, default=-1)
        return ActionChunk(history[-1].t_obs, self.dt, np.zeros(3), actions)


def _blas_threads_in_the_child(threads: int) -> int:
    from latsim.runtime import InferenceRequest

    worker = ProcessWorker(ReportsBlasThreads(), WallClock(), threads=threads)
    try:
        worker.start()
        observation = Observation(0.0, np.zeros(3), np.zeros(3))
        worker.submit(InferenceRequest(observation, 0.0, {}))
        deadline = time.monotonic() + 30.0
        taken: list[object] = []
        while not taken and time.monotonic() < deadline:
            time.sleep(0.01)
            taken = worker.take()  # type: ignore[assignment]
        assert taken, "no answer from the inference process"
        _, result = taken[0]  # type: ignore[misc]
        return int(result.chunk.actions[0, 0])
    finally:
        worker.close()


def test_the_inference_process_caps_its_blas_threads_so_a_core_stays_free() -> None:
    # a policy whose BLAS spreads over every core keeps them all busy; on a VM the host then
    # steals the EGM loop's vCPU for whole ticks (the bench's misses of session 5)
    assert _blas_threads_in_the_child(1) == 1
    if (os.cpu_count() or 1) >= 2:
        assert _blas_threads_in_the_child(2) == 2


def test_an_unknown_worker_kind_is_a_clear_error_not_a_thread_worker() -> None:
    # the bench once passed its label "process, nice 10" as the kind and silently got a thread
    from latsim_egm.inference import make_worker

    with pytest.raises(LatsimError, match=r"'process, nice 10' is not one of 'process', 'thread'"):
        make_worker("process, nice 10", Raising(), WallClock())  # type: ignore[arg-type]


def test_the_thread_cap_flag_defaults_to_one_and_takes_1_to_the_cores() -> None:
    from latsim_egm.cli import UsageError, build_parser

    required = ["run", "--strategy", "lae", "--policy", "path", "--out", "t.parquet"]
    parser = build_parser()
    assert parser.parse_args([*required, "--listen", "x:1"]).inference_threads == 1
    top = str(os.cpu_count() or 1)
    assert parser.parse_args([*required, "--inference-threads", top]).inference_threads == int(top)
    for bad in ("0", str(int(top) + 1)):
        with pytest.raises(UsageError, match="--inference-threads"):
            parser.parse_args([*required, "--inference-threads", bad])


def test_the_warm_up_is_due_one_period_after_the_last_feedback_less_its_lead() -> None:
    from latsim_egm.codec import RobotWare
    from latsim_egm.reply_path import ReplyPathWarmUp

    warm = ReplyPathWarmUp(RobotWare.RW7, True, lead_s=0.001)
    assert warm.due is None
    warm.on_feedback(1.000)
    assert warm.due is None  # no period known yet
    warm.on_feedback(1.004)
    assert warm.due == pytest.approx(1.007)
    warm.on_feedback(1.5)  # a gap too long to be the period: the last period stays
    assert warm.due == pytest.approx(1.503)
    warm.run(None, 1.503)  # nothing to decode yet
    assert warm.due is None
    assert warm.warm_ups == 0
    warm.on_feedback(1.504)
    warm.run(b"late", 1.504 + 0.004 - 0.001 + 0.0006)  # woke over half the lead late: skipped
    assert warm.due is None
    assert warm.warm_ups == 0
    off = ReplyPathWarmUp(RobotWare.RW7, False)
    off.on_feedback(1.0)
    off.on_feedback(1.004)
    assert off.due is None


def test_a_warm_up_leaves_the_run_session_and_its_replies_as_they_were(scenario: Scenario) -> None:
    # the runner's own session, counters and replies are what they would be without it
    from latsim_egm.codec import RobotWare
    from latsim_egm.reply_path import ReplyPathWarmUp

    clock = ScaledWallClock(4.0)
    server = EgmServer(EgmSession(RobotWare.RW7), ("127.0.0.1", 0), clock)
    controller = VirtualController(server.address, plant_params(scenario), clock)
    thread = threading.Thread(target=controller.run, args=(0.2,), daemon=True)
    thread.start()
    try:
        poll = server.poll(2.0)
        while poll.feedback is None:
            poll = server.poll(2.0)
        data = server.last_feedback_bytes
        assert data is not None
        before = (server.session.stats, server.replies, server.session.awaiting_reply)
        warm = ReplyPathWarmUp(RobotWare.RW7, True)
        warm.run(data, clock.now())
        assert warm.warm_ups == 1
        assert (server.session.stats, server.replies, server.session.awaiting_reply) == before
    finally:
        controller.stop.set()
        thread.join(10.0)
        server.close()
