"""The compiled pairwise sum is numpy's ``add.reduce`` of a contiguous run, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from latsim import _pairwise_kernel as kernel


def numba_sum(a: np.ndarray, n: int) -> float:
    depth = kernel.scratch_depth(max(n, 1))
    stack = np.empty((depth, 3), np.int64)
    partial = np.empty(depth)
    return 0.0 + kernel.pairwise(a, n, stack, partial)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_sum_of_every_length_up_to_700_is_numpys(seed: int) -> None:
    # Values of mixed signs over many magnitudes: the order of the additions shows in the
    # last bits, so only numpy's own tree gives its sums.
    rng = np.random.default_rng(seed)
    a = rng.normal(size=700) * 10.0 ** rng.uniform(-8, 8, size=700)
    rows = np.ascontiguousarray(np.broadcast_to(a, (3, 700)))
    for n in range(701):
        expected = a[:n].sum()
        got = numba_sum(a, n)
        assert np.float64(got).tobytes() == expected.tobytes(), n
        # a C array's row sums (the k-NN rule's distances) take the same path
        assert rows[:, :n].copy().sum(axis=1)[1].tobytes() == expected.tobytes(), n


def test_squares_of_615_differences_sum_as_the_knn_rule() -> None:
    rng = np.random.default_rng(7)
    embedded = rng.normal(size=(21, 615))
    query = rng.normal(size=615)
    expected = np.square(embedded - query).sum(axis=1)
    for row in range(21):
        squares = np.square(embedded[row] - query)
        assert np.float64(numba_sum(squares, 615)).tobytes() == expected[row].tobytes()


def test_an_empty_or_negative_zero_run_sums_to_numpys_zero() -> None:
    assert np.float64(numba_sum(np.zeros(0), 0)).tobytes() == np.zeros(0).sum().tobytes()
    zeros = np.full(5, -0.0)
    assert np.float64(numba_sum(zeros, 5)).tobytes() == zeros.sum().tobytes()


def test_the_planned_tree_of_every_length_up_to_700_sums_as_numpy() -> None:
    # The k-NN kernel walks numpy's tree from a plan made once per row length.
    rng = np.random.default_rng(11)
    a = rng.normal(size=700) * 10.0 ** rng.uniform(-8, 8, size=700)
    for n in range(701):
        plan = kernel.sum_plan(n)
        partial = np.empty(kernel.scratch_depth(max(n, 1)))
        got = 0.0 + kernel.planned_pairwise(a, plan, partial)
        assert np.float64(got).tobytes() == a[:n].sum().tobytes(), n
        leaves = plan[plan[:, 1] >= 0]
        # the leaves tile the run in order, none longer than numpy's block
        assert leaves[:, 1].sum() == n
        assert (leaves[:, 1] <= kernel.BLOCK).all()
        assert (np.cumsum(leaves[:, 1])[:-1] == leaves[1:, 0]).all()
