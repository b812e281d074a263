"""Latency-aware execution (LAE), the paper's proposed strategy.

Action ``i`` of a chunk is stamped with its intended time ``t_obs + i * dt`` and the
buffer is sampled at ``now + delta``, where ``delta`` is the estimated execution latency
of the controller. A new chunk replaces the buffer. Points stamped before ``now + delta``
are stale and dropped (the one just before may still be the earlier end of the segment
being interpolated); if no point exists at or after ``now + delta`` the executor holds the
previous command (paper, "Latency-aware execution").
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


@register_strategy(
    label="LAE",
    colour="#2ca02c",
    order=30,
    paper=True,
    settings={"execution_latency": "execution_latency_s"},
    summary="latency-aware: points stamped t_obs + i*dt, sampled at now + delta",
)
@final
class LatencyAwareExecutor(ExecutorBase):
    """LAE: time-stamped chunks sampled ``execution_latency`` seconds ahead of now.

    :param execution_latency: ``delta`` (s), the estimated command-to-motion delay of the
        controller, >= 0 (about 0.225 s on the paper's cell).
    """

    strategy = "lae"

    def __init__(
        self,
        execution_latency: float,
        workspace: Workspace | None = None,
        project: TargetProjection | None = None,
    ) -> None:
        delta = float(execution_latency)
        if not (math.isfinite(delta) and delta >= 0.0):
            raise ConfigError(
                f"LatencyAwareExecutor.execution_latency must be a finite time >= 0 s, "
                f"got {execution_latency!r}"
            )
        super().__init__(workspace, project)
        self.execution_latency = delta
        self._start = 0

    @property
    def live_points(self) -> int:
        """Buffered points not yet dropped as stale."""
        return 0 if self._buffer is None else len(self._buffer) - self._start

    def _ready(self, now: float) -> bool:
        return True

    def _accept(self, chunk: ActionChunk, now: float) -> None:
        self._buffer = PointBuffer(chunk.intended_times(), chunk.targets, chunk.t_obs, chunk.anchor)
        self._start = 0

    def _next(self, now: float) -> tuple[Target | None, CommandReason, float | None]:
        buffer = self._buffer
        if buffer is None:
            return None, CommandReason.NO_CHUNK, None
        tau = now + self.execution_latency
        if tau > buffer.last_time + TIME_TOLERANCE:
            self._start = len(buffer)
            return None, CommandReason.STALE_BUFFER, None
        target, right = buffer.sample_values(tau, self._start)
        self._start = right
        return target, CommandReason.NEW, tau
