"""Evaluation-mode observation assembly: every modality from its most recent measurement.

At evaluation time nothing from the future exists, so each modality uses the newest
measurement captured at or before the query time (paper, "Policy instantiation"). The
observation is stamped ``t_obs`` = **the capture time of the anchor (pose) measurement**,
not the query time: the actions are relative to that pose, and the latency-aware executor
stamps action ``i`` at ``t_obs + i*dt``, so ``t_obs`` must be the time at which the anchor
pose was true. The other modalities may be older (the camera lags ~82 ms); their capture
times are reported in :attr:`AssembledObservation.capture_times`.

"Newest at or before the query time" is by capture time. A live runtime appends every
measurement to its buffer when it is received, so there it is the newest measurement
*received* by ``now``: the simulated cell delivers each stream's samples after their
observation latency, and a real driver when they arrive. A modality may also be *fixed*:
fed a constant vector instead of a stream (a camera that is switched off feeds zeros).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np
import numpy.typing as npt

from latsim.chunk import FloatArray
from latsim.errors import ConfigError, DataError
from latsim.geometry import pose7_to_pose9
from latsim.sensing.encoders import (
    POSE_DIM,
    WRENCH_DIM,
    encode_image_hog,
    encode_pose,
    encode_wrench,
)
from latsim.sensing.layout import PAPER_LAYOUT, ObservationLayout
from latsim.sensing.stream_buffer import StreamBuffer

Encoder = Callable[[npt.NDArray[Any]], FloatArray]
"""A modality encoder: raw measurement value -> vector of the modality's dimension."""

DEFAULT_ENCODERS: Mapping[str, Encoder] = MappingProxyType(
    {"pose": encode_pose, "wrench": encode_wrench, "image": encode_image_hog}
)
"""Encoders of the paper's modalities, by modality name."""


@dataclass(frozen=True, slots=True)
class AssembledObservation:
    """An assembled observation ``o_t`` with its timing.

    ``latsim.policy.Observation(t_obs=a.t_obs, vector=a.vector, anchor=a.anchor)`` turns it
    into the policy's input (sensing sits below policy, so it cannot build that itself).

    :param vector: ``o_t``, shape ``(layout.dim,)`` (615 for the paper), read-only.
    :param t_obs: capture time (s) of the anchor measurement: the stamp of the observation.
    :param anchor: the encoded anchor pose ``x_obs`` (9D), read-only.
    :param t_query: the time the observation was assembled for (>= ``t_obs``).
    :param capture_times: capture time (s) of the measurement used for each modality.
    """

    vector: FloatArray
    t_obs: float
    anchor: FloatArray
    t_query: float
    capture_times: Mapping[str, float]


def assemble_observation(
    t: float,
    buffers: Mapping[str, StreamBuffer],
    layout: ObservationLayout = PAPER_LAYOUT,
    encoders: Mapping[str, Encoder] = DEFAULT_ENCODERS,
    *,
    fixed: Mapping[str, FloatArray] | None = None,
) -> AssembledObservation:
    """Assemble ``o_t`` from the newest measurement at or before *t* of every modality.

    :param t: query time (s), usually ``now``.
    :param buffers: one stream buffer per modality, keyed by modality name.
    :param layout: modalities and their order; its anchor gives ``t_obs`` and ``x_obs``.
    :param encoders: encoder per modality name.
    :param fixed: modalities fed a constant, already encoded vector instead of a stream
        (e.g. zeros for a camera that is off); they need no buffer and have no capture
        time. The anchor cannot be fixed.
    :raises ConfigError: a modality has no buffer or no encoder, or the anchor is fixed.
    :raises DataError: a modality has no measurement at or before *t*, or encodes to the
        wrong length.
    """
    parts: dict[str, FloatArray] = {}
    capture_times: dict[str, float] = {}
    if fixed and layout.anchor in fixed:
        raise ConfigError(
            f"observation anchor {layout.anchor!r} stamps t_obs and cannot be a fixed modality"
        )
    for modality in layout.modalities:
        name = modality.name
        if fixed and name in fixed:
            parts[name] = fixed[name]
            continue
        if name not in buffers or name not in encoders:
            raise ConfigError(
                f"observation modality {name!r} needs a buffer and an encoder; buffers "
                f"{sorted(buffers)}, encoders {sorted(encoders)}"
            )
        measurement = buffers[name].latest_at_or_before(t)
        if measurement is None:
            raise DataError(
                f"observation at t={t!r} needs a measurement of modality {name!r} captured "
                f"at or before it; stream {buffers[name].name!r} has "
                + (f"its first at {buffers[name].first_time!r}" if len(buffers[name]) else "none")
            )
        parts[name] = encoders[name](measurement.value)
        capture_times[name] = measurement.t_capture
    vector = layout.concatenate(parts)
    vector.setflags(write=False)
    anchor = np.array(parts[layout.anchor], dtype=np.float64)
    anchor.setflags(write=False)
    return AssembledObservation(
        vector=vector,
        t_obs=capture_times[layout.anchor],
        anchor=anchor,
        t_query=float(t),
        capture_times=MappingProxyType(capture_times),
    )


# How a bound assembler encodes one modality (see ObservationAssembler).
_FIXED, _POSE7, _ROW, _GENERIC = 0, 1, 2, 3


class ObservationAssembler:
    """:func:`assemble_observation` bound to one set of buffers, layout, encoders and fixed
    modalities: the same observation, bit for bit, without re-deciding per call what the
    layout and the encoders are (a runtime assembles one every inference).

    Bound once, it reads each vector stream's newest row in place
    (:meth:`~latsim.sensing.StreamBuffer.row_at_or_before`, no :class:`Measurement` per
    modality), encodes a 7-D pose with :func:`~latsim.geometry.pose7_to_pose9` only when
    its quaternion's bits differ from the previous call's (the position is copied, the
    rotation columns reused: the same floats) and writes every block into the vector
    directly (a buffer's rows were checked finite when appended; every other block is
    checked here). Anything it does not recognise (another encoder, a frame stream) goes through
    the modality's encoder as in :func:`assemble_observation`; any failure (a missing
    buffer or encoder, no measurement yet, a block of the wrong length) is reported by
    :func:`assemble_observation` itself, with its message.

    :param buffers: one stream buffer per streamed modality, by modality name (read at
        every :meth:`assemble`; the mapping is not copied, the buffers are bound).
    :param layout: modalities and their order.
    :param encoders: encoder per modality name.
    :param fixed: constant, already encoded modalities (see :func:`assemble_observation`).
    """

    __slots__ = ("_anchor", "_buffers", "_dim", "_encoders", "_fixed", "_layout", "_plan", "_quat")

    def __init__(
        self,
        buffers: Mapping[str, StreamBuffer],
        layout: ObservationLayout = PAPER_LAYOUT,
        encoders: Mapping[str, Encoder] = DEFAULT_ENCODERS,
        *,
        fixed: Mapping[str, FloatArray] | None = None,
    ) -> None:
        self._buffers = buffers
        self._layout = layout
        self._encoders = encoders
        self._fixed = fixed
        self._anchor = layout.anchor
        self._dim = layout.dim
        self._quat: tuple[bytes, list[float]] | None = None
        self._plan = _plan(buffers, layout, encoders, fixed)

    def assemble(self, t: float) -> AssembledObservation:
        """The observation at *t*, exactly :func:`assemble_observation`'s."""
        parts = self.assemble_parts(t)
        if parts is None:
            return self._generic(t)
        vector, t_obs, anchor, capture_times = parts
        return AssembledObservation(
            vector=vector,
            t_obs=t_obs,
            anchor=anchor,
            t_query=float(t),
            capture_times=MappingProxyType(capture_times),
        )

    def assemble_parts(
        self, t: float
    ) -> tuple[FloatArray, float, FloatArray, dict[str, float]] | None:
        """``(vector, t_obs, anchor, capture_times)`` of the observation at *t*: the
        arrays fresh, finite and read-only, ``t_obs`` a finite float. ``None`` where
        :func:`assemble_observation` would raise, a block is not finite (a policy's
        observation refuses it) or this assembler does not apply: call :meth:`assemble`
        then, for the observation or its error.

        :raises DataError: the newest sample at or before *t* was discarded (``keep_last``),
            as :func:`assemble_observation` raises."""
        plan = self._plan
        if plan is None:
            return None
        vector = np.empty(self._dim, dtype=np.float64)
        capture_times: dict[str, float] = {}
        anchor_name = self._anchor
        anchor: FloatArray | None = None
        for name, start, stop, kind, source, encoder in plan:
            if kind == _FIXED:
                vector[start:stop] = source
                continue
            if kind == _GENERIC:
                measurement = source.latest_at_or_before(t)
                if measurement is None:
                    return None
                assert encoder is not None
                code = np.asarray(encoder(measurement.value), dtype=np.float64).reshape(-1)
                if code.shape != (stop - start,) or not np.isfinite(code).all():
                    return None
                t_capture = measurement.t_capture
            else:
                found = source.row_at_or_before(t)
                if found is None:
                    return None
                t_capture, row = found
                code = self._pose9(row) if kind == _POSE7 else row
            vector[start:stop] = code
            capture_times[name] = t_capture
            if name == anchor_name:
                anchor = np.array(code, dtype=np.float64)
        assert anchor is not None
        vector.setflags(write=False)
        anchor.setflags(write=False)
        return vector, capture_times[anchor_name], anchor, capture_times

    def _pose9(self, row: FloatArray) -> FloatArray:
        """:func:`~latsim.sensing.encode_pose` of a finite 7-D row (a buffer's rows are
        checked finite when appended): the rotation columns are computed once per distinct
        quaternion (compared bit for bit, so a -0.0 is not a 0.0)."""
        key = row[3:].tobytes()
        cached = self._quat
        if cached is None or cached[0] != key:
            cached = self._quat = (key, pose7_to_pose9(row)[3:].tolist())
        px, py, pz = row[:3].tolist()
        return np.array((px, py, pz, *cached[1]), dtype=np.float64)

    def _generic(self, t: float) -> AssembledObservation:
        return assemble_observation(
            t, self._buffers, self._layout, self._encoders, fixed=self._fixed
        )


_Step = tuple[str, int, int, int, Any, Encoder | None]
"""One modality of a bound assembler: name, vector slice, kind, buffer or fixed value,
encoder."""


def _plan(
    buffers: Mapping[str, StreamBuffer],
    layout: ObservationLayout,
    encoders: Mapping[str, Encoder],
    fixed: Mapping[str, FloatArray] | None,
) -> list[_Step] | None:
    """How to assemble each modality, in layout order; ``None`` where
    :func:`assemble_observation` must decide (and say what is wrong)."""
    plan: list[_Step] = []
    for modality in layout.modalities:
        name = modality.name
        where = layout.slice(name)
        start, stop = int(where.start), int(where.stop)
        if fixed and name in fixed:
            if name == layout.anchor:
                return None  # refused by assemble_observation
            value = np.asarray(fixed[name], dtype=np.float64).reshape(-1)
            if value.shape != (stop - start,) or not np.isfinite(value).all():
                return None
            plan.append((name, start, stop, _FIXED, value, None))
            continue
        buffer, encoder = buffers.get(name), encoders.get(name)
        if buffer is None or encoder is None:
            return None
        kind = _GENERIC
        if encoder is encode_pose and buffer.dim == 7 and stop - start == POSE_DIM:
            kind = _POSE7
        elif encoder is encode_wrench and buffer.dim == WRENCH_DIM == stop - start:
            kind = _ROW
        plan.append((name, start, stop, kind, buffer, encoder))
    return plan
