"""StreamBuffer: queries against brute force, ordering, retention, growth."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, precondition, rule

from latsim.errors import DataError, TimeWentBackwards
from latsim.sensing import LazyFrame, Measurement, StreamBuffer
from latsim.sensing.stream_buffer import check_stream_times

increments = st.floats(min_value=1e-3, max_value=1.0, allow_nan=False)
values = st.floats(min_value=-100.0, max_value=100.0, allow_nan=False)


@st.composite
def streams(draw: st.DrawFn) -> tuple[list[float], list[list[float]]]:
    steps = draw(st.lists(increments, min_size=1, max_size=40))
    start = draw(st.floats(min_value=-10.0, max_value=10.0))
    times = list(np.cumsum([start, *steps[1:]]))
    vals = [draw(st.lists(values, min_size=2, max_size=2)) for _ in times]
    return [float(t) for t in times], vals


def brute_latest(times: list[float], t: float) -> int:
    candidates = [i for i, ti in enumerate(times) if ti <= t]
    return max(candidates) if candidates else -1


def brute_interpolate(times: list[float], vals: list[list[float]], t: float) -> np.ndarray:
    for i in range(len(times) - 1):
        if times[i] <= t <= times[i + 1]:
            w = (t - times[i]) / (times[i + 1] - times[i])
            return (1 - w) * np.array(vals[i]) + w * np.array(vals[i + 1])
    assert t == times[-1]
    return np.array(vals[-1])


def fill(times: list[float], vals: list[list[float]], capacity: int = 1) -> StreamBuffer:
    buffer = StreamBuffer("s", 2, capacity=capacity)
    for t, v in zip(times, vals, strict=True):
        buffer.append_sample(t, t + 0.01, v)
    return buffer


@given(streams(), st.lists(st.floats(min_value=-12.0, max_value=60.0), max_size=20))
def test_latest_at_or_before_matches_brute_force(
    stream: tuple[list[float], list[list[float]]], queries: list[float]
) -> None:
    times, vals = stream
    buffer = fill(times, vals)
    for q in [*queries, *times]:
        i = brute_latest(times, q)
        m = buffer.latest_at_or_before(q)
        if i < 0:
            assert m is None
        else:
            assert m is not None
            assert m.t_capture == times[i]
            assert m.value.tolist() == vals[i]
            assert m.t_receive == times[i] + 0.01
    assert buffer.positions_at_or_before(queries).tolist() == [
        brute_latest(times, q) for q in queries
    ]


@given(streams(), st.lists(st.floats(min_value=0.0, max_value=1.0), max_size=20))
def test_interpolate_matches_brute_force(
    stream: tuple[list[float], list[list[float]]], fractions: list[float]
) -> None:
    times, vals = stream
    buffer = fill(times, vals)
    # t0 + 1.0 * (tN - t0) can round to one ulp past tN: keep the queries inside the range
    inside = [min(times[0] + f * (times[-1] - times[0]), times[-1]) for f in fractions]
    queries = inside + times
    expected = np.array([brute_interpolate(times, vals, q) for q in queries])
    scalar = np.array([buffer.interpolate(q) for q in queries])
    np.testing.assert_allclose(scalar, expected, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(buffer.interpolate_many(queries), expected, rtol=1e-12, atol=1e-9)
    # at a sample's own time the sample comes back exactly
    for t, v in zip(times, vals, strict=True):
        assert buffer.interpolate(t).tolist() == v
    assert buffer.interpolate_many(times).tolist() == vals


def test_interpolate_hand_example_and_range() -> None:
    buffer = StreamBuffer("pose", 1)
    buffer.append_sample(1.0, 1.0, [10.0])
    buffer.append_sample(3.0, 3.5, [20.0])
    assert buffer.interpolate(1.5).tolist() == [12.5]
    assert buffer.interpolate_many([1.0, 2.0, 3.0]).tolist() == [[10.0], [15.0], [20.0]]
    with pytest.raises(DataError, match="no extrapolation"):
        buffer.interpolate(3.0001)
    with pytest.raises(DataError, match="no extrapolation"):
        buffer.interpolate_many([0.5, 2.0])
    assert buffer.interpolate(0.0, clamp=True).tolist() == [10.0]
    assert buffer.interpolate_many([0.0, 9.0], clamp=True).tolist() == [[10.0], [20.0]]


def test_out_of_order_and_duplicate_capture_times_are_rejected() -> None:
    buffer = StreamBuffer("wrench", 6)
    buffer.append_sample(1.0, 1.1, np.zeros(6))
    with pytest.raises(TimeWentBackwards, match="increase strictly"):
        buffer.append_sample(0.5, 1.2, np.zeros(6))
    with pytest.raises(TimeWentBackwards):
        buffer.append_sample(1.0, 1.2, np.zeros(6))
    assert len(buffer) == 1


def test_time_arrays_are_checked_with_the_row_that_is_wrong() -> None:
    t = np.array([0.0, 1.0, 1.0])
    with pytest.raises(
        TimeWentBackwards, match=r"got t_capture\[2\]=1\.0 after t_capture\[1\]=1\.0"
    ):
        check_stream_times("pose", t, t)
    with pytest.raises(DataError, match="'pose': capture times must increase strictly") as info:
        check_stream_times("pose", t, t, out_of_order=DataError)
    assert not isinstance(info.value, TimeWentBackwards)
    t = np.array([0.0, 1.0, 2.0])
    with pytest.raises(DataError, match=r"row 1 has t_receive=0\.5 < t_capture=1\.0"):
        check_stream_times("pose", t, np.array([0.0, 0.5, 2.0]))
    with pytest.raises(DataError, match="expected finite capture and receive times"):
        check_stream_times("pose", t, np.array([0.0, np.inf, 2.0]))
    check_stream_times("pose", t, t + 0.01)
    with pytest.raises(TimeWentBackwards, match=r"t_capture\[1\]=0\.5 after"):
        StreamBuffer.from_arrays("pose", [1.0, 0.5], [[0.0], [0.0]])


def test_bad_values_are_rejected() -> None:
    buffer = StreamBuffer("wrench", 6)
    with pytest.raises(DataError, match=r"shape \(6,\)"):
        buffer.append_sample(0.0, 0.0, np.zeros(5))
    with pytest.raises(DataError, match="finite"):
        buffer.append_sample(0.0, 0.0, [0, 0, math.nan, 0, 0, 0])
    with pytest.raises(DataError, match="t_receive"):
        buffer.append_sample(1.0, 0.5, np.zeros(6))
    with pytest.raises(DataError, match="stream"):
        buffer.append(Measurement("pose", 0.0, 0.0, np.zeros(6)))
    assert len(buffer) == 0


def test_frame_stream_holds_images_and_refuses_interpolation() -> None:
    buffer = StreamBuffer("camera")
    frames = [np.full((4, 5, 3), k, dtype=np.uint8) for k in range(3)]
    for k, frame in enumerate(frames):
        buffer.append(Measurement("camera", k / 60, k / 60 + 0.082, frame))
    frames[1][:] = 99  # the buffer holds its own copy
    m = buffer.latest_at_or_before(1.5 / 60)
    assert m is not None
    assert m.value.dtype == np.uint8
    assert int(m.value[0, 0, 0]) == 1
    with pytest.raises(ValueError, match="read-only"):
        m.value[0, 0, 0] = 3
    with pytest.raises(DataError, match="vector stream"):
        buffer.interpolate(0.01)


def test_a_frame_stream_holds_lazy_frames_made_once_on_first_use() -> None:
    made: list[int] = []

    def make(k: int) -> np.ndarray:
        made.append(k)
        return np.full((4, 5), k, dtype=np.uint8)

    buffer = StreamBuffer("camera", keep_last=4)
    for k in range(6):
        buffer.append(LazyFrame("camera", k / 60, k / 60 + 0.082, lambda k=k: make(k)))
    assert made == []  # appending and querying make nothing
    frame = buffer.latest_at_or_before(2.5 / 60)
    assert isinstance(frame, LazyFrame)
    assert not frame.made
    assert made == []
    assert int(frame.value[0, 0]) == 2
    assert frame.value is frame.value  # made once
    assert made == [2]
    assert frame.made
    with pytest.raises(ValueError, match="read-only"):
        frame.value[0, 0] = 3
    assert buffer.latest() is buffer.measurement(-1)
    assert buffer.discarded == 2
    with pytest.raises(DataError, match="vector stream"):
        StreamBuffer("pose", 3).append(LazyFrame("pose", 0.0, 0.0, lambda: np.zeros(3)))
    with pytest.raises(TimeWentBackwards):
        buffer.append(LazyFrame("camera", 0.05, 0.1, lambda: np.zeros((4, 5), np.uint8)))


def test_a_lazy_frame_checks_its_times_and_its_image() -> None:
    with pytest.raises(DataError, match="received at or after its capture"):
        LazyFrame("camera", 1.0, 0.5, lambda: np.zeros(1))
    with pytest.raises(DataError, match="finite times"):
        LazyFrame("camera", float("nan"), 0.5, lambda: np.zeros(1))
    with pytest.raises(DataError, match="numeric, non-empty image"):
        _ = LazyFrame("camera", 0.0, 0.1, lambda: np.array([object()])).value


@settings(max_examples=60, deadline=None)
@given(
    batches=st.lists(st.integers(min_value=0, max_value=9), min_size=1, max_size=12),
    keep=st.one_of(st.none(), st.integers(min_value=1, max_value=7)),
    capacity=st.integers(min_value=1, max_value=5),
    arrays=st.booleans(),
)
def test_extend_is_append_sample_row_by_row(
    batches: list[int], keep: int | None, capacity: int, arrays: bool
) -> None:
    # lists of floats take extend's plain-Python checks, arrays numpy's: the same result
    bulk = StreamBuffer("s", 2, keep_last=keep, capacity=capacity)
    one = StreamBuffer("s", 2, keep_last=keep, capacity=capacity)
    k = 0
    for n in batches:
        t = [0.012 * (k + i) for i in range(n)]
        r = [x + 0.008 for x in t]
        v = [[0.1 * (k + i), -1.0 * (k + i)] for i in range(n)]
        if arrays:
            bulk.extend(np.array(t), np.array(r), np.array(v).reshape(n, 2))
        else:
            bulk.extend(t, r, v)
        for row in zip(t, r, v, strict=True):
            one.append_sample(*row)
        k += n
        assert bulk.times.tolist() == one.times.tolist()
        assert bulk.receive_times.tolist() == one.receive_times.tolist()
        assert bulk.values.tolist() == one.values.tolist()
        assert bulk.discarded == one.discarded


def test_extend_appends_nothing_when_a_row_is_wrong() -> None:
    buffer = StreamBuffer("s", 1)
    buffer.extend([0.0, 1.0], [0.0, 1.0], [[0.0], [1.0]])
    for t, r, v, error, message in [
        ([2.0, 2.0], [2.0, 2.0], [[0.0], [0.0]], TimeWentBackwards, "increase strictly"),
        ([0.5, 3.0], [0.5, 3.0], [[0.0], [0.0]], TimeWentBackwards, "after 1.0"),
        ([2.0, 3.0], [2.0, 2.5], [[0.0], [0.0]], DataError, "t_receive >= t_capture"),
        ([2.0, 3.0], [2.0, 3.0], [[0.0], [math.inf]], DataError, "finite values"),
        ([2.0, 3.0], [2.0, 3.0], [[0.0, 1.0], [0.0, 1.0]], DataError, r"values \(n, 1\)"),
    ]:
        with pytest.raises(error, match=message):
            buffer.extend(t, r, v)
        assert buffer.times.tolist() == [0.0, 1.0]
    buffer.extend([2.0, 3.0], [2, 3], [[1], [2]])  # ints: checked by numpy, appended
    assert buffer.values[-2:].tolist() == [[1.0], [2.0]]
    with pytest.raises(DataError, match="append frames one by one"):
        StreamBuffer("camera").extend([0.0], [0.0], [[0.0]])


def test_growth_keeps_every_sample() -> None:
    buffer = StreamBuffer("pose", 3, capacity=2)
    for k in range(10_000):
        buffer.append_sample(k * 0.012, k * 0.012, [k, -k, 2 * k])
    assert len(buffer) == 10_000
    assert buffer.values[-1].tolist() == [9999, -9999, 19998]
    np.testing.assert_allclose(buffer.interpolate(0.018), [1.5, -1.5, 3.0], rtol=1e-12)


def test_keep_last_discards_old_samples_and_says_so() -> None:
    buffer = StreamBuffer("camera", 1, keep_last=3, capacity=2)
    for k in range(10):
        buffer.append_sample(float(k), float(k), [k])
    assert buffer.times.tolist() == [7.0, 8.0, 9.0]
    assert buffer.discarded == 7
    m = buffer.latest_at_or_before(8.5)
    assert m is not None
    assert m.t_capture == 8.0
    with pytest.raises(DataError, match="discarded"):
        buffer.latest_at_or_before(6.5)
    with pytest.raises(DataError, match="discarded"):
        buffer.interpolate(6.5, clamp=True)


class BufferModel(RuleBasedStateMachine):
    """Appends and queries in any order, with retention, against a plain list."""

    @initialize(keep=st.one_of(st.none(), st.integers(min_value=1, max_value=6)))
    def start(self, keep: int | None) -> None:
        self.keep = keep
        self.buffer = StreamBuffer("s", 1, keep_last=keep, capacity=1)
        self.model: list[tuple[float, float]] = []
        self.now = 0.0

    @rule(step=increments, value=values)
    def append(self, step: float, value: float) -> None:
        self.now += step
        self.buffer.append_sample(self.now, self.now, [value])
        self.model.append((self.now, value))

    @rule(back=st.floats(min_value=0.0, max_value=5.0))
    def append_in_the_past(self, back: float) -> None:
        if not self.model:
            return
        with pytest.raises(TimeWentBackwards):
            self.buffer.append_sample(self.now - back, self.now, [0.0])

    @precondition(lambda self: bool(self.model))
    @rule(offset=st.floats(min_value=-2.0, max_value=2.0))
    def query_latest(self, offset: float) -> None:
        t = self.now + offset
        retained = self.model if self.keep is None else self.model[-self.keep :]
        candidates = [(ti, v) for ti, v in retained if ti <= t]
        if len(retained) < len(self.model) and t < retained[0][0]:
            with pytest.raises(DataError):
                self.buffer.latest_at_or_before(t)
            return
        m = self.buffer.latest_at_or_before(t)
        if not candidates:
            assert m is None
        else:
            assert m is not None
            assert (m.t_capture, float(m.value[0])) == candidates[-1]

    @invariant()
    def retained_window(self) -> None:
        retained = self.model if self.keep is None else self.model[-self.keep :]
        assert self.buffer.times.tolist() == [t for t, _ in retained]
        assert self.buffer.values[:, 0].tolist() == [v for _, v in retained]


TestBufferModel = BufferModel.TestCase
TestBufferModel.settings = settings(max_examples=60, stateful_step_count=40, deadline=None)


def _plain_rows_ok_reference(
    buffer: StreamBuffer, t: list[Any], r: list[Any], v: list[Any]
) -> bool:
    """extend's plain-Python row check as a loop per row (before issue 14)."""
    n, dim, isfinite = len(t), buffer.dim, math.isfinite
    if n > StreamBuffer._PLAIN_ROWS or len(r) != n or len(v) != n:
        return False
    last = buffer._last_time
    try:
        for i in range(n):
            tc, tr, row = t[i], r[i], v[i]
            if not (tc > last and tr >= tc and isfinite(tr) and isfinite(tc)):
                return False
            if len(row) != dim or not isfinite(sum(row)):
                return False
            last = tc
    except TypeError:
        return False
    return True


_NUMBER = st.one_of(
    st.floats(-2.0, 2.0),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e308, 0.0, -0.0]),
    st.integers(-2, 2),
)


@settings(max_examples=300, deadline=None)
@given(
    times=st.lists(st.floats(-2.0, 2.0), max_size=5, unique=True).map(sorted),
    delays=st.lists(st.floats(0.0, 1.0), min_size=5, max_size=5),
    values=st.lists(st.tuples(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0)), min_size=5, max_size=5),
    last=st.sampled_from([-math.inf, -1.0, 0.0]),
    row=st.integers(0, 4),
    change=st.sampled_from(["none", "t", "r", "v", "v-row", "swap"]),
    bad=_NUMBER,
)
def test_the_plain_row_check_is_the_per_row_loop(
    times: list[float],
    delays: list[float],
    values: list[tuple[float, float]],
    last: float,
    row: int,
    change: str,
    bad: Any,
) -> None:
    buffer = StreamBuffer("s", 2)
    buffer._last_time = last
    n = len(times)
    t: list[Any] = list(times)
    r: list[Any] = [x + d for x, d in zip(times, delays, strict=False)]
    v: list[Any] = [list(p) for p in values[:n]]
    if n:  # one value (or row) changed: anything the check must catch, or must not
        i = row % n
        if change == "t":
            t[i] = bad
        elif change == "r":
            r[i] = bad
        elif change == "v":
            v[i][1] = bad
        elif change == "v-row":
            v[i] = [bad] if isinstance(bad, int) else "ab"
        elif change == "swap" and n > 1:
            t[0], t[-1] = t[-1], t[0]
    assert buffer._plain_rows_ok(t, r, v) == _plain_rows_ok_reference(buffer, t, r, v)
