"""The F/T sensor model as it was before its compiled kernels (issue 14), kept as the
oracle of tests/plant/test_ft_kernel.py: ``latsim.plant.ft_sensor`` must give the same
samples bit for bit. Not used by latsim; change it only together with the model (and say
so). The model is described in ``latsim.plant.ft_sensor``'s module docstring.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np
import numpy.typing as npt

from latsim.chunk import FloatArray
from latsim.errors import DataError, LatsimError, TimeWentBackwards
from latsim.plant.ft_sensor import FTSample, FTSensorParams, Vector6

_TICK_TOLERANCE: Final[float] = 1e-6

Floats = Sequence[float] | FloatArray
"""A short vector given as a sequence of floats or a float array."""


def _as_floats(name: str, value: Floats, n: int) -> list[float]:
    items: list[float] = (
        value.tolist() if isinstance(value, np.ndarray) else [float(v) for v in value]
    )
    if len(items) != n:
        raise DataError(f"{name} must have {n} entries, got {len(items)}")
    if not math.isfinite(sum(items)):  # NaN and inf propagate into the sum
        raise DataError(f"{name} must be finite, got {items}")
    return items


_SEQUENCE_TYPES: Final = (tuple, list)
"""Input types :meth:`FTSensorModel.true_load` converts on its fast path."""


class FTSensorModel:
    """The simulated F/T sensor of one episode. Deterministic given its generator.

    Give it a Generator of its own (e.g. spawned from the episode's seed sequence): the
    numbers it draws depend only on the output periods it covers, so the result is then
    independent of what else the simulation draws and of how often it is updated or read.
    The noise and drift of whole output periods are drawn ahead, :data:`BLOCK_PERIODS`
    periods per generator call (the partial first period after the start on its own), so
    the generator may be up to a block ahead of the last period processed. Which number
    serves which sample does not depend on the block size or on the reads.

    Usage: call :meth:`update` whenever the plant has been advanced (every 4 ms controller
    cycle and at extra event times, in non-decreasing time), then :meth:`output_at` for
    the 60 Hz sample a consumer would see at time ``t`` (``t`` <= the last update time).
    Internal samples are computed lazily, in batches of whole output periods, when an
    output is asked for or when :data:`MAX_PENDING_PERIODS` periods are pending.
    """

    MAX_PENDING_PERIODS: Final[int] = 60
    """Output periods (1 s at 60 Hz) an update may leave unprocessed; bounds the memory."""

    BLOCK_PERIODS: Final[int] = 30
    """Output periods whose noise and drift one generator call draws (0.5 s at 60 Hz)."""

    __slots__ = (
        "_a_period",
        "_bias",
        "_block",
        "_block_used",
        "_com",
        "_drift",
        "_drift_frac",
        "_first_output_tick",
        "_fs",
        "_knot_t",
        "_knot_w",
        "_last_t",
        "_last_tick",
        "_limit",
        "_mass",
        "_noise_row",
        "_params",
        "_period_rows",
        "_processed_tick",
        "_rng",
        "_rows",
        "_samples",
        "_spo",
        "_weights",
        "_y",
    )

    def __init__(self, params: FTSensorParams, rng: np.random.Generator) -> None:
        """
        :param params: the sensor and payload parameters.
        :param rng: the only source of randomness; the per-episode bias is drawn here.
        """
        self._params = params
        self._rng = rng
        self._fs = params.internal_rate_hz
        spo = self._spo = params.samples_per_output
        a = params.filter_coefficient
        # Weight of internal sample i (0-based) of an m-sample block in the block's final
        # filter output: (1 - a) a^(m-1-i). The last m entries of this array serve any m.
        self._weights = (1.0 - a) * a ** np.arange(spo - 1, -1, -1, dtype=np.float64)
        self._a_period = a**spo
        self._limit = np.array(params.range_limit)
        # The noise std of the 6 axes repeated for the samples of a period, (6 spo,).
        self._noise_row = np.tile(np.array(params.noise_std), spo)
        self._drift_frac = np.arange(1, spo + 1, dtype=np.float64)[:, None] / spo
        self._bias: FloatArray = np.asarray(
            rng.standard_normal(6) * np.array(params.bias_std), dtype=np.float64
        )
        self._bias.setflags(write=False)
        # Per-axis constants repeated over the rows of a block, and scratch space: ufuncs
        # on equal shapes are cheaper than broadcasting, and n rows are the view [:n].
        rows = self.BLOCK_PERIODS * spo
        self._rows = _Rows(
            bias=np.tile(self._bias, (rows, 1)),
            resolution=np.tile(np.array(params.resolution), (rows, 1)),
            limit=np.tile(self._limit, (rows, 1)),
            negative_limit=np.tile(-self._limit, (rows, 1)),
            magnitude=np.empty((rows, 6)),
            over=np.empty((rows, 6), dtype=np.bool_),
        )
        self._period_rows = self._rows.head(spo)
        self._block = _Block.empty()
        self._block_used = 0
        self._mass = params.payload_mass_kg
        self._com = params.payload_com_m
        self._drift = np.zeros(6)
        self._y: Vector6 = (0.0,) * 6
        self._knot_t: list[float] = []
        # The loads of the knots, six floats per knot one after the other.
        self._knot_w: list[float] = []
        self._last_t = -math.inf
        self._last_tick = 0
        self._processed_tick = 0
        self._first_output_tick = 0
        self._samples: list[FTSample] = []

    @property
    def params(self) -> FTSensorParams:
        """The parameters this model was built with."""
        return self._params

    @property
    def bias(self) -> FloatArray:
        """This episode's constant offset ``(Fx..Tz)`` (read-only)."""
        return self._bias

    @property
    def last_update_time(self) -> float:
        """Time of the latest :meth:`update`, seconds (-inf before the first)."""
        return self._last_t

    def true_load(
        self,
        contact_wrench_sensor: Floats,
        R_wf: Sequence[Sequence[float]] | FloatArray,
        accel_world: Floats = (0.0, 0.0, 0.0),
    ) -> list[float]:
        """The noise-free load on the sensor: contact + payload weight + payload inertia.

        :param contact_wrench_sensor: wrench on the stud from the environment, expressed in
            the sensor frame (moment about the sensor origin), ``(6,)``, N and N·m.
        :param R_wf: rotation of the sensor frame in the world, ``(3, 3)``; the sensor's
            position does not enter (forces are free vectors, moments are taken about the
            sensor origin).
        :param accel_world: linear acceleration of the payload in the world, m/s^2, ``(3,)``.
            For a payload made of parts moving differently (a distal mass on the compliant
            anti-collision unit), pass the mass-weighted mean acceleration. Rotational
            inertia is neglected.
        :returns: 6 floats ``(Fx..Tz)`` in the sensor frame.
        :raises DataError: on wrong shapes or non-finite values.
        """
        c = contact_wrench_sensor
        acc = accel_world
        try:
            # Fast path for what a simulation passes every cycle (tuples or lists of
            # numbers, R as an array or nested sequences): the conversions and checks of
            # _checked_inputs, inline. Anything else takes that path, which raises.
            if type(c) not in _SEQUENCE_TYPES or type(acc) not in _SEQUENCE_TYPES:
                raise TypeError
            c0, c1, c2, c3, c4, c5 = c
            c0, c1, c2 = float(c0), float(c1), float(c2)
            c3, c4, c5 = float(c3), float(c4), float(c5)
            ax, ay, az = acc
            ax, ay, az = float(ax), float(ay), float(az)
            if not (math.isfinite(c0 + c1 + c2 + c3 + c4 + c5) and math.isfinite(ax + ay + az)):
                raise ValueError
            rows = R_wf.tolist() if isinstance(R_wf, np.ndarray) else R_wf
            (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rows
        except (TypeError, ValueError):
            (c0, c1, c2, c3, c4, c5), (ax, ay, az), rows = _checked_inputs(c, R_wf, acc)
            (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rows
        m = self._mass
        gx, gy, gz = -ax, -ay, -self._params.gravity_m_s2 - az
        fx = m * (r00 * gx + r10 * gy + r20 * gz)
        fy = m * (r01 * gx + r11 * gy + r21 * gz)
        fz = m * (r02 * gx + r12 * gy + r22 * gz)
        if not math.isfinite(fx + fy + fz):
            raise DataError(f"R_wf must be finite, got {R_wf!r}")
        cx, cy, cz = self._com
        return [
            c0 + fx,
            c1 + fy,
            c2 + fz,
            c3 + cy * fz - cz * fy,
            c4 + cz * fx - cx * fz,
            c5 + cx * fy - cy * fx,
        ]

    def update(
        self,
        t: float,
        contact_wrench_sensor: Floats,
        R_wf: Sequence[Sequence[float]] | FloatArray,
        accel_world: Floats = (0.0, 0.0, 0.0),
    ) -> list[float]:
        """Tell the sensor the load at time *t* (after the plant was advanced to *t*).

        Parameters after *t* as :meth:`true_load`. The first call fixes the sensor's start:
        it is assumed to have carried this load, filtered, forever before, so the first
        sample (at the last output tick at or before *t*) is that load plus the bias.

        :param t: simulation time in seconds, not earlier than the previous update.
        :returns: the noise-free load of :meth:`true_load` (what an overload check reads).
        :raises TimeWentBackwards: if *t* is earlier than the previous update.
        :raises DataError: on wrong shapes or non-finite values.
        """
        t = float(t)
        if not math.isfinite(t):
            raise DataError(f"F/T update time must be finite, got {t}")
        if t < self._last_t:
            raise TimeWentBackwards(
                f"F/T update at t={t!r} s is before the previous update at t={self._last_t!r} s"
            )
        load = self.true_load(contact_wrench_sensor, R_wf, accel_world)
        tick = math.floor(t * self._fs + _TICK_TOLERANCE)
        self._last_t = t
        self._last_tick = tick
        self._knot_t.append(t)
        self._knot_w.extend(load)
        if len(self._knot_t) == 1:
            self._start(tick, load)
        elif tick - self._processed_tick >= self.MAX_PENDING_PERIODS * self._spo:
            self._process_until(tick)
        return load

    def output_at(self, t: float) -> FTSample:
        """The latest 60 Hz sample at or before *t* (sample-and-hold).

        :param t: query time, seconds; at most the latest update time.
        :raises LatsimError: before the first update, if *t* is after the latest update
            (update the sensor first) or before the first sample.
        """
        if not self._samples:
            raise LatsimError("F/T sensor has no output yet: call update() first")
        if t > self._last_t:
            raise LatsimError(
                f"F/T output asked for t={t!r} s but the sensor was updated only up to "
                f"t={self._last_t!r} s; call update() up to t first"
            )
        tick = math.floor(t * self._fs + _TICK_TOLERANCE)
        index = (tick - self._first_output_tick) // self._spo
        if index < 0:
            raise LatsimError(
                f"F/T output asked for t={t!r} s, before the first sample at "
                f"t={self._samples[0].t_capture!r} s"
            )
        if index >= len(self._samples):
            self._process_until(tick)
        return self._samples[index]

    def samples_after(self, t: float) -> list[FTSample]:
        """All samples up to the latest update with ``t_capture > t``, oldest first.

        :param t: a time in seconds (``-math.inf`` for all); for recording the stream. A
            ``t`` within the model's tick tolerance of a sample's capture tick counts as that
            sample's time (so the sample is not after it), like every time the model reads.
        """
        samples = self._samples
        if not samples:
            return []
        known = len(samples)
        newest = samples[-1].t_capture
        self._process_until(self._last_tick)
        if t == newest:  # the usual call when recording the stream: what is new since then
            return samples[known:]
        if t < samples[0].t_capture:
            return list(samples)
        tick = math.floor(t * self._fs + _TICK_TOLERANCE)
        index = (tick - self._first_output_tick) // self._spo + 1
        return samples[index:]

    def _start(self, tick: int, load: list[float]) -> None:
        self._processed_tick = tick
        y0, y1, y2, y3, y4, y5 = (v + b for v, b in zip(load, self._bias.tolist(), strict=True))
        self._y = (y0, y1, y2, y3, y4, y5)
        self._first_output_tick = tick - tick % self._spo
        self._samples.append(FTSample(self._first_output_tick / self._fs, self._y, False))

    def _process_until(self, tick: int) -> None:
        """Compute every output period that ends at or before *tick*."""
        spo = self._spo
        start = self._processed_tick
        if start % spo:
            # The first, partial period after the start.
            if tick < start - start % spo + spo:
                return
            m = spo - start % spo
            self._emit(start, 1, m, self._draw(start, 1, m), 0)
            start = self._processed_tick
        periods = (tick - start) // spo
        while periods > 0:
            block = self._block
            used = self._block_used
            if used == block.periods:
                block = self._block = self._draw(start, self.BLOCK_PERIODS, spo)
                used = 0
            k = min(periods, block.periods - used)
            self._block_used = used + k
            self._emit(start, k, spo, block, used * spo)
            start += k * spo
            periods -= k

    def _draw(self, start: int, periods: int, m: int) -> _Block:
        """Noise and drift of the *periods* blocks of *m* samples after tick *start*.

        Per period: 6*m noise numbers, then 6 drift steps (drift is linear within it).
        """
        fs = self._fs
        z = self._rng.standard_normal((periods, 6 * m + 6))
        steps = z[:, 6 * m :] * (np.array(self._params.drift_std_per_sqrt_s) * math.sqrt(m / fs))
        # The drift at the end of each period, accumulated one period after the other.
        increments = steps.copy()
        increments[0] += self._drift
        ends = np.cumsum(increments, axis=0)
        frac = (
            self._drift_frac
            if m == self._spo
            else np.arange(1, m + 1, dtype=np.float64)[:, None] / m
        )
        # Drift at sample j of period p: start + frac_j * step, computed as (j, p * axis) so
        # that the inner loops run over all periods' axes, then laid out (p, j, axis).
        drift = frac * steps.reshape(1, periods * 6)
        drift += (ends - steps).reshape(1, periods * 6)
        drift = np.ascontiguousarray(drift.reshape(m, periods, 6).transpose(1, 0, 2))
        noise = z[:, : 6 * m] * self._noise_row[: 6 * m]
        self._drift = ends[-1]
        n = periods * m
        times = np.arange(start + 1, start + n + 1, dtype=np.float64)
        times /= fs
        return _Block(periods, times, noise.reshape(n, 6), drift.reshape(n, 6))

    def _emit(self, start: int, periods: int, m: int, block: _Block, offset: int) -> None:
        """Run *periods* blocks of *m* internal samples after tick *start*, emit outputs.

        :param block: noise, drift and times of these ``periods * m`` internal samples,
            from its row *offset* on.
        """
        fs = self._fs
        n = periods * m
        end = offset + n
        rows = self._period_rows if n == self._spo else self._rows.head(n)
        raw = self._interpolate(start, block.times[offset:end])
        # Outputs passed positionally: on arrays this small a call costs its overhead.
        add = np.add
        add(raw, rows.bias, raw)
        add(raw, block.drift[offset:end], raw)
        add(raw, block.noise[offset:end], raw)
        np.divide(raw, rows.resolution, raw)
        np.rint(raw, raw)
        np.multiply(raw, rows.resolution, raw)
        over = np.greater(np.abs(raw, rows.magnitude), rows.limit, rows.over)
        if np.count_nonzero(over):
            if periods == 1:
                saturated = [True]
            else:
                per_period = np.count_nonzero(over.reshape(periods, m * 6), axis=1)
                saturated = [bool(v) for v in per_period]
            np.minimum(raw, rows.limit, out=raw)
            np.maximum(raw, rows.negative_limit, out=raw)
        else:
            saturated = [False] * periods
        weights = self._weights if m == self._spo else self._weights[self._spo - m :]
        if periods == 1:
            contributions: list[list[float]] = [(weights @ raw).tolist()]
        else:
            contributions = (weights @ raw.reshape(periods, m, 6)).tolist()
        a = self._a_period if m == self._spo else self._params.filter_coefficient**m
        y0, y1, y2, y3, y4, y5 = self._y
        samples = self._samples
        tick = start
        for (c0, c1, c2, c3, c4, c5), flag in zip(contributions, saturated, strict=True):
            y0, y1, y2 = a * y0 + c0, a * y1 + c1, a * y2 + c2
            y3, y4, y5 = a * y3 + c3, a * y4 + c4, a * y5 + c5
            tick += m
            samples.append(FTSample(tick / fs, (y0, y1, y2, y3, y4, y5), flag))
        self._y = (y0, y1, y2, y3, y4, y5)
        self._processed_tick = tick
        # Keep the last knot at or before the end: later ticks interpolate from it.
        keep = bisect_right(self._knot_t, tick / fs) - 1
        if keep > 0:
            del self._knot_t[:keep]
            del self._knot_w[: 6 * keep]

    def _interpolate(self, start: int, times: FloatArray) -> FloatArray:
        """The load ``(n, 6)`` at the *times* of ticks ``start + 1 .. start + n`` (new array)."""
        knot_t = self._knot_t
        n = len(times)
        k = len(knot_t)
        if k == 1:
            return np.tile(np.array(self._knot_w, dtype=np.float64), (n, 1))
        kt = np.array(knot_t, dtype=np.float64)
        kt_next = kt[1:]
        # side="left": a tick exactly at a repeated knot time takes the first value given
        # for that time, later ticks interpolate from the last one (a step at that time).
        # Searching kt[1:] gives the knot each tick's segment starts at.
        i = kt_next.searchsorted(times)
        # Ticks after the last knot use the last segment, with w clamped to 1; ticks at or
        # before the first knot use the first one (the search gives 0 there).
        clamped = (start + 1) / self._fs <= knot_t[0] or (start + n) / self._fs > knot_t[-1]
        if clamped:
            np.minimum(i, k - 2, out=i)
        t0 = kt.take(i)
        span = kt_next.take(i)
        np.subtract(span, t0, span)
        w = np.subtract(times, t0)
        if clamped:
            w /= np.where(span > 0.0, span, 1.0)
            np.minimum(w, 1.0, out=w)
            w[span <= 0.0] = 1.0
        else:
            # Here kt[i] < t <= kt[i + 1]: the span is > 0 and w <= 1 (rounding is
            # monotonic), so the clamping above would change nothing.
            np.divide(w, span, w)
        kw = np.array(self._knot_w, dtype=np.float64).reshape(k, 6)
        load = kw.take(i, axis=0)
        step = kw[1:].take(i, axis=0)
        np.subtract(step, load, step)
        np.multiply(step, w[:, None], step)
        np.add(load, step, load)
        return load


def _checked_inputs(
    contact_wrench_sensor: Floats,
    R_wf: Sequence[Sequence[float]] | FloatArray,
    accel_world: Floats,
) -> tuple[list[float], list[float], Sequence[Sequence[float]]]:
    """The inputs of :meth:`FTSensorModel.true_load` as floats and rows; raises if bad."""
    c = _as_floats("contact wrench", contact_wrench_sensor, 6)
    a = _as_floats("payload acceleration", accel_world, 3)
    rows = R_wf.tolist() if isinstance(R_wf, np.ndarray) else R_wf
    try:
        (_, _, _), (_, _, _), (_, _, _) = rows
    except (TypeError, ValueError) as exc:
        raise DataError(f"R_wf must have shape (3, 3), got {R_wf!r}") from exc
    return c, a, rows


@dataclass(frozen=True, slots=True)
class _Block:
    """Internal samples drawn ahead for whole output *periods*: their times (s), white
    noise and drift, ``(n, 6)``."""

    periods: int
    times: FloatArray
    noise: FloatArray
    drift: FloatArray

    @staticmethod
    def empty() -> _Block:
        return _Block(0, np.empty(0), np.empty((0, 6)), np.empty((0, 6)))


@dataclass(frozen=True, slots=True)
class _Rows:
    """Per-axis constants repeated over ``n`` rows, and scratch arrays of that shape."""

    bias: FloatArray
    resolution: FloatArray
    limit: FloatArray
    negative_limit: FloatArray
    magnitude: FloatArray
    over: npt.NDArray[np.bool_]

    def head(self, n: int) -> _Rows:
        """The first *n* rows (views)."""
        return _Rows(
            self.bias[:n],
            self.resolution[:n],
            self.limit[:n],
            self.negative_limit[:n],
            self.magnitude[:n],
            self.over[:n],
        )
