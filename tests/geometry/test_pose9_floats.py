"""``project_pose9_floats`` (the executors' per-command projection, issue 14, with
Gram-Schmidt inlined) returns the bits of ``project_pose9`` as it was before, on
``gram_schmidt_columns``, and raises its errors, word for word."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from latsim.errors import DataError
from latsim.geometry import project_pose9, project_pose9_floats
from latsim.geometry.rotation6d import gram_schmidt_columns


def _reference(p9: np.ndarray) -> np.ndarray:
    """``project_pose9`` before issue 14 (verbatim but for the shape check)."""
    x = p9.tolist()
    if len(x) != 9:
        raise DataError(f"9D pose must have shape (9,), got shape ({len(x)},)")
    px, py, pz = x[0], x[1], x[2]
    if not (np.isfinite(px) and np.isfinite(py) and np.isfinite(pz)):
        raise DataError(f"9D pose position must be finite, got {[px, py, pz]}")
    b1, b2 = gram_schmidt_columns((x[3], x[4], x[5]), (x[6], x[7], x[8]))
    return np.array((px, py, pz, *b1, *b2), dtype=np.float64)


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
def test_floats_form_is_the_former_project_pose9_bit_for_bit(x: list[float]) -> None:
    expected = _outcome(_reference, np.array(x))
    assert _outcome(project_pose9_floats, x) == expected
    assert _outcome(project_pose9, np.array(x)) == expected


def test_floats_form_is_the_former_project_pose9_on_random_poses() -> None:
    rng = np.random.default_rng(14)
    for x in rng.normal(size=(2000, 9)):
        assert _outcome(project_pose9_floats, x.tolist()) == _outcome(_reference, x)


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
