"""The text a calibration monitor encodes in its QR code: a clock time in seconds.

The format is fixed-point seconds with six decimals (``'%.6f'``, microseconds), e.g.
``'1734567890.123456'`` for a wall-clock time or ``'12.345678'`` for a simulation time. The
simulated monitor (:func:`latsim.plant.camera.qr_time_text`) writes exactly this format; a
test checks that the two agree. Kept here, not imported from the simulator, so the
calibration runs on recordings of a real cell without the simulation package.
"""

from __future__ import annotations

import math
import re
from typing import Final

from latsim.errors import DataError

QR_TIME_DECIMALS: Final[int] = 6
"""Decimals of the encoded time: microseconds."""

_QR_TIME_PATTERN: Final = re.compile(r"[+-]?\d+(?:\.\d+)?")
"""A plain decimal number: what the monitor writes (no exponent, no 'nan' or 'inf')."""


def format_qr_time(t_display: float) -> str:
    """The QR text for clock time *t_display* (seconds), rounded to the microsecond.

    :raises DataError: if *t_display* is not finite.
    """
    if not math.isfinite(t_display):
        raise DataError(f"QR time must be a finite time in seconds, got {t_display!r}")
    return f"{t_display:.{QR_TIME_DECIMALS}f}"


def parse_qr_time(text: str) -> float:
    """The clock time (seconds) that *text* encodes; inverse of :func:`format_qr_time`.

    Surrounding whitespace is ignored; anything but a plain decimal number is rejected, so
    a QR code of something else in view (a URL, a label) is not mistaken for a time.

    :raises DataError: if *text* is not a decimal time in seconds.
    """
    stripped = text.strip()
    if _QR_TIME_PATTERN.fullmatch(stripped) is None:
        raise DataError(
            f"QR text must be a time in seconds like '12.345678' (format '%.6f'), got {text!r}"
        )
    return float(stripped)
