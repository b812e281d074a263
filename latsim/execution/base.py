"""The executor interface and the bookkeeping every executor shares.

An executor sits between a policy and a controller driver. The driver calls, with the
current time ``now`` of its own clock:

- :meth:`Executor.wants_inference` to ask whether to start an inference now. ``True`` is a
  request: the driver starts one inference and later delivers its chunk with
  :meth:`Executor.on_chunk` (or reports failure with :meth:`Executor.on_inference_failed`).
  While that inference is in flight the executor answers ``False``.
- :meth:`Executor.on_chunk` when a chunk arrives.
- :meth:`Executor.command` once per command cycle, to get the :class:`Command` to send.
- :meth:`Executor.on_feedback`, only for an executor whose :attr:`Executor.wants_feedback`
  is true (the adaptive ``alae``), with every robot pose measurement received, before the
  cycle's command. The paper's strategies want none and are never called.

Executors read no clock: every time comes in as ``now``; time must never go backwards.
"""

from __future__ import annotations

import math
import struct
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from latsim.chunk import ActionChunk, FloatArray
from latsim.errors import InvalidChunkError, TimeWentBackwards
from latsim.execution.buffer import PointBuffer
from latsim.execution.command import Command, CommandReason, Workspace, make_command
from latsim.geometry.pose import project_pose9, project_pose9_floats

_pack9 = struct.Struct("=9d").pack
_from_bytes = np.frombuffer

TargetProjection = Callable[[FloatArray], FloatArray]
"""Maps an interpolated target back onto the valid pose set (e.g. Gram-Schmidt on 6D rotation)."""

Target = FloatArray | list[float]
"""A sampled target: an array, or the same numbers as a list of Python floats."""

FLOAT_FORMS: dict[TargetProjection, Callable[[list[float]], list[float]]] = {
    project_pose9: project_pose9_floats
}
"""Projections with a form on Python floats that returns the same numbers (bit for bit) and
raises the same errors; the executors use it on their per-cycle path. A form returns only
finite numbers (or raises), as :func:`~latsim.geometry.project_pose9_floats` does, so the
executor's finiteness check is not repeated."""


@runtime_checkable
class Executor(Protocol):
    """What the SimPy model, the real-time runner and the tests drive identically.

    Everything a driver may use is here, so a driver types against this protocol, not
    against :class:`ExecutorBase`.
    """

    @property
    def strategy(self) -> str:
        """The registered strategy name (``"be"``, ``"lae"``, ...)."""
        ...

    @property
    def inference_in_flight(self) -> bool:
        """Whether an inference this executor asked for has not yet delivered (or failed)."""
        ...

    @property
    def previous_target(self) -> FloatArray | None:
        """The last target issued (read-only), or ``None`` before the first one."""
        ...

    @property
    def chunks_accepted(self) -> int:
        """How many chunks :meth:`on_chunk` has accepted."""
        ...

    @property
    def wants_feedback(self) -> bool:
        """Whether the driver must forward pose measurements with :meth:`on_feedback`."""
        ...

    def wants_inference(self, now: float) -> bool:
        """Ask whether to start an inference now; ``True`` means the caller starts one."""
        ...

    def on_chunk(self, chunk: ActionChunk, now: float) -> None:
        """Hand over the chunk of the inference in flight, arrived at *now*."""
        ...

    def on_inference_failed(self, now: float) -> None:
        """Report that the inference in flight produced no chunk."""
        ...

    def command(self, now: float) -> Command:
        """Return the command for the cycle at *now*."""
        ...

    def on_feedback(self, t_capture: float, pose: FloatArray, now: float) -> None:
        """A robot pose measurement captured at *t_capture* (s), received by *now*: the
        pose stream's raw value (position first). Called once per measurement, in capture
        order, only if :attr:`wants_feedback`."""
        ...


class ExecutorBase(ABC):
    """Time checks, in-flight tracking, chunk validation and target finishing.

    Subclasses implement :meth:`_ready`, :meth:`_accept` and :meth:`_next`; they keep the
    accepted chunk's points in ``self._buffer`` (a :class:`PointBuffer`).

    :param workspace: box the position part of every target is clipped into.
    :param project: applied to every sampled target before clipping (e.g. re-orthonormalise
        the rotation part); its output must be finite or the executor holds.
    """

    strategy = "base"
    wants_feedback = False
    """Executors that need robot feedback (:meth:`on_feedback`) set this to ``True``."""

    def __init__(
        self,
        workspace: Workspace | None = None,
        project: TargetProjection | None = None,
    ) -> None:
        self._workspace = workspace
        self._project = project
        self._project_floats = None if project is None else FLOAT_FORMS.get(project)
        self._last_now = -math.inf
        self._in_flight = False
        self._dim: int | None = None
        self._previous: FloatArray | None = None
        self._buffer: PointBuffer | None = None
        self.chunks_accepted = 0

    # -- the interface -----------------------------------------------------------------

    @property
    def inference_in_flight(self) -> bool:
        """Whether an inference this executor asked for has not yet delivered."""
        return self._in_flight

    @property
    def previous_target(self) -> FloatArray | None:
        """The last target issued, or ``None`` before the first one."""
        return self._previous

    def interpolation_slope(self, t: float) -> FloatArray | None:
        """Slope (per second) of the newest chunk's interpolated targets at time *t*, e.g.
        a command's ``sampled_at``: a feed-forward speed for the controller. ``None`` before
        any chunk. Reads no state that :meth:`command` changes and changes none."""
        buffer = self._buffer
        return None if buffer is None else buffer.slope(t)

    def wants_inference(self, now: float) -> bool:
        self._advance(now, "wants_inference")
        if self._in_flight or not self._ready(now):
            return False
        self._in_flight = True
        return True

    def on_chunk(self, chunk: ActionChunk, now: float) -> None:
        """Accept *chunk* or raise :class:`InvalidChunkError`, leaving the buffer unchanged.

        Either way the inference in flight is over, so the executor may ask for another.
        """
        self._advance(now, "on_chunk")
        self._in_flight = False
        if not isinstance(chunk, ActionChunk):
            raise InvalidChunkError(f"on_chunk expected an ActionChunk, got {type(chunk).__name__}")
        if chunk.t_obs > now:
            raise InvalidChunkError(
                f"{self.strategy}: chunk observed at t_obs = {chunk.t_obs!r} s arrived at "
                f"now = {now!r} s; an observation cannot come from the future"
            )
        expected = self._dim if self._dim is not None else chunk.dim
        if chunk.dim != expected:
            raise InvalidChunkError(
                f"{self.strategy}: chunk has dimension {chunk.dim}, expected {expected} "
                f"like the chunks before it"
            )
        if self._workspace is not None and chunk.dim < self._workspace.dim:
            raise InvalidChunkError(
                f"{self.strategy}: chunk dimension {chunk.dim} is smaller than the "
                f"workspace's {self._workspace.dim} bounded coordinates"
            )
        self._dim = chunk.dim
        self._accept(chunk, now)
        self.chunks_accepted += 1

    def on_inference_failed(self, now: float) -> None:
        self._advance(now, "on_inference_failed")
        self._in_flight = False

    def on_feedback(self, t_capture: float, pose: FloatArray, now: float) -> None:
        self._advance(now, "on_feedback")
        self._feedback(t_capture, pose, now)

    def command(self, now: float) -> Command:
        # the per-cycle path: time check inline, targets in Python floats (numpy's per-call
        # overhead dominates on 9 numbers), one array at the end for the Command
        if not now >= self._last_now:
            self._advance(now, "command")
        self._last_now = now
        target, reason, sampled_at = self._next(now)
        if target is None:
            return make_command(self._previous, True, reason, now)
        if isinstance(target, list):
            floats = self._project_floats
            if floats is not None:
                values = floats(target)  # finite, or it raised
            elif self._project is not None:  # a projection on arrays only
                return self._finish_array(
                    np.array(target, dtype=np.float64), reason, now, sampled_at
                )
            elif all(map(math.isfinite, target)):
                values = target
            else:
                return make_command(self._previous, True, CommandReason.NON_FINITE_TARGET, now)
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
            return make_command(array, False, reason, now, sampled_at, clipped)
        return self._finish_array(target, reason, now, sampled_at)

    def _finish_array(
        self, target: FloatArray, reason: CommandReason, now: float, sampled_at: float | None
    ) -> Command:
        """:meth:`command`'s end for a target given as an array: the same steps in numpy."""
        if self._project is not None:
            target = self._project(target)
        values = target.tolist()
        if not all(map(math.isfinite, values)):
            return make_command(self._previous, True, CommandReason.NON_FINITE_TARGET, now)
        workspace = self._workspace
        clipped = workspace is not None and not workspace.contains(values)
        if clipped and workspace is not None:
            target = workspace.clip(target)
        # sampled targets are fresh arrays or read-only chunk rows: freezing needs no copy
        target.setflags(write=False)
        self._previous = target
        return make_command(target, False, reason, now, sampled_at, clipped)

    # -- subclass hooks ----------------------------------------------------------------

    @abstractmethod
    def _ready(self, now: float) -> bool:
        """Whether to ask for inference at *now* (no inference is in flight)."""

    @abstractmethod
    def _accept(self, chunk: ActionChunk, now: float) -> None:
        """Install a validated chunk that arrived at *now*."""

    @abstractmethod
    def _next(self, now: float) -> tuple[Target | None, CommandReason, float | None]:
        """The new target for *now* with its reason and sample time, or ``(None, reason, None)``
        to hold the previous one. The target is an array, or a list of Python floats (the
        faster path), which :meth:`command` never changes (it may be a buffer's own row)."""

    def _feedback(self, t_capture: float, pose: FloatArray, now: float) -> None:
        """Use a pose measurement (only called when :attr:`wants_feedback`); default: none."""
        return None

    # -- helpers -----------------------------------------------------------------------

    def _advance(self, now: float, method: str) -> None:
        if not now >= self._last_now:  # also catches NaN
            raise TimeWentBackwards(
                f"{type(self).__name__}.{method}: now = {now!r} s is earlier than "
                f"{self._last_now!r} s already seen (or not a number)"
            )
        self._last_now = now


if TYPE_CHECKING:  # mypy proves that every ExecutorBase is an Executor

    def _is_an_executor(executor: ExecutorBase) -> Executor:
        return executor
