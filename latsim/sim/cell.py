"""The simulated cell: a SimPy model of the EGM robot, its sensors and the inference loop.

SimPy processes exist only where something happens: the EGM sample cycle (12 ms), the
camera frame instants (60 Hz) and each inference (start -> latency -> chunk arrival). The
F/T sensor's 60 Hz output needs no process: the samples are computed as the plant runs and
read in one batch whenever an observation is assembled.
Simulation time is in integer ticks of 1/3000 s (:mod:`latsim.sim.ticks`), so 4 ms, 12 ms,
1/60 s and 82 ms are exact and nothing drifts; every time handed to an executor, a buffer
or a trace is in seconds (``ticks / 3000``).

The plant (controller model + anti-collision unit + distal mass + contact) is advanced
lazily and exactly to whichever instant a process needs it, one 4 ms controller cycle at a
time; the F/T sensor sees the load at every cycle. Measurements become visible to the
workstation only after their stream's observation latency (timestamped queues), stamped
with their capture time. Camera frames are rendered only when an inference consumes them.

The same :class:`Cell` runs demonstrations (a :class:`TeleopDevice` turns the simulated
operator's VR controller into EGM setpoints) and rollouts (an :class:`ExecutorDevice`
drives a BE/NAE/LAE executor and the policy): nothing in the model knows which executor
is running.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Generator
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import simpy

from latsim.chunk import ActionChunk, FloatArray
from latsim.execution import ExecutorBase
from latsim.geometry import gravity_wrench_in_sensor_batch
from latsim.geometry.pose import pose7_to_pose9
from latsim.policy import Observation, Policy
from latsim.sensing import encode_image_hog
from latsim.sim.camera import Box, CameraRenderer, UInt8Array, held_stud_box
from latsim.sim.contact import ContactModel, ContactSnapshot
from latsim.sim.controller import EgmControllerModel
from latsim.sim.ft_sensor import FTSensorModel
from latsim.sim.latency import LatencyModel
from latsim.sim.scenario import Scenario
from latsim.sim.ticks import (
    TICKS_PER_SECOND,
    ceil_ticks,
    floor_ticks,
    seconds_to_ticks,
    whole_multiple,
)
from latsim.sim.trace import TraceRecorder

TOOL_ROTATION: FloatArray = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
"""Tool frame in the task frame: tool z points down (the stud hangs below the flange)."""
TOOL_QUATERNION = (0.0, 1.0, 0.0, 0.0)
""":data:`TOOL_ROTATION` as a scalar-first unit quaternion (180 degrees about x)."""

RNG_STREAMS = ("ft", "camera", "inference", "operator")
"""Named child generators spawned, in this order, from the run's one seeded generator."""


def spawn_generators(seed: int) -> dict[str, np.random.Generator]:
    """One generator per model component, all derived from *seed* (same seed, same draws)."""
    children = np.random.default_rng(seed).spawn(len(RNG_STREAMS))
    return dict(zip(RNG_STREAMS, children, strict=True))


def look_at(eye: FloatArray, target: FloatArray, up: FloatArray) -> FloatArray:
    """Camera pose ``T_wc`` (OpenCV axes: z forward, y down) at *eye* looking at *target*."""
    z = target - eye
    z = z / np.linalg.norm(z)
    x = np.cross(z, up)
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, z])
    T[:3, 3] = eye
    return T


@dataclass(frozen=True, slots=True)
class RobotView:
    """What a device sees of the robot at one EGM cycle (feedback of that cycle)."""

    t: float
    tcp: tuple[float, float, float]
    normal_force_n: float
    contact_x_n: float


class Device(Protocol):
    """The thing on the workstation side of EGM that answers every feedback message."""

    def on_cycle(self, cell: Cell, now: float, view: RobotView) -> FloatArray | None:
        """Return the 3-D position setpoint to send for this cycle, or None to send none."""
        ...

    @property
    def finished(self) -> bool:
        """Whether the device has ended the run (the operator let go)."""
        ...


class _DelayedStream:
    """Measurements that reach the workstation ``latency_s`` after capture, in order."""

    __slots__ = ("_pending", "latency_s", "times", "values")

    def __init__(self, latency_s: float) -> None:
        self.latency_s = latency_s
        self._pending: deque[tuple[float, float, Any]] = deque()
        self.times: list[float] = []
        self.values: list[Any] = []

    def capture(self, t_capture: float, value: Any) -> None:
        self._pending.append((t_capture + self.latency_s, t_capture, value))

    def flush(self, now: float) -> None:
        """Deliver everything received by *now*."""
        pending = self._pending
        while pending and pending[0][0] <= now + 1e-12:
            _, t_capture, value = pending.popleft()
            self.times.append(t_capture)
            self.values.append(value)


@dataclass(frozen=True, slots=True)
class RunOutcome:
    """How a run ended."""

    success: bool
    onset_s: float | None
    completion_s: float | None
    end_s: float
    reason: str


class Cell:
    """One simulated run of the cell.

    :param scenario: every parameter.
    :param seed: seeds the run's single generator (children per component).
    :param device: the teleop or executor device answering EGM.
    :param render_camera: render frames for inference (False feeds a constant zero HOG and
        records no frames, for speed benchmarks, probes and tests that do not need vision).
    """

    def __init__(
        self, scenario: Scenario, seed: int, device: Device, *, render_camera: bool = True
    ) -> None:
        self.scenario = scenario
        self.seed = seed
        self.device = device
        self.render_camera = render_camera
        self.rng = spawn_generators(seed)
        self.trace = TraceRecorder()
        self.env = simpy.Environment()

        ctl = scenario.controller
        self.cycle_ticks = seconds_to_ticks(ctl.cycle_s, what="controller.cycle_s")
        self.sample_ticks = (
            whole_multiple(ctl.sample_rate_s, ctl.cycle_s, what="controller.sample_rate_s")
            * self.cycle_ticks
        )
        self.frame_ticks = seconds_to_ticks(
            1.0 / scenario.camera.frame_rate_hz, what="camera.frame_rate_hz"
        )
        # the F/T model samples on the same tick grid: reject an output rate off it here
        seconds_to_ticks(1.0 / scenario.ft.output_rate_hz, what="ft.output_rate_hz")

        start = tuple(float(v) for v in scenario.setup.start_tcp_m)
        self.controller = EgmControllerModel(ctl, start)
        self.contact = ContactModel(scenario.task, scenario.contact, start)
        self.ft = FTSensorModel(scenario.ft, self.rng["ft"])
        self.payload_mass = scenario.ft.payload_mass_kg
        self.payload_com = np.array(scenario.ft.payload_com_m, dtype=np.float64)
        self.sensor_height = scenario.task.sensor_above_tip_m
        # The tool never rotates, so the payload's weight seen by the sensor is one constant
        # wrench (the closed form uses only the sensor's orientation): the observations and
        # the recorded streams are compensated by subtracting exactly the same numbers.
        at_origin = self.sensor_pose(np.zeros(3))[np.newaxis]
        self.gravity_in_sensor: FloatArray = gravity_wrench_in_sensor_batch(
            self.payload_mass, self.payload_com, at_origin
        )[0]
        self.renderer = CameraRenderer(scenario.camera, self._scene(), self.rng["camera"])
        setup = scenario.setup
        # the tool never rotates, so the camera's pose relative to the TCP is one constant
        self._camera_in_tool = look_at(
            np.array(setup.camera_offset_m),
            np.array(setup.camera_look_at_m),
            np.array([0.0, 0.0, 1.0]),
        )

        lat = scenario.streams
        self.pose_stream = _DelayedStream(lat.proprio_s)
        self.wrench_stream = _DelayedStream(lat.wrench_s)
        self.camera_latency_s = scenario.camera.latency_s
        self.frame_poses: list[tuple[float, FloatArray, FloatArray]] = []
        self._rendered: dict[int, FloatArray] = {}
        self._ft_recorded_until = -math.inf

        self._distal_mass = scenario.contact.distal_mass_kg
        self._snapshot: ContactSnapshot | None = None
        self.seated_since: float | None = None
        self.onset_s: float | None = None
        self.outcome: RunOutcome | None = None
        self._done = self.env.event()

    # -- geometry of the tool and the camera ------------------------------------------

    def _scene(self) -> list[Box]:
        wood = (90, 150, 195)
        boxes = []
        for x0, x1, y0, y1, z0, z1 in self.scenario.task.solids():
            center = ((x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2)
            boxes.append(Box(center, (x1 - x0, y1 - y0, z1 - z0), color=wood))
        floor_z = -self.scenario.task.floor_thickness_m - 0.30
        boxes.append(
            Box((0.0, 0.0, floor_z - 0.01), (3.0, 3.0, 0.02), color=(70, 70, 70), layer=-1)
        )
        return boxes

    def sensor_pose(self, tcp: FloatArray) -> FloatArray:
        """``T_wf``: the F/T sensor frame (tool axes) above the TCP."""
        T = np.eye(4)
        T[:3, :3] = TOOL_ROTATION
        T[:3, 3] = tcp + np.array([0.0, 0.0, self.sensor_height])
        return T

    def camera_pose(self, tcp: FloatArray) -> FloatArray:
        """``T_wc`` of the eye-in-hand camera for a TCP position (orientation is constant)."""
        T = self._camera_in_tool.copy()
        T[:3, 3] += tcp
        return T

    # -- the plant -----------------------------------------------------------------------

    def advance_plant(self, tick: int) -> None:
        """Advance controller, contact and F/T sensor through every cycle ending by *tick*."""
        ctl, contact, ft = self.controller, self.contact, self.ft
        target_cycle = tick // self.cycle_ticks
        if ctl.cycle >= target_cycle:
            return
        mass = self._distal_mass
        while ctl.cycle < target_cycle:
            ctl.step_cycle()
            t = ctl.time_s
            contact.add_flange_knot(t, ctl.position)
            contact.advance_to(t)
            force, moment, inertial = contact.loads()
            # task frame -> sensor (tool) frame: R^T v with R = diag(1, -1, -1)
            wrench = (force[0], -force[1], -force[2], moment[0], -moment[1], -moment[2])
            accel = (inertial[0] / mass, inertial[1] / mass, inertial[2] / mass)
            ft.update(t, wrench, TOOL_ROTATION, accel)
        self._snapshot = None

    @property
    def snapshot(self) -> ContactSnapshot:
        """The contact model's snapshot at the plant's current state (built when asked)."""
        snap = self._snapshot
        if snap is None:
            snap = self._snapshot = self.contact.snapshot()
        return snap

    # -- processes -----------------------------------------------------------------------

    def _egm(self) -> Generator[simpy.Event, Any, None]:
        env = self.env
        timeout_ticks = ceil_ticks(self.scenario.setup.timeout_s, what="setup.timeout_s")
        dwell = self.scenario.setup.seat_dwell_s
        start = np.array(self.scenario.setup.start_tcp_m)
        trace, pose_stream = self.trace, self.pose_stream
        while True:
            tick = int(env.now)
            now = tick / TICKS_PER_SECOND
            self.advance_plant(tick)
            x, y, z = self.controller.position
            snap = self.snapshot
            pose_stream.capture(now, np.array((x, y, z)))
            stud, force = snap.stud_position, snap.contact_force
            trace.add(
                "feedback",
                now,
                x=x,
                y=y,
                z=z,
                stud_x=stud[0],
                stud_y=stud[1],
                stud_z=stud[2],
                contact_fx=force[0],
                contact_fy=force[1],
                contact_fz=force[2],
                normal_force=snap.normal_force,
                phase=snap.phase.value,
                seated=snap.seated,
            )
            if self.onset_s is None and float(np.linalg.norm(np.array((x, y, z)) - start)) > 0.001:
                self.onset_s = now
            if snap.seated:
                if self.seated_since is None:
                    self.seated_since = now
                if now - self.seated_since >= dwell - 1e-9:
                    self._finish(True, now, "seated")
                    return
            else:
                self.seated_since = None
            if tick >= timeout_ticks:
                self._finish(False, now, "timeout")
                return
            view = RobotView(now, (x, y, z), snap.normal_force, force[0])
            setpoint = self.device.on_cycle(self, now, view)
            if setpoint is not None:
                self.controller.set_reference(setpoint.tolist())
            if self.device.finished:
                self._finish(bool(self.snapshot.seated), now, "operator-done")
                return
            yield env.timeout(self.sample_ticks)

    def _sensors(self) -> Generator[simpy.Event, Any, None]:
        """Camera frame instants (60 Hz on the default cell): the pose each frame is filmed
        from. F/T samples need no process: :meth:`_receive_wrench` reads them when asked."""
        env = self.env
        next_frame = 0
        while True:
            if next_frame > env.now:
                yield env.timeout(next_frame - int(env.now))
            now = next_frame / TICKS_PER_SECOND
            self.advance_plant(next_frame)
            # the camera films through the plant state of the last controller cycle
            tcp = np.array(self.controller.position)
            self.frame_poses.append(
                (now, self.camera_pose(tcp), np.array(self.snapshot.stud_position))
            )
            next_frame += self.frame_ticks

    def _receive_wrench(self, now: float) -> None:
        """Put every F/T sample of the controller cycles completed by *now* into the delayed
        wrench stream (reading in batches, once per observation, is much cheaper than once
        per output period).

        The plant never runs past *now* here, so frames filmed later still see the state of
        their own last cycle. A sample needs the load of the cycle containing it, so one
        captured in the cycle still running at *now* is read at the next call; it can be
        visible by *now* only if the wrench latency is shorter than one controller cycle
        (4 ms; the paper's cell has exactly 4 ms), and then it arrives up to a cycle late.
        """
        self.advance_plant(floor_ticks(now, what="wrench read time"))
        samples = self.ft.samples_after(self._ft_recorded_until)
        if samples:
            capture = self.wrench_stream.capture
            for sample in samples:
                capture(sample.t_capture, np.array(sample.wrench))
            self._ft_recorded_until = samples[-1].t_capture

    def _finish(self, success: bool, now: float, reason: str) -> None:
        completion = self.seated_since if success else None
        self.outcome = RunOutcome(success, self.onset_s, completion, now, reason)
        if not self._done.triggered:
            self._done.succeed()

    def run(self) -> RunOutcome:
        """Run until the stud is seated, the device finishes or the timeout; return how."""
        if self.render_camera:
            # without the camera no frame is ever consumed: no frame instants to record
            self.env.process(self._sensors())
        self.env.process(self._egm())
        self.env.run(until=self._done)
        assert self.outcome is not None
        return self.outcome

    # -- observations --------------------------------------------------------------------

    @property
    def rendered_frames(self) -> list[int]:
        """Indices of the frames rendered so far (the ones inference consumed)."""
        return list(self._rendered)

    def latest_frame_index(self, now: float) -> int | None:
        """The newest frame received by *now* (captured at or before now - camera latency)."""
        t_capture = now - self.camera_latency_s
        if t_capture < 0:
            return None
        frame_s = self.frame_ticks / TICKS_PER_SECOND
        index = min(math.floor(t_capture / frame_s + 1e-9), len(self.frame_poses) - 1)
        return index if index >= 0 else None

    def frame_image(self, index: int) -> UInt8Array:
        """Render frame *index* from the camera pose it was captured at."""
        _, T_wc, stud = self.frame_poses[index]
        T_stud = np.eye(4)
        T_stud[:3, 3] = stud
        return self.renderer.render(T_wc, (held_stud_box(T_stud),))

    def observation_ready(self, now: float) -> bool:
        """Whether every modality has delivered a measurement by *now* (inference can start)."""
        self.pose_stream.flush(now)
        if not self.wrench_stream.times:
            self._receive_wrench(now)
            self.wrench_stream.flush(now)
        has_frame = not self.render_camera or self.latest_frame_index(now) is not None
        return bool(self.pose_stream.times and self.wrench_stream.times and has_frame)

    def observe(self, now: float) -> tuple[Observation, float | None]:
        """The policy's observation from the newest measurements received by *now*.

        Returns the observation (stamped with the pose's capture time) and the capture time
        of the frame it used.
        """
        self.pose_stream.flush(now)
        self._receive_wrench(now)
        self.wrench_stream.flush(now)
        t_pose = self.pose_stream.times[-1]
        tcp = self.pose_stream.values[-1]
        pose9 = pose7_to_pose9(np.concatenate([tcp, TOOL_QUATERNION]))
        if self.wrench_stream.values:
            wrench = self.wrench_stream.values[-1] - self.gravity_in_sensor
        else:
            wrench = np.zeros(6)
        index = self.latest_frame_index(now)
        t_frame = None
        hog: FloatArray
        if index is None or not self.render_camera:
            hog = np.zeros(600)
        else:
            t_frame = self.frame_poses[index][0]
            cached = self._rendered.get(index)
            if cached is None:
                cached = encode_image_hog(self.frame_image(index))
                self._rendered[index] = cached
            hog = cached
        vector = np.concatenate([pose9, wrench, hog])
        return Observation(t_obs=t_pose, vector=vector, anchor=pose9), t_frame

    def compensated_wrench_table(self) -> tuple[FloatArray, FloatArray]:
        """All F/T samples so far, gravity-compensated: capture times and (n, 6) wrenches."""
        self.advance_plant(int(self.env.now))
        samples = self.ft.samples_after(-math.inf)
        times = np.array([s.t_capture for s in samples])
        raw = np.array([s.wrench for s in samples]).reshape(-1, 6)
        return times, raw - self.gravity_in_sensor


def record_command(
    cell: Cell,
    now: float,
    target: FloatArray | None,
    hold: bool,
    reason: str,
    **extra: Any,
) -> None:
    """Append the setpoint of one EGM cycle to the trace's ``command`` stream (NaN: none)."""
    x, y, z = (np.nan, np.nan, np.nan) if target is None else target[:3].tolist()
    cell.trace.add("command", now, x=x, y=y, z=z, hold=hold, reason=reason, **extra)


class ExecutorDevice:
    """Closed-loop policy execution: an executor, the policy and the simulated inference.

    :param executor: BE, NAE, LAE or any :class:`latsim.execution.ExecutorBase`.
    :param policy: runs for real on every observation.
    :param latency: simulated inference latency model.
    :param add_compute_time: add the measured compute time of the policy to the latency.
    """

    def __init__(
        self,
        executor: ExecutorBase,
        policy: Policy,
        latency: LatencyModel,
        *,
        add_compute_time: bool = False,
    ) -> None:
        self.executor = executor
        self.policy = policy
        self.latency = latency
        self.add_compute_time = add_compute_time
        self.inferences = 0

    @property
    def finished(self) -> bool:
        return False

    def on_cycle(self, cell: Cell, now: float, view: RobotView) -> FloatArray | None:
        self._maybe_infer(cell, now)
        command = self.executor.command(now)
        target = command.target
        record_command(
            cell,
            now,
            target,
            command.hold,
            command.reason,
            sampled_at=np.nan if command.sampled_at is None else command.sampled_at,
            in_flight=self.executor.inference_in_flight,
        )
        return None if target is None else target[:3]

    def _maybe_infer(self, cell: Cell, now: float) -> None:
        if cell.observation_ready(now) and self.executor.wants_inference(now):
            cell.env.process(self._inference(cell, now))

    def _inference(self, cell: Cell, start: float) -> Generator[simpy.Event, Any, None]:
        observation, t_frame = cell.observe(start)
        t0 = time.perf_counter()
        chunk: ActionChunk = self.policy.predict([observation])
        compute = time.perf_counter() - t0
        latency = self.latency.sample(cell.rng["inference"])
        if self.add_compute_time:
            latency += compute
        start_tick = int(cell.env.now)
        delay = max(ceil_ticks(start + latency, what="inference finish") - start_tick, 0)
        yield cell.env.timeout(delay)
        arrival = int(cell.env.now) / TICKS_PER_SECOND
        self.inferences += 1
        cell.trace.add(
            "inference",
            start,
            t_obs=observation.t_obs,
            t_frame=np.nan if t_frame is None else t_frame,
            t_arrival=arrival,
            latency_s=latency,
            compute_s=compute if self.add_compute_time else np.nan,
        )
        first = chunk.targets[0]
        cell.trace.add(
            "chunk",
            arrival,
            t_obs=chunk.t_obs,
            a1_x=float(first[0]),
            a1_y=float(first[1]),
            a1_z=float(first[2]),
        )
        if cell.outcome is not None:
            return
        self.executor.on_chunk(chunk, arrival)
        if delay > 0:
            # Back to back: the next request goes out as this chunk arrives. A chunk that
            # arrived at the instant it was requested (zero latency, or below the tolerance
            # of one tick) is not re-requested at that instant: nothing in the cell has
            # changed, so it would be the same inference again, without end. The next
            # request then comes from the executor's driver at the next EGM cycle.
            self._maybe_infer(cell, arrival)


__all__ = [
    "Cell",
    "Device",
    "ExecutorDevice",
    "RobotView",
    "RunOutcome",
    "spawn_generators",
]
