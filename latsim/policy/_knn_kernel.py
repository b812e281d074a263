"""The compiled part of :class:`~latsim.policy.KNNPolicy`: one query of the repeated-block
search, from the raw observation vector to the de-normalised mean chunk (numba, cached on
disk, explicit signatures: the vector is a read-only C-contiguous float64 array, as an
:class:`~latsim.policy.Observation`'s).

:func:`predict_repeated_block` is the numpy path of ``KNNPolicy.predict`` when the query's
largest block repeats the previous query's (a rollout without camera: its HOG block is a
constant), operation for operation where the output depends on it, so the neighbours and
the chunk are bit-identical to it (tests/policy/test_knn_kernel.py runs both on random
policies; numba neither reassociates nor contracts into fused multiply-adds without
``fastmath``, which is off):

- the embedding: ``transform_checked``'s ``((x - lower) * scale - shift)`` and the modality
  weight, element by element;
- the search values ``t = base - 2 e_rest.q_rest`` over the columns outside the block, the
  dot products summed column by column (an order BLAS does not use: the module docstring of
  :mod:`latsim.policy.knn` allows any, and its tolerance stays the same), and the ``k + 16``
  rows of the smallest ``t`` kept by insertion (any such set: ties at the boundary are
  covered by the proof);
- the rule's distance of each candidate, ``np.square(np.take(E, rows, 0) - q).sum(axis=1)``:
  numpy's pairwise tree of the row (:func:`latsim._pairwise_kernel.sum_plan`) from its
  initial 0, each leaf the ``block_sum`` of the squared differences. A leaf that lies inside
  the block sums the same numbers for every query with this block value, so
  :func:`prepare_block` sums it once per block value for every row (``leaf_sums``); a query
  reads the training rows only over the other leaves (72 of 615 columns for the paper's
  layout) and 7 numbers per candidate;
- the order by (squared distance, index) of ``np.lexsort((candidates, squared))``, and the
  tie check ``squared[last] > squared[k - 1] + tolerance`` with the tolerance computed as
  :meth:`KNNPolicy._search_values` does;
- the mean chunk: ``np.add.reduce`` over the neighbours (from 0, in order, nearest first),
  true division by ``k``, then ``inverse_checked``'s ``(x + shift) * half_range + lower``.
  That is numpy's order when a chunk holds more than one number (the reduction is then the
  outer loop); for chunks of one number numpy sums the neighbours pairwise, and the policy
  averages them with numpy instead.

The repeated block is recognised by its raw values: a block ``==`` to the one
:func:`prepare_block` kept embeds to values ``==`` to the numpy path's ``seen`` block (the
embedding is elementwise; only the sign of a zero can differ, which no square sees).

The kernels check nothing the policy checked (shapes); they report what they cannot finish
(a status code) and the policy then takes its numpy path, which keeps the rare cases (a
non-finite input, a block that changed, a non-finite search value, a possible tie at the
``k``-th place) exactly as they were.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numba import njit, types
from numba.core.typing.templates import Signature

from latsim._pairwise_kernel import block_sum, scratch_depth, sum_plan

Floats = npt.NDArray[np.float64]
Ints = npt.NDArray[np.int64]

DONE = 0
"""The neighbours and the chunk are written."""
NOT_FINITE = 1
"""The observation vector has a non-finite entry (the numpy path raises the error)."""
NEW_BLOCK = 2
"""The query's block differs from the repeated one (the numpy path resets the cache)."""
SEARCH_NOT_FINITE = 3
"""A search value is not finite: the proof's bound does not hold; the numpy path decides."""
TIE = 4
"""The candidates could hide a tie at the ``k``-th place: rank every row."""


def _array(ndim: int, dtype: types.Type = types.float64, *, readonly: bool = False) -> types.Array:
    return types.Array(dtype, ndim, "C", readonly=readonly)


def _prepare_signature() -> Signature:
    return types.int64(
        _array(1, readonly=True),  # vector (n,)
        _array(2),  # embedding (4, n): lower, scale, shift, weight
        _array(1),  # seen: the repeated block, embedded (block_stop - block_start,)
        _array(2, readonly=True),  # embedded (N, n)
        _array(1, types.int64),  # ints: block_start, block_stop, k, candidates
        _array(2, types.int64),  # plan: numpy's pairwise tree of n (sum_plan)
        _array(1, types.int64),  # cached: per plan row, its column of leaf_sums or -1
        _array(1),  # out: the block, raw (block_stop - block_start,)
        _array(2),  # out: leaf_sums (N, cached leaves)
    )


def _query_signature() -> Signature:
    return types.int64(
        _array(1, readonly=True),  # vector (n,)
        _array(2),  # embedding (4, n): lower, scale, shift, weight
        _array(1),  # the block, raw, as prepare_block wrote it
        _array(1),  # base (N,)
        _array(2, readonly=True),  # rest_t (n_rest, N): the rows' other columns, transposed
        _array(2, readonly=True),  # embedded (N, n)
        _array(2, types.int64),  # plan
        _array(1, types.int64),  # cached
        _array(2),  # leaf_sums
        _array(3, readonly=True),  # normalised actions (N, Tp, d)
        _array(2),  # action inverse (3, d): shift, half range, lower
        _array(1, types.int64),  # ints: block_start, block_stop, k, candidates
        _array(1),  # floats: block |q|^2, max |e|, tolerance factor, tolerance floor
        _array(1, types.int64),  # out: the neighbours (k,), nearest first
        _array(2),  # out: the de-normalised mean chunk (Tp, d)
    )


@njit(cache=True)
def _embed_one(vector: Floats, embedding: Floats, j: int) -> float:  # pragma: no cover
    """``transform_checked`` and the modality weight of ``vector[j]``, as numpy computes
    them element by element."""
    return float(
        ((vector[j] - embedding[0, j]) * embedding[1, j] - embedding[2, j]) * embedding[3, j]
    )


@njit(_prepare_signature(), cache=True)
def prepare_block(  # pragma: no cover - compiled
    vector: Floats,
    embedding: Floats,
    seen: Floats,
    embedded: Floats,
    ints: Ints,
    plan: Ints,
    cached: Ints,
    raw: Floats,
    leaf_sums: Floats,
) -> int:
    """Once per repeated block value: if *vector*'s block embeds to *seen* (``==``, as
    ``np.array_equal``), keep its raw values in *raw* (a later query whose raw block is
    ``==`` to them embeds to values ``==`` to *seen*, whose squared differences are the
    same) and every row's ``block_sum`` of the squared differences over each leaf of the
    plan that lies inside the block (the rule's partial sums there are the same for every
    query with this block). Returns :data:`DONE`, :data:`NEW_BLOCK` or :data:`NOT_FINITE`."""
    block_start = ints[0]
    block_stop = ints[1]
    for j in range(block_start, block_stop):
        if not math.isfinite(vector[j]):
            return NOT_FINITE
        if _embed_one(vector, embedding, j) != seen[j - block_start]:
            return NEW_BLOCK
    for j in range(block_start, block_stop):
        raw[j - block_start] = vector[j]
    n = vector.shape[0]
    squares = np.empty(n)
    for row in range(embedded.shape[0]):
        for op in range(plan.shape[0]):
            leaf = cached[op]
            if leaf < 0:
                continue
            start = plan[op, 0]
            length = plan[op, 1]
            for j in range(start, start + length):
                d = embedded[row, j] - seen[j - block_start]
                squares[j - start] = d * d
            leaf_sums[row, leaf] = block_sum(squares, 0, length)
    return DONE


@njit(_query_signature(), cache=True)
def predict_repeated_block(  # pragma: no cover - compiled
    vector: Floats,
    embedding: Floats,
    raw: Floats,
    base: Floats,
    rest_t: Floats,
    embedded: Floats,
    plan: Ints,
    cached: Ints,
    leaf_sums: Floats,
    actions: Floats,
    inverse: Floats,
    ints: Ints,
    floats: Floats,
    chosen: Ints,
    out: Floats,
) -> int:
    """One query of the repeated-block search (module docstring) with the block's state
    from :func:`prepare_block`; returns a status."""
    n = vector.shape[0]
    block_start = ints[0]
    block_stop = ints[1]
    k = ints[2]
    m = ints[3]
    # a NaN is != everything, an infinity != the finite raw block: both are NEW_BLOCK
    for j in range(block_start, block_stop):
        if vector[j] != raw[j - block_start]:
            return NEW_BLOCK
    query = np.empty(n)
    for op in range(plan.shape[0]):
        length = plan[op, 1]
        if length > 0 and cached[op] < 0:
            start = plan[op, 0]
            for j in range(start, start + length):
                query[j] = _embed_one(vector, embedding, j)
    n_rest = rest_t.shape[0]
    query_rest = np.empty(n_rest)
    c = 0
    for j in range(n):
        if j < block_start or j >= block_stop:
            if not math.isfinite(vector[j]):
                return NOT_FINITE
            query_rest[c] = query[j]
            c += 1
    # the search: t = base - 2 e_rest.q_rest, the m smallest kept in order of t
    n_rows = base.shape[0]
    sums = np.zeros(n_rows)
    for c in range(n_rest):
        q = query_rest[c]
        column = rest_t[c]
        for i in range(n_rows):
            sums[i] += column[i] * q
    values = np.empty(m)
    rows = np.empty(m, np.int64)
    filled = 0
    for i in range(n_rows):
        value = base[i] - 2.0 * sums[i]
        if not math.isfinite(value):
            return SEARCH_NOT_FINITE
        if filled < m:
            at = filled
            filled += 1
        elif value < values[m - 1]:
            at = m - 1
        else:
            continue
        while at > 0 and values[at - 1] > value:
            values[at] = values[at - 1]
            rows[at] = rows[at - 1]
            at -= 1
        values[at] = value
        rows[at] = i
    # the tolerance, as KNNPolicy._search_values computes it
    rest_sq_norm = 0.0
    for c in range(n_rest):
        rest_sq_norm += query_rest[c] * query_rest[c]
    root_b = floats[1] + math.sqrt(rest_sq_norm + floats[0])
    tolerance = floats[2] * root_b * root_b + floats[3]
    # the rule's distances of the candidates (numpy's pairwise tree, the leaves inside the
    # block from leaf_sums), ordered by (distance, index)
    squares = np.empty(n)
    partial = np.empty(scratch_depth(n))
    squared = np.empty(m)
    for c in range(m):
        row = rows[c]
        done = 0
        for op in range(plan.shape[0]):
            length = plan[op, 1]
            if length < 0:
                done -= 1
                partial[done - 1] = partial[done - 1] + partial[done]
                continue
            leaf = cached[op]
            if leaf >= 0:
                partial[done] = leaf_sums[row, leaf]
            else:
                start = plan[op, 0]
                for j in range(start, start + length):
                    d = embedded[row, j] - query[j]
                    squares[j - start] = d * d
                partial[done] = block_sum(squares, 0, length)
            done += 1
        s = 0.0 + partial[0]
        at = c
        while at > 0 and (squared[at - 1] > s or (squared[at - 1] == s and rows[at - 1] > row)):
            squared[at] = squared[at - 1]
            rows[at] = rows[at - 1]
            at -= 1
        squared[at] = s
        rows[at] = row
    if not squared[m - 1] > squared[k - 1] + tolerance:
        return TIE
    for i in range(k):
        chosen[i] = rows[i]
    horizon = out.shape[0]
    dim = out.shape[1]
    divisor = float(k)
    for t in range(horizon):
        for a in range(dim):
            total = 0.0
            for i in range(k):
                total += actions[rows[i], t, a]
            mean = total / divisor
            out[t, a] = (mean + inverse[0, a]) * inverse[1, a] + inverse[2, a]
    return DONE


def block_plan(n: int, block_start: int, block_stop: int) -> tuple[Ints, Ints, int]:
    """numpy's pairwise tree of a row of *n* (:func:`latsim._pairwise_kernel.sum_plan`), for
    each of its rows the column of ``leaf_sums`` that holds it (a leaf inside the block) or
    -1, and the number of such leaves."""
    plan: Ints = sum_plan(n)
    inside = (
        (plan[:, 1] > 0) & (plan[:, 0] >= block_start) & (plan[:, 0] + plan[:, 1] <= block_stop)
    )
    cached = np.full(len(plan), -1, dtype=np.int64)
    cached[inside] = np.arange(int(inside.sum()))
    return plan, cached, int(inside.sum())
