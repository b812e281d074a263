"""The compiled part of :class:`~latsim.policy.KNNPolicy`: one query of the repeated-block
search, from the raw observation vector to the de-normalised mean chunk (numba, cached on
disk, one explicit signature per writability of the vector, a C-contiguous float64 array).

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
  the difference, its square, numpy's pairwise sum of the row from its initial 0
  (:func:`latsim._pairwise_kernel.pairwise`);
- the order by (squared distance, index) of ``np.lexsort((candidates, squared))``, and the
  tie check ``squared[last] > squared[k - 1] + tolerance`` with the tolerance computed as
  :meth:`KNNPolicy._search_values` does;
- the mean chunk: ``np.add.reduce`` over the neighbours (from 0, in order, nearest first),
  true division by ``k``, then ``inverse_checked``'s ``(x + shift) * half_range + lower``.

The kernel checks nothing the policy checked (shapes); it reports what it cannot finish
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

from latsim._pairwise_kernel import pairwise, scratch_depth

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
"""The candidates could hide a tie at the ``k``-th place: rank every row (the query is
written)."""


def _array(ndim: int, dtype: types.Type = types.float64, *, readonly: bool = False) -> types.Array:
    return types.Array(dtype, ndim, "C", readonly=readonly)


def _signature(vector_readonly: bool) -> Signature:
    return types.int64(
        _array(1, readonly=vector_readonly),  # vector (n,)
        _array(2),  # embedding (4, n): lower, scale, shift, weight
        _array(1),  # seen block (block_stop - block_start,)
        _array(1),  # base (N,)
        _array(2, readonly=True),  # rest_t (n_rest, N): the rows' other columns, transposed
        _array(2, readonly=True),  # embedded (N, n)
        _array(3, readonly=True),  # normalised actions (N, Tp, d)
        _array(2),  # action inverse (3, d): shift, half range, lower
        _array(1, types.int64),  # ints: block_start, block_stop, k, candidates
        _array(1),  # floats: block |q|^2, max |e|, tolerance factor, tolerance floor
        _array(1),  # out: the embedded query (n,)
        _array(1, types.int64),  # out: the neighbours (k,), nearest first
        _array(2),  # out: the de-normalised mean chunk (Tp, d)
    )


@njit([_signature(True), _signature(False)], cache=True)
def predict_repeated_block(  # pragma: no cover - compiled
    vector: Floats,
    embedding: Floats,
    seen: Floats,
    base: Floats,
    rest_t: Floats,
    embedded: Floats,
    actions: Floats,
    inverse: Floats,
    ints: Ints,
    floats: Floats,
    query: Floats,
    chosen: Ints,
    out: Floats,
) -> int:
    """One query of the repeated-block search (module docstring); returns a status."""
    n = vector.shape[0]
    block_start = ints[0]
    block_stop = ints[1]
    k = ints[2]
    m = ints[3]
    for j in range(n):
        x = vector[j]
        if not math.isfinite(x):
            return NOT_FINITE
        query[j] = ((x - embedding[0, j]) * embedding[1, j] - embedding[2, j]) * embedding[3, j]
    for j in range(block_start, block_stop):
        if query[j] != seen[j - block_start]:
            return NEW_BLOCK
    n_rest = rest_t.shape[0]
    query_rest = np.empty(n_rest)
    c = 0
    for j in range(n):
        if j < block_start or j >= block_stop:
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
    # the rule's distances of the candidates, ordered by (distance, index)
    squares = np.empty(n)
    depth = scratch_depth(n)
    stack = np.empty((depth, 3), np.int64)
    partial = np.empty(depth)
    squared = np.empty(m)
    for c in range(m):
        row = rows[c]
        for j in range(n):
            d = embedded[row, j] - query[j]
            squares[j] = d * d
        s = 0.0 + pairwise(squares, n, stack, partial)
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
