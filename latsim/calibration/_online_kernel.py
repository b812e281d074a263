"""The compiled part of :mod:`latsim.calibration.online`: the cost of the grid's cells and
the commands' first-order lags (numba, cached on disk).

:func:`grid_cost` is the numpy code it replaced (``_fill_cost_numpy`` in
:mod:`latsim.calibration.online`, kept there as the oracle), operation for operation and
element by element, so every cost is bit-identical to it (tests/calibration/
test_online_kernel.py runs both on random windows; the estimator's fits are compared
whole on random drives):

- the same expressions in the same order (numba does not reassociate or contract into
  fused multiply-adds without ``fastmath``, which is off);
- the squared residuals of a cell summed as numpy's ``add.reduce`` sums a contiguous run:
  pairwise (:func:`latsim._pairwise_kernel.pairwise`, numpy's ``pairwise_sum``: eight
  accumulators up to 128 numbers, halves cut at a multiple of eight above), after numpy's
  initial 0;
- the projection on the decay (numpy's ``einsum("lka,k->la")``) and the three squared
  projections summed in order, from 0;
- the decay (numpy's ``exp``, whose vectorised form differs from libm's in the last bit)
  and ``decay @ decay`` (BLAS) are not here: the caller passes them.

A cell costs no temporaries but one scratch run of ``3 K`` numbers: the fit's working set
is a few kilobytes, not the megabyte of the numpy rows (which pushed the executor's
per-cycle data out of the cache), and one call costs every chosen cell of the grid. The
commands come as the estimator's arrays and their kept rows ``lo:hi`` (so their layout,
and the compiled specialisation, never change). The kernels check nothing (the estimator
builds their arrays, finite and in order).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from numba import njit

from latsim._pairwise_kernel import pairwise as _pairwise

Floats = npt.NDArray[np.float64]
Ints = npt.NDArray[np.int64]


@njit(cache=True)
def grid_cost(
    cost: Floats,
    cells: npt.NDArray[np.bool_],
    rows: Ints,
    ring_t: Floats,
    ring_f: Floats,
    lo: int,
    hi: int,
    tk: Floats,
    xk: Floats,
    dead: Floats,
    decays: Floats,
    norms: Floats,
) -> None:  # pragma: no cover - compiled
    """``cost[i, l]`` for every chosen cell (``cells[i, l]``, *i* in *rows*): the mean
    squared residual of the model, its initial offset fitted.

    :param ring_t: command times, rows ``lo:hi`` the kept ones (``hi - lo >= 2``), in
        order; *tk* (``(K,)``, the window's feedback times) in order too, so each cell's
        interpolation index is found once and then walked forward.
    :param ring_f: ``(n_tau, cap, 3)`` the commands through each time constant's lag.
    :param xk: ``(K, 3)`` the window's feedback positions.
    :param dead: ``(n_tau, n_lag)`` the cells' dead times.
    :param decays: ``(n_tau, K)`` row *i*'s initial-offset decay; *norms* its squared
        norm (0: none), both filled by the caller for the chosen rows.
    """
    n = hi - lo
    size = tk.size
    scratch = np.empty(3 * size)
    depth = 2
    while (1 << depth) < 3 * size:
        depth += 1
    stack = np.empty((depth + 2, 3), np.int64)
    partial = np.empty(depth + 2)
    for i in rows:
        norm = norms[i]
        for col in range(cells.shape[1]):
            if not cells[i, col]:
                continue
            d = dead[i, col]
            p0 = 0.0
            p1 = 0.0
            p2 = 0.0
            right = 0  # searchsorted(ct, query, side="right"): the queries only grow with k
            for k in range(size):
                query = tk[k] - d
                if k == 0:
                    a = 0
                    b = n
                    while a < b:
                        mid = (a + b) >> 1
                        if query < ring_t[lo + mid]:
                            b = mid
                        else:
                            a = mid + 1
                    right = a
                else:
                    while right < n and not (query < ring_t[lo + right]):
                        right += 1
                j = right - 1  # clipped to [0, n - 2]
                if j < 0:
                    j = 0
                if j > n - 2:
                    j = n - 2
                t0 = ring_t[lo + j]
                span = ring_t[lo + j + 1] - t0
                w = (query - t0) / span if span > 0.0 else 0.0
                # np.clip(w, 0, 1) as numpy's clip loop: max then min, each keeping a NaN
                # and taking the bound on a tie (so -0.0 becomes 0.0)
                if not np.isnan(w):
                    w = w if w > 0.0 else 0.0
                    w = w if w < 1.0 else 1.0
                m = lo + j
                v0 = ring_f[i, m, 0]
                v1 = ring_f[i, m, 1]
                v2 = ring_f[i, m, 2]
                r0 = xk[k, 0] - (v0 + (ring_f[i, m + 1, 0] - v0) * w)
                r1 = xk[k, 1] - (v1 + (ring_f[i, m + 1, 1] - v1) * w)
                r2 = xk[k, 2] - (v2 + (ring_f[i, m + 1, 2] - v2) * w)
                scratch[3 * k] = r0 * r0
                scratch[3 * k + 1] = r1 * r1
                scratch[3 * k + 2] = r2 * r2
                e = decays[i, k]
                p0 += r0 * e
                p1 += r1 * e
                p2 += r2 * e
            sq = 0.0 + _pairwise(scratch, 3 * size, stack, partial)
            if norm > 0.0:
                sq = sq - (((0.0 + p0 * p0) + p1 * p1) + p2 * p2) / norm
            cost[i, col] = sq / size


@njit(cache=True)
def filter_commands(
    ring_t: Floats,
    ring_x: Floats,
    ring_f: Floats,
    first: int,
    stop: int,
    table: Floats,
    which: Ints,
    zero_tau: npt.NDArray[np.bool_],
) -> None:  # pragma: no cover - compiled
    """The first-order lags of every time constant through the commands in rows
    ``first:stop`` (``first >= 1``: row ``first - 1`` holds the state before them).

    numpy's ``a * state + b * u0 + c * (u1 - u0)`` per element, left to right, with
    ``(a, b, c) = table[which[m]]`` (rows of ``(n_tau,)``) for a step ``h > 0``; for
    ``which[m] < 0`` (``h <= 0``) the state is kept but for the lags of ``T = 0``
    (*zero_tau*), which take the command.

    :param ring_t: ``(cap,)`` command times; *ring_x* ``(cap, 3)`` positions; *ring_f*
        ``(n_tau, cap, 3)`` the filtered commands, rows ``first:stop`` written.
    """
    n_tau = ring_f.shape[0]
    for r in range(first, stop):
        k = which[r - first]
        if k >= 0:
            for i in range(n_tau):
                a = table[k, 0, i]
                b = table[k, 1, i]
                c = table[k, 2, i]
                for ax in range(3):
                    u0 = ring_x[r - 1, ax]
                    ring_f[i, r, ax] = (a * ring_f[i, r - 1, ax] + b * u0) + c * (
                        ring_x[r, ax] - u0
                    )
        else:
            for i in range(n_tau):
                for ax in range(3):
                    ring_f[i, r, ax] = ring_x[r, ax] if zero_tau[i] else ring_f[i, r - 1, ax]


@njit(cache=True)
def interpolate(
    out: Floats,
    ring_t: Floats,
    ring_f: Floats,
    row: int,
    lo: int,
    hi: int,
    tk: Floats,
    dead: float,
) -> None:  # pragma: no cover - compiled
    """``out = _interp(ring_t[lo:hi], ring_f[row, lo:hi], tk - dead)``: the lag's output
    at the window's times (linear between commands, clamped at both ends), as
    :func:`grid_cost` computes it."""
    n = hi - lo
    right = 0
    for k in range(tk.size):
        query = tk[k] - dead
        if k == 0:
            a = 0
            b = n
            while a < b:
                mid = (a + b) >> 1
                if query < ring_t[lo + mid]:
                    b = mid
                else:
                    a = mid + 1
            right = a
        else:
            while right < n and not (query < ring_t[lo + right]):
                right += 1
        j = right - 1
        if j < 0:
            j = 0
        if j > n - 2:
            j = n - 2
        t0 = ring_t[lo + j]
        span = ring_t[lo + j + 1] - t0
        w = (query - t0) / span if span > 0.0 else 0.0
        if not np.isnan(w):
            w = w if w > 0.0 else 0.0
            w = w if w < 1.0 else 1.0
        m = lo + j
        for ax in range(3):
            v0 = ring_f[row, m, ax]
            out[k, ax] = v0 + (ring_f[row, m + 1, ax] - v0) * w


@njit(cache=True)
def _np_interp(x: float, ring_t: Floats, ring_x: Floats, lo: int, hi: int, ax: int) -> float:
    # pragma: no cover - compiled
    """``np.interp(x, ring_t[lo:hi], ring_x[lo:hi, ax])`` as numpy computes it (its search
    finds the last sample at or before *x*; exact at a sample; the slope between the two
    samples around *x*, tried from the right end if the left gives NaN)."""
    n = hi - lo
    if x > ring_t[hi - 1]:
        return float(ring_x[hi - 1, ax])
    if x < ring_t[lo]:
        return float(ring_x[lo, ax])
    a = 0
    b = n
    while a < b:
        mid = (a + b) >> 1
        if x >= ring_t[lo + mid]:
            a = mid + 1
        else:
            b = mid
    j = a - 1
    if j == n - 1:
        return float(ring_x[lo + j, ax])
    t0 = ring_t[lo + j]
    if t0 == x:
        return float(ring_x[lo + j, ax])
    y0 = ring_x[lo + j, ax]
    y1 = ring_x[lo + j + 1, ax]
    t1 = ring_t[lo + j + 1]
    slope = (y1 - y0) / (t1 - t0)
    value = slope * (x - t0) + y0
    if np.isnan(value):
        value = slope * (x - t1) + y1
        if np.isnan(value) and y0 == y1:
            value = y0
    return float(value)


@njit(cache=True)
def summary(
    xk: Floats,
    model: Floats,
    ring_t: Floats,
    ring_x: Floats,
    lo: int,
    hi: int,
    start: float,
    stop: float,
) -> tuple[float, float, float]:  # pragma: no cover - compiled
    """The fit's residual, spread and commanded path, as the numpy code computes them:

    - ``sqrt(((xk - model) ** 2).sum(axis=1).mean())`` (three squares summed in order, their
      mean over the window summed pairwise);
    - ``sqrt(((model - model.mean(axis=0)) ** 2).sum(axis=1).mean())`` (numpy's mean along
      the first axis of a C array sums in order, not pairwise);
    - the length of the polyline from ``np.interp(start)`` through the commands strictly
      between *start* and *stop* to ``np.interp(stop)``: ``np.linalg.norm(np.diff(p,
      axis=0), axis=1).sum()``.
    """
    size = xk.shape[0]
    n = hi - lo
    depth = 2
    while (1 << depth) < size + n + 2:
        depth += 1
    stack = np.empty((depth + 2, 3), np.int64)
    partial = np.empty(depth + 2)
    run = np.empty(max(size, n + 1))
    for k in range(size):
        d0 = xk[k, 0] - model[k, 0]
        d1 = xk[k, 1] - model[k, 1]
        d2 = xk[k, 2] - model[k, 2]
        run[k] = ((0.0 + d0 * d0) + d1 * d1) + d2 * d2
    residual = np.sqrt((0.0 + _pairwise(run, size, stack, partial)) / size)
    m0 = 0.0
    m1 = 0.0
    m2 = 0.0
    for k in range(size):
        m0 += model[k, 0]
        m1 += model[k, 1]
        m2 += model[k, 2]
    m0 = m0 / size
    m1 = m1 / size
    m2 = m2 / size
    for k in range(size):
        d0 = model[k, 0] - m0
        d1 = model[k, 1] - m1
        d2 = model[k, 2] - m2
        run[k] = ((0.0 + d0 * d0) + d1 * d1) + d2 * d2
    spread = np.sqrt((0.0 + _pairwise(run, size, stack, partial)) / size)
    p0 = _np_interp(start, ring_t, ring_x, lo, hi, 0)
    p1 = _np_interp(start, ring_t, ring_x, lo, hi, 1)
    p2 = _np_interp(start, ring_t, ring_x, lo, hi, 2)
    segments = 0
    for r in range(lo, hi):
        t = ring_t[r]
        if t > start and t < stop:
            d0 = ring_x[r, 0] - p0
            d1 = ring_x[r, 1] - p1
            d2 = ring_x[r, 2] - p2
            run[segments] = np.sqrt(((0.0 + d0 * d0) + d1 * d1) + d2 * d2)
            segments += 1
            p0 = ring_x[r, 0]
            p1 = ring_x[r, 1]
            p2 = ring_x[r, 2]
    d0 = _np_interp(stop, ring_t, ring_x, lo, hi, 0) - p0
    d1 = _np_interp(stop, ring_t, ring_x, lo, hi, 1) - p1
    d2 = _np_interp(stop, ring_t, ring_x, lo, hi, 2) - p2
    run[segments] = np.sqrt(((0.0 + d0 * d0) + d1 * d1) + d2 * d2)
    segments += 1
    path = 0.0 + _pairwise(run, segments, stack, partial)
    return residual, spread, path
