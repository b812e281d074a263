"""The pure-Python EGM controller model as it was before its compiled motion kernel
(issue 14), kept as the oracle of tests/plant/test_controller_kernel.py:
``latsim.plant.controller`` must give the same trajectory bit for bit. Not used by latsim;
change it only together with the model (and say so). The model is described in
``latsim.plant.controller``'s module docstring.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import replace
from typing import Final, final

import numpy as np
import scipy.linalg

from latsim.errors import ConfigError
from latsim.plant.controller import ControllerFeedback, ControllerParams

Vec3 = tuple[float, float, float]
"""A Cartesian vector (x, y, z)."""

_K_VELOCITY_MODE: Final[float] = 1e-9
"""Gains at or below this (1/s) are pure velocity mode (EGM's PosCorrGain = 0)."""

_MAX_SEGMENTS: Final[int] = 8
"""Clamp engage/release events handled within one 4 ms cycle per axis (2 suffice in practice)."""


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
        "_active",
        "_amax_step",
        "_clamp",
        "_cps",
        "_cycle",
        "_delay",
        "_delay_line",
        "_fault",
        "_fault_cycle",
        "_flow_h",
        "_halted",
        "_k",
        "_latched",
        "_params",
        "_pending",
        "_servo",
        "_t0",
        "_v",
        "_va",
        "_vmax",
        "_wf",
        "_x",
        "_xa",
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
        self._vmax = params.max_speed_m_per_s
        self._cps = params.cycles_per_sample
        self._delay = params.delay_cycles
        self._flow_h = _flow(self._k, self._wf, params.cycle_s)
        position = _vec3(initial_position, "initial_position")
        self._x = list(position)
        self._v = [0.0, 0.0, 0.0]
        # Arm stages: the servo's exact per-cycle transition (None = no stage) and its state,
        # the TCP; the acceleration limit as the largest speed change per cycle (0 = none).
        self._servo = (
            _servo_flow(params.servo_bandwidth_hz, params.servo_damping_ratio, params.cycle_s)
            if params.servo_bandwidth_hz > 0.0
            else None
        )
        self._xa = list(position)
        self._va = [0.0, 0.0, 0.0]
        self._amax_step = params.max_acceleration_m_per_s2 * params.cycle_s
        self._clamp = [0, 0, 0]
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
        self._flow_h = _flow(self._k, self._wf, params.cycle_s)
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
        cycle = self._cycle
        self._cycle = cycle + 1
        if self._halted:
            return
        if cycle % self._cps == 0 and self._latch(cycle):
            return
        if self._delay:
            self._delay_line.append(self._latched)
            active = self._delay_line.popleft()
        else:
            active = self._latched
        self._active = active
        ref, vff = active[0], active[1]
        k = self._k
        p11, p12, p21, p22, g1, g2 = self._flow_h
        vmax = self._vmax
        xs, vs, clamp = self._x, self._v, self._clamp
        if self._servo is not None or self._amax_step > 0.0:
            self._step_arm(ref, vff)
            return
        for i in range(3):
            w = k * ref[i] + vff[i]
            if clamp[i] == 0:
                x, v = xs[i], vs[i]
                v1 = p21 * x + p22 * v + g2 * w
                if -vmax <= v1 <= vmax:
                    xs[i] = p11 * x + p12 * v + g1 * w
                    vs[i] = v1
                    continue
            self._advance_axis(i, w, self._params.cycle_s)

    def step(self) -> tuple[float, Vec3]:
        """:meth:`step_cycle`, then the new boundary's :attr:`time_s` and :attr:`position`
        (one call for a plant stepping every cycle)."""
        self.step_cycle()
        xs = self._x if self._servo is None else self._xa
        return self._t0 + self._cycle * self._params.cycle_s, (xs[0], xs[1], xs[2])

    def _step_arm(self, ref: Vec3, vff: Vec3) -> None:
        """One cycle with the arm stages: EGM law, acceleration limit, servo (module doc)."""
        k = self._k
        dt = self._params.cycle_s
        p11, p12, p21, p22, g1, g2 = self._flow_h
        vmax, amax = self._vmax, self._amax_step
        xs, vs, clamp = self._x, self._v, self._clamp
        servo = self._servo
        xa, va = self._xa, self._va
        if servo is not None:
            f11, f12, f21, f22, h1, h2, r1, r2 = servo
        for i in range(3):
            x0, v0 = xs[i], vs[i]
            w = k * ref[i] + vff[i]
            done = False
            if clamp[i] == 0:
                v1 = p21 * x0 + p22 * v0 + g2 * w
                if -vmax <= v1 <= vmax:
                    xs[i] = p11 * x0 + p12 * v0 + g1 * w
                    vs[i] = v1
                    done = True
            if not done:
                self._advance_axis(i, w, dt)
            if amax > 0.0:
                dv = vs[i] - v0
                if dv > amax or dv < -amax:
                    # the planner's limit: a constant-acceleration ramp over the cycle, and
                    # the filter state is the limited speed (anti-windup, as at the clamp)
                    v1 = v0 + (amax if dv > 0.0 else -amax)
                    vs[i] = v1
                    xs[i] = x0 + 0.5 * (v0 + v1) * dt
                    if clamp[i] != 0 and clamp[i] * v1 < vmax:
                        clamp[i] = 0
            if servo is None:
                xa[i], va[i] = xs[i], vs[i]
            else:
                a, b = xa[i], va[i]
                slope = xs[i] - x0
                xa[i] = f11 * a + f12 * b + h1 * x0 + r1 * slope
                va[i] = f21 * a + f22 * b + h2 * x0 + r2 * slope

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
        """Time of cycle boundary *cycle* (s)."""
        return self._t0 + cycle * self._params.cycle_s

    @property
    def position(self) -> Vec3:
        """TCP position at the current cycle boundary (m): the servo stage's output, or the
        motion reference without that stage."""
        xs = self._x if self._servo is None else self._xa
        return (xs[0], xs[1], xs[2])

    @property
    def velocity(self) -> Vec3:
        """TCP velocity at the current cycle boundary (m/s)."""
        vs = self._v if self._servo is None else self._va
        return (vs[0], vs[1], vs[2])

    @property
    def reference_position(self) -> Vec3:
        """The motion reference the P loop closes on (m): EGM's output before the servo."""
        xs = self._x
        return (xs[0], xs[1], xs[2])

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
        c = self._clamp
        return (c[0] != 0, c[1] != 0, c[2] != 0)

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
                    self._v = [0.0, 0.0, 0.0]
                    self._va = [0.0, 0.0, 0.0]
                    self._clamp = [0, 0, 0]
                    return True
        self._latched = new
        return False

    def _advance_axis(self, i: int, w: float, duration: float) -> None:
        """Exact motion of axis *i* over *duration* with input ``w = k r + v_ff``, clamp aware."""
        k, wf, vmax = self._k, self._wf, self._vmax
        x, v, c = self._x[i], self._v[i], self._clamp[i]
        remaining = duration
        for _ in range(_MAX_SEGMENTS):
            if remaining <= 0.0:
                break
            if c != 0:
                # Pinned at c*vmax: the clamp holds while the filter still pushes outward,
                # i.e. while c*(w - k x) >= vmax; x moves linearly, so solve for the release.
                push = c * (w - k * x) - vmax
                if k > _K_VELOCITY_MODE:
                    t_release = push / (k * vmax)
                else:
                    t_release = math.inf if push >= 0.0 else 0.0
                if t_release >= remaining:
                    x += c * vmax * remaining
                    v = c * vmax
                    remaining = 0.0
                    break
                t_release = max(t_release, 0.0)
                x += c * vmax * t_release
                v = c * vmax
                remaining -= t_release
                c = 0
                continue
            p11, p12, p21, p22, g1, g2 = _flow(k, wf, remaining)
            v_end = p21 * x + p22 * v + g2 * w
            if -vmax <= v_end <= vmax:
                x = p11 * x + p12 * v + g1 * w
                v = v_end
                remaining = 0.0
                break
            side = 1 if v_end > 0.0 else -1
            t_hit = _time_to_speed(k, wf, x, v, w, side * vmax, remaining)
            q11, q12, _, _, h1, _ = _flow(k, wf, t_hit)
            x = q11 * x + q12 * v + h1 * w
            v = side * vmax
            c = side
            remaining -= t_hit
        else:
            # Unreachable with a finite input (each segment ends in a state from which the
            # next one makes progress); keep the motion continuous if it ever happens.
            x += v * remaining
        self._x[i], self._v[i], self._clamp[i] = x, v, c


def _flow(k: float, wf: float, tau: float) -> tuple[float, float, float, float, float, float]:
    """Exact transition over *tau* of ``x' = v, v' = wf (w - k x - v)`` with ``w`` held.

    Returns ``(p11, p12, p21, p22, g1, g2)`` with ``x(tau) = p11 x + p12 v + g1 w`` and
    ``v(tau) = p21 x + p22 v + g2 w``. Closed form of the 2x2 matrix exponential
    ``e^{A tau} = e^{s tau} [C I + S (A - s I)]`` with ``s = tr A / 2``.
    """
    if tau <= 0.0:
        return (1.0, 0.0, 0.0, 1.0, 0.0, 0.0)
    b = wf
    if k <= _K_VELOCITY_MODE:
        e = math.exp(-b * tau)
        one_minus = -math.expm1(-b * tau)
        return (1.0, one_minus / b, 0.0, e, tau - one_minus / b, one_minus)
    a = wf * k
    s = -0.5 * b
    q2 = s * s - a
    if q2 > 0.0:
        q = math.sqrt(q2)
        cc = math.cosh(q * tau)
        ss = math.sinh(q * tau) / q
    elif q2 < 0.0:
        q = math.sqrt(-q2)
        cc = math.cos(q * tau)
        ss = math.sin(q * tau) / q
    else:
        cc = 1.0
        ss = tau
    e = math.exp(s * tau)
    p11 = e * (cc - s * ss)
    p12 = e * ss
    p21 = -a * e * ss
    p22 = e * (cc + (-b - s) * ss)
    return (p11, p12, p21, p22, (1.0 - p11) / k, -p21 / k)


def _servo_flow(
    bandwidth_hz: float, zeta: float, dt: float
) -> tuple[float, float, float, float, float, float, float, float]:
    """Exact transition over *dt* of ``x'' = wn^2 (u - x) - 2 zeta wn x'`` with ``u`` linear
    over the step, ``u(s) = u0 + slope * s / dt``.

    Returns ``(f11, f12, f21, f22, h1, h2, r1, r2)`` with
    ``x(dt) = f11 x + f12 v + h1 u0 + r1 slope`` and ``v(dt) = f21 x + f22 v + h2 u0 + r2 slope``:
    the matrix exponential of the system augmented with the input and its rate (first-order
    hold), computed once.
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


def _time_to_speed(
    k: float, wf: float, x: float, v: float, w: float, target: float, horizon: float
) -> float:
    """First time in ``[0, horizon]`` at which the unclamped speed reaches *target*.

    The speed starts inside the limit and ends beyond it at *horizon*; bisection on the
    closed form, to 1e-12 s (the speed's crossing is then exact to float precision).
    """
    sign = 1.0 if target > 0.0 else -1.0
    if sign * v >= sign * target:
        return 0.0
    lo, hi = 0.0, horizon
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        _, _, p21, p22, _, g2 = _flow(k, wf, mid)
        if sign * (p21 * x + p22 * v + g2 * w) >= sign * target:
            hi = mid
        else:
            lo = mid
        if hi - lo <= 1e-12:
            break
    return hi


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
