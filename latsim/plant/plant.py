"""The plant: the physical cell as one object, stepped in exact 4 ms controller cycles.

:class:`Plant` composes the EGM controller model (:mod:`latsim.plant.controller`), the
anti-collision unit with the distal mass and the lap-joint contact
(:mod:`latsim.plant.contact`), the F/T sensor (:mod:`latsim.plant.ft_sensor`) and the
eye-in-hand camera renderer (:mod:`latsim.plant.camera`). It knows nothing of SimPy, of
sockets or of wall time: whoever drives it says which instant to advance to. The SimPy
cell advances it lazily to whichever instant a process needs; a real-time virtual
controller calls :meth:`Plant.step_cycle` once per controller cycle and reads
:meth:`Plant.feedback`, nothing else.

Time is integer ticks of 1/3000 s (:mod:`latsim.ticks`) inside; every time handed out is
in seconds. Per controller cycle the plant steps the controller, adds the flange knot to
the contact model, advances it and gives the F/T sensor the load of that cycle: the
contact wrench flipped from the task frame into the sensor (tool) frame and the distal
mass's acceleration. The tool never rotates, so the payload's weight in the sensor frame
is one constant wrench (:attr:`Plant.gravity_in_sensor`) and the camera's pose relative to
the TCP is one constant transform.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from latsim.chunk import FloatArray
from latsim.errors import ConfigError
from latsim.geometry import gravity_wrench_in_sensor_batch
from latsim.plant import _contact_kernel, _cycle_kernel
from latsim.plant import camera as _camera
from latsim.plant import contact as _contact
from latsim.plant import controller as _controller
from latsim.plant import ft_sensor as _ft_sensor
from latsim.plant.camera import Box, CameraParams, CameraRenderer, UInt8Array, held_stud_box
from latsim.plant.contact import (
    ContactModel,
    ContactParams,
    ContactReadout,
    ContactSnapshot,
    TaskGeometry,
)
from latsim.plant.controller import (
    ControllerFeedback,
    ControllerParams,
    ControllerStep,
    EgmControllerModel,
)
from latsim.plant.ft_sensor import FTSample, FTSensorModel, FTSensorParams
from latsim.plant.safety import ProtectiveStop, ProtectiveStopMonitor, ProtectiveStopParams
from latsim.ticks import TICKS_PER_SECOND, ceil_ticks, floor_ticks, seconds_to_ticks, whole_multiple

Vec3 = tuple[float, float, float]

TOOL_ROTATION: FloatArray = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
"""Tool frame in the task frame: tool z points down (the stud hangs below the flange)."""
TOOL_QUATERNION = (0.0, 1.0, 0.0, 0.0)
""":data:`TOOL_ROTATION` as a scalar-first unit quaternion (180 degrees about x)."""

_TOOL_ROWS: tuple[Vec3, Vec3, Vec3] = ((1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, -1.0))
""":data:`TOOL_ROTATION` as rows of floats: what the F/T model reads (no per-cycle tolist)."""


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
class PlantParams:
    """Everything the plant is built from (the scenario's cell sections and tool mounting).

    :param start_tcp_m: TCP (stud tip) at time 0, at rest (task frame, m).
    :param camera_offset_m: eye-in-hand camera position relative to the TCP (m).
    :param camera_look_at_m: the point, relative to the TCP, the camera looks at (m).
    :param safety: when the cell stops the robot (:mod:`latsim.plant.safety`).
    :param controller_drift: step changes of the controller's gain or pipeline delay during
        the run (:class:`~latsim.plant.controller.ControllerStep`), in increasing ``at_s``;
        each applies from the first controller cycle starting at or after its ``at_s``.
        Empty (the default): the controller keeps its parameters.
    """

    controller: ControllerParams
    task: TaskGeometry
    contact: ContactParams
    ft: FTSensorParams
    camera: CameraParams
    start_tcp_m: Vec3
    camera_offset_m: Vec3
    camera_look_at_m: Vec3
    safety: ProtectiveStopParams = field(default_factory=ProtectiveStopParams)
    controller_drift: tuple[ControllerStep, ...] = ()


@dataclass(frozen=True, slots=True)
class CameraShot:
    """What a frame is filmed from: enough to render it later, only if it is consumed.

    :param t_s: capture time (s).
    :param T_wc: camera pose in the world (4x4).
    :param stud_position: the held stud's tip (m), which moves in the image.
    """

    t_s: float
    T_wc: FloatArray
    stud_position: FloatArray


class Plant:
    """The simulated cell's physics, advanced exactly to any instant on the tick grid.

    :param params: the cell.
    :param ft_rng: the F/T sensor's own generator (bias, noise, drift).
    :param camera_rng: the camera's own generator (lighting jitter, pixel noise).
    :raises ConfigError: a period (controller cycle, EGM sample, camera frame, F/T output)
        is off the 3 kHz tick grid or the sample rate is not a whole number of cycles.
    """

    def __init__(
        self, params: PlantParams, *, ft_rng: np.random.Generator, camera_rng: np.random.Generator
    ) -> None:
        self.params = params
        ctl = params.controller
        self.cycle_ticks = seconds_to_ticks(ctl.cycle_s, what="controller.cycle_s")
        """Ticks per controller cycle (12: 4 ms)."""
        self.sample_ticks = (
            whole_multiple(ctl.sample_rate_s, ctl.cycle_s, what="controller.sample_rate_s")
            * self.cycle_ticks
        )
        """Ticks per EGM sample (36: 12 ms): the controller reads a setpoint at each."""
        self.frame_ticks = seconds_to_ticks(
            1.0 / params.camera.frame_rate_hz, what="camera.frame_rate_hz"
        )
        """Ticks per camera frame (50: 60 Hz)."""
        # the F/T model samples on the same tick grid: reject an output rate off it here
        seconds_to_ticks(1.0 / params.ft.output_rate_hz, what="ft.output_rate_hz")

        start = tuple(float(v) for v in params.start_tcp_m)
        self.controller = EgmControllerModel(ctl, start)
        self._retimes = drift_schedule(ctl, params.controller_drift, self.cycle_ticks)
        """(cycle, parameters from then on) per drift step, soonest last (popped)."""
        self._next_retime = self._retimes[-1][0] if self._retimes else _NEVER
        self.contact = ContactModel(params.task, params.contact, start)
        self.ft = FTSensorModel(params.ft, ft_rng)
        self._sensor_height = params.task.sensor_above_tip_m
        at_origin = self.sensor_pose(np.zeros(3))[np.newaxis]
        payload_com = np.array(params.ft.payload_com_m, dtype=np.float64)
        self.gravity_in_sensor: FloatArray = gravity_wrench_in_sensor_batch(
            params.ft.payload_mass_kg, payload_com, at_origin
        )[0]
        """The payload's weight as the sensor reads it, the same at every TCP position."""
        self.renderer = CameraRenderer(params.camera, self._scene(), camera_rng)
        self._camera_in_tool = look_at(
            np.array(params.camera_offset_m),
            np.array(params.camera_look_at_m),
            np.array([0.0, 0.0, 1.0]),
        )
        self._distal_mass = params.contact.distal_mass_kg
        self._snapshot: ContactSnapshot | None = None
        self._readout: ContactReadout | None = None
        unit = params.contact
        self.safety = ProtectiveStopMonitor(
            params.safety,
            axial_yield_m=unit.opr_axial_preload_n / unit.opr_stiff_n_per_m,
            axial_stroke_m=unit.opr_axial_stroke_m,
            lateral_yield_m=unit.opr_lateral_preload_n / unit.opr_stiff_n_per_m,
            lateral_stroke_m=unit.opr_lateral_stroke_m,
            ft_range=params.ft.range_limit,
        )
        """The protective stop's trip rule."""
        axial, lateral, ft_limit = self.safety.limits
        self._kernel_constants = np.array(
            [
                self._distal_mass,
                *self.ft.payload,
                *(v for row in _TOOL_ROWS for v in row),
                1.0 if self.safety.enabled else 0.0,
                axial,
                lateral,
                *ft_limit,
            ],
            dtype=np.float64,
        )
        """The per-cycle compiled call's constants (layout ``_cycle_kernel.S_*``)."""
        self._run: Callable[..., tuple[Any, ...]] | None = None
        """The per-cycle compiled call's entry point (on the first advance)."""
        self._hot: tuple[Any, ...] | None = None
        """What every advance reads (:meth:`_hot_path`, on the first advance)."""
        assert self._kernel_constants.shape == (_cycle_kernel.S_SIZE,)
        self.stop: ProtectiveStop | None = None
        """The protective stop, once it tripped: the plant stands still from then on (the
        robot is stopped and nothing moves any more), so every later advance is a no-op."""

    # -- geometry of the tool and the camera ------------------------------------------

    def _scene(self) -> list[Box]:
        wood = (90, 150, 195)
        task = self.params.task
        boxes = []
        for x0, x1, y0, y1, z0, z1 in task.solids():
            center = ((x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2)
            boxes.append(Box(center, (x1 - x0, y1 - y0, z1 - z0), color=wood))
        floor_z = -task.floor_thickness_m - 0.30
        boxes.append(
            Box((0.0, 0.0, floor_z - 0.01), (3.0, 3.0, 0.02), color=(70, 70, 70), layer=-1)
        )
        return boxes

    def sensor_pose(self, tcp: FloatArray) -> FloatArray:
        """``T_wf``: the F/T sensor frame (tool axes) above the TCP."""
        T = np.eye(4)
        T[:3, :3] = TOOL_ROTATION
        T[:3, 3] = tcp + np.array([0.0, 0.0, self._sensor_height])
        return T

    def camera_pose(self, tcp: FloatArray) -> FloatArray:
        """``T_wc`` of the eye-in-hand camera for a TCP position (orientation is constant)."""
        T = self._camera_in_tool.copy()
        T[:3, 3] += tcp
        return T

    # -- driving -------------------------------------------------------------------------

    def set_setpoint(self, position: Sequence[float], speed: Sequence[float] | None = None) -> None:
        """The newest position setpoint (m); the controller reads it at its next sample.

        :param speed: EGM's ``speedRef`` feed-forward (m/s), latched and delayed with the
            position; ``None`` is zero (the simulated cell never sends one).
        """
        self.controller.set_reference(position, speed)

    def set_setpoint_trusted(self, position: Vec3, speed: Vec3 | None = None) -> None:
        """:meth:`set_setpoint` for a caller that has validated the setpoint: *position*
        (and *speed*, if given) a tuple of three finite floats, checked no further."""
        self.controller.set_reference_trusted(position, speed)

    def advance_to_tick(self, tick: int) -> None:
        """Advance controller, contact and F/T sensor through every cycle ending by *tick*,
        or up to the cycle a protective stop trips at (the plant then stands still)."""
        ctl = self.controller
        target_cycle = tick // self.cycle_ticks
        cycle = ctl.cycle
        if cycle >= target_cycle or self.stop is not None:
            return
        hot = self._hot
        if hot is None:
            hot = self._hot = self._hot_path()
        begin, t0, cycle_s, add_load, commit_out, run, C, at, S, cycle_ticks = hot
        P, W, N, table, KT, KP = self.contact.kernel_state
        fast = None  # the last cycle's output while every cycle is fast (not yet committed)
        while cycle < target_cycle:
            if cycle >= self._next_retime:
                self._retime()
            active = begin()
            cycle += 1
            tick = cycle * cycle_ticks
            # the controller's motion, the contact step, the F/T load and the protective
            # stop's comparisons in one compiled call
            if active is None:  # halted: no motion, the contact still runs
                out = run(
                    C, False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, at, P, W, N, table, KT, KP, tick, S
                )
            else:
                (r0, r1, r2), (f0, f1, f2) = active
                out = run(C, True, r0, r1, r2, f0, f1, f2, at, P, W, N, table, KT, KP, tick, S)
            if out[0] == _OK and out[22] == _LOAD_OK:
                # the contact's view is committed once, at the last of these cycles (or
                # before a cycle that needs it): nothing reads it in between
                fast = out
                # the controller's time_of_cycle(cycle), inline (the same expression)
                add_load(t0 + cycle * cycle_s, out[16:22])
                continue
            if fast is not None:
                commit_out(tick - cycle_ticks, fast)
                fast = None
            if self._checked_cycle(cycle, tick, out):
                break
            P, W, N, table, KT, KP = self.contact.kernel_state  # the knot arrays may grow
        if fast is not None:
            commit_out(cycle * cycle_ticks, fast)
        self._snapshot = self._readout = None

    def _hot_path(self) -> tuple[Any, ...]:
        """What every advance reads, bound once: the controller's per-cycle call and its
        time base, the F/T model's per-cycle call, the contact's commit, the compiled
        per-cycle call's entry point and its fixed arguments, the cycle's ticks."""
        ctl, contact, ft = self.controller, self.contact, self.ft
        C, at = ctl.motion_state
        P, W, N, table, KT, KP = contact.kernel_state
        S = self._kernel_constants
        run = self._run = _cycle_kernel.entry_point(
            C, True, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, at, P, W, N, table, KT, KP, 0, S
        )
        return (
            ctl.begin_cycle,
            ctl.t0_s,
            ctl.params.cycle_s,  # retime keeps it
            ft.add_load_trusted,
            contact.commit_out,
            run,
            C,
            at,
            S,
            self.cycle_ticks,
        )

    def _checked_cycle(self, cycle: int, tick: int, out: tuple[Any, ...]) -> bool:
        """Finish controller cycle *cycle* (ending at *tick*) whose compiled call returned
        *out* and was not fast: a contact step to resume (refill, knot arrays to grow), a
        position that is not finite, a load the F/T model checks or a possible stop.
        Return whether the protective stop tripped."""
        contact = self.contact
        commit = contact.commit_step
        if out[0] == _OK:
            (force, moment, inertial), stud = commit(tick, out)
        elif out[0] == _cycle_kernel.NOT_FINITE:
            # nothing appended: the checked path raises (or accepts an overflow)
            (force, moment, inertial), stud = contact.advance_knot_tick(tick, out[13:16])
        else:
            position = out[13:16]
            out = contact.resume_step(tick, position, out)
            (force, moment, inertial), stud = commit(tick, out)
            out = (*out, *position)
        t = self.controller.time_of_cycle(cycle)
        mass = self._distal_mass
        # task frame -> sensor (tool) frame: R^T v with R = diag(1, -1, -1)
        wrench = (force[0], -force[1], -force[2], moment[0], -moment[1], -moment[2])
        accel = (inertial[0] / mass, inertial[1] / mass, inertial[2] / mass)
        load = self.ft.update_trusted(t, wrench, _TOOL_ROWS, accel)
        safety = self.safety
        if safety.enabled:
            fx, fy, fz = out[13:16]
            sx, sy, sz = stud
            stop = safety.check(t, (sx - fx, sy - fy, sz - fz), load)
            if stop is not None:
                self.stop = stop
                return True
        return False

    def _retime(self) -> None:
        """Apply the drift steps due at the current cycle (the controller's next)."""
        cycle = self.controller.cycle
        while self._retimes and self._retimes[-1][0] <= cycle:
            self.controller.retime(self._retimes.pop()[1])
        self._next_retime = self._retimes[-1][0] if self._retimes else _NEVER

    def advance_to(self, t_s: float) -> None:
        """Advance through every controller cycle ending by time *t_s* (s)."""
        self.advance_to_tick(floor_ticks(t_s, what="plant time"))

    def step_cycle(self) -> None:
        """Advance exactly one controller cycle (4 ms): what a virtual controller calls."""
        self.advance_to_tick((self.controller.cycle + 1) * self.cycle_ticks)

    # -- reading -------------------------------------------------------------------------

    @property
    def tick(self) -> int:
        """Tick of the current state (the end of the last controller cycle)."""
        return self.controller.cycle * self.cycle_ticks

    @property
    def time_s(self) -> float:
        """Time of the current state (s)."""
        return self.controller.time_s

    @property
    def position(self) -> Vec3:
        """The TCP position of the current state (EGM feedback, m)."""
        return self.controller.position

    def feedback(self) -> ControllerFeedback:
        """The controller's feedback message content at the current state."""
        return self.controller.feedback()

    @property
    def snapshot(self) -> ContactSnapshot:
        """Forces, phase and kinematics of the contact at the current state (built once per
        state, when asked)."""
        snap = self._snapshot
        if snap is None:
            snap = self._snapshot = self.contact.snapshot()
        return snap

    @property
    def readout(self) -> ContactReadout:
        """The part of :attr:`snapshot` the cell reads every EGM cycle, with the same values
        (built once per state, when asked, and cheaper than the whole snapshot)."""
        readout = self._readout
        if readout is None:
            readout = self._readout = self.contact.readout()
        return readout

    @property
    def seated(self) -> bool:
        """Whether the stud tip is within tolerance of its seat."""
        return self.snapshot.seated

    def read_ft(self, until_s: float, after_s: float) -> list[FTSample]:
        """The F/T samples captured after *after_s* by the controller cycles completed by
        *until_s* (the plant is advanced to *until_s*, never past it). A sample needs the
        load of the cycle containing it, so one captured in the cycle still running at
        *until_s* is returned by a later call."""
        self.advance_to_tick(floor_ticks(until_s, what="wrench read time"))
        return self.ft.samples_after(after_s)

    def shoot(self, tick: int) -> CameraShot:
        """Advance to *tick* and note what a frame captured then is filmed from (the plant
        state of the last controller cycle)."""
        tcp, stud = self.film(tick)
        return self.shot(tick, tcp, stud)

    def film(self, tick: int) -> tuple[Vec3, Vec3]:
        """Advance to *tick* and return the TCP and the stud tip positions a frame captured
        then is filmed from: all of :meth:`shoot` a frame needs, kept as plain tuples, for a
        caller that builds the :class:`CameraShot` (:meth:`shot`) only for the frames it
        renders."""
        self.advance_to_tick(tick)
        return self.controller.position, self.contact.stud_position

    def shot(self, tick: int, tcp: Vec3, stud: Vec3) -> CameraShot:
        """The :class:`CameraShot` of a frame captured at *tick* with the TCP at *tcp* and
        the stud tip at *stud* (what :meth:`film` returned then)."""
        return CameraShot(tick / TICKS_PER_SECOND, self.camera_pose(np.array(tcp)), np.array(stud))

    def render(self, shot: CameraShot) -> UInt8Array:
        """Render the frame filmed from *shot* (draws the camera's noise)."""
        T_stud = np.eye(4)
        T_stud[:3, 3] = shot.stud_position
        return self.renderer.render(shot.T_wc, (held_stud_box(T_stud),))


def compile_kernels() -> None:
    """Compile (or load from numba's on-disk cache) every compiled kernel of the plant now:
    the controller's motion, the contact integration, the F/T sensor's and the camera's. A
    parent calls it before forking workers, which then inherit them instead of each
    compiling them."""
    _camera.compile_kernels()
    _controller.compile_kernels()
    _contact.compile_kernels()
    _ft_sensor.compile_kernels()
    # the per-cycle kernel: a tiny plant through a few cycles
    params = PlantParams(
        controller=ControllerParams.paper(),
        task=TaskGeometry(),
        contact=ContactParams(),
        ft=FTSensorParams(payload_mass_kg=1.0, payload_com_m=(0.0, 0.0, 0.05)),
        camera=CameraParams(),
        start_tcp_m=(0.0, 0.0, 0.01),
        camera_offset_m=(-0.1, 0.0, 0.3),
        camera_look_at_m=(0.0, 0.0, 0.0),
    )
    plant = Plant(params, ft_rng=np.random.default_rng(0), camera_rng=np.random.default_rng(1))
    plant.set_setpoint((0.0, 0.0, 0.0))
    plant.advance_to_tick(4 * plant.cycle_ticks)


_OK = _contact_kernel.OK
_LOAD_OK = _cycle_kernel.LOAD_OK

_NEVER = 1 << 62
"""A cycle index no run reaches: no drift step pending."""


def drift_schedule(
    controller: ControllerParams, steps: Sequence[ControllerStep], cycle_ticks: int
) -> list[tuple[int, ControllerParams]]:
    """Each step's first controller cycle (starting at or after its ``at_s``) and the
    controller's parameters from then on, the steps applied in turn; soonest *last*.

    :raises ConfigError: if the steps are not in strictly increasing ``at_s`` or a step's
        parameters are invalid for the controller (e.g. a delay that is not a whole number
        of cycles); the message names the step by its index.
    """
    schedule: list[tuple[int, ControllerParams]] = []
    params = controller
    previous = -math.inf
    for index, step in enumerate(steps):
        if not step.at_s > previous:
            raise ConfigError(
                f"controller_drift[{index}].at_s must be later than the step before it "
                f"({previous!r} s), got {step.at_s!r} s"
            )
        previous = step.at_s
        try:
            params = step.apply(params)
        except ConfigError as exc:
            raise ConfigError(f"controller_drift[{index}]: {exc}") from None
        ticks = ceil_ticks(step.at_s, what=f"controller_drift[{index}].at_s")
        schedule.append((-(-ticks // cycle_ticks), params))
    schedule.reverse()
    return schedule


__all__ = [
    "TOOL_QUATERNION",
    "TOOL_ROTATION",
    "CameraShot",
    "Plant",
    "PlantParams",
    "compile_kernels",
    "drift_schedule",
    "look_at",
]
