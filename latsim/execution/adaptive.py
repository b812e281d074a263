"""Adaptive latency-aware execution (``alae``): LAE whose delta is measured online.

The executor feeds every command it issues (its ``now`` and target position) and every
feedback sample the runtime forwards (:meth:`~latsim.execution.Executor.on_feedback`) to an
:class:`~latsim.calibration.online.OnlineLatencyEstimator`, and samples its buffer at
``now + delta(now)``. ``delta`` starts at the offline calibration
(``[execution] execution_latency_s``) and follows the estimate at no more than
``max_delta_rate`` seconds per second, so the sample time ``now + delta`` keeps moving
forward (it never goes back in any case). Everything else is LAE's.
"""

from __future__ import annotations

import math
import struct
from typing import final

import numpy as np

from latsim.calibration.online import OnlineEstimatorParams, OnlineLatencyEstimator
from latsim.chunk import FloatArray
from latsim.errors import ConfigError
from latsim.execution.base import TargetProjection
from latsim.execution.buffer import TIME_TOLERANCE
from latsim.execution.command import Command, CommandReason, Workspace, make_command
from latsim.execution.registry import register_strategy
from latsim.execution.switching import TimeSampledExecutor

_FLOAT64 = np.dtype(np.float64)
_NEVER = -math.inf
_pack9 = struct.Struct("=9d").pack
_from_bytes = np.frombuffer


@register_strategy(
    label="ALAE",
    colour="#7b4173",
    order=80,
    settings={"execution_latency": "execution_latency_s"},
    summary="adaptive LAE: delta is the online estimate of the execution latency",
)
@final
class AdaptiveLatencyAwareExecutor(TimeSampledExecutor):
    """``alae``: LAE with ``delta`` from an online estimator fed commands and feedback.

    :param execution_latency: the initial ``delta`` and the estimator's prior (s), >= 0.
    :param estimator: the estimator to use (default: a new one with default parameters).
    :param max_delta_rate: largest change of ``delta`` per second of ``now``, in (0, 1)
        (default 0.5, assumed: ``now + delta`` then advances at least half as fast as time).
    """

    strategy = "alae"
    wants_feedback = True

    def __init__(
        self,
        execution_latency: float,
        workspace: Workspace | None = None,
        project: TargetProjection | None = None,
        *,
        estimator: OnlineLatencyEstimator | None = None,
        estimator_params: OnlineEstimatorParams | None = None,
        max_delta_rate: float = 0.5,
    ) -> None:
        super().__init__(execution_latency, workspace, project)
        rate = float(max_delta_rate)
        if not (math.isfinite(rate) and 0.0 < rate < 1.0):
            raise ConfigError(
                f"AdaptiveLatencyAwareExecutor.max_delta_rate must be in (0, 1), "
                f"got {max_delta_rate!r}"
            )
        self.estimator = (
            OnlineLatencyEstimator(self.execution_latency, estimator_params)
            if estimator is None
            else estimator
        )
        self.max_delta_rate = rate
        self._delta_now = self.execution_latency
        self._delta_at = -math.inf
        self._add_command = self.estimator.add_command_array
        self._add_feedback_array = self.estimator.add_feedback_array

    @property
    def delta(self) -> float:
        """The ``delta`` used at the last command (s)."""
        return self._delta_now

    def command(self, now: float) -> Command:
        # ExecutorBase.command with this executor's _next inline and the estimator fed
        # (the per-cycle path: no calls through to the base's command or to _next, no tuple
        # between them): the same steps, checks and errors in the same order, and every
        # command with a target goes to the estimator, held ones included
        if not now >= self._last_now:
            self._advance(now, "command")
        self._last_now = now
        buffer = self._buffer
        if buffer is None:
            return self._hold(now, CommandReason.NO_CHUNK)
        # TimeSampledExecutor._tau with this executor's _delta, inline
        goal = self.estimator.estimate_s
        current = self._delta_now
        if goal != current:
            at = self._delta_at
            step = 0.0 if at == _NEVER else self.max_delta_rate * (now - at)
            change = goal - current
            if -step > change:
                change = -step
            if step < change:
                change = step
            self._delta_now = current = current + change
        elif current == 0.0:
            self._delta_now = current = current + 0.0
        self._delta_at = now
        tau = now + current
        if tau < self._last_tau:
            tau = self._last_tau
        self._last_tau = tau
        if tau > buffer.last_time + TIME_TOLERANCE:
            self._start = len(buffer)
            return self._hold(now, CommandReason.STALE_BUFFER)
        target, right = buffer.sample_values(tau, self._start)
        self._start = right
        # ExecutorBase.command's finish of a target list
        floats = self._project_floats
        if floats is not None:
            values = floats(target)  # finite, or it raised
        elif self._project is not None:  # a projection on arrays only
            return self._finish_recorded(
                np.array(target, dtype=np.float64), CommandReason.NEW, now, tau
            )
        elif all(map(math.isfinite, target)):
            values = target
        else:
            return self._hold(now, CommandReason.NON_FINITE_TARGET)
        clipped = False
        workspace = self._workspace
        if workspace is not None:
            outside = workspace.clip_floats(values)
            if outside is not None:
                values, clipped = outside, True
        if len(values) == 9:  # read-only from the start: on immutable bytes
            array = _from_bytes(_pack9(*values))
        else:
            array = np.array(values, dtype=np.float64)
            array.setflags(write=False)
        self._previous = array
        self._add_command(now, array)  # read-only and finite: read at the next fit
        return make_command(array, False, CommandReason.NEW, now, tau, clipped)

    def _hold(self, now: float, reason: CommandReason) -> Command:
        """Hold the previous target (which the estimator gets as this cycle's command)."""
        previous = self._previous
        if previous is not None:
            self._add_command(now, previous)
        return make_command(previous, True, reason, now)

    def _finish_recorded(
        self, target: FloatArray, reason: CommandReason, now: float, sampled_at: float | None
    ) -> Command:
        """:meth:`_finish_array`, its command's target then given to the estimator."""
        command = self._finish_array(target, reason, now, sampled_at)
        if command.target is not None:
            self._add_command(now, command.target)
        return command

    def _delta(self, now: float) -> float:
        """Delta at *now*: moved towards the estimate at no more than ``max_delta_rate``
        (TimeSampledExecutor's ``_tau`` and ``_next`` use it; :meth:`command` inlines all
        three)."""
        goal = self.estimator.estimate_s
        current = self._delta_now
        if goal != current:
            at = self._delta_at
            step = 0.0 if at == _NEVER else self.max_delta_rate * (now - at)
            # min(max(goal - current, -step), step) by comparisons (the same picks, signed
            # zeros included: max and min keep their first argument on a tie)
            change = goal - current
            if -step > change:
                change = -step
            if step < change:
                change = step
            self._delta_now = current = current + change
        elif current == 0.0:  # caught up: the step is + 0.0, which only turns -0.0 into 0.0
            self._delta_now = current = current + 0.0
        self._delta_at = now
        return current

    def _feedback(self, t_capture: float, pose: FloatArray, now: float) -> None:
        if type(pose) is np.ndarray and pose.ndim == 1 and pose.dtype == _FLOAT64:
            self._add_feedback_array(t_capture, pose)
        else:
            self.estimator.add_feedback(t_capture, pose[:3])


__all__ = ["AdaptiveLatencyAwareExecutor"]
