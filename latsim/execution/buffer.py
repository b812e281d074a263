"""The action buffer shared by every executor: stamped target points, linearly interpolated."""

from __future__ import annotations

from bisect import bisect_right
from typing import final

import numpy as np

from latsim.chunk import FloatArray

_Segment = tuple[float, float, list[float], list[float], list[float]]
"""``(t0, t1 - t0, x0, x1 - x0, x1)`` of one interpolation segment, in Python floats."""

TIME_TOLERANCE = 1e-9
"""Times closer than this (s) are the same instant: ``0.3 + 3 * 0.1`` must meet a cycle at 0.6."""


@final
class PointBuffer:
    """Target points ``(time, target)`` in increasing time, behind an anchor point.

    A time before the first point interpolates from the anchor to the first point; a time
    after the last point is the caller's business (each executor treats it differently),
    and :meth:`sample` clamps it to the last point.

    :param times: strictly increasing point times (s), shape ``(n,)``, ``n >= 1``.
    :param targets: absolute targets, shape ``(n, d)``.
    :param anchor_time: time of the anchor (s), at or before ``times[0]``.
    :param anchor_target: the anchor pose, shape ``(d,)``.
    """

    __slots__ = (
        "_anchor_values",
        "_nine",
        "_rows",
        "_segments",
        "_times",
        "anchor_target",
        "anchor_time",
        "first_time",
        "last_time",
        "targets",
    )

    def __init__(
        self,
        times: FloatArray,
        targets: FloatArray,
        anchor_time: float,
        anchor_target: FloatArray,
    ) -> None:
        self._times: list[float] = np.asarray(times, dtype=np.float64).tolist()
        self.first_time: float = self._times[0]
        """Time of the first point."""
        self.last_time: float = self._times[-1]
        """Time of the last point."""
        self.targets = targets
        self.anchor_time = float(anchor_time)
        self.anchor_target = anchor_target
        # Python-float forms, each built on first use and kept: a sample (every command
        # cycle) is then a bisect and one multiply-add per coordinate, and a chunk pays only
        # for the segments sampled before the next one replaces it (a few of its 16).
        self._rows: list[list[float]] | None = None
        self._anchor_values: list[float] | None = None
        self._segments: list[_Segment | None] = [None] * len(self._times)
        self._nine = targets.shape[-1] == 9

    @property
    def rows(self) -> list[list[float]]:
        """The targets as lists of Python floats (built on first use; shared: read-only)."""
        rows = self._rows
        if rows is None:
            rows = self._rows = self.targets.tolist()
        return rows

    def _row(self, index: int) -> list[float]:
        rows = self._rows
        return self.targets[index].tolist() if rows is None else rows[index]

    def _segment(self, right: int) -> _Segment:
        """Segment *right* (from point ``right - 1``, or the anchor, to point *right*) in
        Python floats: each number is the one the array arithmetic of :meth:`sample`
        computes, so both give the same bits."""
        end = self._row(right)
        if right == 0:
            t0 = self.anchor_time
            start = self._anchor_values
            if start is None:
                start = self._anchor_values = self.anchor_target.tolist()
        else:
            t0, start = self._times[right - 1], self._row(right - 1)
        delta = [b - a for a, b in zip(start, end, strict=True)]
        segment = (t0, self._times[right] - t0, start, delta, end)
        self._segments[right] = segment
        return segment

    def __len__(self) -> int:
        return len(self._times)

    def time(self, index: int) -> float:
        """Time of point *index* (0-based)."""
        return self._times[index]

    def sample(self, t: float, lo: int = 0) -> tuple[FloatArray, int]:
        """Linearly interpolated target at time *t*, and the index of the segment's right end.

        Points before *lo* are treated as dropped: *lo* only lets the search start later, the
        segment's earlier end may still be point ``lo - 1`` (or the anchor when ``lo == 0``).
        """
        times = self._times
        if t >= times[-1]:
            return self.targets[-1], len(times) - 1
        right = bisect_right(times, t, lo)
        if right == 0:
            t0, x0 = self.anchor_time, self.anchor_target
        else:
            t0, x0 = times[right - 1], self.targets[right - 1]
        t1, x1 = times[right], self.targets[right]
        if t1 <= t0:
            return x1, right
        w = (t - t0) / (t1 - t0)
        if w <= 0.0:
            return x0, right
        result: FloatArray = x0 + (x1 - x0) * w
        return result, right

    def sample_values(self, t: float, lo: int = 0) -> tuple[list[float], int]:
        """:meth:`sample` in Python floats, bit for bit: the interpolated target as a list
        (a fresh one, or one of the buffer's own rows, which the caller must not change)
        and the index of the segment's right end."""
        times = self._times
        if t >= times[-1]:
            return self._row(-1), len(times) - 1
        right = bisect_right(times, t, lo)
        t0, span, start, delta, end = self._segments[right] or self._segment(right)
        if not span > 0.0:  # t1 <= t0
            return end, right
        w = (t - t0) / span
        if w <= 0.0:
            return start, right
        return (mix9 if self._nine else mix)(start, delta, w), right

    def slope(self, t: float) -> FloatArray:
        """Time derivative of :meth:`sample` at *t* (per second): the slope of the segment
        that contains *t* (the later one at a point), zero at and after the last point."""
        times = self._times
        if t >= times[-1]:
            return np.zeros_like(self.targets[-1])
        right = bisect_right(times, t)
        if right == 0:
            t0, x0 = self.anchor_time, self.anchor_target
        else:
            t0, x0 = times[right - 1], self.targets[right - 1]
        t1, x1 = times[right], self.targets[right]
        if t1 <= t0 or t < t0:
            return np.zeros_like(x1)
        result: FloatArray = (x1 - x0) / (t1 - t0)
        return result


def mix(start: list[float], delta: list[float], w: float) -> list[float]:
    """``start + delta * w`` per coordinate, in Python floats (the bits of the array form)."""
    return [x + d * w for x, d in zip(start, delta, strict=True)]


def mix9(start: list[float], delta: list[float], w: float) -> list[float]:
    """:func:`mix` of nine coordinates (the 9-D poses of every rollout), unrolled: 2.5x
    faster than the comprehension."""
    x0, x1, x2, x3, x4, x5, x6, x7, x8 = start
    d0, d1, d2, d3, d4, d5, d6, d7, d8 = delta
    return [
        x0 + d0 * w,
        x1 + d1 * w,
        x2 + d2 * w,
        x3 + d3 * w,
        x4 + d4 * w,
        x5 + d5 * w,
        x6 + d6 * w,
        x7 + d7 * w,
        x8 + d8 * w,
    ]


def stamped(start: float, step: float, count: int) -> FloatArray:
    """``count`` times ``start, start + step, ...`` (s)."""
    return start + step * np.arange(count, dtype=np.float64)
