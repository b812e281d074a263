"""The k-NN policy's per-query path without repeated checks (issue 14): the normalisers'
checked forms and ``ActionChunk.of_checked`` give the numbers of the checked originals."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from latsim.chunk import ActionChunk
from latsim.errors import InvalidChunkError
from latsim.policy import Observation
from latsim.policy.normalization import QuantileNormalizer

finite = st.floats(min_value=-1e6, max_value=1e6)


@settings(max_examples=200, deadline=None)
@given(
    hnp.arrays(np.float64, st.tuples(st.integers(5, 40), st.integers(1, 6)), elements=finite),
    st.data(),
)
def test_checked_forms_are_transform_and_inverse_bit_for_bit(
    data: np.ndarray, draw: st.DataObject
) -> None:
    normalizer = QuantileNormalizer.fit(data)
    shape = draw.draw(st.sampled_from([(data.shape[1],), (3, data.shape[1])]))
    values = draw.draw(hnp.arrays(np.float64, shape, elements=finite))
    assert normalizer.transform_checked(values).tobytes() == normalizer.transform(values).tobytes()
    assert normalizer.inverse_checked(values).tobytes() == normalizer.inverse(values).tobytes()


@settings(max_examples=200, deadline=None)
@given(
    st.integers(1, 9).flatmap(
        lambda d: st.tuples(
            hnp.arrays(np.float64, (d,), elements=finite),
            hnp.arrays(np.float64, st.tuples(st.integers(1, 5), st.just(d)), elements=finite),
        )
    ),
    st.floats(min_value=0.0, max_value=10.0),
)
def test_of_checked_builds_the_constructor_s_chunk(
    parts: tuple[np.ndarray, np.ndarray], t_obs: float
) -> None:
    anchor, actions = parts
    observed = Observation(t_obs, np.zeros(3), anchor)
    slow = ActionChunk(t_obs, 0.1, observed.anchor, actions)
    fast = ActionChunk.of_checked(t_obs, 0.1, observed.anchor, actions.copy())
    for name in ("anchor", "actions", "targets"):
        a, b = getattr(fast, name), getattr(slow, name)
        assert a.tobytes() == b.tobytes()
        assert a.shape == b.shape
        assert not a.flags.writeable
    assert (fast.t_obs, fast.dt, fast.horizon, fast.dim) == (
        slow.t_obs,
        slow.dt,
        slow.horizon,
        slow.dim,
    )


def test_of_checked_copies_a_writable_anchor_and_refuses_non_finite_actions() -> None:
    anchor = np.zeros(2)
    chunk = ActionChunk.of_checked(0.0, 0.1, anchor, np.ones((2, 2)))
    anchor[0] = 5.0
    assert chunk.anchor[0] == 0.0
    with pytest.raises(InvalidChunkError, match="must be finite"):
        ActionChunk.of_checked(0.0, 0.1, np.zeros(2), np.array([[np.nan, 0.0]]))
