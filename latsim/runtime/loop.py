"""The sans-IO run loop: measurements and command cycles in, commands and inference requests out.

One :class:`Runtime` sits between the sensors, an executor, a policy and a trace. Its
driver (the SimPy cell, a real-time runner, a test) owns the clock and the I/O and calls:

- :meth:`Runtime.on_cycle` once per command cycle (every EGM feedback) with ``now``. It
  returns the :class:`~latsim.execution.Command` to send and, when the executor asks for
  an inference and every stream has delivered, an :class:`InferenceRequest` holding the
  observation to infer on. The driver starts that inference however it likes.
- :meth:`Runtime.infer` to run the policy on a request, wherever the driver runs it (at
  once in the simulation, in a worker in real time); the compute time is measured on the
  runtime's injected :class:`~latsim.clock.Clock`.
- :meth:`Runtime.on_chunk` when the chunk arrives. It records the inference, hands the
  chunk to the executor and, for executors that infer back to back, may return the next
  request at once.

Observations are assembled as :func:`latsim.sensing.assemble_observation` does (by an
:class:`~latsim.sensing.ObservationAssembler` bound to the runtime's buffers) from
:class:`~latsim.sensing.StreamBuffer` objects that the
:class:`~latsim.runtime.ports.MeasurementSource` fills with what has been received by
``now``, so every modality is its newest received measurement and ``t_obs`` is the pose's
capture time. Nothing here reads a clock except to time the policy, and nothing waits.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from latsim.chunk import ActionChunk, FloatArray
from latsim.clock import Clock
from latsim.errors import ConfigError
from latsim.execution import Command, ExecutorBase
from latsim.policy import Observation, Policy
from latsim.runtime.ports import MeasurementSource
from latsim.sensing import (
    DEFAULT_ENCODERS,
    PAPER_LAYOUT,
    Encoder,
    ObservationAssembler,
    ObservationLayout,
    StreamBuffer,
    encode_image_hog,
)
from latsim.trace import RowWriter, TraceRecorder

PAPER_STREAMS: Mapping[str, int | None] = MappingProxyType({"pose": 7, "wrench": 6, "image": None})
"""The raw stream behind each of the paper's modalities, by modality name: its vector
dimension, or ``None`` for frames. Pose as EGM sends it ``(x, y, z, qw, qx, qy, qz)``; the
wrench gravity-compensated, in the sensor frame; camera frames."""

FEEDBACK_STREAM = "pose"
"""The stream forwarded to executors that want feedback (:attr:`Executor.wants_feedback`)."""

HISTORY = 256
"""Samples a runtime keeps per vector stream (it needs only the newest; a long session must
not grow without bound)."""

FRAME_HISTORY = 4
"""Frames a runtime keeps: few, since a used frame holds its image (230 kB at 320 x 240),
and holding many would keep the memory of every rendered frame from being reused."""


def record_command(
    trace: TraceRecorder,
    now: float,
    target: FloatArray | None,
    hold: bool,
    reason: str,
    **extra: Any,
) -> None:
    """Append the setpoint of one command cycle to the trace's ``command`` stream (NaN: none)."""
    x, y, z = (np.nan, np.nan, np.nan) if target is None else target[:3].tolist()
    trace.add("command", now, x=x, y=y, z=z, hold=hold, reason=reason, **extra)


COMMAND_COLUMNS = ("x", "y", "z", "hold", "reason", "sampled_at", "in_flight")
"""Columns of the runtime's ``command`` rows (:func:`record_command` with the runtime's
extras ``sampled_at`` and ``in_flight``)."""
INFERENCE_COLUMNS = ("t_obs", "t_frame", "t_arrival", "latency_s", "compute_s")
"""Columns of the ``inference`` rows."""
CHUNK_COLUMNS = ("t_obs", "a1_x", "a1_y", "a1_z")
"""Columns of the ``chunk`` rows."""


@dataclass(frozen=True, slots=True, eq=False)
class InferenceRequest:
    """Start an inference on this observation.

    :param observation: the policy input, stamped with the pose's capture time ``t_obs``.
    :param t_request: the ``now`` it was assembled and asked for at (s).
    :param capture_times: capture time (s) of the measurement used per streamed modality.
    """

    observation: Observation
    t_request: float
    capture_times: Mapping[str, float]


@dataclass(frozen=True, slots=True, eq=False)
class InferenceResult:
    """A policy's answer to a request.

    :param chunk: the action chunk.
    :param compute_s: the policy's compute time on the runtime's clock (s).
    """

    chunk: ActionChunk
    compute_s: float


class Cycle(NamedTuple):
    """What to do at one command cycle (an immutable named tuple: one per cycle, built in
    one call).

    :param command: the executor's command (its target may be ``None``: send nothing).
    :param inference: an inference to start now, or ``None``.
    """

    command: Command
    inference: InferenceRequest | None


class Runtime:
    """The loop between measurement streams, one executor, one policy and a trace.

    :param executor: BE, NAE, LAE or any :class:`~latsim.execution.ExecutorBase`.
    :param policy: evaluated on every requested observation by :meth:`infer`.
    :param sensors: fills the stream buffers with what has been received by ``now``.
    :param clock: times the policy's compute (a :class:`~latsim.clock.WallClock` in the
        simulation too: compute time is real time).
    :param trace: receives the ``command``, ``inference`` and ``chunk`` rows.
    :param layout: the observation's modalities.
    :param streams: per modality, the raw stream's vector dimension (``None``: frames).
    :param blank: modalities fed a constant zero vector instead of a stream (the
        simulated cell without its camera).
    :param history: samples kept per vector stream (frames: :data:`FRAME_HISTORY`).
    """

    def __init__(
        self,
        executor: ExecutorBase,
        policy: Policy,
        sensors: MeasurementSource,
        *,
        clock: Clock,
        trace: TraceRecorder,
        layout: ObservationLayout = PAPER_LAYOUT,
        streams: Mapping[str, int | None] = PAPER_STREAMS,
        blank: Collection[str] = (),
        history: int = HISTORY,
    ) -> None:
        self._executor = executor
        self._policy = policy
        self._sensors = sensors
        self._clock = clock
        self._trace = trace
        self._layout = layout
        unknown = sorted(set(blank) - set(layout.names))
        missing = sorted(set(layout.names) - set(blank) - set(streams))
        if unknown or missing:
            raise ConfigError(
                f"Runtime: blank modalities must be in the layout {list(layout.names)} "
                f"(unknown {unknown}) and every other modality needs a stream (missing "
                f"{missing}, streams {sorted(streams)})"
            )
        self._fixed: dict[str, FloatArray] = {}
        for name in blank:
            zeros = np.zeros(layout.modality_dim(name))
            zeros.setflags(write=False)
            self._fixed[name] = zeros
        self._buffers: dict[str, StreamBuffer] = {
            name: StreamBuffer(
                name,
                streams[name],
                keep_last=history if streams[name] is not None else FRAME_HISTORY,
            )
            for name in layout.names
            if name not in self._fixed
        }
        self._frame_modality = next((name for name in self._buffers if streams[name] is None), None)
        encoders: dict[str, Encoder] = dict(DEFAULT_ENCODERS)
        if self._frame_modality is not None:
            encoders[self._frame_modality] = self._encode_frame
        self._encoders = encoders
        self._assembler = ObservationAssembler(self._buffers, layout, encoders, fixed=self._fixed)
        self._last_frame: npt.NDArray[Any] | None = None
        self._last_frame_code: FloatArray | None = None
        self._ready = False
        # the trace's row writers, made at the first row (a trace may be shared)
        self._command_row: RowWriter | None = None
        self._inference_row: RowWriter | None = None
        self._chunk_row: RowWriter | None = None
        self._fed_until = -np.inf
        self._deferred: float | None = None  # the cycle whose observation waits
        self._wants_feedback = bool(executor.wants_feedback)  # a class constant
        if self._wants_feedback and FEEDBACK_STREAM not in self._buffers:
            raise ConfigError(
                f"Runtime: strategy {executor.strategy!r} needs robot feedback, but the "
                f"layout has no {FEEDBACK_STREAM!r} stream (streams {sorted(self._buffers)})"
            )
        self.inferences = 0
        """Chunks that have arrived (executed or not)."""

    @property
    def executor(self) -> ExecutorBase:
        """The executor this runtime drives."""
        return self._executor

    @property
    def buffers(self) -> Mapping[str, StreamBuffer]:
        """The stream buffers, by modality name (what has been received so far)."""
        return MappingProxyType(self._buffers)

    # -- the driver's calls ------------------------------------------------------------

    def on_cycle(self, now: float, *, defer_observation: bool = False) -> Cycle:
        """One command cycle at *now*: maybe request an inference, then command.

        An executor that wants feedback (``alae``) first gets every pose measurement
        received since the previous cycle (:meth:`~latsim.execution.Executor.on_feedback`).
        The executor is asked whether it wants an inference only once every stream has
        delivered a measurement (before that no observation could be assembled).

        :param defer_observation: leave the wanted inference's observation unassembled
            (``inference`` is then ``None``) until :meth:`take_deferred_request`, so a
            real-time loop can send the command first. Assembling reads only what the
            sensors delivered by *now* and changes nothing the command depends on, so the
            request is the one this cycle would have returned, as long as no measurement
            is pushed in between.
        """
        executor = self._executor
        if self._wants_feedback:
            self._forward_feedback(now)
        request = None  # _request_if_wanted, inline: this runs every cycle
        if (self._ready or self._streams_ready(now)) and executor.wants_inference(now):
            if defer_observation:
                self._deferred = now
            else:
                request = self._observe(now)
        command = executor.command(now)
        # the row record_command writes with the extras sampled_at and in_flight, as a tuple
        write = self._command_row
        if write is None:
            write = self._command_row = self._trace.writer("command", COMMAND_COLUMNS)
        target, sampled_at = command.target, command.sampled_at
        if target is None:
            x = y = z = np.nan
        else:
            x, y, z = target[:3].tolist()
        write(
            (
                float(now),
                x,
                y,
                z,
                command.hold,
                command.reason,
                np.nan if sampled_at is None else sampled_at,
                executor.inference_in_flight,
            )
        )
        # the named tuple built as the tuple it is (its generated __new__ is a Python call)
        return tuple.__new__(Cycle, (command, request))

    def take_deferred_request(self) -> InferenceRequest | None:
        """The inference request :meth:`on_cycle` deferred (``defer_observation``), its
        observation assembled now for that cycle's time; ``None`` if none waits."""
        at = self._deferred
        if at is None:
            return None
        self._deferred = None
        return self._observe(at)

    def infer(self, request: InferenceRequest) -> InferenceResult:
        """Run the policy on *request*'s observation and time it on the runtime's clock."""
        clock = self._clock
        t0 = clock.now()
        chunk = self._policy.predict([request.observation])
        return InferenceResult(chunk, clock.now() - t0)

    def on_chunk(
        self,
        request: InferenceRequest,
        result: InferenceResult,
        now: float,
        *,
        latency_s: float | None = None,
        compute_s: float | None = None,
        execute: bool = True,
    ) -> InferenceRequest | None:
        """The chunk of *request* arrived at *now*: record it, hand it to the executor.

        :param latency_s: the inference latency to record (default ``now - t_request``;
            the simulation records the latency it drew).
        :param compute_s: the compute time to record, or ``None`` to record none (the
            simulation records it only when it adds it to the latency).
        :param execute: ``False`` once the run has ended: the arrival is recorded, the
            chunk is not executed and no inference follows.
        :returns: the next request, for an executor that infers back to back. A chunk that
            arrived at the instant it was requested is not re-requested at that instant:
            nothing can have changed, so it would be the same inference again, without
            end; the next request then comes from the next command cycle.
        """
        self.inferences += 1
        chunk = result.chunk
        t_frame = (
            None
            if self._frame_modality is None
            else request.capture_times.get(self._frame_modality)
        )
        if self._inference_row is None or self._chunk_row is None:
            self._inference_row = self._trace.writer("inference", INFERENCE_COLUMNS)
            self._chunk_row = self._trace.writer("chunk", CHUNK_COLUMNS)
        self._inference_row(
            (
                float(request.t_request),
                request.observation.t_obs,
                np.nan if t_frame is None else t_frame,
                now,
                now - request.t_request if latency_s is None else latency_s,
                np.nan if compute_s is None else compute_s,
            )
        )
        first = chunk.targets[0]
        self._chunk_row(
            (float(now), chunk.t_obs, float(first[0]), float(first[1]), float(first[2]))
        )
        if not execute:
            return None
        self._executor.on_chunk(chunk, now)
        if now > request.t_request:
            return self._request_if_wanted(now)
        return None

    # -- internals ---------------------------------------------------------------------

    def _request_if_wanted(self, now: float) -> InferenceRequest | None:
        if not (self._ready or self._streams_ready(now)):
            return None
        if not self._executor.wants_inference(now):
            return None
        return self._observe(now)

    def _forward_feedback(self, now: float) -> None:
        """Hand the executor every pose measurement received since the last cycle."""
        buffer = self._buffers[FEEDBACK_STREAM]  # checked at construction
        self._sensors.receive(now, {FEEDBACK_STREAM: buffer})
        if not len(buffer):
            return
        times = buffer.times
        first = int(np.searchsorted(times, self._fed_until, side="right"))
        if first >= len(times):
            return
        values = buffer.values
        executor = self._executor
        for i in range(first, len(times)):
            executor.on_feedback(float(times[i]), values[i], now)
        self._fed_until = float(times[-1])

    def _streams_ready(self, now: float) -> bool:
        """Whether every stream has delivered; asks only the streams still empty."""
        buffers = self._buffers
        empty = {name: buffer for name, buffer in buffers.items() if not len(buffer)}
        if empty:
            self._sensors.receive(now, empty)
        self._ready = all(len(buffer) for buffer in buffers.values())
        return self._ready

    def _observe(self, now: float) -> InferenceRequest:
        self._sensors.receive(now, self._buffers)
        assembler = self._assembler
        parts = assembler.assemble_parts(now)
        if parts is None:  # raises what assemble_observation raises, or assembles
            assembled = assembler.assemble(now)
            observation = Observation(
                t_obs=assembled.t_obs, vector=assembled.vector, anchor=assembled.anchor
            )
            return InferenceRequest(observation, now, assembled.capture_times)
        vector, t_obs, anchor, capture_times = parts
        # what Observation's constructor checks and copies, the assembler has made sure of
        observation = Observation.trusted(t_obs, vector, anchor)
        return InferenceRequest(observation, now, MappingProxyType(capture_times))

    def _encode_frame(self, image: npt.NDArray[Any]) -> FloatArray:
        # Frames only get newer, so a frame used again is the one used last: encode it once.
        if image is not self._last_frame:
            self._last_frame_code = encode_image_hog(image)
            self._last_frame = image
        assert self._last_frame_code is not None
        return self._last_frame_code


__all__ = [
    "FRAME_HISTORY",
    "HISTORY",
    "PAPER_STREAMS",
    "Cycle",
    "InferenceRequest",
    "InferenceResult",
    "Runtime",
    "record_command",
]
