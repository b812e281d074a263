"""grid_times includes an end that lies on the grid, from any start (issue 9, finding 16:
the only end-inclusion test started at 0)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from latsim.sensing import grid_times


def test_hand_examples_with_non_zero_starts() -> None:
    times = grid_times(0.3, 0.7, 0.1)
    np.testing.assert_allclose(times, [0.3, 0.4, 0.5, 0.6, 0.7], rtol=0.0, atol=1e-15)
    assert times[-1] == 0.7
    assert len(grid_times(2.0, 2.0, 0.1)) == 1
    assert grid_times(-0.5, 0.25, 0.25).tolist() == [-0.5, -0.25, 0.0, 0.25]


@given(
    st.floats(min_value=-1e3, max_value=1e3),
    st.floats(min_value=1e-3, max_value=10.0),
    st.integers(min_value=0, max_value=10_000),
)
def test_an_end_on_the_grid_is_included_and_nothing_beyond_it(
    start: float, dt: float, n: int
) -> None:
    end = start + dt * n  # exactly the grid's own t_n
    times = grid_times(start, end, dt)
    assert len(times) == n + 1
    assert times[0] == start
    assert times[-1] == end
    # the end one ulp short of t_n: t_n lies beyond it and is left out
    assert len(grid_times(start, math.nextafter(end, -math.inf), dt)) == n
    # one ulp past t_n: t_{n+1} is still far beyond
    assert len(grid_times(start, math.nextafter(end, math.inf), dt)) == n + 1
