"""EGM position-guidance controller model: what the robot does with streamed setpoints.

Per Cartesian translational axis the model follows EGM's documented law (reference/egm.md
§2, "Control law"; reference/plant-model.md §1), then the arm's own motion stages:

- every ``sample_rate_s`` (12 ms on the paper's cell) the controller reads the newest
  setpoint that has arrived and holds it until the next sample; with no new setpoint it keeps
  the last one;
- the setpoint passes a pipeline delay of a whole number of 4 ms cycles (transport plus
  controller buffering);
- inside, every 4 ms cycle applies ``u = k (r - x) + v_ff`` with ``k = Kp * PosCorrGain``,
  a first-order low-pass on the speed (``lp_bandwidth_hz``), and a per-axis Cartesian speed
  clamp (``max_speed_m_per_s``, a TCP speed supervision; it is *not* RAPID's
  ``\\MaxSpeedDeviation``, which bounds the change of joint speed in deg/s). This gives
  the motion's reference position ``x`` (the P loop closes on it);
- optionally an acceleration limit (``max_acceleration_m_per_s2``): per 4 ms cycle and axis
  the reference speed may change by at most ``a_max * cycle_s`` (the path planner's limit;
  the speed is then a constant-acceleration ramp over the cycle and the filter state is the
  limited speed, as for the clamp);
- optionally the servo / arm stage (``servo_bandwidth_hz``, ``servo_damping_ratio``): the
  TCP tracks the reference position through a second-order lag
  ``x_a'' = wn^2 (x - x_a) - 2 zeta wn x_a'`` with ``wn = 2 pi servo_bandwidth_hz``,
  the reference taken as linear over each cycle (exact for a constant-velocity reference).
  The TCP (feedback, contact) is ``x_a``; without the stage it is ``x``.

With the delayed reference held over a cycle the EGM motion is linear in ``(x, v)`` and is
integrated exactly in closed form. While the clamp holds, the speed is pinned at the limit
(the filter state is held there: anti-windup) and the motion is a straight line; the instants
when the clamp engages and releases are solved for within the cycle. The servo stage is a
linear system driven by a piecewise-linear input, also integrated exactly per cycle.

There is no execution-latency parameter. The lag of a constant-velocity ramp emerges as
``delay + 1/k + 2 zeta / wn`` plus half a sample of hold (the P loop's ramp error is ``v/k``,
the servo's ``2 zeta v / wn``; the filter and the acceleration limit add none in steady
state), and a calibration routine measures it back.

With both new stages off (``servo_bandwidth_hz = 0``, ``max_acceleration_m_per_s2 = 0``)
the model is exactly the EGM law alone (bit-identical to the model before the stages
existed; ``scenarios/paper-delay-dominated.toml``).

Orientation is held constant in the paper's task (paper, "Task description"), so the model
carries an optional orientation through the same sample-and-hold and pipeline delay without
dynamics. Fidelity limits: one nominal 4 ms cycle (the real one is 4.032 ms), per-axis clamp
and acceleration limit rather than joint-space limits, one servo mode for every axis and
pose, no Level/ramp-in/convergence logic, no joint kinematics.
"""

from __future__ import annotations

import functools
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Final, final

import numpy as np
import numpy.typing as npt
import scipy.linalg

from latsim.errors import ConfigError
from latsim.plant import _controller_kernel as _ck
from latsim.ticks import whole_multiple

Vec3 = tuple[float, float, float]
"""A Cartesian vector (x, y, z)."""

_K_VELOCITY_MODE: Final[float] = _ck.K_VELOCITY_MODE
"""Gains at or below this (1/s) are pure velocity mode (EGM's PosCorrGain = 0); the
compiled motion's threshold, so both agree."""

_motion = _ck.motion
"""One cycle's motion, compiled (:mod:`latsim.plant._controller_kernel`)."""


@dataclass(frozen=True, slots=True)
class ControllerParams:
    """Parameters of the EGM controller model, per translational axis.

    :param kp_per_s: EGM *Default Proportional Position Gain* (1/s); EGM range 0-20,
        default 5 (reference/egm.md §2).
    :param pos_corr_gain: RAPID ``\\PosCorrGain`` (dimensionless, 0-1, default 1); the loop
        gain is ``k = kp_per_s * pos_corr_gain``; 0 is pure velocity control.
    :param lp_bandwidth_hz: *Default Low Pass Filter Bandwidth* on the speed (Hz), EGM range
        (0, 100], default 20.
    :param pipeline_delay_s: transport plus controller buffering (s) between the sample at
        which a setpoint is read and the cycle at which it starts to act; a whole number of
        ``cycle_s``.
    :param max_speed_m_per_s: per-axis Cartesian speed clamp on EGM's speed output (m/s), > 0:
        a TCP speed supervision of the cell (e.g. the ISO 10218-1 reduced speed, 250 mm/s).
        It is *not* RAPID's ``\\MaxSpeedDeviation`` (EGMActPose), which limits the change of
        joint speed in deg/s (reference/egm.md §2).
    :param sample_rate_s: EGM ``\\SampleRate`` (s): how often a setpoint is read; a whole
        number (>= 1) of ``cycle_s``. The paper's cell: 12 ms ("Proprioception": ~83 Hz).
    :param cycle_s: controller cycle (s), 4 ms nominal (reference/egm.md §2: 4.032 ms real).
    :param fault_jump_m: if set, a latched setpoint farther than this (m, Euclidean) from the
        previously latched one raises the :attr:`EgmControllerModel.fault` flag (the real
        controller faults with "dynamic load" on large jumps, abb_libegm#49). ``None``
        disables detection.
    :param halt_on_fault: when true, a fault stops the robot where it is (speed zero) and
        every later setpoint is ignored; when false the fault is only flagged and motion is
        exactly as without detection.
    :param servo_bandwidth_hz: natural frequency (Hz) of the second-order servo / arm stage
        between the motion reference and the TCP; 0 = no stage (the TCP is the reference),
        else in [0.5, 50].
    :param servo_damping_ratio: damping ratio of that stage, in [0.1, 2] (read only when the
        stage is on).
    :param max_acceleration_m_per_s2: per-axis limit on the change of the reference speed
        (m/s^2), applied per controller cycle; 0 = no limit, else in [0.1, 100].
    """

    kp_per_s: float = 5.0
    pos_corr_gain: float = 1.0
    lp_bandwidth_hz: float = 20.0
    pipeline_delay_s: float = 0.020
    max_speed_m_per_s: float = 0.25
    sample_rate_s: float = 0.012
    cycle_s: float = 0.004
    fault_jump_m: float | None = None
    halt_on_fault: bool = False
    servo_bandwidth_hz: float = 0.0
    servo_damping_ratio: float = 0.7
    max_acceleration_m_per_s2: float = 0.0

    def __post_init__(self) -> None:
        _check_off_or_range("servo_bandwidth_hz", self.servo_bandwidth_hz, 0.5, 50.0, "Hz")
        _check_range("servo_damping_ratio", self.servo_damping_ratio, 0.1, 2.0, what="allowed")
        _check_off_or_range(
            "max_acceleration_m_per_s2", self.max_acceleration_m_per_s2, 0.1, 100.0, "m/s^2"
        )
        _check_range("kp_per_s", self.kp_per_s, 0.0, 20.0)
        _check_range("pos_corr_gain", self.pos_corr_gain, 0.0, 1.0)
        _check_range("lp_bandwidth_hz", self.lp_bandwidth_hz, 0.0, 100.0, low_open=True)
        if not (math.isfinite(self.cycle_s) and self.cycle_s > 0.0):
            raise ConfigError(
                f"ControllerParams.cycle_s must be a time > 0 s, got {self.cycle_s!r}"
            )
        if not (math.isfinite(self.max_speed_m_per_s) and self.max_speed_m_per_s > 0.0):
            raise ConfigError(
                "ControllerParams.max_speed_m_per_s must be a speed > 0 m/s, "
                f"got {self.max_speed_m_per_s!r}"
            )
        whole_multiple(
            self.pipeline_delay_s, self.cycle_s, what="ControllerParams.pipeline_delay_s"
        )
        samples = whole_multiple(
            self.sample_rate_s, self.cycle_s, what="ControllerParams.sample_rate_s"
        )
        if samples < 1:
            raise ConfigError(
                f"ControllerParams.sample_rate_s must be at least one cycle ({self.cycle_s!r} s), "
                f"got {self.sample_rate_s!r} s"
            )
        if self.fault_jump_m is not None and not (
            math.isfinite(self.fault_jump_m) and self.fault_jump_m > 0.0
        ):
            raise ConfigError(
                "ControllerParams.fault_jump_m must be None or a distance > 0 m, "
                f"got {self.fault_jump_m!r}"
            )

    @property
    def gain_per_s(self) -> float:
        """The loop gain ``k = kp_per_s * pos_corr_gain`` (1/s)."""
        return self.kp_per_s * self.pos_corr_gain

    @property
    def delay_cycles(self) -> int:
        """The pipeline delay in whole controller cycles."""
        return whole_multiple(self.pipeline_delay_s, self.cycle_s, what="pipeline_delay_s")

    @property
    def cycles_per_sample(self) -> int:
        """Controller cycles per EGM sample (3 for 12 ms samples of 4 ms cycles)."""
        return whole_multiple(self.sample_rate_s, self.cycle_s, what="sample_rate_s")

    @property
    def servo_lag_s(self) -> float:
        """Steady ramp lag of the servo stage, ``2 zeta / wn`` (s); 0 without the stage."""
        if self.servo_bandwidth_hz == 0.0:
            return 0.0
        return 2.0 * self.servo_damping_ratio / (2.0 * math.pi * self.servo_bandwidth_hz)

    @property
    def ramp_lag_s(self) -> float:
        """The lag of a constant-velocity ramp this split implies (s): pipeline delay, the P
        loop's ``1/k``, the servo's ``2 zeta / wn`` and half a sample of hold (the filter and
        the acceleration limit add none in steady state). Infinite in velocity mode."""
        k = self.gain_per_s
        if k <= _K_VELOCITY_MODE:
            return math.inf
        return self.pipeline_delay_s + 1.0 / k + self.servo_lag_s + 0.5 * self.sample_rate_s

    @classmethod
    def paper(cls) -> ControllerParams:
        """The paper cell's default (``paper.toml``): an IRB 4600-class arm under EGM.

        - ``pipeline_delay_s = 0.020``: ABB's "usually around 20 ms" from writing a position
          to it affecting the robot (reference/egm.md §2, [M7]).
        - ``servo_bandwidth_hz = 8``, ``servo_damping_ratio = 0.7`` (assumed, ranges 5-15 Hz
          and 0.5-1): a servo bandwidth below the first structural modes of large arms
          (~10-20 Hz); its ramp lag ``2 zeta / wn = 28 ms`` plus the 20 ms delay is the
          40-50 ms lag a user measured on an IRB 4600 (abb_libegm#49).
        - ``max_acceleration_m_per_s2 = 3`` (assumed, range 1-10): the inertial load the
          anti-collision unit's preload is sized for (``contact.opr_axial_preload_n``).
        - ``kp_per_s = 6``: within EGM's 0-20 (default 5), so that the ramp lag is
          ``0.020 + 1/6 + 0.028 + 0.006 = 0.221 s``, the paper's ~225 ms ("Proprioception").
        - 20 Hz low-pass (EGM default), 12 ms sample rate (paper: ~83 Hz feedback),
          0.25 m/s speed clamp (ISO 10218-1 reduced speed; assumed).
        """
        return cls(
            kp_per_s=6.0,
            pos_corr_gain=1.0,
            pipeline_delay_s=0.020,
            servo_bandwidth_hz=8.0,
            servo_damping_ratio=0.7,
            max_acceleration_m_per_s2=3.0,
        )

    @classmethod
    def delay_dominated(cls) -> ControllerParams:
        """The former default (``paper-delay-dominated.toml``): no arm stages, Kp 20 /s.

        ``kp_per_s = 20`` (EGM's maximum) and ``pipeline_delay_s = 0.168`` (42 cycles), so the
        ramp lag is ``0.168 + 1/20 + 0.006 = 0.224 s``. The 168 ms of pure delay is not
        sourced (ABB: ~20 ms; users: 40-80 ms); it was chosen for the paper's BE idle ratios.
        """
        return cls(kp_per_s=20.0, pos_corr_gain=1.0, pipeline_delay_s=0.168)

    @classmethod
    def factory(cls) -> ControllerParams:
        """EGM's factory gain with the default arm (``paper-factory-gain.toml``).

        ``kp_per_s = 5`` (EGM default, reference/egm.md §2) gives ``1/k = 200 ms``; with the
        20 ms delay and the servo stage of :meth:`paper` the ramp lag is
        ``0.020 + 0.2 + 0.028 + 0.006 = 0.254 s``.
        """
        return replace(cls.paper(), kp_per_s=5.0)


@dataclass(frozen=True, slots=True)
class ControllerFeedback:
    """What the controller reports at a cycle boundary (EGM feedback, without noise).

    :param cycle: cycle index since the model started (0 at ``t0_s``).
    :param time_s: time of the boundary (s).
    :param position: TCP position (m).
    :param velocity: TCP velocity (m/s): the filtered, clamped speed.
    :param orientation: the carried-through orientation, or ``None`` if none was given.
    :param fault: whether a jump fault has been flagged.
    """

    cycle: int
    time_s: float
    position: Vec3
    velocity: Vec3
    orientation: tuple[float, ...] | None
    fault: bool


@dataclass(frozen=True, slots=True, kw_only=True)
class ControllerStep:
    """A step change of the controller's timing at a given time (``[[drift.controller]]``).

    A real cell's lag drifts: someone retunes the gain, the network or the controller's
    load adds buffering. :meth:`EgmControllerModel.retime` applies a step; the
    :class:`~latsim.plant.Plant` applies its schedule of steps at the first controller cycle
    starting at or after each ``at_s``.

    :param at_s: time of the change (s, >= 0, on the run's clock).
    :param kp_per_s: the new *Default Proportional Position Gain* (1/s, EGM range 0-20), or
        ``None`` to keep it.
    :param pipeline_delay_s: the new pipeline delay (s, >= 0, a whole number of the
        controller's ``cycle_s``), or ``None`` to keep it.
    """

    at_s: float
    kp_per_s: float | None = None
    pipeline_delay_s: float | None = None

    def __post_init__(self) -> None:
        at = self.at_s
        if not (isinstance(at, int | float) and math.isfinite(at) and at >= 0.0):
            raise ConfigError(f"ControllerStep.at_s must be a finite time >= 0 s, got {at!r}")
        if self.kp_per_s is None and self.pipeline_delay_s is None:
            raise ConfigError(
                "ControllerStep needs kp_per_s or pipeline_delay_s (or both): a step that "
                "changes nothing"
            )
        if self.kp_per_s is not None:
            _check_range("kp_per_s", self.kp_per_s, 0.0, 20.0, owner="ControllerStep")
        delay = self.pipeline_delay_s
        if delay is not None and not (
            isinstance(delay, int | float) and math.isfinite(delay) and 0.0 <= delay <= 2.0
        ):
            raise ConfigError(
                f"ControllerStep.pipeline_delay_s must be a time in [0, 2] s, got {delay!r}"
            )

    def apply(self, params: ControllerParams) -> ControllerParams:
        """*params* with this step's changes (validated as any :class:`ControllerParams`:
        the delay must be a whole number of ``params.cycle_s``)."""
        kp = params.kp_per_s if self.kp_per_s is None else float(self.kp_per_s)
        delay = (
            params.pipeline_delay_s
            if self.pipeline_delay_s is None
            else float(self.pipeline_delay_s)
        )
        return replace(params, kp_per_s=kp, pipeline_delay_s=delay)


_Setpoint = tuple[Vec3, Vec3, "tuple[float, ...] | None"]
"""(position, feed-forward velocity, orientation) as latched at a sample."""


@final
class EgmControllerModel:
    """The EGM controller of one robot, advanced in exact 4 ms cycles.

    :param params: controller parameters.
    :param initial_position: TCP position (m) at ``t0_s``; the robot is at rest there and the
        held setpoint is this position.
    :param t0_s: time of cycle 0 (s); cycle ``j`` is at ``t0_s + j * cycle_s``.
    :param initial_orientation: optional orientation carried through unchanged.

    Call :meth:`set_reference` whenever a setpoint arrives; the controller reads the newest
    one at the next sample boundary (cycle index a multiple of ``cycles_per_sample``).
    """

    __slots__ = (
        "_C",
        "_active",
        "_cps",
        "_cycle",
        "_delay",
        "_delay_line",
        "_fault",
        "_fault_cycle",
        "_halted",
        "_k",
        "_latched",
        "_params",
        "_pending",
        "_position_at",
        "_t0",
        "_wf",
    )

    def __init__(
        self,
        params: ControllerParams,
        initial_position: Sequence[float],
        *,
        t0_s: float = 0.0,
        initial_orientation: Sequence[float] | None = None,
    ) -> None:
        if not math.isfinite(t0_s):
            raise ConfigError(f"EgmControllerModel t0_s must be a finite time (s), got {t0_s!r}")
        self._params = params
        self._t0 = float(t0_s)
        self._k = params.gain_per_s
        self._wf = 2.0 * math.pi * params.lp_bandwidth_hz
        self._cps = params.cycles_per_sample
        self._delay = params.delay_cycles
        position = _vec3(initial_position, "initial_position")
        # Parameters and motion state in one array, the compiled motion's (layout in
        # latsim.plant._controller_kernel): the reference (x, v), the TCP (servo output) and
        # the clamp per axis; the arm stages as the servo's exact per-cycle transition and
        # the acceleration limit as the largest speed change per cycle (0 = none).
        C = self._C = np.zeros(_ck.C_LEN)
        C[_ck.C_K] = self._k
        C[_ck.C_WF] = self._wf
        C[_ck.C_VMAX] = params.max_speed_m_per_s
        C[_ck.C_DT] = params.cycle_s
        C[_ck.C_AMAX] = params.max_acceleration_m_per_s2 * params.cycle_s
        C[_ck.C_FLOW : _ck.C_FLOW + 6] = _flow(self._k, self._wf, params.cycle_s)
        if params.servo_bandwidth_hz > 0.0:
            C[_ck.C_SERVO] = 1.0
            C[_ck.C_SF : _ck.C_SF + 8] = _servo_flow(
                params.servo_bandwidth_hz, params.servo_damping_ratio, params.cycle_s
            )
        C[_ck.C_X : _ck.C_X + 3] = position
        C[_ck.C_XA : _ck.C_XA + 3] = position
        # the TCP: the servo stage's output, or the motion reference without that stage
        self._position_at = _ck.C_XA if params.servo_bandwidth_hz > 0.0 else _ck.C_X
        orientation = _orientation(initial_orientation)
        hold: _Setpoint = (position, (0.0, 0.0, 0.0), orientation)
        self._pending: _Setpoint = hold
        self._latched: _Setpoint = hold
        self._delay_line: deque[_Setpoint] = deque([hold] * self._delay)
        self._active: _Setpoint = hold
        self._cycle = 0
        self._fault = False
        self._fault_cycle: int | None = None
        self._halted = False

    # ------------------------------------------------------------------ inputs

    def set_reference(
        self,
        position: Sequence[float],
        velocity_ff: Sequence[float] | None = None,
        orientation: Sequence[float] | None = None,
    ) -> None:
        """Record the setpoint that arrived most recently (read at the next sample).

        :param position: target TCP position (m).
        :param velocity_ff: feed-forward speed ``speedRef`` (m/s); zero when ``None``.
        :param orientation: optional orientation, carried through; when ``None`` the previous
            one is kept.
        :raises ConfigError: if a vector does not hold three finite floats.
        """
        pos = _vec3(position, "setpoint position")
        vff = (0.0, 0.0, 0.0) if velocity_ff is None else _vec3(velocity_ff, "velocity_ff")
        ori = self._pending[2] if orientation is None else _orientation(orientation)
        self._pending = (pos, vff, ori)

    def set_reference_trusted(self, position: Vec3, velocity_ff: Vec3 | None = None) -> None:
        """:meth:`set_reference` for a caller that has validated the setpoint: *position*
        (and *velocity_ff*, if given) a tuple of three finite floats; the orientation is
        kept. Nothing is checked or converted."""
        vff = _ZERO3 if velocity_ff is None else velocity_ff
        self._pending = (position, vff, self._pending[2])

    def retime(self, params: ControllerParams) -> None:
        """Continue from the current cycle boundary with *params*' gain and pipeline delay
        (a :class:`ControllerStep`); every other parameter must be unchanged.

        The motion state (reference position and speed, servo state, clamp) carries over
        unchanged, so the robot does not jump: a new gain changes only how the loop
        reacts from now on. The pipeline buffer is re-timed so that its output never
        skips back in the command history and never repeats a setpoint out of order:

        - a longer delay (``n`` -> ``m > n`` cycles) prepends ``m - n`` copies of the
          setpoint in effect: the reference holds still for ``m - n`` cycles, then the
          buffered setpoints come out in order, ``m`` cycles after they were read (a
          buffer that fills up);
        - a shorter delay drops the ``n - m`` oldest setpoints: the reference steps
          forward along the commanded path by what was commanded over those cycles (the
          P loop, the speed clamp, the acceleration limit and the servo smooth the step,
          as they smooth any setpoint change; a buffer that drains at once).

        :raises ConfigError: if *params* differs in anything but ``kp_per_s`` and
            ``pipeline_delay_s``.
        """
        old = self._params
        if replace(params, kp_per_s=old.kp_per_s, pipeline_delay_s=old.pipeline_delay_s) != old:
            raise ConfigError(
                "EgmControllerModel.retime changes only kp_per_s and pipeline_delay_s; "
                "every other controller parameter must stay as it is"
            )
        self._params = params
        self._k = params.gain_per_s
        self._C[_ck.C_K] = self._k
        self._C[_ck.C_FLOW : _ck.C_FLOW + 6] = _flow(self._k, self._wf, params.cycle_s)
        delay = params.delay_cycles
        line = self._delay_line
        if delay > self._delay:
            line.extendleft([self._active] * (delay - self._delay))
        else:
            for _ in range(self._delay - delay):
                line.popleft()
        self._delay = delay

    # ------------------------------------------------------------------ stepping

    def step_cycle(self) -> None:
        """Advance one controller cycle (``cycle_s``)."""
        active = self.begin_cycle()
        if active is not None:
            (r0, r1, r2), (f0, f1, f2) = active
            _motion(self._C, r0, r1, r2, f0, f1, f2)

    def begin_cycle(self) -> tuple[Vec3, Vec3] | None:
        """The bookkeeping part of :meth:`step_cycle` (the cycle count, the sample's latch,
        the pipeline delay): the reference position and speed the cycle's motion runs with,
        or None if the robot does not move this cycle (halted). The caller then runs the
        motion (``_controller_kernel.motion`` on :attr:`motion_state`) with them, itself or
        inside a compiled call of its own: the plant's per-cycle kernel."""
        cycle = self._cycle
        self._cycle = cycle + 1
        if self._halted:
            return None
        if cycle % self._cps == 0 and self._latch(cycle):
            return None
        if self._delay:
            self._delay_line.append(self._latched)
            active = self._delay_line.popleft()
        else:
            active = self._latched
        self._active = active
        return active[0], active[1]

    @property
    def motion_state(self) -> tuple[npt.NDArray[np.float64], int]:
        """The compiled motion's state array and the index of the TCP position in it (what
        :meth:`begin_cycle`'s caller runs the motion on)."""
        return self._C, self._position_at

    def advance_cycles(self, n: int) -> None:
        """Advance *n* >= 0 cycles.

        :raises ConfigError: if *n* is negative.
        """
        if n < 0:
            raise ConfigError(f"advance_cycles needs n >= 0 cycles, got {n}")
        for _ in range(n):
            self.step_cycle()

    def advance_to_cycle(self, cycle: int) -> None:
        """Advance to cycle boundary *cycle* (no-op if already there).

        :raises ConfigError: if *cycle* is before the current cycle (the model cannot go back).
        """
        if cycle < self._cycle:
            raise ConfigError(
                f"advance_to_cycle needs a cycle >= the current {self._cycle}, got {cycle}"
            )
        self.advance_cycles(cycle - self._cycle)

    # ------------------------------------------------------------------ outputs

    @property
    def params(self) -> ControllerParams:
        """The parameters this model runs with."""
        return self._params

    @property
    def cycle(self) -> int:
        """Index of the current cycle boundary (0 at ``t0_s``)."""
        return self._cycle

    @property
    def time_s(self) -> float:
        """Time of the current cycle boundary (s), computed from the index (no drift)."""
        return self.time_of_cycle(self._cycle)

    def time_of_cycle(self, cycle: int) -> float:
        """Time of cycle boundary *cycle* (s): ``t0_s + cycle * params.cycle_s``."""
        return self._t0 + cycle * self._params.cycle_s

    @property
    def t0_s(self) -> float:
        """Time of cycle 0 (s): with ``params.cycle_s`` (which :meth:`retime` keeps), what
        :meth:`time_of_cycle` computes from, for a caller that computes it inline."""
        return self._t0

    @property
    def position(self) -> Vec3:
        """TCP position at the current cycle boundary (m): the servo stage's output, or the
        motion reference without that stage."""
        i = self._position_at
        x, y, z = self._C[i : i + 3].tolist()
        return (x, y, z)

    @property
    def velocity(self) -> Vec3:
        """TCP velocity at the current cycle boundary (m/s)."""
        i = self._position_at + (_ck.C_V - _ck.C_X)
        x, y, z = self._C[i : i + 3].tolist()
        return (x, y, z)

    @property
    def reference_position(self) -> Vec3:
        """The motion reference the P loop closes on (m): EGM's output before the servo."""
        x, y, z = self._C[_ck.C_X : _ck.C_X + 3].tolist()
        return (x, y, z)

    @property
    def orientation(self) -> tuple[float, ...] | None:
        """The orientation in effect (after sample-and-hold and delay), or ``None``."""
        return self._active[2]

    @property
    def active_reference(self) -> tuple[Vec3, Vec3]:
        """The (position, feed-forward) reference that drove the last cycle, after the delay."""
        return self._active[0], self._active[1]

    @property
    def clamped(self) -> tuple[bool, bool, bool]:
        """Per axis, whether the speed clamp holds at the current boundary."""
        c = self._C[_ck.C_CL : _ck.C_CL + 3].tolist()
        return (c[0] != 0.0, c[1] != 0.0, c[2] != 0.0)

    @property
    def fault(self) -> bool:
        """Whether a setpoint jump above ``fault_jump_m`` has been seen."""
        return self._fault

    @property
    def fault_cycle(self) -> int | None:
        """Cycle at which the first fault was flagged, or ``None``."""
        return self._fault_cycle

    @property
    def halted(self) -> bool:
        """Whether the robot stopped on a fault (only with ``halt_on_fault``)."""
        return self._halted

    def feedback(self) -> ControllerFeedback:
        """The feedback message content at the current cycle boundary."""
        return ControllerFeedback(
            cycle=self._cycle,
            time_s=self.time_s,
            position=self.position,
            velocity=self.velocity,
            orientation=self.orientation,
            fault=self._fault,
        )

    # ------------------------------------------------------------------ internals

    def _latch(self, cycle: int) -> bool:
        """Read the newest setpoint at a sample; return whether the robot halted on a fault."""
        new = self._pending
        limit = self._params.fault_jump_m
        if limit is not None and new is not self._latched:
            old = self._latched[0]
            jump = math.dist(new[0], old)
            if jump > limit:
                if not self._fault:
                    self._fault = True
                    self._fault_cycle = cycle
                if self._params.halt_on_fault:
                    self._halted = True
                    C = self._C
                    C[_ck.C_V : _ck.C_V + 3] = 0.0
                    C[_ck.C_VA : _ck.C_VA + 3] = 0.0
                    C[_ck.C_CL : _ck.C_CL + 3] = 0.0
                    return True
        self._latched = new
        return False


def compile_kernels() -> None:
    """Compile (or load from numba's on-disk cache) the controller's motion kernel now by
    running a tiny model through a clamped and an unclamped cycle with the arm stages: a
    parent calls it before forking workers, which then inherit it."""
    model = EgmControllerModel(ControllerParams.paper(), (0.0, 0.0, 0.0))
    model.set_reference((1.0, 0.0, 0.0))
    for _ in range(40):
        model.step_cycle()


def _flow(k: float, wf: float, tau: float) -> tuple[float, float, float, float, float, float]:
    """Exact transition over *tau* of ``x' = v, v' = wf (w - k x - v)`` with ``w`` held:
    ``(p11, p12, p21, p22, g1, g2)`` with ``x(tau) = p11 x + p12 v + g1 w`` and
    ``v(tau) = p21 x + p22 v + g2 w``. The compiled kernel's own Python source
    (:func:`latsim.plant._controller_kernel.flow`), run by the interpreter, so the
    coefficients set up here and those the kernel computes mid-cycle are one formula."""
    result: tuple[float, float, float, float, float, float] = _ck.flow.py_func(k, wf, tau)
    return result


@functools.lru_cache(maxsize=64)
def _servo_flow(
    bandwidth_hz: float, zeta: float, dt: float
) -> tuple[float, float, float, float, float, float, float, float]:
    """Exact transition over *dt* of ``x'' = wn^2 (u - x) - 2 zeta wn x'`` with ``u`` linear
    over the step, ``u(s) = u0 + slope * s / dt``.

    Returns ``(f11, f12, f21, f22, h1, h2, r1, r2)`` with
    ``x(dt) = f11 x + f12 v + h1 u0 + r1 slope`` and ``v(dt) = f21 x + f22 v + h2 u0 + r2 slope``:
    the matrix exponential of the system augmented with the input and its rate (first-order
    hold), computed once per parameters and process (the expm costs milliseconds, about as
    much as the rest of a plant's construction; the function is pure, the floats the same).
    """
    wn = 2.0 * math.pi * bandwidth_hz
    augmented = np.zeros((4, 4))
    augmented[0, 1] = 1.0
    augmented[1, 0] = -wn * wn
    augmented[1, 1] = -2.0 * zeta * wn
    augmented[1, 2] = wn * wn
    augmented[2, 3] = 1.0 / dt
    e = scipy.linalg.expm(augmented * dt)
    return (
        float(e[0, 0]),
        float(e[0, 1]),
        float(e[1, 0]),
        float(e[1, 1]),
        float(e[0, 2]),
        float(e[1, 2]),
        float(e[0, 3]),
        float(e[1, 3]),
    )


def _vec3(values: Sequence[float], what: str) -> Vec3:
    if type(values) in _PLAIN and len(values) == 3:
        # what the cell and the executors pass every cycle: three floats, checked at once
        # (a sum with a NaN or an infinity is not finite; an overflowing one takes the
        # general path below, which accepts it)
        x, y, z = values
        if type(x) is float and type(y) is float and type(z) is float and math.isfinite(x + y + z):
            return (x, y, z)
    try:
        seq = [float(value) for value in values]
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{what} must be three floats (m or m/s), got {values!r}") from exc
    if len(seq) != 3 or not all(math.isfinite(value) for value in seq):
        raise ConfigError(f"{what} must be three finite floats (m or m/s), got {values!r}")
    return (seq[0], seq[1], seq[2])


_PLAIN: Final = (list, tuple)
_ZERO3: Final[Vec3] = (0.0, 0.0, 0.0)


def _orientation(values: Sequence[float] | None) -> tuple[float, ...] | None:
    if values is None:
        return None
    try:
        seq = tuple(float(value) for value in values)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"orientation must be a sequence of floats, got {values!r}") from exc
    if not seq or not all(math.isfinite(value) for value in seq):
        raise ConfigError(f"orientation must be non-empty and finite, got {values!r}")
    return seq


def _check_range(
    name: str,
    value: float,
    low: float,
    high: float,
    *,
    low_open: bool = False,
    what: str = "EGM's range",
    owner: str = "ControllerParams",
) -> None:
    ok = (
        isinstance(value, int | float)
        and math.isfinite(value)
        and (value > low if low_open else value >= low)
        and value <= high
    )
    if not ok:
        bracket = "(" if low_open else "["
        raise ConfigError(
            f"{owner}.{name} must be in {bracket}{low}, {high}] ({what}), got {value!r}"
        )


def _check_off_or_range(name: str, value: float, low: float, high: float, unit: str) -> None:
    ok = (
        isinstance(value, int | float)
        and math.isfinite(value)
        and (value == 0.0 or low <= value <= high)
    )
    if not ok:
        raise ConfigError(
            f"ControllerParams.{name} must be 0 (no stage) or in [{low}, {high}] {unit}, "
            f"got {value!r}"
        )
