"""``alae``'s per-cycle path (issue 14): its ``_next`` inlines ``TimeSampledExecutor``'s
``_tau`` and the rate-limited delta step, with a shortcut once delta has caught up with the
estimate. The commands, sample times and deltas must be those of the composed form it
replaced, bit for bit (signed zeros included), whatever the estimate does."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from latsim.chunk import ActionChunk
from latsim.execution import AdaptiveLatencyAwareExecutor
from latsim.execution.switching import TimeSampledExecutor


class Composed(TimeSampledExecutor):
    """The former ``alae`` path: ``TimeSampledExecutor._next`` calling ``_tau`` calling
    the rate-limited ``_delta`` (min / max written out)."""

    def __init__(self, execution_latency: float, rate: float, goals: list[float]) -> None:
        super().__init__(execution_latency)
        self.rate, self.goals = rate, goals
        self.delta_now, self.delta_at = self.execution_latency, -math.inf

    def _delta(self, now: float) -> float:
        goal = self.goals[0]
        at = self.delta_at
        elapsed = 0.0 if math.isinf(at) else now - at
        step = self.rate * elapsed
        self.delta_at = now
        current = self.delta_now
        change = goal - current
        if -step > change:
            change = -step
        if step < change:
            change = step
        self.delta_now = current = current + change
        return current


class Estimate:
    """A stand-in estimator whose estimate the test sets."""

    def __init__(self, goals: list[float]) -> None:
        self.goals = goals

    @property
    def estimate_s(self) -> float:
        return self.goals[0]

    def add_command_array(self, t_s: float, target: object) -> None:
        pass


@settings(max_examples=150, deadline=None)
@given(
    st.sampled_from([0.0, -0.0, 0.1, 0.225]),
    st.sampled_from([0.1, 0.5, 0.9]),
    st.lists(
        st.tuples(
            st.sampled_from([0.0, 0.004, 0.012, 0.012, 0.1]),
            st.one_of(st.just(None), st.sampled_from([0.0, -0.0, 0.05, 0.1, 0.225, 0.4])),
        ),
        min_size=1,
        max_size=120,
    ),
    st.integers(0, 2**16),
)
def test_inlined_delta_step_is_the_composed_one_bit_for_bit(
    prior: float,
    rate: float,
    steps: list[tuple[float, float | None]],
    seed: int,
) -> None:
    goals = [prior]
    fast = AdaptiveLatencyAwareExecutor(prior, max_delta_rate=rate)
    fast.estimator = Estimate(goals)  # type: ignore[assignment]
    fast._add_command = fast.estimator.add_command_array
    slow = Composed(prior, rate, goals)
    rng = np.random.default_rng(seed)
    now = 0.0
    for k, (dt, goal) in enumerate(steps):
        now += dt
        if goal is not None:
            goals[0] = goal
        if k % 10 == 0:
            chunk = ActionChunk(now, 0.1, rng.normal(size=3), rng.normal(size=(8, 3)) * 0.01)
            fast.on_chunk(chunk, now)
            slow.on_chunk(chunk, now)
        a, b = fast.command(now), slow.command(now)
        assert (None if a.target is None else a.target.tobytes()) == (
            None if b.target is None else b.target.tobytes()
        )
        assert (a.hold, a.reason, a.issued_at) == (b.hold, b.reason, b.issued_at)
        assert repr(a.sampled_at) == repr(b.sampled_at)
        assert fast.delta.hex() == slow.delta_now.hex()
