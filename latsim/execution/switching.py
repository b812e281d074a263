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
from collections.abc import Callable
from types import ModuleType
from typing import final

import numpy as np

from latsim.chunk import ActionChunk, FloatArray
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


def _compiled() -> ModuleType:
    """:mod:`latsim.execution._blend_kernel`, imported and its kernel compiled (or loaded
    from numba's on-disk cache) on first use: numba is a heavy import that a process with
    no blend, e.g. the report's, does not need, and a driver's loop should not pay it."""
    global _blend9
    from latsim.execution import _blend_kernel

    _blend9 = _blend_kernel.blend9
    return _blend_kernel


def _blend9_unloaded(*args: object) -> tuple[float, ...]:
    raise AssertionError("the compiled blend runs only after _compiled() loaded it")


_blend9: Callable[..., tuple[float, ...]] = _blend9_unloaded
""":func:`latsim.execution._blend_kernel.blend9` once :func:`_compiled` has loaded it."""


def compile_kernels() -> None:
    """Compile (or load from numba's on-disk cache) ``lae-blend``'s compiled blend now: a
    parent calls it before forking workers, which then inherit it instead of each
    compiling or loading it (an executor with a blend window does it when built)."""
    _compiled()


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

    The blend of 9-D plans (every rollout's) is compiled
    (:func:`latsim.execution._blend_kernel.blend9`, loaded when the executor is built);
    :meth:`_blend` is the same arithmetic in Python floats, used for other dimensions.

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
        # the same plans for the compiled blend of 9-D targets: rows of a ring table, the
        # oldest fading plan at row _first (modulo the row count), the newest at _newest
        self._table: FloatArray | None = None
        self._first = 0
        self._newest = 0
        if self.blend_window > 0.0:
            _compiled()

    def _accept(self, chunk: ActionChunk, now: float) -> None:
        if self._buffer is not None and self.blend_window > 0.0:
            self._fading.append((self._buffer, self._switch))
        self._buffer = chunk_buffer(chunk)
        self._switch = now
        self._start = 0
        if self.blend_window > 0.0 and chunk.dim == 9:
            self._store(chunk, now)

    def _store(self, chunk: ActionChunk, now: float) -> None:
        """Put the new plan in the compiled blend's table, after the plans fading out
        (rows ``_first`` ... ``_newest``, a ring), growing the table when it is full."""
        kernel = _compiled()
        table = self._table
        count = len(self._fading) + 1
        width = kernel.row_width(len(chunk.targets))
        if table is None or count > table.shape[0] or width > table.shape[1]:
            rows = 4 if table is None else max(table.shape[0], 2 * count)
            grown = np.zeros((rows, max(width, 0 if table is None else table.shape[1])))
            if table is not None:  # the fading plans, oldest first from row 0
                for i in range(count - 1):
                    old = table[(self._first + i) % table.shape[0]]
                    grown[i, : len(old)] = old
            table = self._table = grown
            self._first = 0
        self._newest = (self._first + count - 1) % table.shape[0]
        kernel.write_plan(
            table[self._newest],
            now,
            chunk.t_obs,
            chunk.intended_times(),
            chunk.anchor,
            chunk.targets,
        )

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
            self._first = self._newest
            return None, CommandReason.STALE_BUFFER, None
        fading = self._fading
        if not fading:
            return buffer.sample_values(tau)[0], CommandReason.NEW, tau
        window = self.blend_window
        table = self._table
        if table is not None:
            value = list(_blend9(table, self._first, len(fading) + 1, now, tau, window))
        else:
            value = self._blend(now, tau, [*fading, (buffer, self._switch)])
        # plans whose successor has fully taken over are gone for good
        while fading:
            successor_switch = fading[1][1] if len(fading) > 1 else self._switch
            if now - successor_switch >= window:
                fading.pop(0)
                self._first += 1
            else:
                break
        return value, CommandReason.NEW, tau

    def _blend(self, now: float, tau: float, plans: list[tuple[PointBuffer, float]]) -> list[float]:
        """The nested blend at *tau*: the plan each switch faded out of, evaluated oldest
        first (in Python floats: the same bits as the array form ``value + (own - value) *
        w``); the compiled blend (:func:`latsim.execution._blend_kernel.blend9`) is this,
        operation for operation."""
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
    "compile_kernels",
    "covers",
]
