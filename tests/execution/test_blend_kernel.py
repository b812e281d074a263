"""``lae-blend``'s compiled blend of 9-D plans (issue 14) is the Python nested blend bit for
bit: the kernel alone on random plans, weights and sample times, and the executor with it
against the executor blending in Python, over random drives."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from latsim.chunk import ActionChunk
from latsim.execution import switching
from latsim.execution.buffer import TIME_TOLERANCE
from latsim.execution.switching import BlendedLatencyAwareExecutor, chunk_buffer

values = (
    st.floats(min_value=-2.0, max_value=2.0, allow_nan=False)
    | st.sampled_from([0.0, -0.0])
    | st.floats(allow_nan=False, allow_infinity=False, width=64)
)


@st.composite
def chunks(draw: st.DrawFn, t_max: float, dim: int = 9) -> ActionChunk:
    n = draw(st.integers(min_value=1, max_value=6))
    if draw(st.booleans()):  # generic numbers, whose sums round
        rng = np.random.default_rng(draw(st.integers(min_value=0, max_value=2**32)))
        anchor, actions = rng.normal(size=dim), rng.normal(size=(n, dim))
    else:  # signed zeros, round and huge numbers, hypothesis's picks
        anchor = np.array(draw(st.lists(values, min_size=dim, max_size=dim)))
        rows = st.lists(values, min_size=dim, max_size=dim)
        actions = np.array(draw(st.lists(rows, min_size=n, max_size=n)))
    t_obs = draw(st.floats(min_value=0.0, max_value=t_max))
    dt = draw(st.sampled_from([0.02, 0.05, 0.1, 1e-12]))
    return ActionChunk(t_obs, dt, anchor, actions)


def bits(floats: object) -> bytes:
    return np.array(floats, dtype=np.float64).tobytes()


def test_the_kernel_tolerance_is_the_buffer_s() -> None:
    from latsim.execution import _blend_kernel

    assert _blend_kernel.TOLERANCE == TIME_TOLERANCE


@settings(max_examples=400, deadline=None)
@given(
    st.lists(chunks(0.3), min_size=1, max_size=5),
    st.lists(st.floats(min_value=-0.2, max_value=0.6), min_size=5, max_size=5),
    st.floats(min_value=-0.1, max_value=1.1),
    st.floats(min_value=-0.3, max_value=1.5),
    st.sampled_from([0.05, 0.2, 0.3, 1e-9]),
    st.integers(min_value=0, max_value=7),
    st.integers(min_value=0, max_value=3),
)
def test_the_compiled_blend_is_the_nested_blend_bit_for_bit(
    plans: list[ActionChunk],
    switches: list[float],
    where: float,
    when: float,
    window: float,
    first: int,
    spare: int,
) -> None:
    """*where* places tau across the plans (inside, before the anchors and past the ends
    of some), *when* the command time across the newest blend window (before and after
    it too); the plans sit in a ring table from row *first* with *spare* rows free."""
    from latsim.execution import _blend_kernel

    buffers = [chunk_buffer(chunk) for chunk in plans]
    times = switches[: len(plans)]  # any order: the weights only need not reach 1
    lo = min(b.anchor_time for b in buffers)
    hi = buffers[-1].last_time  # the newest plan covers tau
    tau = min(lo + where * (hi - lo), hi + TIME_TOLERANCE)
    now = times[-1] + when * window
    rows = len(plans) + spare
    width = max(_blend_kernel.row_width(len(b)) for b in buffers) + spare
    table = np.full((rows, width), np.nan)
    for i, (chunk, switch) in enumerate(zip(plans, times, strict=True)):
        row = table[(first + i) % rows]
        _blend_kernel.write_plan(
            row, switch, chunk.t_obs, chunk.intended_times(), chunk.anchor, chunk.targets
        )
    executor = BlendedLatencyAwareExecutor(0.0, blend_window=window)
    reference = executor._blend(now, tau, list(zip(buffers, times, strict=True)))
    compiled = _blend_kernel.blend9(table, first, len(plans), now, tau, window)
    assert bits(compiled) == bits(reference)


class PythonBlend:
    """A ``lae-blend`` executor that blends in Python only (its compiled table dropped)."""

    def __init__(self, executor: BlendedLatencyAwareExecutor) -> None:
        self.executor = executor

    def on_chunk(self, chunk: ActionChunk, now: float) -> None:
        self.executor.on_chunk(chunk, now)
        self.executor._table = None


@settings(max_examples=200, deadline=None)
@given(
    st.integers(min_value=0, max_value=2**32),
    st.sampled_from([0.03, 0.2, 0.7, 3.0]),
    st.sampled_from([1, 16, 40]),
)
def test_the_executor_commands_the_same_bits_as_with_the_python_blend(
    seed: int, window: float, horizon: int
) -> None:
    """Chunks of varying length at irregular times (many plans fading at once when the
    window is long, so the table's ring wraps and grows), stale holds, repeated times."""
    rng = np.random.default_rng(seed)
    fast = BlendedLatencyAwareExecutor(0.225, blend_window=window)
    slow = BlendedLatencyAwareExecutor(0.225, blend_window=window)
    plain = PythonBlend(slow)
    now = 0.0
    for _ in range(300):
        now += float(rng.choice([0.0, 0.004, 0.012, 0.05, 0.4], p=[0.05, 0.45, 0.3, 0.15, 0.05]))
        if fast.wants_inference(now):
            assert slow.wants_inference(now)
        if fast.inference_in_flight and rng.random() < 0.3:
            n = int(rng.integers(1, horizon + 1))
            anchor = rng.normal(size=9)
            actions = np.cumsum(rng.normal(size=(n, 9)) * 1e-2, axis=0)
            if rng.random() < 0.05:
                actions[:, 2] = -0.0
                anchor[2] = -0.0
            dt = float(rng.choice([0.1, 0.05, 0.033]))
            chunk = ActionChunk(max(now - float(rng.uniform(0, 0.4)), 0.0), dt, anchor, actions)
            fast.on_chunk(chunk, now)
            plain.on_chunk(chunk, now)
        a, b = fast.command(now), slow.command(now)
        assert (a.hold, a.reason, a.sampled_at) == (b.hold, b.reason, b.sampled_at)
        if a.target is None or b.target is None:
            assert a.target is None
            assert b.target is None
        else:
            assert a.target.tobytes() == b.target.tobytes()
        assert len(fast._fading) == len(slow._fading)
    assert math.isfinite(now)


def test_the_table_is_used_for_9d_plans_only() -> None:
    nine = BlendedLatencyAwareExecutor(0.0, blend_window=0.2)
    three = BlendedLatencyAwareExecutor(0.0, blend_window=0.2)
    lae = BlendedLatencyAwareExecutor(0.0, blend_window=0.0)
    for executor, dim in ((nine, 9), (three, 3), (lae, 9)):
        for k in range(3):
            executor.wants_inference(0.01 * k)
            executor.on_chunk(ActionChunk(0.0, 0.1, np.zeros(dim), np.ones((4, dim))), 0.01 * k)
    assert nine._table is not None
    assert three._table is None
    assert lae._table is None


def test_compile_kernels_loads_the_compiled_blend(monkeypatch: pytest.MonkeyPatch) -> None:
    # as in a fresh process (earlier tests built blending executors, which load it too)
    monkeypatch.setattr(switching, "_blend9", switching._blend9_unloaded)
    switching.compile_kernels()
    from latsim.execution import _blend_kernel

    assert switching._blend9 is _blend_kernel.blend9
    table = np.zeros((4, _blend_kernel.row_width(2)))
    _blend_kernel.write_plan(table[0], 0.0, 0.0, np.array([0.1, 0.2]), np.zeros(9), np.ones((2, 9)))
    assert switching._blend9(table, 0, 1, 0.0, 0.2, 0.1) == (1.0,) * 9
