"""The executors' per-cycle path on Python floats (issue 14) computes, bit for bit, what the
array path computes: the buffer's float samples, the blend's fade, the workspace's float
clip, and, for every registered strategy, whole command sequences finished on floats
(float projection, clip, finiteness) against the same targets finished on arrays."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from latsim.chunk import ActionChunk
from latsim.errors import DataError
from latsim.execution import STRATEGIES, Command, ExecutorBase, Workspace
from latsim.execution.buffer import PointBuffer
from latsim.execution.switching import _fade
from latsim.geometry import project_pose9

values = st.floats(min_value=-2.0, max_value=2.0, allow_nan=False) | st.sampled_from([0.0, -0.0])


@st.composite
def buffers(draw: st.DrawFn) -> tuple[PointBuffer, list[float]]:
    dim = draw(st.sampled_from([1, 3, 9, 10]))
    n = draw(st.integers(min_value=1, max_value=8))
    steps = draw(st.lists(st.floats(min_value=1e-6, max_value=0.3), min_size=n, max_size=n))
    anchor_time = draw(st.floats(min_value=-1.0, max_value=1.0))
    first = anchor_time + draw(st.sampled_from([0.0, 1e-3]) | st.floats(0.0, 0.5))
    times = first + np.cumsum([0.0, *steps[1:]])
    rows = st.lists(values, min_size=dim, max_size=dim)
    targets = np.array(draw(st.lists(rows, min_size=n, max_size=n)))
    anchor = np.array(draw(rows))
    probes = draw(st.lists(st.floats(anchor_time - 0.5, float(times[-1]) + 0.5), max_size=12))
    return PointBuffer(times, targets, anchor_time, anchor), probes


@settings(max_examples=300, deadline=None)
@given(buffers(), st.integers(min_value=0, max_value=3))
def test_sample_values_is_sample_bit_for_bit(
    case: tuple[PointBuffer, list[float]], lo: int
) -> None:
    buffer, probes = case
    lo = min(lo, len(buffer) - 1)
    for t in [*probes, buffer.first_time, buffer.last_time, buffer.anchor_time]:
        array, right = buffer.sample(t, lo)
        floats, right_floats = buffer.sample_values(t, lo)
        assert right_floats == right
        assert np.array(floats, dtype=np.float64).tobytes() == np.asarray(array).tobytes()


@settings(max_examples=500, deadline=None)
@given(
    st.lists(values, min_size=3, max_size=3),
    st.lists(values, min_size=3, max_size=3),
    st.lists(values, min_size=3, max_size=9),
)
def test_clip_floats_is_contains_and_clip_bit_for_bit(
    a: list[float], b: list[float], target: list[float]
) -> None:
    # signed zeros included: numpy's clip picks between 0.0 and -0.0 by > and <
    box = Workspace(np.minimum(a, b), np.maximum(a, b))
    clipped = box.clip_floats(target)
    assert (clipped is None) == box.contains(target)
    if clipped is not None:
        expected = box.clip(np.array(target, dtype=np.float64))
        assert np.array(clipped, dtype=np.float64).tobytes() == expected.tobytes()


def test_clip_floats_keeps_numpy_s_choice_between_signed_zeros() -> None:
    box = Workspace(np.array([0.0, -1.0, -1.0]), np.array([1.0, -0.0, 1.0]))
    # x = -0.0 is inside [0, 1] (-0.0 >= 0.0) but y = 2 is outside: all are clipped
    clipped = box.clip_floats([-0.0, 2.0, 0.5])
    assert clipped is not None
    expected = box.clip(np.array([-0.0, 2.0, 0.5]))
    assert [math.copysign(1.0, v) for v in clipped] == [math.copysign(1.0, v) for v in expected]
    assert np.array(clipped).tobytes() == expected.tobytes()


def _array_path(executor: ExecutorBase) -> ExecutorBase:
    """The same executor with its targets handed to :meth:`command` as arrays (the path a
    subclass returning arrays takes), its projection called on arrays."""
    cls = type(executor)
    next_of = cls._next

    def _next(self: Any, now: float) -> Any:
        target, reason, sampled_at = next_of(self, now)
        if isinstance(target, list):
            target = np.array(target, dtype=np.float64)
        return target, reason, sampled_at

    slow = type(f"Array{cls.__name__}", (cls,), {"_next": _next})
    executor.__class__ = slow
    executor._project_floats = None  # type: ignore[attr-defined]
    return executor


def _same(a: Command, b: Command) -> None:
    assert (a.hold, a.reason, a.issued_at, a.sampled_at, a.clipped) == (
        b.hold,
        b.reason,
        b.issued_at,
        b.sampled_at,
        b.clipped,
    )
    if a.target is None or b.target is None:
        assert a.target is None and b.target is None  # noqa: PT018
    else:
        assert a.target.tobytes() == b.target.tobytes()
        assert a.target.dtype == b.target.dtype
        assert not a.target.flags.writeable
        assert not b.target.flags.writeable


BOX = Workspace(np.array([-0.05, -0.05, -0.05]), np.array([0.05, 0.05, 0.05]))
SETTINGS = {"execution_latency": 0.225, "n_exec": 8, "blend_window": 0.2}
coords = st.floats(min_value=-0.1, max_value=0.1, allow_nan=False)


@st.composite
def chunk_parts(draw: st.DrawFn) -> tuple[float, float, np.ndarray, np.ndarray]:
    age = draw(st.floats(min_value=0.0, max_value=0.4))
    dt = draw(st.sampled_from([0.1, 0.05]) | st.floats(min_value=0.01, max_value=0.3))
    tp = draw(st.integers(min_value=1, max_value=12))
    anchor = np.array(draw(st.lists(coords, min_size=9, max_size=9))) + np.array(
        [0, 0, 0, 1, 0, 0, 0, 1, 0.0]
    )
    if draw(st.integers(0, 9)) == 0:
        anchor[3:6] = 0.0  # a degenerate rotation: the projection refuses it
    actions = np.array(
        draw(st.lists(st.lists(coords, min_size=9, max_size=9), min_size=tp, max_size=tp))
    )
    return age, dt, anchor, actions


operations = st.lists(
    st.one_of(
        st.tuples(st.just("advance"), st.floats(min_value=0.0, max_value=0.2)),
        st.tuples(st.just("ask"), st.none()),
        st.tuples(st.just("deliver"), chunk_parts()),
        st.tuples(st.just("fail"), st.none()),
        st.tuples(st.just("command"), st.none()),
        st.tuples(st.just("feedback"), st.lists(coords, min_size=9, max_size=9)),
    ),
    max_size=80,
)


def _command(executor: ExecutorBase, now: float) -> tuple[Command | None, str | None]:
    try:
        return executor.command(now), None
    except DataError as exc:
        return None, str(exc)


@settings(max_examples=60, deadline=None)
@given(ops=operations, pose=st.booleans())
def test_every_strategy_commands_on_floats_what_it_commands_on_arrays(
    ops: list[tuple[str, Any]], pose: bool
) -> None:
    kwargs: dict[str, Any] = {"workspace": BOX, "project": project_pose9} if pose else {}
    for name, spec in STRATEGIES.items():
        own = {arg: SETTINGS[arg] for arg in spec.settings}
        fast = spec.executor(**own, **kwargs)
        slow = _array_path(spec.executor(**own, **kwargs))
        now = 0.0
        for op, value in ops:
            if op == "advance":
                now += value
            elif op == "ask":
                assert fast.wants_inference(now) == slow.wants_inference(now), name
            elif op == "deliver" and slow.inference_in_flight:
                age, dt, anchor, actions = value
                chunk = ActionChunk(max(now - age, 0.0), dt, anchor, actions)
                fast.on_chunk(chunk, now)
                slow.on_chunk(chunk, now)
            elif op == "fail" and slow.inference_in_flight:
                fast.on_inference_failed(now)
                slow.on_inference_failed(now)
            elif op == "feedback" and fast.wants_feedback:
                for executor in (fast, slow):
                    executor.on_feedback(max(now - 0.004, 0.0), np.array(value), now)
            elif op == "command":
                (a, error_a), (b, error_b) = _command(fast, now), _command(slow, now)
                assert error_a == error_b, name
                if a is not None and b is not None:
                    _same(a, b)


@settings(max_examples=300, deadline=None)
@given(
    st.integers(min_value=1, max_value=10).flatmap(
        lambda n: st.tuples(
            st.lists(values, min_size=n, max_size=n), st.lists(values, min_size=n, max_size=n)
        )
    ),
    st.floats(min_value=0.0, max_value=1.0),
)
def test_the_blend_s_fade_is_the_array_form(
    pair: tuple[list[float], list[float]], w: float
) -> None:
    value, own = pair
    expected = np.array(value) + (np.array(own) - np.array(value)) * w
    assert np.array(_fade(value, own, w)).tobytes() == expected.tobytes()
