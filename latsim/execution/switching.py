"""Latency-aware variants that switch between chunks consistently (issue 13).

The paper's LAE (:mod:`latsim.execution.latency_aware`) stamps each chunk at
``t_obs + i * dt``, anchors it on the observed pose and samples at ``now + delta``; a new
chunk replaces the buffer. With back-to-back inference on a delay-dominated controller an
observation reflects the commands of the chunk two (or four) back, so consecutive chunks
are anchored on poses the previous plan has long left, and the target jumps at every
switch. These executors keep LAE's timing (same stamps, same ``now + delta`` sampling, same
hold when no point lies at or after ``now + delta``) and change only how a new chunk takes
over:

- :class:`ChainedLatencyAwareExecutor` (``lae-chained``): the new chunk's relative actions
  are anchored on the current plan's own target at ``t_obs`` (the buffered chunk
  interpolated at that time) instead of the observed pose, so consecutive plans agree at
  ``t_obs``; when no plan covers ``t_obs`` it anchors on the observed pose like LAE;
- :class:`BlendedLatencyAwareExecutor` (``lae-blend``): for ``blend_window_s`` after a
  switch the command cross-fades linearly from the old plan to the new one (RTC-style soft
  switching, no policy change);
- :class:`GatedLatencyAwareExecutor` (``lae-gated``): asks for the next inference only once
  an observation can reflect the current chunk, at ``t_arrival + delta`` (the commands of
  the chunk that arrived at ``t_arrival`` reach the robot ``delta`` later); one loop
  instead of interleaved ones, at the cost of a longer inference period.
"""

from __future__ import annotations

import math
from typing import final

from latsim.chunk import ActionChunk
from latsim.errors import ConfigError
from latsim.execution.base import ExecutorBase, Target, TargetProjection
from latsim.execution.buffer import TIME_TOLERANCE, PointBuffer
from latsim.execution.command import CommandReason, Workspace
from latsim.execution.registry import register_strategy


def check_latency(name: str, value: float) -> float:
    """*value* as a float, or :class:`ConfigError` naming *name* unless finite and >= 0."""
    delta = float(value)
    if not (math.isfinite(delta) and delta >= 0.0):
        raise ConfigError(f"{name} must be a finite time >= 0 s, got {value!r}")
    return delta


def covers(buffer: PointBuffer, t: float) -> bool:
    """Whether *buffer*'s plan is defined at *t*: from its anchor to its last point."""
    return buffer.anchor_time - TIME_TOLERANCE <= t <= buffer.last_time + TIME_TOLERANCE


def _fade(value: list[float], own: list[float], w: float) -> list[float]:
    """``value + (own - value) * w`` per coordinate in Python floats (the array form's bits);
    nine coordinates, every rollout's poses, unrolled."""
    if len(value) != 9:
        return [v + (o - v) * w for v, o in zip(value, own, strict=True)]
    v0, v1, v2, v3, v4, v5, v6, v7, v8 = value
    o0, o1, o2, o3, o4, o5, o6, o7, o8 = own
    return [
        v0 + (o0 - v0) * w,
        v1 + (o1 - v1) * w,
        v2 + (o2 - v2) * w,
        v3 + (o3 - v3) * w,
        v4 + (o4 - v4) * w,
        v5 + (o5 - v5) * w,
        v6 + (o6 - v6) * w,
        v7 + (o7 - v7) * w,
        v8 + (o8 - v8) * w,
    ]


def chunk_buffer(chunk: ActionChunk) -> PointBuffer:
    """LAE's buffer of *chunk*: its targets at ``t_obs + i * dt`` behind its anchor."""
    return PointBuffer(chunk.intended_times(), chunk.targets, chunk.t_obs, chunk.anchor)


class TimeSampledExecutor(ExecutorBase):
    """LAE's rules with a pluggable ``delta``: sample the newest plan at ``now + delta``.

    Subclasses may override :meth:`_delta` (the sampling offset at *now*),
    :meth:`_plan` (the buffer a chunk becomes) and :meth:`_ready`.

    :param execution_latency: ``delta`` (s), >= 0.
    """

    strategy = "lae-base"

    def __init__(
        self,
        execution_latency: float,
        workspace: Workspace | None = None,
        project: TargetProjection | None = None,
    ) -> None:
        delta = check_latency(f"{type(self).__name__}.execution_latency", execution_latency)
        super().__init__(workspace, project)
        self.execution_latency = delta
        self._start = 0
        self._last_tau = -math.inf

    def _ready(self, now: float) -> bool:
        return True

    def _plan(self, chunk: ActionChunk, now: float) -> PointBuffer:
        return chunk_buffer(chunk)

    def _accept(self, chunk: ActionChunk, now: float) -> None:
        self._buffer = self._plan(chunk, now)
        self._start = 0

    def _delta(self, now: float) -> float:
        return self.execution_latency

    def _tau(self, now: float) -> float:
        # a sample time never goes back, even if delta shrinks faster than time passes
        tau = now + self._delta(now)
        if tau < self._last_tau:
            tau = self._last_tau
        self._last_tau = tau
        return tau

    def _next(self, now: float) -> tuple[Target | None, CommandReason, float | None]:
        buffer = self._buffer
        if buffer is None:
            return None, CommandReason.NO_CHUNK, None
        tau = self._tau(now)
        if tau > buffer.last_time + TIME_TOLERANCE:
            self._start = len(buffer)
            return None, CommandReason.STALE_BUFFER, None
        target, right = buffer.sample_values(tau, self._start)
        self._start = right
        return target, CommandReason.NEW, tau


@register_strategy(
    label="LAE-chained",
    colour="#393b79",
    order=50,
    settings={"execution_latency": "execution_latency_s"},
    summary="LAE with each chunk anchored on the current plan's target at t_obs",
)
@final
class ChainedLatencyAwareExecutor(TimeSampledExecutor):
    """``lae-chained``: LAE whose chunks are anchored on the current plan at ``t_obs``.

    A chunk's targets become ``plan(t_obs) + a_i`` at ``t_obs + i * dt``, where ``plan`` is
    the buffer in use (interpolated from its anchor through its points); its anchor point
    is ``(t_obs, plan(t_obs))``. When the buffer does not cover ``t_obs`` (no chunk yet, or
    it ended before ``t_obs``), the chunk keeps its observed anchor.
    """

    strategy = "lae-chained"

    def __init__(
        self,
        execution_latency: float,
        workspace: Workspace | None = None,
        project: TargetProjection | None = None,
    ) -> None:
        super().__init__(execution_latency, workspace, project)
        self.chained = 0
        """Chunks anchored on the previous plan (the rest fell back to the observed pose)."""

    def _plan(self, chunk: ActionChunk, now: float) -> PointBuffer:
        previous = self._buffer
        if previous is None or not covers(previous, chunk.t_obs):
            return chunk_buffer(chunk)
        anchor, _ = previous.sample(chunk.t_obs)
        anchor = anchor.copy()
        targets = anchor + chunk.actions
        anchor.setflags(write=False)
        targets.setflags(write=False)
        self.chained += 1
        return PointBuffer(chunk.intended_times(), targets, chunk.t_obs, anchor)


@register_strategy(
    label="LAE-blend",
    colour="#843c39",
    order=60,
    settings={"execution_latency": "execution_latency_s", "blend_window": "blend_window_s"},
    summary="LAE cross-fading from the old plan to the new one over blend_window_s",
)
@final
class BlendedLatencyAwareExecutor(TimeSampledExecutor):
    """``lae-blend``: LAE that cross-fades linearly from the old plan to the new one.

    A chunk arriving at ``t_a`` takes over from the plan in use (itself possibly a blend)
    over command times ``[t_a, t_a + blend_window]``: the command at ``now`` is
    ``(1 - w) * old(tau) + w * new(tau)`` with ``tau = now + delta`` and
    ``w = (now - t_a) / blend_window`` clipped to ``[0, 1]``. Where the old plan has no
    point at or after ``tau`` the new one is used alone; where the new one has none the
    executor holds, as LAE does. ``blend_window = 0`` is LAE.

    :param blend_window: cross-fade duration (s), >= 0.
    """

    strategy = "lae-blend"

    def __init__(
        self,
        execution_latency: float,
        blend_window: float = 0.2,
        workspace: Workspace | None = None,
        project: TargetProjection | None = None,
    ) -> None:
        super().__init__(execution_latency, workspace, project)
        self.blend_window = check_latency("BlendedLatencyAwareExecutor.blend_window", blend_window)
        # (buffer, switch time) of the plans still fading out, oldest first; the newest
        # plan is self._buffer, which took over at self._switch
        self._fading: list[tuple[PointBuffer, float]] = []
        self._switch = -math.inf

    def _accept(self, chunk: ActionChunk, now: float) -> None:
        if self._buffer is not None and self.blend_window > 0.0:
            self._fading.append((self._buffer, self._switch))
        self._buffer = chunk_buffer(chunk)
        self._switch = now
        self._start = 0

    def _next(self, now: float) -> tuple[Target | None, CommandReason, float | None]:
        buffer = self._buffer
        if buffer is None:
            return None, CommandReason.NO_CHUNK, None
        # _tau with the fixed delta, inline (the class is final)
        tau = now + self.execution_latency
        if tau < self._last_tau:
            tau = self._last_tau
        self._last_tau = tau
        if tau > buffer.last_time + TIME_TOLERANCE:
            self._fading.clear()
            return None, CommandReason.STALE_BUFFER, None
        fading = self._fading
        if not fading:
            return buffer.sample_values(tau)[0], CommandReason.NEW, tau
        value = self._blend_fused(now, tau, fading, buffer) if len(fading) <= 2 else None
        if value is None:
            value = self._blend(now, tau, [*fading, (buffer, self._switch)])
        # plans whose successor has fully taken over are gone for good
        window = self.blend_window
        while fading:
            successor_switch = fading[1][1] if len(fading) > 1 else self._switch
            if now - successor_switch >= window:
                fading.pop(0)
            else:
                break
        return value, CommandReason.NEW, tau

    def _blend(self, now: float, tau: float, plans: list[tuple[PointBuffer, float]]) -> list[float]:
        """The nested blend at *tau*: the plan each switch faded out of, evaluated oldest
        first (in Python floats: the same bits as the array form ``value + (own - value) *
        w``)."""
        value: list[float] | None = None
        for index, (plan, switch) in enumerate(plans):
            own = plan.sample_values(tau)[0] if tau <= plan.last_time + TIME_TOLERANCE else None
            if index == 0 or value is None:
                value = own
                continue
            if own is None:
                continue
            w = min(max((now - switch) / self.blend_window, 0.0), 1.0)
            value = own if w >= 1.0 else _fade(value, own, w)
        assert value is not None  # the newest plan covers tau
        return value

    def _blend_fused(
        self,
        now: float,
        tau: float,
        fading: list[tuple[PointBuffer, float]],
        buffer: PointBuffer,
    ) -> list[float] | None:
        """:meth:`_blend` of two or three 9-D plans in the common case (every plan covers
        *tau* between two of its points, no weight has reached 1) as one unrolled
        expression per coordinate, the same operations in the same order; ``None`` in
        any other case."""
        window = self.blend_window
        x = (now - self._switch) / window  # min(max(x, 0.0), 1.0) by comparisons
        w_new = 0.0 if x < 0.0 else x
        if not w_new < 1.0:
            return None
        s2, d2, ws2 = buffer.sample_parts(tau)
        if d2 is None or len(s2) != 9:
            return None
        plan, _ = fading[0]
        if not tau <= plan.last_time + TIME_TOLERANCE:
            return None
        s0, d0, ws0 = plan.sample_parts(tau)
        if d0 is None:
            return None
        if len(fading) == 1:
            return _fade2_9(s0, d0, ws0, s2, d2, ws2, w_new)
        plan, switch = fading[1]
        x = (now - switch) / window
        w_mid = 0.0 if x < 0.0 else x
        if not (w_mid < 1.0 and tau <= plan.last_time + TIME_TOLERANCE):
            return None
        s1, d1, ws1 = plan.sample_parts(tau)
        if d1 is None:
            return None
        return _fade3_9(s0, d0, ws0, s1, d1, ws1, w_mid, s2, d2, ws2, w_new)


def _fade2_9(
    s: list[float],
    d: list[float],
    ws: float,
    s2: list[float],
    d2: list[float],
    ws2: float,
    w: float,
) -> list[float]:
    """``_fade(mix(s, d, ws), mix(s2, d2, ws2), w)`` of nine coordinates, unrolled."""
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = s
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = d
    c0, c1, c2, c3, c4, c5, c6, c7, c8 = s2
    e0, e1, e2, e3, e4, e5, e6, e7, e8 = d2
    v0, v1, v2 = a0 + b0 * ws, a1 + b1 * ws, a2 + b2 * ws
    v3, v4, v5 = a3 + b3 * ws, a4 + b4 * ws, a5 + b5 * ws
    v6, v7, v8 = a6 + b6 * ws, a7 + b7 * ws, a8 + b8 * ws
    return [
        v0 + ((c0 + e0 * ws2) - v0) * w,
        v1 + ((c1 + e1 * ws2) - v1) * w,
        v2 + ((c2 + e2 * ws2) - v2) * w,
        v3 + ((c3 + e3 * ws2) - v3) * w,
        v4 + ((c4 + e4 * ws2) - v4) * w,
        v5 + ((c5 + e5 * ws2) - v5) * w,
        v6 + ((c6 + e6 * ws2) - v6) * w,
        v7 + ((c7 + e7 * ws2) - v7) * w,
        v8 + ((c8 + e8 * ws2) - v8) * w,
    ]


def _fade3_9(
    s: list[float],
    d: list[float],
    ws: float,
    s1: list[float],
    d1: list[float],
    ws1: float,
    w1: float,
    s2: list[float],
    d2: list[float],
    ws2: float,
    w2: float,
) -> list[float]:
    """``_fade(_fade(mix(s, d, ws), mix(s1, d1, ws1), w1), mix(s2, d2, ws2), w2)`` of nine
    coordinates, unrolled."""
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = s
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = d
    c0, c1, c2, c3, c4, c5, c6, c7, c8 = s1
    e0, e1, e2, e3, e4, e5, e6, e7, e8 = d1
    v0, v1, v2 = a0 + b0 * ws, a1 + b1 * ws, a2 + b2 * ws
    v3, v4, v5 = a3 + b3 * ws, a4 + b4 * ws, a5 + b5 * ws
    v6, v7, v8 = a6 + b6 * ws, a7 + b7 * ws, a8 + b8 * ws
    v0 = v0 + ((c0 + e0 * ws1) - v0) * w1
    v1 = v1 + ((c1 + e1 * ws1) - v1) * w1
    v2 = v2 + ((c2 + e2 * ws1) - v2) * w1
    v3 = v3 + ((c3 + e3 * ws1) - v3) * w1
    v4 = v4 + ((c4 + e4 * ws1) - v4) * w1
    v5 = v5 + ((c5 + e5 * ws1) - v5) * w1
    v6 = v6 + ((c6 + e6 * ws1) - v6) * w1
    v7 = v7 + ((c7 + e7 * ws1) - v7) * w1
    v8 = v8 + ((c8 + e8 * ws1) - v8) * w1
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = s2
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = d2
    return [
        v0 + ((a0 + b0 * ws2) - v0) * w2,
        v1 + ((a1 + b1 * ws2) - v1) * w2,
        v2 + ((a2 + b2 * ws2) - v2) * w2,
        v3 + ((a3 + b3 * ws2) - v3) * w2,
        v4 + ((a4 + b4 * ws2) - v4) * w2,
        v5 + ((a5 + b5 * ws2) - v5) * w2,
        v6 + ((a6 + b6 * ws2) - v6) * w2,
        v7 + ((a7 + b7 * ws2) - v7) * w2,
        v8 + ((a8 + b8 * ws2) - v8) * w2,
    ]


@register_strategy(
    label="LAE-gated",
    colour="#637939",
    order=70,
    settings={"execution_latency": "execution_latency_s"},
    summary="LAE asking for inference only once the observation can reflect the current chunk",
)
@final
class GatedLatencyAwareExecutor(TimeSampledExecutor):
    """``lae-gated``: LAE whose next inference waits until ``t_arrival + delta``.

    The commands of a chunk that arrived at ``t_arrival`` move the robot from about
    ``t_arrival + delta``; an observation taken before that shows only older chunks' motion.
    So the executor asks for inference at once when it has no chunk, and otherwise once
    ``now >= t_arrival + delta`` of the newest chunk (immediately after a failed
    inference). Sampling and stale dropping are LAE's.
    """

    strategy = "lae-gated"

    def __init__(
        self,
        execution_latency: float,
        workspace: Workspace | None = None,
        project: TargetProjection | None = None,
    ) -> None:
        super().__init__(execution_latency, workspace, project)
        self._next_request = -math.inf

    @property
    def next_request_time(self) -> float:
        """When the executor will next ask for inference (``-inf``: at once)."""
        return self._next_request

    def _ready(self, now: float) -> bool:
        return now >= self._next_request - TIME_TOLERANCE

    def _accept(self, chunk: ActionChunk, now: float) -> None:
        super()._accept(chunk, now)
        self._next_request = now + self.execution_latency


__all__ = [
    "BlendedLatencyAwareExecutor",
    "ChainedLatencyAwareExecutor",
    "GatedLatencyAwareExecutor",
    "TimeSampledExecutor",
    "check_latency",
    "chunk_buffer",
    "covers",
]
