"""StreamBuffer: the timestamped samples of one sensor stream, queried by capture time.

A simulator appends about 10k samples per stream and episode and queries often, so the
buffer stores times (and vector values) in numpy arrays that grow by doubling (amortised
O(1) append) and answers every query by binary search (O(log n)). Image streams keep their
frozen :class:`~latsim.sensing.measurement.Measurement` objects (or
:class:`~latsim.sensing.measurement.LazyFrame` objects, made on first use) in a list instead,
because preallocating room for hundreds of frames would waste memory.

A live runtime appends each measurement when it is received, so a buffer holds what has
reached the workstation, and the newest sample at or before ``now`` is the newest received.

Capture times must increase strictly: a sample at or before the last one raises
:class:`~latsim.errors.TimeWentBackwards`. With ``keep_last`` the buffer retains only the
newest samples (a long real-time session at 60 Hz cannot keep every frame); a query that
would need a discarded sample raises :class:`~latsim.errors.DataError` instead of quietly
answering from the wrong sample.
"""

from __future__ import annotations

import math
import operator
from itertools import islice
from typing import Any, final

import numpy as np
import numpy.typing as npt

from latsim.chunk import FloatArray
from latsim.errors import ConfigError, DataError, LatsimError, TimeWentBackwards
from latsim.sensing.measurement import LazyFrame, Measurement, Sample

IntArray = npt.NDArray[np.int64]


@final
class StreamBuffer:
    """Samples of one stream in increasing capture time.

    :param name: stream name; appended measurements must carry it.
    :param dim: vector dimension for a vector stream (pose, wrench), stored in numpy
        arrays and interpolable; ``None`` for a frame stream (images), most-recent only.
    :param keep_last: retain only this many newest samples (``None``: keep all).
    :param capacity: initial room in samples; the storage doubles when full.
    """

    __slots__ = (
        "_dim",
        "_dropped",
        "_frames",
        "_keep_last",
        "_last_time",
        "_r",
        "_start",
        "_stop",
        "_t",
        "_v",
        "name",
    )

    def __init__(
        self,
        name: str,
        dim: int | None = None,
        *,
        keep_last: int | None = None,
        capacity: int = 1024,
    ) -> None:
        if dim is not None and dim < 1:
            raise ConfigError(f"StreamBuffer {name!r}: dim must be >= 1 or None, got {dim!r}")
        if keep_last is not None and keep_last < 1:
            raise ConfigError(
                f"StreamBuffer {name!r}: keep_last must be >= 1 or None, got {keep_last!r}"
            )
        capacity = max(int(capacity), 1)
        self.name = name
        self._dim = dim
        self._keep_last = keep_last
        self._t: FloatArray = np.empty(capacity, dtype=np.float64)
        self._r: FloatArray = np.empty(capacity, dtype=np.float64)
        self._v: FloatArray | None = (
            np.empty((capacity, dim), dtype=np.float64) if dim is not None else None
        )
        self._frames: list[Sample | None] | None = [] if dim is None else None
        self._start = 0
        self._stop = 0
        self._dropped = 0
        self._last_time = -math.inf

    @classmethod
    def from_arrays(
        cls,
        name: str,
        t_capture: npt.ArrayLike,
        values: npt.ArrayLike,
        t_receive: npt.ArrayLike | None = None,
    ) -> StreamBuffer:
        """Build a vector stream buffer from whole arrays (offline data).

        :param t_capture: strictly increasing capture times (s), shape ``(n,)``.
        :param values: samples, shape ``(n, d)``.
        :param t_receive: receive times (s), shape ``(n,)``; defaults to ``t_capture``.
        """
        t = np.asarray(t_capture, dtype=np.float64)
        v = np.asarray(values, dtype=np.float64)
        if t.ndim != 1 or v.ndim != 2 or v.shape[0] != t.shape[0]:
            raise DataError(
                f"stream {name!r}: expected t_capture (n,) and values (n, d), got "
                f"{t.shape} and {v.shape}"
            )
        r = t if t_receive is None else np.asarray(t_receive, dtype=np.float64)
        if r.shape != t.shape:
            raise DataError(
                f"stream {name!r}: expected t_receive of shape {t.shape}, got {r.shape}"
            )
        buffer = cls(name, int(v.shape[1]), capacity=max(t.shape[0], 1))
        check_stream_times(name, t, r)
        if not np.all(np.isfinite(v)):
            row = int(np.argwhere(~np.isfinite(v))[0, 0])
            raise DataError(f"stream {name!r}: expected finite values, row {row} is {v[row]}")
        n = t.shape[0]
        buffer._t[:n] = t
        buffer._r[:n] = r
        assert buffer._v is not None
        buffer._v[:n] = v
        buffer._stop = n
        if n:
            buffer._last_time = float(t[-1])
        return buffer

    # ------------------------------------------------------------------ appending

    @property
    def dim(self) -> int | None:
        """Vector dimension, or ``None`` for a frame stream."""
        return self._dim

    def append(self, measurement: Sample) -> None:
        """Append *measurement*; its capture time must be later than every earlier one.

        :param measurement: a :class:`Measurement`, or for a frame stream also a
            :class:`LazyFrame` (its image is not made here).
        :raises TimeWentBackwards: the capture time is at or before the last one.
        :raises DataError: wrong stream name, shape or a non-finite value, or a lazy frame
            for a vector stream.
        """
        if measurement.stream != self.name:
            raise DataError(
                f"StreamBuffer {self.name!r} expected a measurement of that stream, got one "
                f"of stream {measurement.stream!r}"
            )
        if self._frames is None:
            if isinstance(measurement, LazyFrame):
                raise DataError(
                    f"StreamBuffer {self.name!r} is a vector stream; a LazyFrame belongs in a "
                    "frame stream (StreamBuffer(name))"
                )
            self.append_sample(measurement.t_capture, measurement.t_receive, measurement.value)
            return
        self._check_next_time(measurement.t_capture)
        self._push(measurement.t_capture, measurement.t_receive)
        self._frames.append(measurement)
        self._retain()

    def append_sample(self, t_capture: float, t_receive: float, value: npt.ArrayLike) -> None:
        """Append one sample without building a :class:`Measurement` first (fast path).

        :param t_capture: capture time (s), later than the previous sample's.
        :param t_receive: receive time (s), ``>= t_capture``.
        :param value: vector of shape ``(dim,)``, or an image for a frame stream.
        """
        t_capture, t_receive = float(t_capture), float(t_receive)
        if self._frames is not None:
            self.append(Measurement(self.name, t_capture, t_receive, np.asarray(value)))
            return
        self._check_next_time(t_capture)
        if not (math.isfinite(t_receive) and t_receive >= t_capture):
            raise DataError(
                f"stream {self.name!r}: expected a finite t_receive >= t_capture="
                f"{t_capture!r}, got t_receive={t_receive!r}"
            )
        v = np.asarray(value, dtype=np.float64)
        if v.shape != (self._dim,):
            raise DataError(
                f"stream {self.name!r}: expected a value of shape ({self._dim},), got {v.shape}"
            )
        # a Python loop over a handful of floats is cheaper than numpy's per-call overhead
        if not all(map(math.isfinite, v.tolist())):
            raise DataError(f"stream {self.name!r}: expected finite values, got {v}")
        self._push(t_capture, t_receive)
        assert self._v is not None
        self._v[self._stop - 1] = v
        self._retain()

    def extend(
        self, t_capture: npt.ArrayLike, t_receive: npt.ArrayLike, values: npt.ArrayLike
    ) -> None:
        """Append samples in bulk: the same as :meth:`append_sample` row by row, checked at
        once (a batch of received samples costs a few numpy calls, not a loop of them).

        Nothing is appended if any row is wrong.

        :param t_capture: capture times (s), shape ``(n,)``, strictly increasing and later
            than every earlier sample.
        :param t_receive: receive times (s), shape ``(n,)``, each ``>= t_capture``.
        :param values: samples, shape ``(n, dim)``; a vector stream only.
        :raises TimeWentBackwards: a capture time is not later than the one before it.
        :raises DataError: wrong shapes, non-finite values or times, a receive time before
            its capture, or a frame stream.
        """
        if self._v is None:
            raise DataError(
                f"stream {self.name!r} holds frames; extend needs a vector stream "
                "(StreamBuffer(name, dim)), append frames one by one"
            )
        if (
            isinstance(t_capture, list)
            and isinstance(t_receive, list)
            and isinstance(values, list)
            and self._plain_rows_ok(t_capture, t_receive, values)
        ):
            # a handful of received samples as plain floats: checked in Python, which on
            # rows this few is several times cheaper than numpy calls
            self._push_rows(t_capture, t_receive, values, len(t_capture))
            return
        t = np.asarray(t_capture, dtype=np.float64)
        r = np.asarray(t_receive, dtype=np.float64)
        v = np.asarray(values, dtype=np.float64)
        n = t.shape[0] if t.ndim == 1 else -1
        if n == 0 and r.size == 0 and v.size == 0:
            return
        if n < 0 or r.shape != t.shape or v.shape != (n, self._dim):
            raise DataError(
                f"stream {self.name!r}: extend expected t_capture (n,), t_receive (n,) and "
                f"values (n, {self._dim}), got {t.shape}, {r.shape} and {v.shape}"
            )
        check_stream_times(self.name, t, r)
        if not t[0] > self._last_time:
            self._check_next_time(float(t[0]))
        if not np.isfinite(v).all():
            row = int(np.argwhere(~np.isfinite(v))[0, 0])
            raise DataError(f"stream {self.name!r}: expected finite values, got {v[row]}")
        self._push_rows(t, r, v, n)

    _PLAIN_ROWS = 64
    """Up to this many rows of plain floats are checked in Python by :meth:`extend`."""

    def _plain_rows_ok(self, t: list[Any], r: list[Any], v: list[Any]) -> bool:
        """Whether small lists of numbers are valid rows (False: let numpy check them, and
        say what is wrong). Checked with builtins over whole lists, not a loop per row."""
        n, isfinite = len(t), math.isfinite
        if n > self._PLAIN_ROWS or len(r) != n or len(v) != n:
            return False
        if n == 0:
            return True
        try:
            # strictly increasing capture times after the last sample, receive >= capture
            if not (t[0] > self._last_time and all(map(operator.lt, t, islice(t, 1, None)))):
                return False
            if not all(map(operator.ge, r, t)):
                return False
            # a sum is finite only if every term is (inf - inf is nan); one that overflows
            # is left to numpy, which accepts it
            if not (isfinite(sum(t)) and isfinite(sum(r))):
                return False
            if set(map(len, v)) != {self._dim} or not isfinite(sum(map(sum, v))):
                return False
        except TypeError:
            return False
        return True

    def _push_rows(self, t: Any, r: Any, v: Any, n: int) -> None:
        """Store *n* checked rows after the last sample."""
        if n == 0:
            return
        self._reserve(n)
        start, stop = self._stop, self._stop + n
        assert self._v is not None
        self._t[start:stop] = t
        self._r[start:stop] = r
        self._v[start:stop] = v
        self._stop = stop
        self._last_time = float(self._t[stop - 1])
        if self._keep_last is not None and stop - self._start > self._keep_last:
            excess = stop - self._start - self._keep_last
            self._start += excess
            self._dropped += excess

    def _reserve(self, n: int) -> None:
        """Room for *n* more samples after the last (compacting, or doubling as needed)."""
        capacity = self._t.shape[0]
        if self._stop + n <= capacity:
            return
        start, stop = self._start, self._stop
        count = stop - start
        new_capacity = capacity
        while 2 * (count + n) > new_capacity:
            new_capacity *= 2
        self._t = _moved(self._t, start, stop, new_capacity)
        self._r = _moved(self._r, start, stop, new_capacity)
        assert self._v is not None
        self._v = _moved(self._v, start, stop, new_capacity)
        self._start, self._stop = 0, count

    def _check_next_time(self, t: float) -> None:
        if not math.isfinite(t):
            raise DataError(f"stream {self.name!r}: expected a finite capture time, got {t!r}")
        if t <= self._last_time:
            raise TimeWentBackwards(
                f"stream {self.name!r}: capture times must increase strictly, got "
                f"t_capture={t!r} after {self._last_time!r}"
            )

    def _push(self, t_capture: float, t_receive: float) -> None:
        if self._stop == self._t.shape[0]:
            self._make_room()
        self._t[self._stop] = t_capture
        self._r[self._stop] = t_receive
        self._stop += 1
        self._last_time = t_capture

    def _make_room(self) -> None:
        start, stop = self._start, self._stop
        count = stop - start
        capacity = self._t.shape[0]
        new_capacity = capacity if 2 * count <= capacity else 2 * capacity
        self._t = _moved(self._t, start, stop, new_capacity)
        self._r = _moved(self._r, start, stop, new_capacity)
        if self._v is not None:
            self._v = _moved(self._v, start, stop, new_capacity)
        if self._frames is not None:
            del self._frames[:start]
        self._start, self._stop = 0, count

    def _retain(self) -> None:
        if self._keep_last is None or self._stop - self._start <= self._keep_last:
            return
        if self._frames is not None:
            self._frames[self._start] = None
        self._start += 1
        self._dropped += 1

    # ------------------------------------------------------------------ inspecting

    def __len__(self) -> int:
        return self._stop - self._start

    @property
    def discarded(self) -> int:
        """How many old samples ``keep_last`` has discarded so far."""
        return self._dropped

    @property
    def times(self) -> FloatArray:
        """Capture times (s) of the retained samples, a read-only view."""
        return _readonly(self._t[self._start : self._stop])

    @property
    def receive_times(self) -> FloatArray:
        """Receive times (s) of the retained samples, a read-only view."""
        return _readonly(self._r[self._start : self._stop])

    @property
    def values(self) -> FloatArray:
        """Retained samples of a vector stream, shape ``(n, dim)``, a read-only view."""
        return _readonly(self._vector_storage()[self._start : self._stop])

    @property
    def first_time(self) -> float:
        """Capture time of the oldest retained sample."""
        self._require_samples()
        return float(self._t[self._start])

    @property
    def last_time(self) -> float:
        """Capture time of the newest sample."""
        self._require_samples()
        return float(self._t[self._stop - 1])

    def measurement(self, position: int) -> Sample:
        """The retained sample at *position* (0 = oldest retained): a :class:`Measurement`
        (or, in a frame stream, the :class:`LazyFrame` appended)."""
        n = len(self)
        if not -n <= position < n:
            raise DataError(
                f"stream {self.name!r}: position must be in [{-n}, {n}), got {position}"
            )
        i = self._start + (position % n)
        if self._frames is not None:
            frame = self._frames[i]
            assert frame is not None
            return frame
        assert self._v is not None
        value = self._v[i].copy()
        value.flags.writeable = False
        return Measurement._trusted(self.name, float(self._t[i]), float(self._r[i]), value)

    # ------------------------------------------------------------------ querying

    def latest(self) -> Sample | None:
        """The newest sample, or ``None`` when the buffer is empty."""
        return self.measurement(-1) if len(self) else None

    def latest_at_or_before(self, t: float) -> Sample | None:
        """The newest sample captured at or before *t*, or ``None`` if there is none.

        :raises DataError: that sample was discarded (``keep_last``).
        """
        position = self.position_at_or_before(t)
        return None if position < 0 else self.measurement(position)

    def row_at_or_before(self, t: float) -> tuple[float, FloatArray] | None:
        """The capture time and value of the newest sample captured at or before *t* in a
        vector stream, or ``None`` if there is none: :meth:`latest_at_or_before` without a
        :class:`Measurement` or a copy. The value is a read-only view of the buffer's
        storage; a stored row is never written again, so the view keeps its values.

        :raises DataError: a frame stream, or that sample was discarded (``keep_last``).
        """
        values = self._v
        if values is None:
            self._vector_storage()  # raises, naming the stream
        assert values is not None
        stop = self._stop
        if t >= self._last_time and stop > self._start:
            i = stop - 1  # the newest sample: the common query, no search needed
        else:
            position = self.position_at_or_before(t)
            if position < 0:
                return None
            i = self._start + position
        return float(self._t[i]), _readonly(values[i])

    def position_at_or_before(self, t: float) -> int:
        """Position (0 = oldest retained) of the newest sample at or before *t*, -1 if none."""
        position = int(self._t[self._start : self._stop].searchsorted(t, side="right")) - 1
        if position < 0:
            self._check_not_discarded(t)
        return position

    def positions_at_or_before(self, ts: npt.ArrayLike) -> IntArray:
        """Vectorised :meth:`position_at_or_before` for query times *ts* of any order."""
        q = np.asarray(ts, dtype=np.float64)
        positions = np.searchsorted(self.times, q, side="right").astype(np.int64) - 1
        if self._dropped and np.any(positions < 0):
            self._check_not_discarded(float(np.min(q)))
        return positions

    def interpolate(self, t: float, *, clamp: bool = False) -> FloatArray:
        """Linear interpolation of a vector stream at capture time *t*.

        At a sample's own time the sample is returned exactly.

        :param clamp: outside the sampled range return the first/last sample instead of
            raising.
        :raises DataError: *t* is outside ``[first_time, last_time]`` and not *clamp*, or the
            stream is empty or a frame stream.
        """
        values = self._vector_storage()[self._start : self._stop]
        times = self._t[self._start : self._stop]
        t = float(t)
        n = times.shape[0]
        self._require_samples()
        if t < times[0] or t > times[-1] or math.isnan(t):
            self._check_not_discarded(t)
            if not clamp or math.isnan(t):
                raise DataError(self._range_message(t))
            return np.array(values[0] if t < times[0] else values[-1])
        right = int(times.searchsorted(t, side="right"))
        if right == n:
            return np.array(values[-1])
        t0, t1 = float(times[right - 1]), float(times[right])
        w = (t - t0) / (t1 - t0)
        result: FloatArray = (1.0 - w) * values[right - 1] + w * values[right]
        return result

    def interpolate_many(self, ts: npt.ArrayLike, *, clamp: bool = False) -> FloatArray:
        """Vectorised :meth:`interpolate` at times *ts* (shape ``(k,)``) -> ``(k, dim)``."""
        values = self.values
        times = self.times
        q = np.asarray(ts, dtype=np.float64)
        self._require_samples()
        if q.ndim != 1:
            raise DataError(f"stream {self.name!r}: expected query times (k,), got {q.shape}")
        if q.size == 0:
            return np.empty((0, values.shape[1]), dtype=np.float64)
        if np.any(np.isnan(q)):
            raise DataError(f"stream {self.name!r}: expected query times, got NaN")
        outside = (q < times[0]) | (q > times[-1])
        if np.any(outside):
            self._check_not_discarded(float(np.min(q)))
            if not clamp:
                raise DataError(self._range_message(float(q[outside][0])))
            q = np.clip(q, times[0], times[-1])
        if times.shape[0] == 1:
            return np.repeat(values[:1], q.shape[0], axis=0)
        left = np.clip(np.searchsorted(times, q, side="right") - 1, 0, times.shape[0] - 2)
        t0, t1 = times[left], times[left + 1]
        w = ((q - t0) / (t1 - t0))[:, None]
        result: FloatArray = (1.0 - w) * values[left] + w * values[left + 1]
        return result

    # ------------------------------------------------------------------ helpers

    def _vector_storage(self) -> FloatArray:
        if self._v is None:
            raise DataError(
                f"stream {self.name!r} holds frames; vector values and interpolation need a "
                "vector stream (StreamBuffer(name, dim))"
            )
        return self._v

    def _require_samples(self) -> None:
        if self._stop == self._start:
            raise DataError(f"stream {self.name!r} has no samples yet")

    def _check_not_discarded(self, t: float) -> None:
        if self._dropped and len(self) and t < self._t[self._start]:
            raise DataError(
                f"stream {self.name!r}: a query at t={t!r} needs samples before "
                f"{float(self._t[self._start])!r}, which keep_last={self._keep_last} discarded"
            )

    def _range_message(self, t: float) -> str:
        return (
            f"stream {self.name!r}: interpolation needs t in [{self.first_time!r}, "
            f"{self.last_time!r}] (no extrapolation), got {t!r}"
        )


def _moved(array: npt.NDArray[Any], start: int, stop: int, capacity: int) -> npt.NDArray[Any]:
    moved = np.empty((capacity, *array.shape[1:]), dtype=array.dtype)
    moved[: stop - start] = array[start:stop]
    return moved


def _readonly(view: FloatArray) -> FloatArray:
    view.flags.writeable = False
    return view


def check_stream_times(
    stream: str,
    t_capture: FloatArray,
    t_receive: FloatArray,
    out_of_order: type[LatsimError] = TimeWentBackwards,
) -> None:
    """Check one stream's time arrays: finite, capture strictly increasing, receive >= capture.

    :param stream: the stream's name, for the message.
    :param t_capture: capture times (s), shape ``(n,)``.
    :param t_receive: receive times (s), the same shape.
    :param out_of_order: raised when capture times do not increase (a file on disk that
        holds them is malformed data rather than a clock going back: pass ``DataError``).
    :raises DataError: on a non-finite time or a receive time before its capture time.
    """
    t, r = t_capture, t_receive
    # array methods rather than np.all/np.any: the same answers without their dispatch
    if not (np.isfinite(t).all() and np.isfinite(r).all()):
        raise DataError(f"stream {stream!r}: expected finite capture and receive times")
    if t.shape[0] > 1 and not (np.diff(t) > 0.0).all():
        k = int(np.argmin(np.diff(t) > 0.0))
        raise out_of_order(
            f"stream {stream!r}: capture times must increase strictly, got t_capture[{k + 1}]"
            f"={float(t[k + 1])!r} after t_capture[{k}]={float(t[k])!r}"
        )
    if (r < t).any():
        k = int(np.argmax(r < t))
        raise DataError(
            f"stream {stream!r}: expected t_receive >= t_capture, row {k} has "
            f"t_receive={float(r[k])!r} < t_capture={float(t[k])!r}"
        )
