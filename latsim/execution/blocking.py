"""Blocking execution (BE): inference and execution are serialised.

Paper, "Baseline execution strategies": command updates pause while inference runs, then a
fixed number of predicted actions are executed. Here: when a chunk arrives at
``t_arrival``, its first ``n_exec`` targets are stamped ``t_arrival + (i - 1) * dt`` and
sampled at ``now``; the next inference is asked for at ``t_arrival + n_exec * dt``, once
the last executed action has had its period; while it runs the executor holds.
"""

from __future__ import annotations

from typing import final

from latsim.chunk import ActionChunk
from latsim.errors import ConfigError
from latsim.execution.base import ExecutorBase, Target, TargetProjection
from latsim.execution.buffer import TIME_TOLERANCE, PointBuffer, stamped
from latsim.execution.command import CommandReason, Workspace
from latsim.execution.registry import register_strategy


class _ArrivalStampedExecutor(ExecutorBase):
    """Shared by BE and paced NAE: points stamped from arrival, sampled at ``now``."""

    def __init__(
        self, workspace: Workspace | None = None, project: TargetProjection | None = None
    ) -> None:
        super().__init__(workspace, project)
        self._end_issued = False

    def _stamp(self, chunk: ActionChunk, now: float, count: int) -> None:
        times = stamped(now, chunk.dt, count)
        self._buffer = PointBuffer(times, chunk.targets[:count], chunk.t_obs, chunk.anchor)
        self._end_issued = False

    def _sample_now(self, now: float) -> tuple[Target | None, CommandReason, float | None]:
        buffer = self._buffer
        if buffer is None:
            return None, CommandReason.NO_CHUNK, None
        if now >= buffer.last_time - TIME_TOLERANCE:
            if self._end_issued:
                return None, CommandReason.BUFFER_END, None
            self._end_issued = True
        target, _ = buffer.sample_values(now)
        return target, CommandReason.NEW, now


@register_strategy(
    label="BE",
    colour="#1f77b4",
    order=10,
    paper=True,
    settings={"n_exec": "n_exec"},
    summary="blocking: n_exec actions per chunk at the policy rate, then wait for inference",
)
@final
class BlockingExecutor(_ArrivalStampedExecutor):
    """BE: executes ``n_exec`` actions of each chunk at the policy rate, then waits.

    :param n_exec: actions executed per chunk (default 8); a shorter chunk executes all.
    """

    strategy = "be"

    def __init__(
        self,
        n_exec: int = 8,
        workspace: Workspace | None = None,
        project: TargetProjection | None = None,
    ) -> None:
        if isinstance(n_exec, bool) or not isinstance(n_exec, int) or n_exec < 1:
            raise ConfigError(f"BlockingExecutor.n_exec must be an integer >= 1, got {n_exec!r}")
        super().__init__(workspace, project)
        self.n_exec = n_exec
        self._next_request = -float("inf")

    @property
    def next_request_time(self) -> float:
        """When BE will next ask for inference (``-inf`` before the first chunk)."""
        return self._next_request

    def _ready(self, now: float) -> bool:
        return now >= self._next_request - TIME_TOLERANCE

    def _accept(self, chunk: ActionChunk, now: float) -> None:
        count = min(self.n_exec, chunk.horizon)
        self._stamp(chunk, now, count)
        self._next_request = now + count * chunk.dt

    def _next(self, now: float) -> tuple[Target | None, CommandReason, float | None]:
        if self._in_flight:
            return None, CommandReason.INFERENCE_IN_FLIGHT, None
        return self._sample_now(now)
