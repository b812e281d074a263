"""The online estimator's compiled cost kernel against the numpy code it replaced (issue 14):
every cell's cost bit for bit, on random windows, grids and command histories (repeated
command times, windows past either end of the commands, long windows whose sums split
into several pairwise blocks)."""

from __future__ import annotations

from typing import Any

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from latsim.calibration import _online_kernel
from latsim.calibration.online import (
    _Decays,
    _fill_cost,
    _fill_cost_numpy,
    _median,
    _summary,
    _summary_numpy,
)


def _window(
    seed: int, n_cmd: int, n_fb: int, n_tau: int, n_lag: int, repeats: bool
) -> tuple[Any, ...]:
    rng = np.random.default_rng(seed)
    ct = np.sort(rng.uniform(0.0, 3.0, n_cmd))
    if repeats:
        ct[rng.integers(0, n_cmd, max(n_cmd // 4, 1))] = ct[n_cmd // 2]
        ct.sort()
    scale = float(rng.choice([1e-3, 1.0, 1e3]))
    filtered = rng.normal(size=(n_tau, n_cmd, 3)) * scale
    tk = np.sort(rng.uniform(0.5, 3.5, n_fb))
    xk = rng.normal(size=(n_fb, 3)) * scale
    taus = np.arange(n_tau) * 0.02
    lags = np.arange(n_lag) * 0.004
    dead = lags[None, :] - taus[:, None]
    cells = rng.random(dead.shape) < 0.6
    return ct, filtered, tk, xk, taus, dead, cells


@settings(max_examples=150, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.integers(2, 400),
    st.integers(1, 700),
    st.integers(1, 27),
    st.integers(1, 160),
    st.booleans(),
)
def test_kernel_costs_are_the_numpy_costs_bit_for_bit(
    seed: int, n_cmd: int, n_fb: int, n_tau: int, n_lag: int, repeats: bool
) -> None:
    ct, filtered, tk, xk, taus, dead, cells = _window(seed, n_cmd, n_fb, n_tau, n_lag, repeats)
    # the commands as the estimator keeps them: rows lo:hi of longer arrays
    lo = seed % 7
    ring_t = np.concatenate([np.full(lo, -1.0), ct, np.full(3, 9.0)])
    ring_f = np.concatenate([np.zeros((n_tau, lo, 3)), filtered, np.ones((n_tau, 3, 3))], axis=1)
    fast = np.full(dead.shape, np.inf)
    slow = fast.copy()
    # in two calls sharing the decays, as the fit's coarse and fine passes
    first = cells & (np.arange(n_lag)[None, :] % 3 == 0)
    decays = _Decays(tk, n_tau)
    for part in (first, cells & ~first):
        _fill_cost(fast, part, ring_t, ring_f, lo, lo + n_cmd, tk, xk, taus, dead, decays)
    _fill_cost_numpy(slow, cells, ct, filtered, tk, xk, taus, dead)
    assert fast.tobytes() == slow.tobytes()


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(0, 5000))
def test_pairwise_sum_is_numpys(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    a = rng.normal(size=n) * 10.0 ** rng.uniform(-8, 8, n)
    stack = np.empty((16, 3), np.int64)
    partial = np.empty(16)
    got = 0.0 + _online_kernel._pairwise(a, n, stack, partial)
    assert got.hex() == float(np.add.reduce(a)).hex()


def test_pairwise_sum_keeps_numpys_order_on_a_cancelling_run() -> None:
    # a run whose sum depends on the order: numpy's blocks of 8 accumulators, halves at
    # multiples of 8, give one answer; a sequential sum another
    a = np.tile([1e16, 1.0, -1e16, 1.0, 3.0, -3.0, 0.5, 0.25], 40)
    stack = np.empty((16, 3), np.int64)
    partial = np.empty(16)
    got = _online_kernel._pairwise(a, a.size, stack, partial)
    assert got == float(np.add.reduce(a))
    assert got != float(sum(a.tolist()))


@settings(max_examples=300, deadline=None)
@given(
    st.lists(
        st.one_of(
            st.floats(allow_nan=False, allow_infinity=False),
            st.sampled_from([0.0, -0.0, 0.225, 0.3, -1e-300]),
        ),
        min_size=1,
        max_size=7,
    )
)
def test_median_is_numpys_bit_for_bit(values: list[float]) -> None:
    assert _median(values).hex() == float(np.median(np.array(values))).hex()


def test_median_of_a_nan_is_nan() -> None:
    assert np.isnan(_median([0.1, float("nan"), 0.2]))


@settings(max_examples=200, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.integers(2, 300),
    st.integers(1, 400),
    st.booleans(),
    st.sampled_from([0.0, 0.02, 0.3]),
    st.floats(-0.5, 4.0),
    st.sampled_from(["inside", "sample", "outside"]),
)
def test_summary_is_the_numpy_summary_bit_for_bit(
    seed: int, n_cmd: int, n_fb: int, repeats: bool, tau: float, dead: float, ends: str
) -> None:
    ct, filtered, tk, xk, _, _, _ = _window(seed, n_cmd, n_fb, 1, 1, repeats)
    rng = np.random.default_rng(seed + 1)
    cx = rng.normal(size=(n_cmd, 3)) * float(rng.choice([1e-3, 1.0]))
    if ends == "inside":
        start, stop = sorted(rng.uniform(ct[0], ct[-1], 2).tolist())
    elif ends == "sample":  # exactly on command times (numpy's exact branch)
        start, stop = float(ct[n_cmd // 3]), float(ct[-1])
    else:
        start, stop = float(ct[0] - 1.0), float(ct[-1] + 1.0)
    lo = seed % 5
    ring_t = np.concatenate([np.full(lo, -1.0), ct, np.full(2, 9.0)])
    ring_x = np.concatenate([np.zeros((lo, 3)), cx, np.ones((2, 3))])
    ring_f = np.concatenate([np.zeros((1, lo, 3)), filtered, np.ones((1, 2, 3))], axis=1)
    dead = max(dead, 0.0)  # as the fit passes it
    fast = _summary(ring_t, ring_f, ring_x, lo, lo + n_cmd, 0, tk, xk, tau, dead, start, stop)
    slow = _summary_numpy(ct, filtered[0], cx, tk, xk, tau, dead, start, stop)
    assert [v.hex() for v in fast] == [v.hex() for v in slow]
