"""The compiled part of :mod:`latsim.plant.contact`: the piecewise-exact integration, the
contact geometry, the friction return map and the forces (numba, cached on disk).

Every function here is the Python model it replaced, operation for operation, so that a
trajectory is bit-identical to it (tests/plant/test_contact_kernel.py runs both on random
flange paths; ``scripts/reference_traces.py`` on whole rollouts):

- the same expressions in the same order (numba does not reassociate or contract into
  fused multiply-adds without ``fastmath``, which is off);
- Python's ``max(a, b)`` / ``min(a, b)`` (the first argument on a tie) and
  ``math.hypot`` as CPython computes it (:func:`py_hypot`; libm's ``hypot``, which numba
  calls, differs in the last bit for about 0.5 % of arguments);
- the transition coefficients (a 4x4 matrix exponential per axis and piece length) are not
  computed here: they come from a table filled in Python with ``scipy.linalg.expm`` on a
  miss (:data:`MISS`), as before. Closed-form coefficients differ in the last bits and the
  trajectory then drifts apart at a preload switch.

The model's state lives in flat arrays (layouts below) owned by the Python
:class:`~latsim.plant.contact.ContactModel`, which validates every argument before it gets
here; the kernels check nothing but the knot order of the fast path.
"""

from __future__ import annotations

import math
import sys
from typing import Any

import numpy as np
import numpy.typing as npt
from numba import njit

from latsim.ticks import TICK_S

# -- status codes returned by the entry points
OK = 0
MISS = 1
"""A transition coefficient is not in the table: its key is in ``W[W_MISS:W_MISS + 2]``
(stiffness, damping) and ``N[I_MISS_TICKS]``; the committed state is consistent, so the
caller fills the table and calls again (the work done so far is kept)."""
FULL = 2
"""The knot arrays are full: the caller grows them and calls again."""
BACKWARDS = 3
"""The new knot is not after the last one."""

# -- P: parameters (read only)
P_MASS, P_COPR, P_WEIGHT, P_KT, P_CT, P_MUS, P_MUK = 0, 1, 2, 3, 4, 5, 6
P_KC = 7  # 3: contact stiffness by normal axis
P_CC = 10  # 3: contact damping by normal axis
P_PIECES = 13  # 3 axes x 5 pieces x (k, a), pieces indexed 0, 1, 2, -2, -1 (mod 5)
P_YIELD = 43  # 3
P_STOP = 46  # 3
P_BOX = 49  # hx, hy, length
P_BROAD = 52  # 6
P_SOLIDS = 58  # 4 boxes x (x0, x1, y0, y1, z0, z1)
P_SENSOR = 82
P_SEAT_TOL = 83
P_MACRO = 84
P_SUB = 85
P_LEN = 86
N_SOLIDS = 4

# -- a state: px, py, pz, vx, vy, vz, the number of friction entries, then per contact
#    (box, axis, sign, anchor_a, anchor_b, slipping)
S_NF = 6
S_FRIC = 7
FRIC_W = 6
MAX_CONTACTS = 4
S_LEN = S_FRIC + FRIC_W * MAX_CONTACTS

# -- an assembly (the modes frozen over a piece): unit k and a, added stiffness, damping,
#    constant force u0 (3 each), then the signature: ix, iy, iz, the number of contacts and
#    per contact (box, axis * sign, normal force > 0, slipping)
A_K, A_A, A_STIFF, A_DAMP, A_U0 = 0, 3, 6, 9, 12
A_SIG = 15
A_ENT = 19
A_LEN = A_ENT + 4 * MAX_CONTACTS

# -- W: the model's float state
W_S = 0  # the committed state (on the macro-step grid)
W_A = W_S + S_LEN  # its assembly
W_V = W_A + A_LEN  # the view: the state at the tick asked for
W_F = W_V + S_LEN  # the view's forces (see F_*)
F_CONTACT, F_MOMENT, F_INERTIAL, F_OPR, F_FRIC, F_FLANGE = 0, 3, 6, 9, 12, 15
F_NORMAL, F_DEPTH, F_COUNT, F_SEATED, F_SLIPPING = 18, 19, 20, 21, 22
F_LEN = 23
W_MISS = W_F + F_LEN  # stiffness, damping of a missing coefficient
W_MEMO = W_MISS + 2  # per axis and slot: stiffness, damping, ticks, the 8 coefficients
MEMO_W = 11
MEMO_SLOTS = 4
W_TMP = W_MEMO + 3 * MEMO_SLOTS * MEMO_W  # scratch: the kernels allocate nothing
W_TS = W_TMP  # a state and assembly being integrated
W_TA = W_TS + S_LEN
W_NS = W_TA + A_LEN  # a piece's end state and assembly
W_NA = W_NS + S_LEN
W_SEG = W_NA + A_LEN  # the flange over a piece
W_G = W_SEG + 9  # the contacts found, MAX_CONTACTS x 8
W_FT = W_G + 8 * MAX_CONTACTS  # the forces' sums: opr, normal, friction, moment, force
W_OUT = W_FT + 15  # a piece's end positions and velocities
W_LEN = W_OUT + 6

# -- N: the model's integer state
I_TICK, I_VIEW, I_NK, I_MISS_TICKS, I_FORCES = 0, 1, 2, 3, 4
I_MEMO_NEXT = 5  # 3: per axis, the memo slot to replace next
I_LEN = 8

_TRIM_AFTER = 64
"""Knots that end before the committed state are dropped once there are more than this."""

_T27 = 134217729.0  # 2**27 + 1, Veltkamp's splitter
_NEW_HYPOT = sys.version_info >= (3, 12)


@njit(cache=True)
def _hypot_311(x: float, y: float) -> float:  # pragma: no cover - compiled
    # CPython 3.10/3.11 Modules/mathmodule.c vector_norm() for n = 2 (finite arguments)
    mx = 0.0
    if x > mx:
        mx = x
    if y > mx:
        mx = y
    if mx == 0.0:
        return mx
    max_e = math.frexp(mx)[1]
    csum = 1.0
    frac1 = 0.0
    frac2 = 0.0
    frac3 = 0.0
    if max_e >= -1023:
        scale = math.ldexp(1.0, -max_e)
        for value in (x, y):
            v = value * scale
            t = v * _T27
            hi = t - (t - v)
            lo = v - hi
            v = hi * hi
            old = csum
            csum += v
            frac1 += (old - csum) + v
            v = 2.0 * hi * lo
            old = csum
            csum += v
            frac2 += (old - csum) + v
            frac3 += lo * lo
        h = math.sqrt(csum - 1.0 + (frac1 + frac2 + frac3))
        t = h * _T27
        hi = t - (t - h)
        lo = h - hi
        v = -hi * hi
        old = csum
        csum += v
        frac1 += (old - csum) + v
        v = -2.0 * hi * lo
        old = csum
        csum += v
        frac2 += (old - csum) + v
        v = -lo * lo
        old = csum
        csum += v
        frac3 += (old - csum) + v
        v = csum - 1.0 + (frac1 + frac2 + frac3)
        return (h + v / (2.0 * h)) / scale
    for value in (x, y):
        v = value / mx
        v = v * v
        old = csum
        csum += v
        frac1 += (old - csum) + v
    return mx * math.sqrt(csum - 1.0 + frac1)


@njit(cache=True)
def _dl_mul(x: float, y: float) -> tuple[float, float]:  # pragma: no cover - compiled
    # the exact product as (hi, lo) by Dekker's split (what fma() gives for these operands)
    t = x * _T27
    xh = t - (t - x)
    xl = x - xh
    t = y * _T27
    yh = t - (t - y)
    yl = y - yh
    p = xh * yh
    q = xh * yl + xl * yh
    z = p + q
    return z, p - z + q + xl * yl


@njit(cache=True)
def _hypot_312(x: float, y: float) -> float:  # pragma: no cover - compiled
    # CPython 3.12+ vector_norm() for n = 2 (finite arguments)
    mx = 0.0
    if x > mx:
        mx = x
    if y > mx:
        mx = y
    if mx == 0.0:
        return mx
    max_e = math.frexp(mx)[1]
    if max_e < -1023:
        tiny = 2.2250738585072014e-308
        return tiny * _hypot_312(x / tiny, y / tiny)
    scale = math.ldexp(1.0, -max_e)
    csum = 1.0
    frac1 = 0.0
    frac2 = 0.0
    for value in (x, y):
        v = value * scale
        hi, lo = _dl_mul(v, v)
        s = csum + hi
        frac2 += (csum - s) + hi
        csum = s
        frac1 += lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    hi, lo = _dl_mul(-h, h)
    s = csum + hi
    frac2 += (csum - s) + hi
    csum = s
    frac1 += lo
    v = csum - 1.0 + (frac1 + frac2)
    h += v / (2.0 * h)
    return h / scale


@njit(cache=True)
def py_hypot(a: float, b: float) -> float:  # pragma: no cover - compiled
    """``math.hypot(a, b)`` of the running CPython, for finite *a* and *b*."""
    if _NEW_HYPOT:
        return _hypot_312(abs(a), abs(b))
    return _hypot_311(abs(a), abs(b))


@njit(cache=True)
def _py_max(a: float, b: float) -> float:  # pragma: no cover - compiled
    return b if b > a else a


@njit(cache=True)
def _py_min(a: float, b: float) -> float:  # pragma: no cover - compiled
    return b if b < a else a


@njit(cache=True)
def _tangents(axis: int) -> tuple[int, int]:  # pragma: no cover - compiled
    if axis == 0:
        return 1, 2
    if axis == 1:
        return 0, 2
    return 0, 1


@njit(cache=True)
def _piece_index(P: Any, axis: int, d: float) -> int:  # pragma: no cover - compiled
    y = P[P_YIELD + axis]
    if d > y:
        return 2 if d > P[P_STOP + axis] else 1
    if d < -y:
        return -2 if d < -P[P_STOP + axis] else -1
    return 0


@njit(cache=True)
def _piece_offset(axis: int, index: int) -> int:  # pragma: no cover - compiled
    return P_PIECES + axis * 10 + (index + 5 if index < 0 else index) * 2


@njit(cache=True)
def _bisect_right(KT: Any, n: int, x: int) -> int:  # pragma: no cover - compiled
    lo = 0
    hi = n
    while lo < hi:
        mid = (lo + hi) // 2
        if x < KT[mid]:
            hi = mid
        else:
            lo = mid + 1
    return lo


@njit(cache=True)
def _geometry_at(P: Any, px: float, py: float, pz: float, G: Any) -> int:  # pragma: no cover
    """Penetrating boxes into ``G`` rows (box, axis, sign, depth, anchor, cx, cy, cz)."""
    if (
        pz >= P[P_BROAD + 5]
        or px <= P[P_BROAD]
        or px >= P[P_BROAD + 1]
        or py <= P[P_BROAD + 2]
        or py >= P[P_BROAD + 3]
        or pz <= P[P_BROAD + 4]
    ):
        return 0
    hx = P[P_BOX]
    hy = P[P_BOX + 1]
    length = P[P_BOX + 2]
    sx0, sx1, sy0, sy1, sz0, sz1 = px - hx, px + hx, py - hy, py + hy, pz, pz + length
    n = 0
    for box in range(N_SOLIDS):
        o = P_SOLIDS + 6 * box
        x0, x1, y0, y1, z0, z1 = P[o], P[o + 1], P[o + 2], P[o + 3], P[o + 4], P[o + 5]
        dxp, dxm = x1 - sx0, sx1 - x0
        if dxp <= 0.0 or dxm <= 0.0:
            continue
        dyp, dym = y1 - sy0, sy1 - y0
        if dyp <= 0.0 or dym <= 0.0:
            continue
        dzp, dzm = z1 - sz0, sz1 - z0
        if dzp <= 0.0 or dzm <= 0.0:
            continue
        cx = 0.5 * (_py_max(sx0, x0) + _py_min(sx1, x1))
        cy = 0.5 * (_py_max(sy0, y0) + _py_min(sy1, y1))
        cz = 0.5 * (_py_max(sz0, z0) + _py_min(sz1, z1))
        depth = _py_min(
            _py_min(_py_min(dxp, dxm), _py_min(dyp, dym)), _py_min(dzp, dzm)
        )
        row = G[n]
        row[0] = box
        if depth == dzp:
            row[1], row[2], row[3], row[4], row[5], row[6], row[7] = 2, 1, dzp, z1, cx, cy, z1
        elif depth == dxm:
            row[1], row[2], row[3], row[4], row[5], row[6], row[7] = (
                0, -1, dxm, x0 - hx, x0, cy, cz
            )
        elif depth == dxp:
            row[1], row[2], row[3], row[4], row[5], row[6], row[7] = (
                0, 1, dxp, x1 + hx, x1, cy, cz
            )
        elif depth == dyp:
            row[1], row[2], row[3], row[4], row[5], row[6], row[7] = (
                1, 1, dyp, y1 + hy, cx, y1, cz
            )
        elif depth == dym:
            row[1], row[2], row[3], row[4], row[5], row[6], row[7] = (
                1, -1, dym, y0 - hy, cx, y0, cz
            )
        else:
            row[1], row[2], row[3], row[4], row[5], row[6], row[7] = (
                2, -1, dzm, z0 - length, cx, cy, z0
            )
        n += 1
    return n


@njit(cache=True)
def _settle(
    P: Any,
    px: float,
    py: float,
    pz: float,
    vx: float,
    vy: float,
    vz: float,
    prev: Any,
    fx: float,
    fy: float,
    fz: float,
    S_out: Any,
    A_out: Any,
    G: Any,
) -> None:  # pragma: no cover - compiled
    """At a new state: contacts, the bristles' return map and the next piece's modes."""
    S_out[0], S_out[1], S_out[2], S_out[3], S_out[4], S_out[5] = px, py, pz, vx, vy, vz
    flange = (fx, fy, fz)
    for axis in range(3):
        index = _piece_index(P, axis, S_out[axis] - flange[axis])
        o = _piece_offset(axis, index)
        A_out[A_K + axis] = P[o]
        A_out[A_A + axis] = P[o + 1]
        A_out[A_SIG + axis] = index
    n_geo = _geometry_at(P, px, py, pz, G)
    weight = P[P_WEIGHT]
    A_out[A_SIG + 3] = n_geo
    S_out[S_NF] = n_geo
    if n_geo == 0:
        for i in range(3):
            A_out[A_STIFF + i] = 0.0
            A_out[A_DAMP + i] = 0.0
        A_out[A_U0], A_out[A_U0 + 1], A_out[A_U0 + 2] = 0.0, 0.0, -weight
        return
    kt, ct, mu_s, mu_k = P[P_KT], P[P_CT], P[P_MUS], P[P_MUK]
    for i in range(3):
        A_out[A_STIFF + i] = 0.0
        A_out[A_DAMP + i] = 0.0
    A_out[A_U0], A_out[A_U0 + 1], A_out[A_U0 + 2] = 0.0, 0.0, -weight
    pos = (px, py, pz)
    vel = (vx, vy, vz)
    n_prev = int(prev[S_NF])
    for j in range(n_geo):
        row = G[j]
        box = row[0]
        axis = int(row[1])
        sign = row[2]
        depth = row[3]
        anchor = row[4]
        ta, tb = _tangents(axis)
        k_n = P[P_KC + axis]
        c_n = P[P_CC + axis]
        n = k_n * depth - c_n * sign * vel[axis]
        found = -1
        for e in range(n_prev):
            if prev[S_FRIC + FRIC_W * e] == box:
                found = e
                break
        o = S_FRIC + FRIC_W * found
        if found < 0 or prev[o + 1] != axis or prev[o + 2] != sign or n <= 0.0:
            # onset (or no normal force): the bristle starts relaxed
            anchor_a, anchor_b, slipping = pos[ta], pos[tb], False
        else:
            da, db = pos[ta] - prev[o + 3], pos[tb] - prev[o + 4]
            norm = py_hypot(da, db)
            old_slip = prev[o + 5] != 0.0
            if norm * kt > (mu_k if old_slip else mu_s) * n:
                keep = mu_k * n / (kt * norm)
                anchor_a, anchor_b, slipping = pos[ta] - da * keep, pos[tb] - db * keep, True
            else:
                anchor_a, anchor_b, slipping = prev[o + 3], prev[o + 4], False
        q = S_FRIC + FRIC_W * j
        S_out[q], S_out[q + 1], S_out[q + 2] = box, axis, sign
        S_out[q + 3], S_out[q + 4], S_out[q + 5] = anchor_a, anchor_b, 1.0 if slipping else 0.0
        q = A_ENT + 4 * j
        A_out[q], A_out[q + 1] = box, axis * sign
        A_out[q + 2], A_out[q + 3] = 1.0 if n > 0.0 else 0.0, 1.0 if slipping else 0.0
        if n <= 0.0:
            continue
        A_out[A_STIFF + axis] += k_n
        A_out[A_DAMP + axis] += c_n
        A_out[A_U0 + axis] += k_n * anchor
        if slipping:
            # held over the piece: kinetic friction along the (projected) bristle
            A_out[A_U0 + ta] -= kt * (pos[ta] - anchor_a)
            A_out[A_U0 + tb] -= kt * (pos[tb] - anchor_b)
        else:
            A_out[A_STIFF + ta] += kt
            A_out[A_STIFF + tb] += kt
            A_out[A_DAMP + ta] += ct
            A_out[A_DAMP + tb] += ct
            A_out[A_U0 + ta] += kt * anchor_a
            A_out[A_U0 + tb] += kt * anchor_b


@njit(cache=True)
def _coefficients(
    P: Any, W: Any, N: Any, table: Any, A: Any, axis: int, ticks: int
) -> tuple[float, float, float, float, float, float, float, float, bool]:  # pragma: no cover
    """The transition of *axis* over *ticks* with the modes of *A*; the last item False on a
    miss (its key then in W and N)."""
    k = A[A_K + axis] + A[A_STIFF + axis]
    c = P[P_COPR] + A[A_DAMP + axis]
    base = W_MEMO + MEMO_W * MEMO_SLOTS * axis
    for slot in range(MEMO_SLOTS):
        m = base + MEMO_W * slot
        if W[m] == k and W[m + 1] == c and W[m + 2] == ticks:
            return (
                W[m + 3], W[m + 4], W[m + 5], W[m + 6], W[m + 7], W[m + 8], W[m + 9],
                W[m + 10], True,
            )
    row = _lookup(table, P[P_MASS], k, c, ticks)
    if row < 0:
        W[W_MISS] = k
        W[W_MISS + 1] = c
        N[I_MISS_TICKS] = ticks
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False
    a1, a2, a3, a4 = table[row, 4], table[row, 5], table[row, 6], table[row, 7]
    b1, b2, b3, b4 = table[row, 8], table[row, 9], table[row, 10], table[row, 11]
    # replace the slots in turn
    slot = N[I_MEMO_NEXT + axis]
    N[I_MEMO_NEXT + axis] = (slot + 1) % MEMO_SLOTS
    m = base + MEMO_W * slot
    W[m], W[m + 1], W[m + 2] = k, c, ticks
    W[m + 3], W[m + 4], W[m + 5], W[m + 6] = a1, a2, a3, a4
    W[m + 7], W[m + 8], W[m + 9], W[m + 10] = b1, b2, b3, b4
    return a1, a2, a3, a4, b1, b2, b3, b4, True


@njit(cache=True)
def _axis_step(
    P: Any, W: Any, N: Any, table: Any, S: Any, A: Any, i: int, ticks: int, seg: Any
) -> tuple[float, float, bool]:  # pragma: no cover - compiled
    a1, a2, a3, a4, b1, b2, b3, b4, ok = _coefficients(P, W, N, table, A, i, ticks)
    if not ok:
        return 0.0, 0.0, False
    u0 = A[A_U0 + i] + A[A_K + i] * seg[i] - A[A_A + i] + P[P_COPR] * seg[3 + i]
    u1 = A[A_K + i] * seg[3 + i]
    p, v = S[i], S[3 + i]
    return a1 * p + a2 * v + a3 * u0 + a4 * u1, b1 * p + b2 * v + b3 * u0 + b4 * u1, True


@njit(cache=True)
def _piece(
    P: Any,
    W: Any,
    N: Any,
    table: Any,
    S: Any,
    A: Any,
    ticks: int,
    seg: Any,
    S_out: Any,
    A_out: Any,
    G: Any,
) -> bool:  # pragma: no cover - compiled
    """One piece with the modes of *A* frozen, the flange from ``seg[0:3]`` at ``seg[3:6]``
    (reaching ``seg[6:9]``); then friction and modes at the end state. False on a miss."""
    # a loop, not three calls with constant axes: numba would compile one specialisation
    # per literal argument (and the kernels' first compile takes long enough)
    out = W[W_OUT : W_OUT + 6]
    for axis in range(3):
        p, v, ok = _axis_step(P, W, N, table, S, A, axis, ticks, seg)
        if not ok:
            return False
        out[axis] = p
        out[3 + axis] = v
    px, py, pz, vx, vy, vz = out[0], out[1], out[2], out[3], out[4], out[5]
    _settle(P, px, py, pz, vx, vy, vz, S, seg[6], seg[7], seg[8], S_out, A_out, G)
    return True


@njit(cache=True)
def _segment(KT: Any, KP: Any, nk: int, tick: int, end: int, seg: Any) -> int:  # pragma: no cover
    """The flange over the piece from *tick* to the next knot or *end*: into *seg* its start
    position, velocity and end position; returns the piece's end tick."""
    index = _bisect_right(KT, nk, tick) - 1
    t0, t1 = KT[index], KT[index + 1]
    piece_end = end if end < t1 else t1
    length = piece_end - tick
    span = t1 - t0
    inv = 1.0 / (span * TICK_S)
    w0 = (tick - t0) / span
    for i in range(3):
        p0, p1 = KP[index, i], KP[index + 1, i]
        seg[3 + i] = (p1 - p0) * inv
        seg[i] = p0 + w0 * (p1 - p0)
    if piece_end == t1:
        for i in range(3):
            seg[6 + i] = KP[index + 1, i]
    else:
        dt = length * TICK_S
        for i in range(3):
            seg[6 + i] = seg[i] + seg[3 + i] * dt
    return piece_end


@njit(cache=True)
def _differs(A: Any, B: Any) -> bool:  # pragma: no cover - compiled
    n = int(A[A_SIG + 3])
    if B[A_SIG + 3] != n:
        return True
    for q in range(A_SIG, A_ENT + 4 * n):  # noqa: SIM110 - a loop compiles to a loop
        if A[q] != B[q]:
            return True
    return False


@njit(cache=True)
def _accept(S: Any, A: Any, S_new: Any, A_new: Any) -> None:  # pragma: no cover - compiled
    S[:] = S_new
    A[:] = A_new


@njit(cache=True)
def _run_one(
    P: Any, W: Any, N: Any, table: Any, KT: Any, KP: Any, nk: int,
    S: Any, A: Any, tick: int, scratch: Any,
) -> bool:  # pragma: no cover - compiled
    """One tick from *tick* (never refined)."""
    S_new, A_new, G, seg = scratch
    length = _segment(KT, KP, nk, tick, tick + 1, seg) - tick  # 1 (a variable, not a literal)
    if not _piece(P, W, N, table, S, A, length, seg, S_new, A_new, G):
        return False
    _accept(S, A, S_new, A_new)
    return True


@njit(cache=True)
def _run_sub(
    P: Any, W: Any, N: Any, table: Any, KT: Any, KP: Any, nk: int,
    S: Any, A: Any, tick: int, ticks: int, scratch: Any,
) -> bool:  # pragma: no cover - compiled
    """*ticks* (at most ``substep_ticks``) from *tick*, a piece with a mode change redone
    tick by tick."""
    S_new, A_new, G, seg = scratch
    end = tick + ticks
    while tick < end:
        piece_end = _segment(KT, KP, nk, tick, end, seg)
        length = piece_end - tick
        if not _piece(P, W, N, table, S, A, length, seg, S_new, A_new, G):
            return False
        if length > 1 and _differs(A_new, A):
            for t in range(tick, piece_end):
                if not _run_one(P, W, N, table, KT, KP, nk, S, A, t, scratch):
                    return False
        else:
            _accept(S, A, S_new, A_new)
        tick = piece_end
    return True


@njit(cache=True)
def _run(
    P: Any, W: Any, N: Any, table: Any, KT: Any, KP: Any, nk: int,
    S: Any, A: Any, tick: int, ticks: int, scratch: Any,
) -> bool:  # pragma: no cover - compiled
    """*ticks* from *tick*, split at flange knots, refining pieces whose mode changed (in
    ``substep_ticks`` pieces, those tick by tick). Updates *S* and *A*; False on a miss."""
    S_new, A_new, G, seg = scratch
    sub = int(P[P_SUB])
    end = tick + ticks
    while tick < end:
        piece_end = _segment(KT, KP, nk, tick, end, seg)
        length = piece_end - tick
        if not _piece(P, W, N, table, S, A, length, seg, S_new, A_new, G):
            return False
        if length > 1 and _differs(A_new, A):
            t = tick
            if length > sub:
                while t < piece_end:
                    step = min(sub, piece_end - t)
                    if not _run_sub(P, W, N, table, KT, KP, nk, S, A, t, step, scratch):
                        return False
                    t += step
            else:
                while t < piece_end:
                    if not _run_one(P, W, N, table, KT, KP, nk, S, A, t, scratch):
                        return False
                    t += 1
        else:
            _accept(S, A, S_new, A_new)
        tick = piece_end
    return True


@njit(cache=True)
def _scratch(W: Any) -> tuple[Any, Any, Any, Any]:  # pragma: no cover - compiled
    """Views of W: a piece's end state and assembly, the contacts, the flange segment."""
    return (
        W[W_NS : W_NS + S_LEN],
        W[W_NA : W_NA + A_LEN],
        W[W_G : W_G + 8 * MAX_CONTACTS].reshape((MAX_CONTACTS, 8)),
        W[W_SEG : W_SEG + 9],
    )


@njit(cache=True)
def init_state(
    P: Any, W: Any, N: Any, px: float, py: float, pz: float, fx: float, fy: float, fz: float
) -> None:  # pragma: no cover - compiled
    """The stud at rest at (px, py, pz) under the flange at (fx, fy, fz): committed = view."""
    prev = W[W_TS : W_TS + S_LEN]
    prev[:] = 0.0
    G = _scratch(W)[2]
    S = W[W_S : W_S + S_LEN]
    A = W[W_A : W_A + A_LEN]
    _settle(P, px, py, pz, 0.0, 0.0, 0.0, prev, fx, fy, fz, S, A, G)
    W[W_V : W_V + S_LEN] = S
    for slot in range(3 * MEMO_SLOTS):
        W[W_MEMO + MEMO_W * slot + 2] = -1.0  # no memoised coefficients
    N[I_FORCES] = 0


@njit(cache=True)
def advance(
    P: Any, W: Any, N: Any, table: Any, KT: Any, KP: Any, target: int
) -> int:  # pragma: no cover - compiled
    """Advance the view to tick *target* (>= the view's, <= the last knot's)."""
    if target == N[I_VIEW]:
        return OK
    nk = int(N[I_NK])
    macro = int(P[P_MACRO])
    scratch = _scratch(W)
    S_c = W[W_S : W_S + S_LEN]
    A_c = W[W_A : W_A + A_LEN]
    S = W[W_TS : W_TS + S_LEN]
    A = W[W_TA : W_TA + A_LEN]
    tick = N[I_TICK]
    while tick + macro <= target:
        S[:] = S_c
        A[:] = A_c
        if not _run(P, W, N, table, KT, KP, nk, S, A, tick, macro, scratch):
            return MISS
        S_c[:] = S
        A_c[:] = A
        tick += macro
        N[I_TICK] = tick
    index = _bisect_right(KT, nk, tick) - 1
    if index > _TRIM_AFTER:
        # drop knots that end before the committed state (keeps the search short)
        drop = index - 1
        KT[: nk - drop] = KT[drop:nk].copy()
        KP[: nk - drop] = KP[drop:nk].copy()
        nk -= drop
        N[I_NK] = nk
    if target > tick:
        S[:] = S_c
        A[:] = A_c
        if not _run(P, W, N, table, KT, KP, nk, S, A, tick, target - tick, scratch):
            return MISS
        W[W_V : W_V + S_LEN] = S
    else:
        W[W_V : W_V + S_LEN] = S_c
    N[I_VIEW] = target
    N[I_FORCES] = 0
    return OK


@njit(cache=True)
def add_knot(
    N: Any, KT: Any, KP: Any, tick: int, x: float, y: float, z: float
) -> int:  # pragma: no cover - compiled
    """Append a flange knot (the caller checked its order and values)."""
    nk = N[I_NK]
    if nk == KT.shape[0]:
        return FULL
    KT[nk] = tick
    KP[nk, 0], KP[nk, 1], KP[nk, 2] = x, y, z
    N[I_NK] = nk + 1
    return OK


@njit(cache=True)
def compute_forces(P: Any, W: Any, N: Any, KT: Any, KP: Any) -> None:  # pragma: no cover
    """The view's forces into ``W[W_F:]`` (once per view: ``N[I_FORCES]``)."""
    if N[I_FORCES]:
        return
    N[I_FORCES] = 1
    F = W[W_F : W_F + F_LEN]
    V = W[W_V : W_V + S_LEN]
    tick = N[I_VIEW]
    nk = int(N[I_NK])
    # the flange at the view's tick and the velocity of the segment that ends there
    if nk == 1:
        fl = (KP[0, 0], KP[0, 1], KP[0, 2])
        fv = (0.0, 0.0, 0.0)
    else:
        index = _bisect_right(KT, nk, tick - 1) - 1
        index = min(max(index, 0), nk - 2)
        t0, t1 = KT[index], KT[index + 1]
        span = t1 - t0
        w = (tick - t0) / span
        inv = 1.0 / (span * TICK_S)
        fl = (
            KP[index, 0] + w * (KP[index + 1, 0] - KP[index, 0]),
            KP[index, 1] + w * (KP[index + 1, 1] - KP[index, 1]),
            KP[index, 2] + w * (KP[index + 1, 2] - KP[index, 2]),
        )
        fv = (
            (KP[index + 1, 0] - KP[index, 0]) * inv,
            (KP[index + 1, 1] - KP[index, 1]) * inv,
            (KP[index + 1, 2] - KP[index, 2]) * inv,
        )
    c_opr = P[P_COPR]
    weight = P[P_WEIGHT]
    opr = W[W_FT : W_FT + 3]
    for i in range(3):
        o = _piece_offset(i, _piece_index(P, i, V[i] - fl[i]))
        opr[i] = -(P[o] * (V[i] - fl[i]) + P[o + 1]) - c_opr * (V[3 + i] - fv[i])
    G = _scratch(W)[2]
    n_geo = _geometry_at(P, V[0], V[1], V[2], G)
    for i in range(3):
        F[F_OPR + i] = opr[i]
        F[F_FLANGE + i] = fl[i]
    tol = P[P_SEAT_TOL]
    F[F_SEATED] = 1.0 if abs(V[0]) <= tol and abs(V[1]) <= tol and abs(V[2]) <= tol else 0.0
    slipping = 0.0
    for e in range(int(V[S_NF])):
        if V[S_FRIC + FRIC_W * e + 5] != 0.0:
            slipping = 1.0
    F[F_SLIPPING] = slipping
    if n_geo == 0:
        # no contact: the same sums as below with every contact term zero
        for i in range(3):
            F[F_CONTACT + i] = 0.0
            F[F_MOMENT + i] = 0.0
            F[F_FRIC + i] = 0.0
        F[F_INERTIAL] = opr[0] + 0.0
        F[F_INERTIAL + 1] = opr[1] + 0.0
        F[F_INERTIAL + 2] = opr[2] + 0.0 - weight
        F[F_NORMAL] = 0.0
        F[F_DEPTH] = 0.0
        F[F_COUNT] = 0.0
        return
    kt, ct = P[P_KT], P[P_CT]
    normal = W[W_FT + 3 : W_FT + 6]
    fric = W[W_FT + 6 : W_FT + 9]
    moment = W[W_FT + 9 : W_FT + 12]
    force = W[W_FT + 12 : W_FT + 15]
    normal[:] = 0.0
    fric[:] = 0.0
    moment[:] = 0.0
    sensor = (fl[0], fl[1], fl[2] + P[P_SENSOR])
    n_total = 0.0
    depth_max = 0.0
    n_fric = int(V[S_NF])
    for j in range(n_geo):
        row = G[j]
        box = row[0]
        axis = int(row[1])
        sign = row[2]
        depth = row[3]
        cx, cy, cz = row[5], row[6], row[7]
        depth_max = _py_max(depth_max, depth)
        n = P[P_KC + axis] * depth - P[P_CC + axis] * sign * V[3 + axis]
        if not n > 0.0:
            n = 0.0
        force[0] = 0.0
        force[1] = 0.0
        force[2] = 0.0
        force[axis] = sign * n
        found = -1
        for e in range(n_fric):
            if V[S_FRIC + FRIC_W * e] == box:
                found = e
                break
        if n > 0.0 and found >= 0:
            o = S_FRIC + FRIC_W * found
            ta, tb = _tangents(axis)
            delta_a, delta_b = V[ta] - V[o + 3], V[tb] - V[o + 4]
            fa, fb = -kt * delta_a, -kt * delta_b
            if V[o + 5] == 0.0:
                fa -= ct * V[3 + ta]
                fb -= ct * V[3 + tb]
            force[ta] += fa
            force[tb] += fb
            fric[ta] += fa
            fric[tb] += fb
        n_total += n
        normal[axis] += sign * n
        rx, ry, rz = cx - sensor[0], cy - sensor[1], cz - sensor[2]
        moment[0] += ry * force[2] - rz * force[1]
        moment[1] += rz * force[0] - rx * force[2]
        moment[2] += rx * force[1] - ry * force[0]
    for i in range(3):
        F[F_CONTACT + i] = normal[i] + fric[i]
        F[F_MOMENT + i] = moment[i]
        F[F_FRIC + i] = fric[i]
    F[F_INERTIAL] = opr[0] + F[F_CONTACT]
    F[F_INERTIAL + 1] = opr[1] + F[F_CONTACT + 1]
    F[F_INERTIAL + 2] = opr[2] + F[F_CONTACT + 2] - weight
    F[F_NORMAL] = n_total
    F[F_DEPTH] = depth_max
    F[F_COUNT] = n_geo


@njit(cache=True)
def step(
    P: Any, W: Any, N: Any, table: Any, KT: Any, KP: Any,
    tick: int, x: float, y: float, z: float, append: bool,
) -> tuple[int, float, float, float, float, float, float, float, float, float, float, float,
           float]:  # pragma: no cover - compiled
    """The plant's per-cycle call: append the knot (*tick*, x, y, z) if *append*, advance to
    *tick*, and return the status, the loads (contact force, moment, inertial force) and the
    stud position."""
    nk = N[I_NK]
    if append:
        if tick <= KT[nk - 1]:
            return BACKWARDS, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        if add_knot(N, KT, KP, tick, x, y, z) == FULL:
            return FULL, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    status = advance(P, W, N, table, KT, KP, tick)
    if status != OK:
        return status, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    compute_forces(P, W, N, KT, KP)
    F = W_F
    V = W_V
    return (
        OK,
        W[F + F_CONTACT], W[F + F_CONTACT + 1], W[F + F_CONTACT + 2],
        W[F + F_MOMENT], W[F + F_MOMENT + 1], W[F + F_MOMENT + 2],
        W[F + F_INERTIAL], W[F + F_INERTIAL + 1], W[F + F_INERTIAL + 2],
        W[V], W[V + 1], W[V + 2],
    )


# -- the coefficient table: open addressing in one array (a typed dict argument costs about
#    1 us per call to unbox), rows (mass, stiffness, damping, ticks, a1..a4, b1..b4), ticks -1
#    in an empty row

TABLE_ROWS = 8192
"""Rows of the table (a power of two); it is emptied when half full."""


def new_table() -> npt.NDArray[np.float64]:
    """An empty table of transition coefficients by (mass, stiffness, damping, ticks)."""
    table = np.zeros((TABLE_ROWS, 12))
    table[:, 3] = -1.0
    return table


@njit(cache=True)
def _lookup(table: Any, mass: float, k: float, c: float, ticks: int) -> int:  # pragma: no cover
    """The row holding the key, or -1."""
    mask = table.shape[0] - 1
    i: int = hash((mass, k, c, ticks)) & mask
    while True:
        t = table[i, 3]
        if t < 0.0:
            return -1
        if t == ticks and table[i, 0] == mass and table[i, 1] == k and table[i, 2] == c:
            return i
        i = (i + 1) & mask


@njit(cache=True)
def table_put(
    table: Any, mass: float, k: float, c: float, ticks: int,
    value: tuple[float, float, float, float, float, float, float, float],
) -> None:  # pragma: no cover - compiled
    """Put *value* at its key (emptying the table first when it is half full)."""
    if _lookup(table, mass, k, c, ticks) >= 0:
        return
    if np.count_nonzero(table[:, 3] >= 0.0) * 2 >= table.shape[0]:
        table[:, 3] = -1.0
    mask = table.shape[0] - 1
    i = hash((mass, k, c, ticks)) & mask
    while table[i, 3] >= 0.0:
        i = (i + 1) & mask
    table[i, 0], table[i, 1], table[i, 2], table[i, 3] = mass, k, c, ticks
    for j in range(8):
        table[i, 4 + j] = value[j]
