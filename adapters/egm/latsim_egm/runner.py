"""The real-time EGM runner: latsim's executors answering a controller over UDP.

One thread (the EGM loop, :meth:`EgmRunner.run`) owns the socket (:class:`EgmServer`), the
session, the :class:`~latsim.runtime.Runtime` with its executor, the safety filter and the
trace. Per poll that brings new feedback it

1. hands the fed-back pose and ``measuredForce`` (zeros when the controller sends none) to
   the runtime's measurement source, stamped with the receive time;
2. gives the executor every chunk the inference worker has finished;
3. runs one command cycle (:meth:`Runtime.on_cycle`), passes the executor's target through
   :class:`~latsim_egm.safety.SafetyFilter` and sends the one reply;
4. only then records the trace rows and submits an inference request, if one was asked for.

The policy runs in one worker (:mod:`latsim_egm.inference`; by default a child process, so
its Python never holds the GIL the reply path needs), so inference never sits on the reply
path; the loop takes finished chunks between cycles when the worker's fd wakes its
``select``. ``inference_latency_s`` adds a simulated latency before the chunk is handed
back. If the worker fails (the policy raises, the inference process dies) the run faults
(``inference`` in the ``fault`` stream), every later reply holds the fed-back pose (safety
reason ``inference-failed``) until the run ends, and :attr:`RunnerResult.error` says why.
By default the image modality is fed zeros and the wrench is
EGM's ``measuredForce``; on a cell (``measurements`` = :class:`latsim_egm.cell.CellMeasurements`,
``blank=()``) the F/T driver and the camera feed them.

A watchdog faults when the controller has been silent for ``watchdog_s``: nothing can be sent
then (the device only answers), and when messages resume the first reply holds the fed-back
pose (the safety filter resyncs). The run ends when the controller has reported the stud
seated (``RAPIDfromRobot.digVal``, RobotWare 7; the virtual controller sets it) for the
scenario's ``seat_dwell_s``, after ``duration_s``, or when :attr:`EgmRunner.stop` is set.

Times: the runner's clock is shifted so that the run starts at 0 (the trace's convention);
session ``tm`` is then ms since the start. The trace uses latsim's format (``docs/traces.md``)
with the streams ``feedback``, ``wrench``, ``command``, ``inference``, ``chunk`` (as in the
simulation) plus ``reply`` (what was sent, the safety reason, the datagram-to-reply time) and
``fault`` (watchdog and force faults). ``reply.datagrams`` is how many datagrams the poll
drained (more than one: the runner fell behind) and ``reply.waited_s`` the longest any of
them waited in the socket before ``recvfrom`` (kernel stamp, Linux; NaN elsewhere).
"""

from __future__ import annotations

import gc
import math
import select
import sys
import threading
import time
from collections import deque
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from latsim import __version__ as latsim_version
from latsim.clock import Clock
from latsim.execution import Command, ExecutorBase, Workspace, strategy_spec
from latsim.geometry import pose9_to_pose7, project_pose9
from latsim.runtime import Runtime
from latsim.sensing import StreamBuffer
from latsim.sim.scenario import Scenario
from latsim.trace import TraceRecorder, write_trace

from latsim_egm import __version__
from latsim_egm.codec import MotorState
from latsim_egm.inference import (
    CHILD_NICE,
    CHILD_THREADS,
    InferenceFailed,
    InferenceWorker,
    PolicySource,
    WorkerKind,
    make_worker,
)
from latsim_egm.realtime import enter_fifo
from latsim_egm.reply_path import GcBetweenCycles, ReplyPathWarmUp
from latsim_egm.safety import Decision, SafetyFilter, SafetyLimits
from latsim_egm.session import CartesianPose, CartesianVelocity, EgmSession
from latsim_egm.transport import EgmServer, Poll

_ZERO_WRENCH = (0.0,) * 6
_NOTHING = Poll(None, None, 0, 0, None)


class ShiftedClock:
    """*clock* read relative to an origin: ``clock.now() - origin``."""

    def __init__(self, clock: Clock, origin: float) -> None:
        self._clock = clock
        self._origin = origin

    @property
    def origin(self) -> float:
        """The base clock's reading that is 0 here."""
        return self._origin

    def now(self) -> float:
        return self._clock.now() - self._origin

    def seconds_until(self, deadline: float) -> float:
        return self._clock.seconds_until(deadline + self._origin)


class EgmMeasurements:
    """The runtime's measurement source: samples the EGM loop pushed, per stream."""

    def __init__(self) -> None:
        self._pending: dict[str, deque[tuple[float, float, tuple[float, ...]]]] = {
            "pose": deque(),
            "wrench": deque(),
        }

    def push(
        self, stream: str, t_capture: float, t_receive: float, value: tuple[float, ...]
    ) -> None:
        """A sample received at *t_receive*."""
        self._pending[stream].append((t_capture, t_receive, value))

    def retime(self, clock: Clock) -> None:
        """The run-relative clock the runner uses from now on (samples here are on it)."""

    def receive(self, now: float, buffers: Mapping[str, StreamBuffer]) -> None:
        for name, buffer in buffers.items():
            pending = self._pending.get(name)
            while pending and pending[0][1] <= now:
                t_capture, t_receive, value = pending.popleft()
                buffer.append_sample(t_capture, t_receive, value)


@dataclass(frozen=True, slots=True)
class RunnerConfig:
    """How one run goes.

    :param strategy: a registered execution strategy (``be``, ``nae``, ``lae``, ``nae-paced``).
    :param inference_latency_s: simulated latency added to each inference.
    :param duration_s: the run ends after this (s).
    :param watchdog_s: controller silence that faults (s).
    :param poll_s: longest wait per poll while idle (s, on the clock).
    :param stop_when_seated: end the run once the controller reports seated for the dwell.
    :param limits: the safety limits.
    :param inference_worker: ``process`` (default: the policy in a child process) or
        ``thread`` (in this process; any policy object, no start-up cost).
    :param inference_nice: the inference process's ``os.nice`` increment (0: same priority
        as the EGM loop).
    :param inference_threads: the inference process's BLAS / OpenMP thread cap
        (:data:`~latsim_egm.inference.CHILD_THREADS`: one, so a core stays free for the loop).
    :param gc_between_cycles: keep Python's cyclic garbage collector off the reply path
        (:class:`GcBetweenCycles`).
    :param warm_up: warm the reply path just before each sample is due
        (:class:`ReplyPathWarmUp`).
    :param realtime_priority: run the EGM loop's thread under ``SCHED_FIFO`` at this
        priority (1..99) for the run, restored afterwards (Linux; needs ``CAP_SYS_NICE``;
        if refused the run goes on at normal priority and :attr:`EgmRunner.warnings` says
        so). ``None`` (default): the scheduling is left alone.
    :param speed_feedforward: send ``speedRef``: the slope of the executor's interpolation at
        the command's sample time (:meth:`~latsim.execution.ExecutorBase.interpolation_slope`),
        zero when the executor or the safety filter holds or alters the target, and for NAE
        (its actions carry no times); scaled down to ``limits.max_speed_m_per_s``. Off by
        default: it removes the P loop's ramp error (about ``1 / k`` of lag), so LAE's delta
        must be calibrated with it (``latsim-egm calibrate execution --speed-feedforward``).
    """

    strategy: str
    inference_latency_s: float = 0.0
    duration_s: float = 40.0
    watchdog_s: float = 0.25
    poll_s: float = 0.02
    stop_when_seated: bool = True
    limits: SafetyLimits = field(default_factory=SafetyLimits)
    speed_feedforward: bool = False
    inference_worker: WorkerKind = "process"
    inference_nice: int = CHILD_NICE
    inference_threads: int = CHILD_THREADS
    gc_between_cycles: bool = True
    warm_up: bool = True
    realtime_priority: int | None = None


@dataclass(frozen=True, slots=True)
class RunnerResult:
    """A finished run: its trace (as written by :meth:`write`) and what happened.

    :param error: the inference worker's failure, when it failed during the run (the run
        then held the robot from that point on; ``metadata["reason"]`` is
        ``inference-failed``).
    """

    table: Any
    metadata: dict[str, Any]
    error: InferenceFailed | None = None

    def write(self, path: str) -> None:
        """Write the trace as one Parquet file (atomically)."""
        write_trace(path, self.table, self.metadata)


def make_executor(scenario: Scenario, strategy: str) -> ExecutorBase:
    """The executor for *strategy* with the scenario's ``[execution]`` settings."""
    execution = scenario.execution
    workspace = Workspace(
        np.array(execution.workspace_lower_m), np.array(execution.workspace_upper_m)
    )
    return strategy_spec(strategy).build(execution, workspace=workspace, project=project_pose9)


SWITCH_INTERVAL_S = 0.0002
"""The interpreter's thread switch interval while the runner serves with a thread worker
(Python's default is 5 ms): the worker's Python code (HOG, the k-NN's glue) otherwise keeps
the GIL for up to 5 ms at a time, so the reply thread would reach ``recvfrom`` after the
controller's next 4 ms sample and miss it. The process worker does not need it."""


class EgmRunner:
    """One run of an executor against one EGM channel.

    :param server: the bound UDP server (its session's RobotWare is the wire format).
    :param scenario: the executor settings, the seat dwell, the workspace.
    :param policy: the policy the worker runs: a policy object (pickled to the inference
        process) or a :class:`~latsim_egm.inference.PolicyDirectory` (loaded there).
    :param config: strategy, latency, limits, duration, the worker kind.
    :param clock: wall time (or a shared :class:`~latsim.clock.ScaledWallClock`); the server
        must stamp with the same clock.
    """

    def __init__(
        self,
        server: EgmServer,
        scenario: Scenario,
        policy: PolicySource,
        config: RunnerConfig,
        clock: Clock,
        *,
        measurements: EgmMeasurements | None = None,
        blank: tuple[str, ...] = ("image",),
    ) -> None:
        self.server = server
        self.scenario = scenario
        self.config = config
        self._wall = clock
        self.stop = threading.Event()
        """Set to end the run at the next poll."""
        self.trace = TraceRecorder()
        self.executor = make_executor(scenario, config.strategy)
        self.measurements = EgmMeasurements() if measurements is None else measurements
        """Where observations come from: EGM feedback alone by default; a cell's drivers
        (:class:`latsim_egm.cell.CellMeasurements`) with ``--cell``."""
        self._blank = blank
        self.clock: Clock = clock
        self.safety = SafetyFilter(config.limits)
        self._policy = policy
        self.faults: list[tuple[float, str, bool, str]] = []
        self._worker: InferenceWorker | None = None
        self.worker_startup_s: float | None = None
        """Wall seconds the worker took to start and load the policy (:meth:`prepare`)."""
        self.warnings: list[str] = []
        """What the run could not do as configured (e.g. real-time priority refused)."""
        self.warm_ups = 0
        """Warm-ups of the reply path in the last run (:class:`ReplyPathWarmUp`)."""

    @property
    def session(self) -> EgmSession:
        """The server's protocol session."""
        return self.server.session

    def prepare(self) -> float:
        """Start the inference worker and wait until its policy is loaded (:meth:`run` does
        it if not done); returns the wall seconds it took (also :attr:`worker_startup_s`).

        Call it before the controller starts sending to keep the start-up out of the run.

        :raises InferenceFailed: the policy failed to load (naming the directory) or the
            inference process died.
        """
        if self._worker is None:
            # the base clock: the worker only takes differences of its readings
            worker = make_worker(
                self.config.inference_worker,
                self._policy,
                self._wall,
                self.config.inference_latency_s,
                nice=self.config.inference_nice,
                threads=self.config.inference_threads,
            )
            self.worker_startup_s = worker.start()
            self._worker = worker
            if self.config.gc_between_cycles:
                gc.collect()  # the start-up's garbage, before the controller sends
        assert self.worker_startup_s is not None
        return self.worker_startup_s

    @property
    def worker_pid(self) -> int | None:
        """The inference process's id while it runs (``None``: a thread worker, or none
        running)."""
        worker = self._worker
        pid = getattr(worker, "pid", None) if worker is not None else None
        return pid if isinstance(pid, int) else None

    def close(self) -> None:
        """Stop the inference worker (:meth:`run` does it when it returns or raises)."""
        worker, self._worker = self._worker, None
        if worker is not None:
            worker.close()

    def run(self) -> RunnerResult:
        """Serve the controller until seated, the duration or :attr:`stop`.

        The inference worker is stopped when this returns or raises (KeyboardInterrupt
        included).
        """
        try:
            self.prepare()
            worker = self._worker
            assert worker is not None
            clock = ShiftedClock(self._wall, self._wall.now())
            self.clock = clock
            self.server.retime(clock)
            self.measurements.retime(clock)
            runtime = Runtime(
                self.executor,
                _RemotePolicy(),
                self.measurements,
                clock=clock,
                trace=self.trace,
                blank=self._blank,
            )
            previous = sys.getswitchinterval()
            if worker.kind == "thread":
                sys.setswitchinterval(SWITCH_INTERVAL_S)
            collector = GcBetweenCycles(self.config.gc_between_cycles)
            scheduling = enter_fifo(self.config.realtime_priority)
            if scheduling.warning is not None:
                self.warnings.append(scheduling.warning)
            try:
                return self._loop(clock, runtime, worker, collector)
            finally:
                collector.stop()
                sys.setswitchinterval(previous)
                scheduling.leave()
        finally:
            self.close()

    def _fault(self, t: float, kind: str, active: bool, detail: str) -> None:
        self.faults.append((t, kind, active, detail))
        self.trace.add("fault", t, fault=kind, active=active, detail=detail)

    def _loop(
        self, clock: Clock, runtime: Runtime, worker: InferenceWorker, collector: GcBetweenCycles
    ) -> RunnerResult:
        cfg, server, trace, session = self.config, self.server, self.trace, self.session
        dwell = self.scenario.setup.seat_dwell_s
        start_xyz: tuple[float, float, float] | None = None
        onset: float | None = None
        seated_since: float | None = None
        completion: float | None = None
        last_feedback: float | None = None
        silent = False
        force_reported = False
        reason = "duration"
        server_fd, worker_fd = server.fileno(), worker.fileno()
        watched = [server_fd, worker_fd]
        failed: InferenceFailed | None = None
        pose_of = _PoseOf()
        warm = ReplyPathWarmUp(session.robotware, cfg.warm_up)
        now = clock.now()
        while True:
            if self.stop.is_set():
                reason = "stopped"
                break
            now = clock.now()
            if now >= cfg.duration_s:
                reason = "duration"
                break
            wait = clock.seconds_until(min(now + cfg.poll_s, cfg.duration_s))
            if last_feedback is not None and not silent:
                wait = min(wait, clock.seconds_until(last_feedback + cfg.watchdog_s))
            warm_at = warm.due
            if warm_at is not None:
                if now >= warm_at:
                    warm.run(server.last_feedback_bytes, now)
                    now = clock.now()
                else:
                    wait = min(wait, clock.seconds_until(warm_at))
            ready, _, _ = select.select(watched, [], [], max(0.0, wait))
            poll = server.poll(0.0) if server_fd in ready else _NOTHING
            if worker_fd in ready and poll.feedback is None and failed is None:
                # between cycles: hand over the chunks and ask for the next inference
                try:
                    self._take_chunks(runtime, worker, clock.now())
                except InferenceFailed as exc:
                    failed = exc
                    watched = [server_fd]  # a dead child's pipe stays readable
                    self.safety.latch("inference-failed")
                    self._fault(clock.now(), "inference", True, f"{exc}: holding")
            feedback, sender = poll.feedback, poll.sender
            if feedback is None or sender is None:
                now = clock.now()
                if (
                    last_feedback is not None
                    and not silent
                    and now - last_feedback >= cfg.watchdog_s
                ):
                    silent = True
                    self._fault(
                        now,
                        "controller-silent",
                        True,
                        f"no EgmRobot for {now - last_feedback:.3f} s (watchdog "
                        f"{cfg.watchdog_s:g} s): holding",
                    )
                continue
            t_rx = feedback.received_at
            if silent:
                silent = False
                self.safety.resync()
                self._fault(
                    t_rx,
                    "controller-silent",
                    False,
                    f"messages resumed after {t_rx - (last_feedback or t_rx):.3f} s",
                )
            last_feedback = t_rx
            # -- the reply path: measurements, chunks, one cycle, safety, send --------
            pose = feedback.pose
            force = feedback.measured_force
            wrench = tuple(force[:6]) if force is not None and len(force) >= 6 else _ZERO_WRENCH
            if pose is not None:
                self.measurements.push("pose", t_rx, t_rx, (*pose.position, *pose.orientation))
            self.measurements.push("wrench", t_rx, t_rx, wrench)
            # the observation is assembled after the reply (the same request: nothing is
            # pushed in between), off the reply path
            cycle = runtime.on_cycle(t_rx, defer_observation=True)
            target = pose_of(cycle.command.target, pose)
            decision = self.safety.check(t_rx, feedback, target)
            speed = self._feedforward(cycle.command, decision) if cfg.speed_feedforward else None
            t_cmd = clock.now()
            reply = session.command(t_cmd, decision.pose, speed)
            sent = reply is not None and server.reply(reply, sender)
            service_s = time.perf_counter() - poll.read_perf if poll.read_perf else math.nan
            # -- after the reply: inference, trace ---------------------------------------
            request = runtime.take_deferred_request()
            if request is not None and failed is None:
                worker.submit(request)
            warm.on_feedback(t_rx)
            if self.safety.force_fault is not None and not force_reported:
                force_reported = True
                self._fault(t_rx, "force-limit", True, self.safety.force_fault)
            seated = bool(feedback.rapid_dig_val)  # without building feedback.message
            x, y, z = pose.position if pose is not None else (math.nan,) * 3
            planned = feedback.planned_pose
            px, py, pz = planned.position if planned is not None else (math.nan,) * 3
            trace.add(
                "feedback",
                t_rx,
                x=x,
                y=y,
                z=z,
                planned_x=px,
                planned_y=py,
                planned_z=pz,
                seqno=feedback.seqno,
                tm_ms=math.nan if feedback.tm_ms is None else float(feedback.tm_ms),
                missed=feedback.missed,
                feedback_time=_nan(feedback.feedback_time),
                planned_time=_nan(feedback.planned_time),
                motors_on=feedback.motor_state is MotorState.ON,
                motion_allowed=feedback.motion_allowed,
                seated=seated,
            )
            trace.add(
                "wrench",
                t_rx,
                t_receive=t_rx,
                fx=wrench[0],
                fy=wrench[1],
                fz=wrench[2],
                tx=wrench[3],
                ty=wrench[4],
                tz=wrench[5],
            )
            rx, ry, rz = reply.pose.position if reply is not None else (math.nan,) * 3
            trace.add(
                "reply",
                t_cmd,
                in_reply_to=feedback.seqno,
                seqno=-1 if reply is None else reply.seqno,
                x=rx,
                y=ry,
                z=rz,
                hold=decision.hold or (reply is not None and reply.hold is not None),
                safety=decision.reason,
                sent=sent,
                service_s=service_s,
                datagrams=poll.datagrams,
                waited_s=poll.waited_s,
                speed_ref=math.nan if speed is None else math.hypot(*speed.linear),
            )
            collector.after_reply()
            if pose is not None:
                if start_xyz is None:
                    start_xyz = pose.position
                elif onset is None and math.dist(pose.position, start_xyz) > 0.001:
                    onset = t_rx
            if seated:
                if seated_since is None:
                    seated_since = t_rx
                if cfg.stop_when_seated and t_rx - seated_since >= dwell - 1e-9:
                    completion = seated_since
                    reason = "seated"
                    now = t_rx
                    break
            else:
                seated_since = None
        if failed is not None:
            reason = "inference-failed"
        self.warm_ups = warm.warm_ups
        return self._result(runtime, reason, onset, completion, now, failed)

    def _take_chunks(self, runtime: Runtime, worker: InferenceWorker, now: float) -> None:
        """Give the executor every finished chunk (off the reply path).

        A chunk that finished while a reply was being made waits for the next gap between
        cycles (the worker's wake-up keeps the select ready), at most one cycle: that is
        what the simulated cell does too, where a chunk is used from the first command
        cycle after its arrival.
        """
        for request, result in worker.take():
            following = runtime.on_chunk(request, result, now, compute_s=result.compute_s)
            if following is not None:
                worker.submit(following)

    def _feedforward(self, command: Command, decision: Decision) -> CartesianVelocity:
        """The ``speedRef`` for this reply (see :attr:`RunnerConfig.speed_feedforward`)."""
        if command.hold or command.sampled_at is None or decision.hold or decision.reason:
            return CartesianVelocity()
        slope = self.executor.interpolation_slope(command.sampled_at)
        if slope is None or slope.shape[0] < 3:
            return CartesianVelocity()
        vx, vy, vz = (float(v) for v in slope[:3])
        norm = math.sqrt(vx * vx + vy * vy + vz * vz)
        limit = self.config.limits.max_speed_m_per_s
        if not math.isfinite(norm):
            return CartesianVelocity()
        if norm > limit:
            vx, vy, vz = vx * limit / norm, vy * limit / norm, vz * limit / norm
        return CartesianVelocity((vx, vy, vz))

    def _result(
        self,
        runtime: Runtime,
        reason: str,
        onset: float | None,
        completion: float | None,
        end: float,
        error: InferenceFailed | None = None,
    ) -> RunnerResult:
        cfg, scenario = self.config, self.scenario
        stats = self.session.stats
        metadata: dict[str, Any] = {
            "kind": "rollout",
            "latsim_version": latsim_version,
            "latsim_egm_version": __version__,
            "source": "egm",
            "scenario": scenario.name,
            "scenario_sha256": scenario.digest(),
            "seed": 0,
            "success": completion is not None,
            "reason": reason,
            "onset_s": onset,
            "completion_s": completion,
            "end_s": end,
            "render_camera": False,
            "strategy": cfg.strategy,
            "inference_latency_ms": cfg.inference_latency_s * 1000.0,
            "speed_feedforward": cfg.speed_feedforward,
            "inference_worker": cfg.inference_worker,
            "inference_threads": cfg.inference_threads,
            "worker_startup_s": self.worker_startup_s,
            "realtime_priority": cfg.realtime_priority,
            "warnings": list(self.warnings),
            "error": None if error is None else str(error),
            "inferences": runtime.inferences,
            "robotware": int(self.session.robotware),
            "egm_stats": asdict(stats),
            "superseded": self.server.superseded,
            "warm_ups": self.warm_ups,
            "send_errors": self.server.send_errors,
            "safety_counts": dict(self.safety.counts),
            "faults": [list(f) for f in self.faults],
        }
        return RunnerResult(self.trace.to_frame(), metadata, error)


def _nan(value: float | None) -> float:
    return math.nan if value is None else value


class _RemotePolicy:
    """The runtime's policy when the worker runs the real one: never asked to predict."""

    obs_horizon = 1
    pred_horizon = 1
    dt = 1.0

    def predict(self, history: Any) -> Any:
        raise AssertionError("the EGM runner's worker runs the policy, not its runtime")


class _PoseOf:
    """The executor's 9-D target as a pose (orientation from its 6-D rotation).

    The 6-D -> quaternion conversion (:func:`~latsim.geometry.pose9_to_pose7`, about 0.1 ms)
    is the costliest step of the reply path after decoding, and the rotation part of the
    targets rarely changes (it is constant in the paper's task), so the quaternion of the
    last rotation is kept and reused while the rotation is bit-identical.
    """

    def __init__(self) -> None:
        self._rotation: tuple[float, ...] | None = None
        self._quaternion: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)

    def __call__(self, target: Any, fed_back: CartesianPose | None) -> CartesianPose | None:
        if target is None:
            return None
        values = target.tolist() if isinstance(target, np.ndarray) else list(target)
        if not all(map(math.isfinite, values)):
            nan = math.nan
            return CartesianPose((nan, nan, nan), (1.0, 0.0, 0.0, 0.0))
        position = (float(values[0]), float(values[1]), float(values[2]))
        rotation = tuple(values[3:])
        if rotation != self._rotation:
            try:
                p7 = pose9_to_pose7(np.asarray(values, dtype=np.float64))
            except Exception:
                return None if fed_back is None else CartesianPose(position, fed_back.orientation)
            self._rotation = rotation
            self._quaternion = (float(p7[3]), float(p7[4]), float(p7[5]), float(p7[6]))
        return CartesianPose(position, self._quaternion)


__all__ = [
    "EgmMeasurements",
    "EgmRunner",
    "GcBetweenCycles",
    "InferenceWorker",
    "RunnerConfig",
    "RunnerResult",
    "ShiftedClock",
    "make_executor",
]
