"""The action buffer shared by every executor: stamped target points, linearly interpolated."""

from __future__ import annotations

from bisect import bisect_right
from typing import final

import numpy as np

from latsim.chunk import FloatArray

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
        "_deltas",
        "_spans",
        "_starts",
        "_t0s",
        "_times",
        "anchor_target",
        "anchor_time",
        "rows",
        "targets",
    )

    def __init__(
        self,
        times: FloatArray,
        targets: FloatArray,
        anchor_time: float,
        anchor_target: FloatArray,
    ) -> None:
        self._times: list[float] = [float(t) for t in times]
        self.targets = targets
        self.anchor_time = float(anchor_time)
        self.anchor_target = anchor_target
        # Per-segment tables in Python floats, built once per chunk so that a sample (every
        # command cycle) is a bisect and one multiply-add per coordinate. Segment i ends at
        # point i and starts at point i - 1 (the anchor for i = 0). Each entry is the float
        # the array arithmetic of :meth:`sample` produces, so both give the same bits.
        rows: list[list[float]] = targets.tolist()
        self.rows = rows
        """The targets as lists of Python floats (read-only by convention: shared)."""
        starts = [anchor_target.tolist(), *rows[:-1]]
        self._starts = starts
        previous = np.concatenate((anchor_target[None, :], targets[:-1]))
        self._deltas: list[list[float]] = (targets - previous).tolist()
        t0s = [self.anchor_time, *self._times[:-1]]
        self._t0s = t0s
        self._spans = [t1 - t0 for t0, t1 in zip(t0s, self._times, strict=True)]

    def __len__(self) -> int:
        return len(self._times)

    @property
    def first_time(self) -> float:
        """Time of the first point."""
        return self._times[0]

    @property
    def last_time(self) -> float:
        """Time of the last point."""
        return self._times[-1]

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
            return self.rows[-1], len(times) - 1
        right = bisect_right(times, t, lo)
        span = self._spans[right]
        if not span > 0.0:
            return self.rows[right], right
        w = (t - self._t0s[right]) / span
        if w <= 0.0:
            return self._starts[right], right
        start, delta = self._starts[right], self._deltas[right]
        return [x + d * w for x, d in zip(start, delta, strict=True)], right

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


def stamped(start: float, step: float, count: int) -> FloatArray:
    """``count`` times ``start, start + step, ...`` (s)."""
    return start + step * np.arange(count, dtype=np.float64)
