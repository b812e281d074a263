"""``lae-blend``'s unrolled blend of two or three 9-D plans (issue 14) is the nested blend
bit for bit, wherever it applies, and the buffer's sample parts are its float samples."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from latsim.chunk import ActionChunk
from latsim.execution import make_executor
from latsim.execution.buffer import PointBuffer, mix
from latsim.execution.switching import BlendedLatencyAwareExecutor, chunk_buffer

values = st.floats(min_value=-2.0, max_value=2.0, allow_nan=False) | st.sampled_from([0.0, -0.0])


@st.composite
def chunks(draw: st.DrawFn, t_max: float) -> ActionChunk:
    n = draw(st.integers(min_value=1, max_value=6))
    if draw(st.booleans()):  # generic numbers, whose sums round
        rng = np.random.default_rng(draw(st.integers(min_value=0, max_value=2**32)))
        anchor, actions = rng.normal(size=9), rng.normal(size=(n, 9))
    else:  # signed zeros, round numbers, hypothesis's picks
        anchor = np.array(draw(st.lists(values, min_size=9, max_size=9)))
        rows = st.lists(values, min_size=9, max_size=9)
        actions = np.array(draw(st.lists(rows, min_size=n, max_size=n)))
    t_obs = draw(st.floats(min_value=0.0, max_value=t_max))
    dt = draw(st.sampled_from([0.02, 0.05, 0.1]))
    return ActionChunk(t_obs, dt, anchor, actions)


@settings(max_examples=300, deadline=None)
@given(
    st.lists(chunks(0.1), min_size=2, max_size=3),
    st.lists(st.floats(min_value=0.0, max_value=0.5), min_size=3, max_size=3),
    st.floats(min_value=-0.1, max_value=1.1),
    st.floats(min_value=0.0, max_value=1.2),
    st.sampled_from([0.05, 0.2, 0.3]),
)
def test_the_fused_blend_is_the_nested_blend_bit_for_bit(
    plans: list[ActionChunk], switches: list[float], where: float, when: float, window: float
) -> None:
    """*where* places tau across the span every plan covers (mostly inside it), *when* the
    command time across the newest blend window (mostly inside it)."""
    executor = make_executor("lae-blend", execution_latency=0.0, blend_window=window)
    assert isinstance(executor, BlendedLatencyAwareExecutor)
    times = sorted(switches[: len(plans)])
    buffers = [chunk_buffer(chunk) for chunk in plans]
    lo = max(b.anchor_time for b in buffers)
    hi = min(b.last_time for b in buffers)
    tau = lo + where * (hi - lo)
    executor._switch = times[-1]
    fading = list(zip(buffers[:-1], times[:-1], strict=True))
    now = times[-1] + when * window
    fused = executor._blend_fused(now, tau, fading, buffers[-1])
    if fused is None:
        return
    reference = executor._blend(now, tau, [*fading, (buffers[-1], times[-1])])
    assert np.array(fused).tobytes() == np.array(reference).tobytes()


@settings(max_examples=300, deadline=None)
@given(chunks(1.0), st.lists(st.floats(min_value=-0.5, max_value=2.0), max_size=10))
def test_sample_parts_are_the_float_sample(chunk: ActionChunk, probes: list[float]) -> None:
    buffer: PointBuffer = chunk_buffer(chunk)
    for t in [*probes, buffer.anchor_time, buffer.first_time, buffer.last_time]:
        start, delta, w = buffer.sample_parts(t)
        floats = start if delta is None else mix(start, delta, w)
        assert np.array(floats).tobytes() == np.array(buffer.sample_values(t)[0]).tobytes()
