"""The plant's per-cycle compiled call: the controller's motion, then the contact step with
the knot at the new TCP position, then the F/T sensor's noise-free load and the protective
stop's comparisons (numba, cached on disk).

One call instead of two (``_controller_kernel.motion``, then ``_contact_kernel.step``) shares
numba's call overhead and skips the Python hand-over of the position between them. It calls
the same compiled functions with the same arguments, in the same order, so every value is
theirs (``scripts/reference_traces.py`` compares whole rollouts). The load and the stop's
comparisons are ``FTSensorModel.update_trusted``'s and ``ProtectiveStopMonitor.check``'s
expressions in the same order, no ``fastmath`` (tests/plant/test_plant.py runs the Python
models as the oracle); the plant still calls the monitor to build the stop whenever the
comparisons say it may trip, and the F/T model's checked path for a load that is not finite.

numba's disk cache knows only this file: after editing ``_controller_kernel.motion`` or
``_contact_kernel.step`` (or what they call), touch this file too, or the cached ``cycle``
keeps the old code (tests/plant/test_plant.py compares the plant with the two models stepped
in turn, and fails on such a stale cache).
"""

from __future__ import annotations

import math
from typing import Any

from numba import njit, typeof

from latsim.plant._contact_kernel import OK, step
from latsim.plant._controller_kernel import motion

NOT_FINITE = -1
"""Status: the controller's position is not three finite floats (or their sum overflowed);
nothing was appended: the caller takes the checked path, which raises or accepts it."""


# layout of the per-plant constants array ``S`` of :func:`cycle`
S_DISTAL_MASS = 0
"""The anti-collision unit's distal mass (kg): its inertial force over it is the F/T's
acceleration input."""
S_PAYLOAD_MASS = 1
"""The F/T payload's mass (kg)."""
S_GRAVITY = 2
"""Gravity (m/s^2)."""
S_COM = 3
"""The payload's centre of mass in the sensor frame (3 floats, m)."""
S_R = 6
"""The sensor frame's rotation in the task frame, row by row (9 floats)."""
S_CHECK = 15
"""1.0 if the protective stop is checked, else 0.0."""
S_AXIAL = 16
"""The unit's axial trip deflection (m)."""
S_LATERAL = 17
"""The unit's lateral trip deflection (m)."""
S_FT_LIMIT = 18
"""The F/T overload limits (6 floats, N and N m)."""
S_SIZE = 24

LOAD_OK = 0
"""Flag: the F/T load is finite and the protective stop does not trip."""
LOAD_CHECK = 1
"""Flag: the protective stop may trip (or the load holds a NaN): the caller runs the monitor's
own check, which decides."""
LOAD_NOT_FINITE = 2
"""Flag: the F/T load (or the sum the F/T model checks it with) is not finite: the caller
hands the cycle to the F/T model's checked path, which raises what it raises."""


@njit(cache=True)
def cycle(
    C: Any,
    move: bool,
    r0: float,
    r1: float,
    r2: float,
    f0: float,
    f1: float,
    f2: float,
    at: int,
    P: Any,
    W: Any,
    N: Any,
    table: Any,
    KT: Any,
    KP: Any,
    tick: int,
    S: Any,
) -> tuple[Any, ...]:  # pragma: no cover - compiled
    """Run the motion on *C* (if *move*) with reference (r0, r1, r2) and speed (f0, f1, f2),
    then ``step`` the contact to *tick* with the knot at the TCP position ``C[at:at + 3]``;
    return ``step``'s status, loads and stud position (1 + 12 values), that TCP position (3),
    then, if the status is OK, the F/T sensor's noise-free load of the cycle (6, what
    ``FTSensorModel.update_trusted`` computes from the contact wrench flipped into the
    sensor frame and the distal mass's acceleration, expression for expression) and a flag
    (``LOAD_OK``, ``LOAD_CHECK``, ``LOAD_NOT_FINITE``) from the protective stop's trip
    rule (``ProtectiveStopMonitor.check``'s comparisons) and the F/T model's finiteness
    check; with another status these 7 are zeros."""
    if move:
        motion(C, r0, r1, r2, f0, f1, f2)
    x = C[at]
    y = C[at + 1]
    z = C[at + 2]
    if not math.isfinite(x + y + z):
        return (
            NOT_FINITE, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, x, y, z,
            0.0, 0.0, 0.0, 0.0, 0.0, 0.0, LOAD_OK,
        )  # fmt: skip
    s, a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11 = step(
        P, W, N, table, KT, KP, tick, x, y, z, True
    )
    if s != OK:
        return (
            s, a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11, x, y, z,
            0.0, 0.0, 0.0, 0.0, 0.0, 0.0, LOAD_OK,
        )  # fmt: skip
    # the plant's hand-over: task frame -> sensor (tool) frame, R^T v with R = diag(1, -1, -1)
    c0, c1, c2, c3, c4, c5 = a0, -a1, -a2, a3, -a4, -a5
    mass = S[S_DISTAL_MASS]
    ax, ay, az = a6 / mass, a7 / mass, a8 / mass
    # FTSensorModel.update_trusted
    r00, r01, r02 = S[S_R], S[S_R + 1], S[S_R + 2]
    r10, r11, r12 = S[S_R + 3], S[S_R + 4], S[S_R + 5]
    r20, r21, r22 = S[S_R + 6], S[S_R + 7], S[S_R + 8]
    m = S[S_PAYLOAD_MASS]
    gx, gy, gz = -ax, -ay, -S[S_GRAVITY] - az
    fx = m * (r00 * gx + r10 * gy + r20 * gz)
    fy = m * (r01 * gx + r11 * gy + r21 * gz)
    fz = m * (r02 * gx + r12 * gy + r22 * gz)
    cx, cy, cz = S[S_COM], S[S_COM + 1], S[S_COM + 2]
    v0 = c0 + fx
    v1 = c1 + fy
    v2 = c2 + fz
    v3 = c3 + cy * fz - cz * fy
    v4 = c4 + cz * fx - cx * fz
    v5 = c5 + cx * fy - cy * fx
    flag = LOAD_OK
    if not math.isfinite(c0 + c1 + c2 + c3 + c4 + c5 + fx + fy + fz):
        flag = LOAD_NOT_FINITE
    elif S[S_CHECK] != 0.0:
        # ProtectiveStopMonitor.check: the deflection is stud minus flange
        dx, dy, dz = a9 - x, a10 - y, a11 - z
        lateral, axial = S[S_LATERAL], S[S_AXIAL]
        L = S_FT_LIMIT
        if not (
            dz < axial
            and abs(dx) < lateral
            and abs(dy) < lateral
            and abs(v0) < S[L]
            and abs(v1) < S[L + 1]
            and abs(v2) < S[L + 2]
            and abs(v3) < S[L + 3]
            and abs(v4) < S[L + 4]
            and abs(v5) < S[L + 5]
        ):
            flag = LOAD_CHECK
    return (
        s, a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11, x, y, z,
        v0, v1, v2, v3, v4, v5, flag,
    )  # fmt: skip


_ENTRIES: dict[tuple[Any, ...], Any] = {}


def entry_point(*args: Any) -> Any:
    """:func:`cycle`'s compiled entry point for arguments of the types of *args* (compiled,
    or loaded from numba's disk cache, on first use): the same compiled function the
    dispatcher calls, without the dispatcher's per-call type resolution (about 2.7 us of a
    4 ms cycle's 7). The caller must pass arguments of exactly these types on every call
    (the plant's arrays keep their dtypes and layout when they grow; its scalars are bools,
    ints and floats); the entry point converts scalars and does not check arrays."""
    sig = tuple(typeof(a) for a in args)  # type: ignore[no-untyped-call]
    entry = _ENTRIES.get(sig)
    if entry is None:
        entry = _ENTRIES[sig] = cycle.compile(sig)
    return entry
