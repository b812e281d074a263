"""TraceRecorder.to_frame built by column: the table pandas.concat builds, bit for bit."""

from __future__ import annotations

from enum import StrEnum
from typing import Any

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from latsim.errors import DataError
from latsim.trace import TraceRecorder


class Tag(StrEnum):
    A = "a"
    B = "b-tag"


def _reference(recorder: TraceRecorder) -> pd.DataFrame:
    """The table as TraceRecorder built it before issue 14: a DataFrame per stream, concat."""
    parts = []
    for name in recorder.streams():
        part = recorder.frame(name)
        part.insert(0, "stream", name)
        parts.append(part)
    table = pd.concat(parts, ignore_index=True, sort=False)
    return table.sort_values("t", kind="stable", ignore_index=True)


def _same(recorder: TraceRecorder) -> None:
    new, old = recorder.to_frame(), _reference(recorder)
    pd.testing.assert_frame_equal(new, old, check_exact=True)
    for column in new.columns:  # object columns: the same Python objects (bool, not np.bool_)
        if new[column].dtype == object:
            assert [type(v) for v in new[column]] == [type(v) for v in old[column]]


FLOATS = st.floats(allow_nan=True, allow_infinity=True)
VALUES: dict[str, st.SearchStrategy[Any]] = {
    "float": FLOATS,
    "np.float64": FLOATS.map(np.float64),
    "int": st.integers(-(2**70), 2**70),
    "small int": st.integers(-5, 5),
    "np.int64": st.integers(-5, 5).map(np.int64),
    "bool": st.booleans(),
    "np.bool_": st.booleans().map(np.bool_),
    "str": st.text(max_size=4),
    "StrEnum": st.sampled_from(list(Tag)),
    "None or float": st.one_of(st.none(), FLOATS),
    "float32": st.floats(width=32).map(np.float32),
    "mixed": st.one_of(st.booleans(), st.integers(-3, 3), FLOATS),
}
COLUMNS = ["x", "y", "phase", "seated", "index"]


@st.composite
def recorders(draw: st.DrawFn) -> TraceRecorder:
    recorder = TraceRecorder()
    for stream in draw(st.lists(st.sampled_from(["a", "b", "c", "d"]), unique=True, max_size=4)):
        columns = tuple(draw(st.lists(st.sampled_from(COLUMNS), unique=True, max_size=4)))
        kinds = [draw(st.sampled_from(sorted(VALUES))) for _ in columns]
        write = recorder.writer(stream, columns)
        for _ in range(draw(st.integers(1, 6))):
            t = draw(st.sampled_from([0.0, -0.0, 0.004, 0.012, 1.5, 1e-9]))
            write((t, *(draw(VALUES[kind]) for kind in kinds)))
    return recorder


@settings(max_examples=300, deadline=None)
@given(recorders())
def test_the_table_is_concats(recorder: TraceRecorder) -> None:
    if not recorder.streams():
        assert list(recorder.to_frame().columns) == ["stream", "t"]
        return
    _same(recorder)


def test_a_cells_streams_give_concats_table() -> None:
    recorder = TraceRecorder()
    feedback = recorder.writer("feedback", ("x", "phase", "seated"))
    command = recorder.writer("command", ("x", "hold", "reason", "in_flight"))
    for k in range(50):
        t = 0.012 * k
        feedback((t, 0.1 * k, "free" if k < 20 else "contact", k > 40))
        command((t, np.nan if k < 3 else 0.2, k < 3, Tag.A if k % 2 else Tag.B, k % 3 == 0))
    recorder.extend("frame", ("index", "t_receive"), [[0.01, 0.03], [0, 2], [0.09, 0.11]])
    _same(recorder)
    assert recorder.to_frame()["index"].dtype == np.float64  # ints with missing rows
    assert recorder._union_by_column(recorder.streams()) is not None  # not concat's


def test_extend_appends_rows_given_by_column() -> None:
    by_column, by_row = TraceRecorder(), TraceRecorder()
    by_column.extend("wrench", ("fx", "saturated"), [[0.0, 0.5], [1.0, 2.0], [False, True]])
    write = by_row.writer("wrench", ("fx", "saturated"))
    write((0.0, 1.0, False))
    write((0.5, 2.0, True))
    pd.testing.assert_frame_equal(by_column.to_frame(), by_row.to_frame(), check_exact=True)
    with pytest.raises(DataError, match=r"one sequence per column \['fx'\], all of one length"):
        by_column.extend("other", ("fx",), [[0.0, 1.0], [1.0]])
    with pytest.raises(DataError, match=r"expected columns \['fx', 'saturated'\], got \['fx'\]"):
        by_column.extend("wrench", ("fx",), [[0.0], [1.0]])
