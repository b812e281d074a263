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
from latsim.sensing.encoders import encode_image_hog, encode_pose, encode_wrench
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
