"""The simulated cell: SimPy events that schedule the plant, its sensors and a device.

SimPy events exist only where something happens: the EGM sample cycle (12 ms), the
camera frame instants (60 Hz) and each inference (start -> latency -> chunk arrival, see
:mod:`latsim.sim.inference`), each a callback on the queue rather than a process
(:mod:`latsim.sim.events`: the same events in the same order, at less cost). The F/T
sensor's 60 Hz output needs no event: its samples are computed as the plant runs and read
in one batch whenever an observation is assembled.
Simulation time is in integer ticks of 1/3000 s (:mod:`latsim.ticks`), so 4 ms, 12 ms,
1/60 s and 82 ms are exact and nothing drifts; every time handed to a device, the runtime
or a trace is in seconds, read through a :class:`~latsim.clock.SimClock`.

The plant (:class:`~latsim.plant.Plant`) is advanced lazily and exactly to whichever
instant an event needs it, one 4 ms controller cycle at a time. Measurements reach the
workstation only after their stream's observation latency
(:class:`~latsim.sim.sensors.SimulatedSensors`), stamped with their capture time; camera
frames are rendered only when an observation uses them.

The same :class:`Cell` runs demonstrations (a teleop device turns the simulated operator's
VR controller into EGM setpoints) and rollouts (an
:class:`~latsim.sim.inference.ExecutorDevice` drives a BE/NAE/LAE executor through the
runtime): nothing in the model knows which executor is running. The environment is a
parameter: ``simpy.Environment`` runs as fast as it can, ``simpy.rt.RealtimeEnvironment``
(:mod:`latsim.sim.realtime`) in wall time, with the same events in the same order.
"""

from __future__ import annotations

import math

import numpy as np
import simpy

from latsim.chunk import FloatArray
from latsim.clock import SimClock
from latsim.plant import ContactReadout, Plant, PlantParams
from latsim.sim.devices import (
    CellPort,
    Device,
    RobotView,
    RunOutcome,
    Vec3,
    spawn_generators,
)
from latsim.sim.events import Callback, call_again, call_now
from latsim.sim.realtime import RealtimeMonitor
from latsim.sim.scenario import Scenario
from latsim.sim.sensors import BoolArray, SimulatedSensors
from latsim.ticks import ceil_ticks
from latsim.trace import TraceRecorder

FEEDBACK_COLUMNS = (
    "x",
    "y",
    "z",
    "stud_x",
    "stud_y",
    "stud_z",
    "contact_fx",
    "contact_fy",
    "contact_fz",
    "normal_force",
    "phase",
    "seated",
)
"""Columns of the cell's ``feedback`` rows (docs/traces.md)."""


def plant_params(scenario: Scenario) -> PlantParams:
    """The plant a scenario describes."""
    setup = scenario.setup
    return PlantParams(
        controller=scenario.controller,
        task=scenario.task,
        contact=scenario.contact,
        ft=scenario.ft,
        camera=scenario.camera,
        start_tcp_m=setup.start_tcp_m,
        camera_offset_m=setup.camera_offset_m,
        camera_look_at_m=setup.camera_look_at_m,
        safety=scenario.safety,
        controller_drift=scenario.drift.controller,
    )


class Cell:
    """One simulated run of the cell.

    :param scenario: every parameter.
    :param seed: seeds the run's single generator (children per component).
    :param device: the teleop or executor device answering EGM.
    :param env: the SimPy environment to run in (default a new ``simpy.Environment``;
        a ``simpy.rt.RealtimeEnvironment`` runs in wall time).
    :param render_camera: render frames for inference (False feeds a constant zero HOG and
        records no frames, for speed benchmarks, probes and tests that do not need vision).
    :param realtime: measures the pacing of a run in a real-time environment.
    """

    def __init__(
        self,
        scenario: Scenario,
        seed: int,
        device: Device,
        *,
        env: simpy.Environment | None = None,
        render_camera: bool = True,
        realtime: RealtimeMonitor | None = None,
    ) -> None:
        self.scenario = scenario
        self.seed = seed
        self.device = device
        self.render_camera = render_camera
        self.rng = spawn_generators(seed)
        self.trace = TraceRecorder()
        self.env = simpy.Environment() if env is None else env
        self.clock = SimClock(self.env)
        self.realtime = realtime
        self.plant = Plant(
            plant_params(scenario), ft_rng=self.rng["ft"], camera_rng=self.rng["camera"]
        )
        self.sensors = SimulatedSensors(
            self.plant,
            scenario.streams.proprio_s,
            scenario.streams.wrench_s,
            scenario.camera.latency_s,
            camera=render_camera,
        )
        self.seated_since: float | None = None
        self.onset_s: float | None = None
        self.outcome: RunOutcome | None = None
        self._done = self.env.event()
        setup = scenario.setup
        self._timeout_ticks = ceil_ticks(setup.timeout_s, what="setup.timeout_s")
        self._dwell_s = setup.seat_dwell_s
        self._start_tcp = np.array(setup.start_tcp_m)
        self._feedback_write = self.trace.writer("feedback", FEEDBACK_COLUMNS)
        device.attach(
            CellPort(
                env=self.env,
                clock=self.clock,
                trace=self.trace,
                sensors=self.sensors,
                camera=render_camera,
                rng=self.rng["inference"],
                finished=lambda: self.outcome is not None,
            )
        )

    # -- the cell's loops (callbacks on the SimPy queue, see latsim.sim.events) ----------

    def _egm_loop(self) -> Callback:
        """The EGM sample cycle, as the callback of one event rescheduled every sample
        period: advance the plant, record and send the feedback, take the device's
        setpoint. A closure over what stays the same for the run (the cycle runs 83 times
        a simulated second)."""
        env, clock, plant, realtime = self.env, self.clock, self.plant, self.realtime
        sensors, device, feedback_row = self.sensors, self.device, self._feedback_row
        capture_pose = sensors.capture_pose
        timeout_ticks, dwell = self._timeout_ticks, self._dwell_s
        start = self._start_tcp
        # Plant.set_setpoint_trusted's own call, one layer less per cycle
        set_trusted, set_checked = plant.controller.set_reference_trusted, plant.set_setpoint

        def cycle(event: simpy.Event) -> None:
            tick = int(env.now)
            now = clock.now()
            if realtime is not None:
                realtime.cycle(now)
            plant.advance_to_tick(tick)
            stop = plant.stop
            if stop is not None:
                # the robot stopped at the trip (this advance or an earlier one): the last
                # feedback is the stopped state, at the trip instant, and the run ends there
                feedback_row(stop.t_s)
                self._finish(False, stop.t_s, "protective-stop")
                return
            position = plant.position
            _, force, normal_force, _, seated, contacts = feedback_row(now, position)
            capture_pose(now, position)
            if self.onset_s is None and (float(np.linalg.norm(np.array(position) - start)) > 0.001):
                self.onset_s = now
            if seated:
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
            # built as the tuple it is: the named tuple's generated __new__ is a Python call
            view = tuple.__new__(
                RobotView, (now, position, normal_force, force[0], contacts, force)
            )
            setpoint = device.on_cycle(now, view)
            if setpoint is not None:
                values = setpoint.tolist()
                if type(values) is list and len(values) == 3:
                    x, y, z = values
                    # three finite floats (a sum with a NaN or an infinity is not finite):
                    # what the controller's checked path would accept unchanged
                    if (
                        type(x) is float
                        and type(y) is float
                        and type(z) is float
                        and math.isfinite(x + y + z)
                    ):
                        set_trusted((x, y, z))
                    else:
                        set_checked(values)
                else:
                    set_checked(values)
            if device.finished:
                self._finish(plant.readout.seated, now, "operator-done")
                return
            call_again(event, plant.sample_ticks, cycle)

        return cycle

    def _feedback_row(self, t: float, position: Vec3 | None = None) -> ContactReadout:
        """Record the plant's current state as the ``feedback`` row at *t*; its contact
        readout.

        :param position: the plant's current position, if the caller has read it."""
        plant = self.plant
        x, y, z = plant.position if position is None else position
        snap = plant.readout
        stud, force = snap.stud_position, snap.contact_force
        self._feedback_write(
            (
                float(t),
                x,
                y,
                z,
                stud[0],
                stud[1],
                stud[2],
                force[0],
                force[1],
                force[2],
                snap.normal_force,
                snap.phase,
                snap.seated,
            )
        )
        return snap

    def _camera_loop(self) -> Callback:
        """Camera frame instants (60 Hz on the default cell), as the callback of one event
        rescheduled at every frame instant: the pose each frame is filmed from (the plant
        state of the last controller cycle)."""
        env, capture, frame_ticks = self.env, self.sensors.capture_frame, self.plant.frame_ticks
        next_frame = 0

        def frames(event: simpy.Event) -> None:
            nonlocal next_frame
            while next_frame <= env.now:
                capture(next_frame)
                next_frame += frame_ticks
            call_again(event, next_frame - int(env.now), frames)

        return frames

    def _finish(self, success: bool, now: float, reason: str) -> None:
        completion = self.seated_since if success else None
        self.outcome = RunOutcome(success, self.onset_s, completion, now, reason)
        if not self._done.triggered:
            self._done.succeed()

    def run(self) -> RunOutcome:
        """Run until the stud is seated, a protective stop, the device finishes or the
        timeout; return how."""
        if self.render_camera:
            # without the camera no frame is ever consumed: no frame instants to record
            call_now(self.env, self._camera_loop())
        call_now(self.env, self._egm_loop())
        if self.realtime is not None:
            self.realtime.start()
        self.env.run(until=self._done)
        assert self.outcome is not None
        return self.outcome

    def wrench_table(self) -> tuple[FloatArray, FloatArray, BoolArray]:
        """Every F/T sample so far, gravity-compensated: capture times, (n, 6) wrenches and
        the samples' saturation flags."""
        self.plant.advance_to_tick(int(self.env.now))
        return self.sensors.wrench_table()


__all__ = ["Cell", "plant_params"]
