"""Measurement: one timestamped sample of one stream; LazyFrame: a frame made on first use."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, final

import numpy as np
import numpy.typing as npt

from latsim.errors import DataError


@dataclass(frozen=True, slots=True)
class Measurement:
    """One sample of a sensor stream with its two timestamps.

    :param stream: name of the stream the sample belongs to (``"pose"``, ``"wrench"``, ...).
    :param t_capture: capture time ``t`` (s): receive time minus the calibrated observation
        latency of the stream. Every query in :mod:`latsim.sensing` orders by this time.
    :param t_receive: time (s) the sample reached the workstation, ``>= t_capture``.
    :param value: the sample: a vector (pose, wrench) or an image (``uint8``, H x W or
        H x W x 3 BGR). It is copied and made read-only, so a measurement never changes.
    """

    stream: str
    t_capture: float
    t_receive: float
    value: npt.NDArray[Any]

    def __post_init__(self) -> None:
        t_capture, t_receive = float(self.t_capture), float(self.t_receive)
        if not (math.isfinite(t_capture) and math.isfinite(t_receive)):
            raise DataError(
                f"Measurement of stream {self.stream!r} needs finite times in s, got "
                f"t_capture={t_capture!r}, t_receive={t_receive!r}"
            )
        if t_receive < t_capture:
            raise DataError(
                f"Measurement of stream {self.stream!r} must be received at or after its "
                f"capture, got t_capture={t_capture!r} > t_receive={t_receive!r}"
            )
        value = np.array(self.value)
        if value.dtype == object:
            raise DataError(
                f"Measurement of stream {self.stream!r} needs a numeric array value, "
                f"got {type(self.value).__name__}"
            )
        value.setflags(write=False)
        object.__setattr__(self, "t_capture", t_capture)
        object.__setattr__(self, "t_receive", t_receive)
        object.__setattr__(self, "value", value)

    @classmethod
    def _trusted(
        cls, stream: str, t_capture: float, t_receive: float, value: npt.NDArray[Any]
    ) -> Measurement:
        """Build without validating or copying: for stream buffers, whose samples were
        validated on append and whose *value* is a fresh read-only copy."""
        measurement = object.__new__(cls)
        object.__setattr__(measurement, "stream", stream)
        object.__setattr__(measurement, "t_capture", t_capture)
        object.__setattr__(measurement, "t_receive", t_receive)
        object.__setattr__(measurement, "value", value)
        return measurement


@final
class LazyFrame:
    """A camera frame whose image is made on first use, once.

    A simulator renders, and a driver may decode, only the frames an observation consumes:
    the frame stream carries a maker instead of pixels until :attr:`value` is read. To a
    frame :class:`~latsim.sensing.stream_buffer.StreamBuffer` and to
    :func:`~latsim.sensing.observation.assemble_observation` it is a :class:`Measurement`
    of a frame stream.

    :param stream: name of the frame stream.
    :param t_capture: capture time (s), finite.
    :param t_receive: receive time (s), finite and ``>= t_capture``.
    :param make: returns the image, a numeric array it does not keep: the array is made
        read-only, not copied.
    """

    __slots__ = ("_image", "_make", "stream", "t_capture", "t_receive")

    def __init__(
        self,
        stream: str,
        t_capture: float,
        t_receive: float,
        make: Callable[[], npt.NDArray[Any]],
    ) -> None:
        t_capture, t_receive = float(t_capture), float(t_receive)
        if not (math.isfinite(t_capture) and math.isfinite(t_receive)):
            raise DataError(
                f"LazyFrame of stream {stream!r} needs finite times in s, got "
                f"t_capture={t_capture!r}, t_receive={t_receive!r}"
            )
        if t_receive < t_capture:
            raise DataError(
                f"LazyFrame of stream {stream!r} must be received at or after its capture, "
                f"got t_capture={t_capture!r} > t_receive={t_receive!r}"
            )
        self.stream = stream
        self.t_capture = t_capture
        self.t_receive = t_receive
        self._make: Callable[[], npt.NDArray[Any]] | None = make
        self._image: npt.NDArray[Any] | None = None

    @property
    def made(self) -> bool:
        """Whether the image has been made (its value was read)."""
        return self._image is not None

    @property
    def value(self) -> npt.NDArray[Any]:
        """The image, made on the first read (read-only)."""
        image = self._image
        if image is None:
            assert self._make is not None
            image = np.asarray(self._make())
            if image.dtype == object or image.size == 0:
                raise DataError(
                    f"LazyFrame of stream {self.stream!r} needs a numeric, non-empty image, "
                    f"got {image.dtype} of shape {image.shape}"
                )
            image.setflags(write=False)
            self._image = image
            self._make = None  # the maker (and what it holds) is not needed any more
        return image


Sample = Measurement | LazyFrame
"""What a stream buffer holds and returns: a measurement, or a frame made on first use."""
