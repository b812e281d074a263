"""The compiled part of :mod:`latsim.plant.controller`: one cycle's motion (EGM law with
the speed clamp, acceleration limit, servo stage) on a flat state array (numba, cached on
disk).

Every function is the Python model it replaced, operation for operation, so a trajectory is
bit-identical to it (tests/plant/test_controller_kernel.py runs both on random setpoint
paths that engage the clamp and the acceleration limit; ``scripts/reference_traces.py`` on
whole rollouts): the same expressions in the same order, no ``fastmath`` (no reassociation,
no fused multiply-adds), libm's ``exp`` / ``expm1`` / ``cosh`` / ``sinh`` / ``cos`` /
``sin`` as CPython's ``math`` calls them, Python's ``max(t, 0.0)`` as its comparison. The
clamp state (-1, 0, +1) is a float here; multiplying by it is exact either way.

The per-cycle transitions (``_flow`` over a whole cycle and the servo's matrix exponential)
are computed in Python when the parameters are set and stored in the array; the kernel
checks nothing (the model validates every input before it gets here).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numba import njit

# -- C: parameters, then the motion state
C_K, C_WF, C_VMAX, C_DT, C_AMAX, C_SERVO = 0, 1, 2, 3, 4, 5
C_FLOW = 6  # 6: p11, p12, p21, p22, g1, g2 of _flow(k, wf, dt)
C_SF = 12  # 8: f11, f12, f21, f22, h1, h2, r1, r2 of the servo stage
C_X = 20  # 3: reference position
C_V = 23  # 3: reference speed
C_XA = 26  # 3: TCP position (servo output)
C_VA = 29  # 3: TCP speed
C_CL = 32  # 3: clamp state, -1.0, 0.0 or 1.0
C_LEN = 35

K_VELOCITY_MODE = 1e-9
"""Gains at or below this (1/s) are pure velocity mode (EGM's PosCorrGain = 0)."""
MAX_SEGMENTS = 8
"""Clamp engage/release events handled within one cycle per axis."""

Floats = npt.NDArray[np.float64]


@njit(cache=True)
def flow(  # pragma: no cover - compiled
    k: float, wf: float, tau: float
) -> tuple[float, float, float, float, float, float]:
    """The exact transition over *tau* of ``x' = v, v' = wf (w - k x - v)`` with ``w`` held.

    Returns ``(p11, p12, p21, p22, g1, g2)`` with ``x(tau) = p11 x + p12 v + g1 w`` and
    ``v(tau) = p21 x + p22 v + g2 w``. Closed form of the 2x2 matrix exponential
    ``e^{A tau} = e^{s tau} [C I + S (A - s I)]`` with ``s = tr A / 2``. The controller model
    runs this same source in Python (``flow.py_func``) to set up its per-cycle coefficients.
    """
    if tau <= 0.0:
        return (1.0, 0.0, 0.0, 1.0, 0.0, 0.0)
    b = wf
    if k <= K_VELOCITY_MODE:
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


@njit(cache=True)
def time_to_speed(
    k: float, wf: float, x: float, v: float, w: float, target: float, horizon: float
) -> float:  # pragma: no cover - compiled
    """``latsim.plant.controller._time_to_speed``: bisection for the clamp's onset."""
    sign = 1.0 if target > 0.0 else -1.0
    if sign * v >= sign * target:
        return 0.0
    lo, hi = 0.0, horizon
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        _, _, p21, p22, _, g2 = flow(k, wf, mid)
        if sign * (p21 * x + p22 * v + g2 * w) >= sign * target:
            hi = mid
        else:
            lo = mid
        if hi - lo <= 1e-12:
            break
    return hi


@njit(cache=True)
def advance_axis(  # pragma: no cover - compiled
    C: Floats, i: int, w: float, duration: float
) -> None:
    """``EgmControllerModel._advance_axis``: axis *i* over *duration*, clamp aware."""
    k, wf, vmax = C[C_K], C[C_WF], C[C_VMAX]
    x, v, c = C[C_X + i], C[C_V + i], C[C_CL + i]
    remaining = duration
    finished = False
    for _ in range(MAX_SEGMENTS):
        if remaining <= 0.0:
            finished = True
            break
        if c != 0.0:
            push = c * (w - k * x) - vmax
            if k > K_VELOCITY_MODE:
                t_release = push / (k * vmax)
            else:
                t_release = math.inf if push >= 0.0 else 0.0
            if t_release >= remaining:
                x += c * vmax * remaining
                v = c * vmax
                remaining = 0.0
                finished = True
                break
            if t_release < 0.0:  # Python's max(t_release, 0.0): NaN is kept
                t_release = 0.0
            x += c * vmax * t_release
            v = c * vmax
            remaining -= t_release
            c = 0.0
            continue
        p11, p12, p21, p22, g1, g2 = flow(k, wf, remaining)
        v_end = p21 * x + p22 * v + g2 * w
        if -vmax <= v_end <= vmax:
            x = p11 * x + p12 * v + g1 * w
            v = v_end
            remaining = 0.0
            finished = True
            break
        side = 1.0 if v_end > 0.0 else -1.0
        t_hit = time_to_speed(k, wf, x, v, w, side * vmax, remaining)
        q11, q12, _, _, h1, _ = flow(k, wf, t_hit)
        x = q11 * x + q12 * v + h1 * w
        v = side * vmax
        c = side
        remaining -= t_hit
    if not finished:
        x += v * remaining
    C[C_X + i] = x
    C[C_V + i] = v
    C[C_CL + i] = c


@njit(cache=True)
def motion(
    C: Floats, r0: float, r1: float, r2: float, f0: float, f1: float, f2: float
) -> None:  # pragma: no cover - compiled
    """One cycle of motion towards the active reference ``(r, v_ff)``: the body of
    ``EgmControllerModel.step_cycle`` after the sample-and-hold and the delay."""
    k = C[C_K]
    p11, p12, p21, p22 = C[C_FLOW], C[C_FLOW + 1], C[C_FLOW + 2], C[C_FLOW + 3]
    g1, g2 = C[C_FLOW + 4], C[C_FLOW + 5]
    vmax = C[C_VMAX]
    dt = C[C_DT]
    amax = C[C_AMAX]
    servo = C[C_SERVO] != 0.0
    arm = servo or amax > 0.0
    for i in range(3):
        if i == 0:
            ref, vff = r0, f0
        elif i == 1:
            ref, vff = r1, f1
        else:
            ref, vff = r2, f2
        x0, v0 = C[C_X + i], C[C_V + i]
        w = k * ref + vff
        done = False
        if C[C_CL + i] == 0.0:
            v1 = p21 * x0 + p22 * v0 + g2 * w
            if -vmax <= v1 <= vmax:
                C[C_X + i] = p11 * x0 + p12 * v0 + g1 * w
                C[C_V + i] = v1
                done = True
        if not done:
            advance_axis(C, i, w, dt)
        if not arm:
            continue
        if amax > 0.0:
            dv = C[C_V + i] - v0
            if dv > amax or dv < -amax:
                v1 = v0 + (amax if dv > 0.0 else -amax)
                C[C_V + i] = v1
                C[C_X + i] = x0 + 0.5 * (v0 + v1) * dt
                cl = C[C_CL + i]
                if cl != 0.0 and cl * v1 < vmax:
                    C[C_CL + i] = 0.0
        if not servo:
            C[C_XA + i] = C[C_X + i]
            C[C_VA + i] = C[C_V + i]
        else:
            f11, f12, f21, f22 = C[C_SF], C[C_SF + 1], C[C_SF + 2], C[C_SF + 3]
            h1, h2, q1, q2 = C[C_SF + 4], C[C_SF + 5], C[C_SF + 6], C[C_SF + 7]
            a, b = C[C_XA + i], C[C_VA + i]
            slope = C[C_X + i] - x0
            C[C_XA + i] = f11 * a + f12 * b + h1 * x0 + q1 * slope
            C[C_VA + i] = f21 * a + f22 * b + h2 * x0 + q2 * slope
