"""``project_pose9_floats`` (the executors' per-command projection, issue 14) returns the
bits of ``project_pose9`` and raises its errors, word for word."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from latsim.errors import DataError
from latsim.geometry import project_pose9, project_pose9_floats

entries = st.floats(min_value=-3.0, max_value=3.0) | st.sampled_from(
    [0.0, -0.0, 1e-12, 1e300, float("inf"), float("nan")]
)


def _outcome(f: object, x: object) -> tuple[str, object]:
    try:
        out = f(x)  # type: ignore[operator]
    except DataError as exc:
        return "error", str(exc)
    return "value", np.asarray(out, dtype=np.float64).tobytes()


@settings(max_examples=1000, deadline=None)
@given(st.lists(entries, min_size=9, max_size=9))
def test_floats_form_is_project_pose9_bit_for_bit(x: list[float]) -> None:
    assert _outcome(project_pose9_floats, x) == _outcome(project_pose9, np.array(x))


def test_floats_form_refuses_another_length_like_project_pose9() -> None:
    x = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0]
    with pytest.raises(DataError) as fast:
        project_pose9_floats(x)
    with pytest.raises(DataError) as slow:
        project_pose9(np.array(x))
    assert str(fast.value) == str(slow.value)


def test_floats_form_returns_a_new_list() -> None:
    x = [0.1, 0.2, 0.3, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0]
    out = project_pose9_floats(x)
    assert out == x
    assert out is not x
