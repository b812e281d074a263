"""Naive asynchronous execution: inference runs back to back, actions are streamed.

- :class:`NaiveAsyncExecutor` (NAE, the paper's baseline): each new chunk's actions are
  sent one per command cycle, ``a_1`` first, with no timestamps at all; the executor holds
  once they are used up. Its buffer holds the chunk's points at their intended times
  ``t_obs + i * dt`` like LAE's, but NAE walks it by index and never samples it by time.
- :class:`PacedNaiveAsyncExecutor` (``nae-paced``): the rate-correct variant many open
  systems use; points are stamped from the chunk's arrival, ``t_arrival + (i - 1) * dt``,
  and sampled at ``now``, so each new chunk drags the target back to its stale anchor.
"""

from __future__ import annotations

from typing import final

from latsim.chunk import ActionChunk
from latsim.execution.base import ExecutorBase, Target, TargetProjection
from latsim.execution.blocking import _ArrivalStampedExecutor
from latsim.execution.buffer import PointBuffer
from latsim.execution.command import CommandReason, Workspace
from latsim.execution.registry import register_strategy


@register_strategy(
    label="NAE",
    colour="#d62728",
    order=20,
    paper=True,
    summary="naive async: the newest chunk's actions streamed one per command cycle",
)
@final
class NaiveAsyncExecutor(ExecutorBase):
    """NAE: streams the newest chunk's actions in order, one per :meth:`command` call."""

    strategy = "nae"

    def __init__(
        self, workspace: Workspace | None = None, project: TargetProjection | None = None
    ) -> None:
        super().__init__(workspace, project)
        self._cursor = 0

    @property
    def actions_left(self) -> int:
        """Actions of the newest chunk not yet sent."""
        return 0 if self._buffer is None else len(self._buffer) - self._cursor

    def _ready(self, now: float) -> bool:
        return True

    def _accept(self, chunk: ActionChunk, now: float) -> None:
        self._buffer = PointBuffer(chunk.intended_times(), chunk.targets, chunk.t_obs, chunk.anchor)
        self._cursor = 0

    def _next(self, now: float) -> tuple[Target | None, CommandReason, float | None]:
        buffer = self._buffer
        if buffer is None:
            return None, CommandReason.NO_CHUNK, None
        if self._cursor >= len(buffer):
            return None, CommandReason.BUFFER_END, None
        # without a projection the row itself is cheapest (no list, no new array)
        target = (
            buffer.targets[self._cursor] if self._project is None else buffer.rows[self._cursor]
        )
        self._cursor += 1
        return target, CommandReason.NEW, None


@register_strategy(
    label="NAE-paced",
    colour="#ff7f0e",
    order=40,
    summary="paced naive async: points stamped t_arrival + (i-1)*dt, sampled at now",
)
@final
class PacedNaiveAsyncExecutor(_ArrivalStampedExecutor):
    """``nae-paced``: back-to-back inference, whole chunk stamped from arrival, sampled at now."""

    strategy = "nae-paced"

    def _ready(self, now: float) -> bool:
        return True

    def _accept(self, chunk: ActionChunk, now: float) -> None:
        self._stamp(chunk, now, chunk.horizon)

    def _next(self, now: float) -> tuple[Target | None, CommandReason, float | None]:
        return self._sample_now(now)
