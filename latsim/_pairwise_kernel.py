"""numpy's pairwise summation, compiled (numba, cached on disk), bit for bit.

numpy's ``add.reduce`` of a contiguous run of float64 (``a.sum()``, ``a.sum(axis=-1)`` of a C
array) starts from its identity ``0.0`` and adds numpy's ``pairwise_sum`` of the run:
eight accumulators over blocks of at most 128 numbers, a longer run split at half its
length rounded down to a multiple of eight, the halves' sums added left + right. So
``0.0 + pairwise(a, n, stack, partial)`` is numpy's ``a[:n].sum()`` to the bit (numba
neither reassociates nor contracts into fused multiply-adds without ``fastmath``). The
kernels of :mod:`latsim.calibration._online_kernel` and :mod:`latsim.policy._knn_kernel`
use it; tests/test_pairwise_kernel.py compares it with numpy for every length up to 700.

Imported only by compiled kernels (numba is a heavy import).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from numba import njit

Floats = npt.NDArray[np.float64]
Ints = npt.NDArray[np.int64]

BLOCK = 128
"""numpy's ``PW_BLOCKSIZE``."""


@njit(cache=True)
def block_sum(a: Floats, start: int, n: int) -> float:  # pragma: no cover - compiled
    """numpy's ``pairwise_sum`` of ``a[start:start + n]`` for ``n <= 128`` (no split)."""
    if n < 8:
        res = -0.0
        for i in range(start, start + n):
            res += a[i]
        return res
    r0 = a[start]
    r1 = a[start + 1]
    r2 = a[start + 2]
    r3 = a[start + 3]
    r4 = a[start + 4]
    r5 = a[start + 5]
    r6 = a[start + 6]
    r7 = a[start + 7]
    i = 8
    end = n - (n % 8)
    while i < end:
        b = start + i
        r0 += a[b]
        r1 += a[b + 1]
        r2 += a[b + 2]
        r3 += a[b + 3]
        r4 += a[b + 4]
        r5 += a[b + 5]
        r6 += a[b + 6]
        r7 += a[b + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[start + i]
        i += 1
    return float(res)


@njit(cache=True)
def pairwise(a: Floats, n: int, stack: Ints, partial: Floats) -> float:  # pragma: no cover
    """numpy's ``pairwise_sum`` of ``a[:n]`` (unit stride): blocks of at most 128 summed by
    :func:`block_sum`, a longer run split at half its length rounded down to a multiple of
    8 and the halves' sums added, left + right. numpy recurses; this walks the same tree
    with an explicit stack (numba's disk cache does not keep recursive functions):
    *stack* ``(depth, 3)`` rows of (start, length, halves done), *partial* the sums of
    finished halves, both at least ``log2(n) + 2`` long (:func:`scratch_depth`)."""
    if n <= BLOCK:
        return block_sum(a, 0, n)
    top = 0
    stack[0, 0] = 0
    stack[0, 1] = n
    stack[0, 2] = 0
    done = 0
    while top >= 0:
        start = stack[top, 0]
        m = stack[top, 1]
        if m <= BLOCK:
            partial[done] = block_sum(a, start, m)
            done += 1
            top -= 1
            continue
        half = m // 2
        half -= half % 8
        stage = stack[top, 2]
        stack[top, 2] = stage + 1
        if stage == 0:  # the left half first
            top += 1
            stack[top, 0] = start
            stack[top, 1] = half
            stack[top, 2] = 0
        elif stage == 1:  # then the right
            top += 1
            stack[top, 0] = start + half
            stack[top, 1] = m - half
            stack[top, 2] = 0
        else:  # both done: their sum replaces them
            done -= 1
            partial[done - 1] = partial[done - 1] + partial[done]
            top -= 1
    return float(partial[0])


@njit(cache=True)
def scratch_depth(n: int) -> int:  # pragma: no cover - compiled
    """The row count of :func:`pairwise`'s *stack* and *partial* for runs up to *n*."""
    depth = 2
    while (1 << depth) < n:
        depth += 1
    return depth + 2


@njit(cache=True)
def sum_plan(n: int) -> Ints:  # pragma: no cover - compiled
    """The tree :func:`pairwise` walks for a run of *n*, as a program for
    :func:`planned_pairwise`: rows ``(start, length)`` push ``block_sum`` of a block, rows
    ``(0, -1)`` replace the two newest sums by their sum (left + right). Runs of one length
    (a policy's rows) walk the tree once here, not at every sum."""
    depth = scratch_depth(n)
    stack = np.empty((depth, 3), np.int64)
    plan = np.empty((2 * (n // 8) + 2, 2), np.int64)
    ops = 0
    if n <= BLOCK:
        plan[0, 0] = 0
        plan[0, 1] = n
        return plan[:1].copy()
    top = 0
    stack[0, 0] = 0
    stack[0, 1] = n
    stack[0, 2] = 0
    while top >= 0:
        start = stack[top, 0]
        m = stack[top, 1]
        if m <= BLOCK:
            plan[ops, 0] = start
            plan[ops, 1] = m
            ops += 1
            top -= 1
            continue
        half = m // 2
        half -= half % 8
        stage = stack[top, 2]
        stack[top, 2] = stage + 1
        if stage == 0:
            top += 1
            stack[top, 0] = start
            stack[top, 1] = half
            stack[top, 2] = 0
        elif stage == 1:
            top += 1
            stack[top, 0] = start + half
            stack[top, 1] = m - half
            stack[top, 2] = 0
        else:
            plan[ops, 0] = 0
            plan[ops, 1] = -1
            ops += 1
            top -= 1
    return plan[:ops].copy()


@njit(cache=True)
def planned_pairwise(a: Floats, plan: Ints, partial: Floats) -> float:  # pragma: no cover
    """:func:`pairwise` of ``a[:n]`` by the :func:`sum_plan` of *n* (the same additions in
    the same order); *partial* at least :func:`scratch_depth` ``(n)`` long."""
    done = 0
    for op in range(plan.shape[0]):
        length = plan[op, 1]
        if length >= 0:
            partial[done] = block_sum(a, plan[op, 0], length)
            done += 1
        else:
            done -= 1
            partial[done - 1] = partial[done - 1] + partial[done]
    return float(partial[0])
