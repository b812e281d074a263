"""The compiled part of ``lae-blend``
(:class:`~latsim.execution.switching.BlendedLatencyAwareExecutor`): the nested blend of a
9-D command over the plans still fading (numba, cached on disk).

:func:`blend9` is :meth:`BlendedLatencyAwareExecutor._blend` on a table of plans, operation
for operation: each plan's sample is :meth:`PointBuffer.sample_values`' (the same bisect,
the same segment ``start + (end - start) * w`` with ``w = (t - t0) / (t1 - t0)``, the same
end and start cases), each fade is ``value + (own - value) * w`` with the weight clipped by
comparisons as Python's ``min(max(x, 0.0), 1.0)`` does, in the same order, no ``fastmath``
(numba then neither reassociates nor contracts into fused multiply-adds), so every command
is bit-identical to the Python floats (tests/execution/test_blend_kernel.py runs both). The
call (with the list of its result) costs about 0.7 us where the Python blend of three plans
costs 5.4 us.

A plan is one row of the table (see :func:`write_plan`); the plans in use, oldest first,
are rows ``first, first + 1, ...`` modulo the table's row count (a ring: dropping the oldest
moves ``first``). The kernel checks nothing: the executor validated every chunk.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from numba import njit

Floats = npt.NDArray[np.float64]

DIM = 9
"""The compiled blend is for 9-D targets (every rollout's poses); others blend in Python."""

TOLERANCE = 1e-9
""":data:`latsim.execution.buffer.TIME_TOLERANCE` (checked equal by the tests)."""

HEADER = 3
"""Row layout: ``[n, switch, anchor_time, times (n), anchor (9), targets (n x 9)]``."""


def row_width(points: int) -> int:
    """The row length a plan of *points* points needs."""
    return HEADER + points + DIM + points * DIM


def write_plan(
    row: Floats, switch: float, anchor_time: float, times: Floats, anchor: Floats, targets: Floats
) -> None:
    """Store one plan in *row* (at least :func:`row_width` long): its switch time, anchor
    point and ``n`` target points."""
    n = len(times)
    row[0] = n
    row[1] = switch
    row[2] = anchor_time
    row[HEADER : HEADER + n] = times
    row[HEADER + n : HEADER + n + DIM] = anchor
    row[HEADER + n + DIM : HEADER + n + DIM + n * DIM] = np.asarray(targets).reshape(-1)


# one signature, compiled (or loaded from the cache) at import: an int time converts
# instead of compiling a second specialisation in a driver's loop
@njit(
    "UniTuple(float64, 9)(float64[:, ::1], int64, int64, float64, float64, float64)",
    cache=True,
    error_model="numpy",
)
def blend9(  # pragma: no cover - compiled
    table: Floats, first: int, count: int, now: float, tau: float, window: float
) -> tuple[float, float, float, float, float, float, float, float, float]:
    """The nested blend at *tau* of the *count* plans from row *first* on (the newest last,
    which covers *tau*), faded with weights ``(now - switch) / window`` clipped to [0, 1]."""
    slots = table.shape[0]
    value = np.empty(DIM)
    own = np.empty(DIM)
    have = False
    for i in range(count):
        row = table[(first + i) % slots]
        n = int(row[0])
        x = HEADER + n  # the anchor's first coordinate; the targets follow it
        last = row[HEADER + n - 1]
        if not tau <= last + TOLERANCE:
            continue  # this plan has ended: it takes no part
        # PointBuffer.sample_values(tau)
        if tau >= last:
            e = x + DIM + (n - 1) * DIM
            for c in range(DIM):
                own[c] = row[e + c]
        else:
            lo, hi = 0, n  # bisect_right(times, tau)
            while lo < hi:
                mid = (lo + hi) // 2
                if tau < row[HEADER + mid]:
                    hi = mid
                else:
                    lo = mid + 1
            right = lo
            if right == 0:
                t0 = row[2]
                s = x
            else:
                t0 = row[HEADER + right - 1]
                s = x + DIM + (right - 1) * DIM
            e = x + DIM + right * DIM
            span = row[HEADER + right] - t0
            if not span > 0.0:
                for c in range(DIM):
                    own[c] = row[e + c]
            else:
                ws = (tau - t0) / span
                if ws <= 0.0:
                    for c in range(DIM):
                        own[c] = row[s + c]
                else:
                    for c in range(DIM):
                        a = row[s + c]
                        own[c] = a + (row[e + c] - a) * ws
        if not have:
            for c in range(DIM):
                value[c] = own[c]
            have = True
            continue
        w = (now - row[1]) / window
        if 0.0 > w:  # noqa: SIM300 - Python's max(w, 0.0): w unless 0.0 > w
            w = 0.0
        if 1.0 < w:  # noqa: SIM300 - Python's min(w, 1.0): w unless 1.0 < w
            w = 1.0
        if w >= 1.0:
            for c in range(DIM):
                value[c] = own[c]
        else:
            for c in range(DIM):
                v = value[c]
                value[c] = v + (own[c] - v) * w
    return (
        value[0],
        value[1],
        value[2],
        value[3],
        value[4],
        value[5],
        value[6],
        value[7],
        value[8],
    )
