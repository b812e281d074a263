"""The plant's per-cycle compiled call: the controller's motion, then the contact step with
the knot at the new TCP position (numba, cached on disk).

One call instead of two (``_controller_kernel.motion``, then ``_contact_kernel.step``) shares
numba's call overhead and skips the Python hand-over of the position between them. It calls
the same compiled functions with the same arguments, in the same order, so every value is
theirs (``scripts/reference_traces.py`` compares whole rollouts).

numba's disk cache knows only this file: after editing ``_controller_kernel.motion`` or
``_contact_kernel.step`` (or what they call), touch this file too, or the cached ``cycle``
keeps the old code (tests/plant/test_plant.py compares the plant with the two models stepped
in turn, and fails on such a stale cache).
"""

from __future__ import annotations

import math
from typing import Any

from numba import njit

from latsim.plant._contact_kernel import step
from latsim.plant._controller_kernel import motion

NOT_FINITE = -1
"""Status: the controller's position is not three finite floats (or their sum overflowed);
nothing was appended: the caller takes the checked path, which raises or accepts it."""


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
) -> tuple[Any, ...]:  # pragma: no cover - compiled
    """Run the motion on *C* (if *move*) with reference (r0, r1, r2) and speed (f0, f1, f2),
    then ``step`` the contact to *tick* with the knot at the TCP position ``C[at:at + 3]``;
    return ``step``'s status, loads and stud position, then that TCP position."""
    if move:
        motion(C, r0, r1, r2, f0, f1, f2)
    x = C[at]
    y = C[at + 1]
    z = C[at + 2]
    if not math.isfinite(x + y + z):
        return (NOT_FINITE, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, x, y, z)
    s, a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11 = step(
        P, W, N, table, KT, KP, tick, x, y, z, True
    )
    return (s, a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11, x, y, z)
