"""The wrist force/torque sensor: ATI Delta (SI-330-30 calibration) behind a Net F/T box.

Signal chain (reference/plant-model.md §3; paper, "Force/torque"):

1. The *true* load on the sensor, computed at every :meth:`FTSensorModel.update`:
   the contact wrench on the stud (already expressed in the sensor frame ``{f}``) plus the
   payload's weight and inertia, ``f_p = M R^T (g - a)``, ``m_p = c x f_p``
   (``R = wR_f``, ``g = (0, 0, -g)``, ``a`` the payload's acceleration in the world,
   ``c`` the payload's centre of mass in ``{f}``). This is the sign convention of
   :mod:`latsim.geometry.gravity`: a payload hanging still reads its own weight, so the
   paper's subtraction :func:`latsim.geometry.gravity.compensate_gravity` leaves
   ``contact - M a`` (expressed in ``{f}``).
2. The sensor samples that load on its internal grid (``internal_rate_hz``, 3 kHz in the
   paper; integer ticks, so nothing drifts). Between two updates the load is interpolated
   linearly; a second update at the same time is a step (the first value holds *at* that
   time, the second after it).
3. Per internal sample: + per-episode bias + slow random-walk drift (stepped once per
   output period, linear in between) + white noise, then quantisation to the resolution,
   then clipping at the range (saturation), then the first-order IIR low-pass
   ``y = a y + (1 - a) x`` with ``a = exp(-2 pi fc / f_int)``.
4. Sample-and-hold at ``output_rate_hz`` (60 Hz): :meth:`FTSensorModel.output_at`.

Why a fixed internal grid rather than one filter step per plant update with
``a = exp(-2 pi fc dt)``: with per-update noise the output noise would depend on how often
the caller updates (every 4 ms controller cycle plus event times that differ between
executors). On the grid, and with random numbers drawn in blocks aligned to the 60 Hz
output ticks, the output depends only on the piecewise-linear load and the generator:
extra updates that lie on the same line change nothing (tested).

Cost: an update computes the load in plain Python floats and appends it (the plant calls
:meth:`FTSensorModel.update_trusted`, which skips the conversions); the internal samples are
computed lazily in batches of whole output periods (50 internal samples each), when an
output is read or when a second of updates is pending. Noise and drift are drawn ahead for
half a second of periods (one generator call), and both they and a batch's conditioning
(interpolation, bias, drift, noise, quantisation, clipping) run in compiled kernels
(:mod:`latsim.plant._ft_kernel`, numba, cached on disk; :func:`compile_kernels` before
forking workers), bit-identical to the numpy code they replaced. The filter's effect over a
period is one weighted sum (see ``FTSensorModel._weights``), kept as numpy's ``matmul``
(BLAS), whose summation order a loop would not reproduce.
"""

from __future__ import annotations

import math
from array import array
from bisect import bisect_right
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np

from latsim.chunk import FloatArray
from latsim.errors import ConfigError, DataError, LatsimError, TimeWentBackwards
from latsim.geometry.gravity import DEFAULT_GRAVITY
from latsim.plant import _ft_kernel

Vector6 = tuple[float, float, float, float, float, float]
"""Six numbers ordered ``(Fx, Fy, Fz, Tx, Ty, Tz)`` (N, N·m)."""

_TICK_TOLERANCE: Final[float] = 1e-6
"""A time within this many internal ticks below a tick counts as that tick (float error)."""

# Per-axis values that the parameters below default to (each is sourced in FTSensorParams).
_RANGE: Final[Vector6] = (330.0, 330.0, 990.0, 30.0, 30.0, 30.0)
_RESOLUTION: Final[Vector6] = (0.0625, 0.0625, 0.125, 0.00375, 0.00375, 0.00375)
_NOISE: Final[Vector6] = (0.02875, 0.02875, 0.0575, 0.001725, 0.001725, 0.001725)
_BIAS: Final[Vector6] = (1.0, 1.0, 1.0, 0.03, 0.03, 0.03)
_DRIFT: Final[Vector6] = (0.02, 0.02, 0.02, 0.0006, 0.0006, 0.0006)


def _vector6(name: str, value: Sequence[float], *, allow_zero: bool) -> Vector6:
    try:
        items = tuple(float(v) for v in value)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"FTSensorParams.{name} must be 6 numbers, got {value!r}") from exc
    if len(items) != 6:
        raise ConfigError(f"FTSensorParams.{name} must have 6 entries (Fx..Tz), got {len(items)}")
    for axis, v in zip(("Fx", "Fy", "Fz", "Tx", "Ty", "Tz"), items, strict=True):
        if not (math.isfinite(v) and (v > 0.0 or (allow_zero and v == 0.0))):
            bound = ">= 0" if allow_zero else "> 0"
            raise ConfigError(f"FTSensorParams.{name}[{axis}] must be finite and {bound}, got {v}")
    return items


@dataclass(frozen=True, slots=True)
class FTSensorParams:
    """Every number of the F/T sensor model, with unit and source.

    Payload (what hangs below the sensor: anti-collision unit, gripper, camera, stud):

    :param payload_mass_kg: true mass ``M`` in kg, > 0. No default: the paper gives none
        (its mass comes from CAD, "densities adjusted to match the measured physical
        mass"); the task model owns it. Gravity compensation uses an *estimate* passed by
        the caller, so an estimate that differs from this value leaves a residual, as on
        the real cell.
    :param payload_com_m: true centre of mass in the sensor frame, metres, 3 numbers.

    Sensor (ATI Delta, SI-330-30 calibration, measured on hardware in the
    sawyer-lab/sawyer-control F/T notes, summarised in reference/plant-model.md §3):

    :param range_limit: saturation per axis ``(Fx, Fy, Fz, Tx, Ty, Tz)``: ±330, ±330,
        ±990 N, ±30 N·m (SI-330-30 ranges). Samples are clipped here and flagged.
    :param resolution: quantisation step per axis: 0.0625, 0.0625, 0.125 N, 0.00375 N·m
        (ATI's quoted resolution for SI-330-30).
    :param noise_std: white noise per internal sample, per axis (N, N·m). Fz = 0.0575 N is
        calibrated so that, with the quantisation, this model's 35 Hz setting gives the
        0.013 N RMS measured with the Net F/T's 35 Hz filter (Fz, sawyer-control notes).
        The same notes measured 0.044 N unfiltered: the real noise is not white, and the
        filtered figure is the one the policy sees. Other axes: Fz scaled by the ratio of
        their quoted resolutions (inferred; no measurement found).
    :param bias_std: per-episode offset, drawn once per :class:`FTSensorModel`, N(0, std):
        1 N for forces (plant-model.md §3), 0.03 N·m for torques (inferred: 1 N at the
        ~30 mm scale of the transducer). The offset depends on temperature and load
        (iirob/ati_force_torque#14).
    :param drift_std_per_sqrt_s: random-walk drift, std of the increment over 1 s
        (N/sqrt(s), N·m/sqrt(s)): 0.02 and 0.0006 (inferred: about 0.1 N over a 20 s
        episode; "a slow random walk", plant-model.md §3).
    :param filter_cutoff_hz: cut-off ``fc`` of the first-order IIR low-pass, Hz. Default
        18 Hz: Net F/T filter setting 6 (settings 838, 326, 152, 73, 35, 18, 8, 5 Hz,
        sawyer-control notes / Net F/T manual), the highest setting at or below the 30 Hz
        Nyquist frequency of the 60 Hz output, as those notes advise. The paper only says
        "an internal IIR low-pass filter". Its delay is about ``1/(2 pi fc)`` = 8.8 ms.
    :param internal_rate_hz: rate of the internal samples and of the filter, Hz: 3000
        (paper, "Force/torque"; the Net F/T box itself runs at 7 kHz).
    :param output_rate_hz: sample-and-hold output rate, Hz: 60 (paper: "resampled at
        60 Hz before publication"). ``internal_rate_hz / output_rate_hz`` must be whole.
    :param gravity_m_s2: gravitational acceleration, m/s^2; the default is the one
        :mod:`latsim.geometry.gravity` compensates with.
    """

    payload_mass_kg: float
    payload_com_m: tuple[float, float, float]
    range_limit: Vector6 = _RANGE
    resolution: Vector6 = _RESOLUTION
    noise_std: Vector6 = _NOISE
    bias_std: Vector6 = _BIAS
    drift_std_per_sqrt_s: Vector6 = _DRIFT
    filter_cutoff_hz: float = 18.0
    internal_rate_hz: float = 3000.0
    output_rate_hz: float = 60.0
    gravity_m_s2: float = DEFAULT_GRAVITY

    def __post_init__(self) -> None:
        mass = float(self.payload_mass_kg)
        if not (math.isfinite(mass) and mass > 0.0):
            raise ConfigError(
                f"FTSensorParams.payload_mass_kg must be a finite mass > 0 kg, got {mass}"
            )
        try:
            com = tuple(float(v) for v in self.payload_com_m)
        except (TypeError, ValueError) as exc:
            raise ConfigError(
                f"FTSensorParams.payload_com_m must be 3 numbers (m), got {self.payload_com_m!r}"
            ) from exc
        if len(com) != 3 or not all(math.isfinite(v) for v in com):
            raise ConfigError(
                f"FTSensorParams.payload_com_m must be 3 finite numbers (m), got {com!r}"
            )
        object.__setattr__(self, "payload_mass_kg", mass)
        object.__setattr__(self, "payload_com_m", com)
        for name, allow_zero in (
            ("range_limit", False),
            ("resolution", False),
            ("noise_std", True),
            ("bias_std", True),
            ("drift_std_per_sqrt_s", True),
        ):
            value = _vector6(name, getattr(self, name), allow_zero=allow_zero)
            object.__setattr__(self, name, value)
        for name in ("filter_cutoff_hz", "internal_rate_hz", "output_rate_hz", "gravity_m_s2"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v > 0.0):
                raise ConfigError(f"FTSensorParams.{name} must be finite and > 0, got {v}")
            object.__setattr__(self, name, v)
        ratio = self.internal_rate_hz / self.output_rate_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ConfigError(
                "FTSensorParams.internal_rate_hz / output_rate_hz must be a whole number, got "
                f"{self.internal_rate_hz} / {self.output_rate_hz} = {ratio}"
            )
        if self.filter_cutoff_hz >= self.internal_rate_hz / 2.0:
            raise ConfigError(
                f"FTSensorParams.filter_cutoff_hz must be below the internal Nyquist frequency "
                f"{self.internal_rate_hz / 2.0} Hz, got {self.filter_cutoff_hz}"
            )

    @property
    def samples_per_output(self) -> int:
        """Internal samples per output period (50 for 3000 Hz / 60 Hz)."""
        return round(self.internal_rate_hz / self.output_rate_hz)

    @property
    def filter_coefficient(self) -> float:
        """``a = exp(-2 pi fc / internal_rate_hz)`` of ``y = a y + (1 - a) x``."""
        return math.exp(-2.0 * math.pi * self.filter_cutoff_hz / self.internal_rate_hz)

    @property
    def filter_time_constant_s(self) -> float:
        """Time constant ``1 / (2 pi fc)`` of the low-pass, seconds."""
        return 1.0 / (2.0 * math.pi * self.filter_cutoff_hz)


@dataclass(frozen=True, slots=True)
class FTSample:
    """One 60 Hz output sample of the sensor (raw: payload weight still in it).

    :param t_capture: time of the sample on the simulation clock, seconds (a whole number
        of output periods). Transport latency to the consumer is not included.
    :param wrench: ``(Fx, Fy, Fz, Tx, Ty, Tz)`` in the sensor frame, N and N·m.
    :param saturated: True if any internal sample since the previous output was clipped.
    """

    t_capture: float
    wrench: Vector6
    saturated: bool = False

    def as_array(self) -> FloatArray:
        """The wrench as a new ``(6,)`` float array."""
        return np.array(self.wrench, dtype=np.float64)


_new_sample = object.__new__
_set_t: Callable[[FTSample, float], None] = vars(FTSample)["t_capture"].__set__
_set_wrench: Callable[[FTSample, Vector6], None] = vars(FTSample)["wrench"].__set__
_set_saturated: Callable[[FTSample, bool], None] = vars(FTSample)["saturated"].__set__
"""The slots of :class:`FTSample`, for building many without its ``__init__``."""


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
        "_bias_kernel",
        "_block",
        "_block_used",
        "_com",
        "_drift",
        "_first_output_tick",
        "_fs",
        "_knot_t",
        "_knot_w",
        "_last_t",
        "_last_tick",
        "_limit",
        "_mass",
        "_noise_std",
        "_params",
        "_pending_ticks",
        "_processed_tick",
        "_raw",
        "_resolution",
        "_rng",
        "_samples",
        "_saturated",
        "_spo",
        "_step_scale",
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
        self._pending_ticks = self.MAX_PENDING_PERIODS * spo
        a = params.filter_coefficient
        # Weight of internal sample i (0-based) of an m-sample block in the block's final
        # filter output: (1 - a) a^(m-1-i). The last m entries of this array serve any m.
        self._weights = (1.0 - a) * a ** np.arange(spo - 1, -1, -1, dtype=np.float64)
        self._a_period = a**spo
        self._limit = np.array(params.range_limit)
        self._resolution = np.array(params.resolution)
        self._noise_std = np.array(params.noise_std)
        self._step_scale = np.array(params.drift_std_per_sqrt_s) * math.sqrt(spo / self._fs)
        bias = np.asarray(rng.standard_normal(6) * np.array(params.bias_std), dtype=np.float64)
        self._bias_kernel = bias.copy()
        self._bias: FloatArray = bias
        self._bias.setflags(write=False)
        # Scratch for the conditioned samples of up to a block (an emit never spans two) and
        # the saturation flags of its periods: the kernel writes into the first rows.
        self._raw = np.empty((self.BLOCK_PERIODS * spo, 6))
        self._saturated = np.zeros(self.BLOCK_PERIODS, dtype=np.bool_)
        self._block = _Block.empty()
        self._block_used = 0
        self._mass = params.payload_mass_kg
        self._com = params.payload_com_m
        self._drift = np.zeros(6)
        self._y: Vector6 = (0.0,) * 6
        # Flat arrays of doubles, not lists: the compiled conditioning reads them as numpy
        # arrays without a copy (np.frombuffer), where a list would be converted per call.
        self._knot_t = array("d")
        # The loads of the knots, six floats per knot one after the other.
        self._knot_w = array("d")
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
        self.add_load_trusted(t, load)
        return load

    def update_trusted(
        self,
        t: float,
        contact_wrench_sensor: Vector6,
        R_rows: tuple[tuple[float, float, float], ...],
        accel_world: tuple[float, float, float],
    ) -> list[float]:
        """:meth:`update` for a caller that has validated its arguments: the plant, once per
        controller cycle. The same load, samples and errors, without the conversions.

        The caller guarantees that *t* is a finite float not before the previous update,
        the wrench six floats, *R_rows* three rows of three floats and the acceleration
        three floats. A load that is not finite (a non-finite input) is handed to
        :meth:`update`, which raises what it raises for it.
        """
        c0, c1, c2, c3, c4, c5 = contact_wrench_sensor
        ax, ay, az = accel_world
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R_rows
        m = self._mass
        gx, gy, gz = -ax, -ay, -self._params.gravity_m_s2 - az
        fx = m * (r00 * gx + r10 * gy + r20 * gz)
        fy = m * (r01 * gx + r11 * gy + r21 * gz)
        fz = m * (r02 * gx + r12 * gy + r22 * gz)
        cx, cy, cz = self._com
        load = [
            c0 + fx,
            c1 + fy,
            c2 + fz,
            c3 + cy * fz - cz * fy,
            c4 + cz * fx - cx * fz,
            c5 + cx * fy - cy * fx,
        ]
        if not math.isfinite(c0 + c1 + c2 + c3 + c4 + c5 + fx + fy + fz):
            return self.update(t, contact_wrench_sensor, R_rows, accel_world)
        self.add_load_trusted(t, load)
        return load

    def add_load_trusted(self, t: float, load: Sequence[float]) -> None:
        """The bookkeeping of :meth:`update_trusted` for a caller that has computed the load
        itself, expression for expression as :meth:`true_load` (the plant's per-cycle
        compiled call): *load* six finite floats ``(Fx..Tz)``, *t* a finite float not
        before the previous update. Checked no further."""
        tick = math.floor(t * self._fs + _TICK_TOLERANCE)
        self._last_t = t
        self._last_tick = tick
        self._knot_t.append(t)
        self._knot_w.extend(load)
        if len(self._knot_t) == 1:
            self._start(tick, list(load))
        elif tick - self._processed_tick >= self._pending_ticks:
            self._process_until(tick)

    @property
    def payload(self) -> tuple[float, float, float, float, float]:
        """``(mass, gravity, com x, y, z)``: the constants of :meth:`true_load` (kg, m/s^2,
        m in the sensor frame), for a caller that computes the load itself."""
        cx, cy, cz = self._com
        return (self._mass, self._params.gravity_m_s2, cx, cy, cz)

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
            self._emit(start, 1, m, self._draw(1, m), 0)
            start = self._processed_tick
        periods = (tick - start) // spo
        while periods > 0:
            block = self._block
            used = self._block_used
            if used == block.periods:
                block = self._block = self._draw(self.BLOCK_PERIODS, spo)
                used = 0
            k = min(periods, block.periods - used)
            self._block_used = used + k
            self._emit(start, k, spo, block, used * spo)
            start += k * spo
            periods -= k

    def _draw(self, periods: int, m: int) -> _Block:
        """Noise and drift of *periods* blocks of *m* samples (the next ones to process).

        Per period: 6*m noise numbers, then 6 drift steps (drift is linear within it).
        """
        z = self._rng.standard_normal((periods, 6 * m + 6))
        scale = (
            self._step_scale
            if m == self._spo
            else np.array(self._params.drift_std_per_sqrt_s) * math.sqrt(m / self._fs)
        )
        n = periods * m
        noise = np.empty((n, 6))
        drift = np.empty((n, 6))
        _ft_kernel.draw(z, m, scale, self._drift, self._noise_std, noise, drift)
        return _Block(periods, noise, drift)

    def _emit(self, start: int, periods: int, m: int, block: _Block, offset: int) -> None:
        """Run *periods* blocks of *m* internal samples after tick *start*, emit outputs.

        :param block: noise and drift of these ``periods * m`` internal samples, from its
            row *offset* on.
        """
        fs = self._fs
        raw = self._raw[: periods * m]
        clipped = _ft_kernel.condition(
            np.frombuffer(self._knot_t),
            np.frombuffer(self._knot_w),
            start,
            periods,
            m,
            fs,
            block.noise,
            block.drift,
            offset,
            self._bias_kernel,
            self._resolution,
            self._limit,
            raw,
            self._saturated,
        )
        saturated = self._saturated[:periods].tolist() if clipped else [False] * periods
        weights = self._weights if m == self._spo else self._weights[self._spo - m :]
        # numpy's matmul (BLAS) is the filter's weighted sum the samples were computed with
        # before the kernels; a loop would sum in another order (module doc of _ft_kernel)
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
            # FTSample(tick / fs, (y0, ..., y5), flag) without the frozen dataclass's
            # __init__ (three object.__setattr__ calls): its slots set directly
            sample = _new_sample(FTSample)
            _set_t(sample, tick / fs)
            _set_wrench(sample, (y0, y1, y2, y3, y4, y5))
            _set_saturated(sample, flag)
            samples.append(sample)
        self._y = (y0, y1, y2, y3, y4, y5)
        self._processed_tick = tick
        # Keep the last knot at or before the end: later ticks interpolate from it.
        keep = bisect_right(self._knot_t, tick / fs) - 1
        if keep > 0:
            del self._knot_t[:keep]
            del self._knot_w[: 6 * keep]


def compile_kernels() -> None:
    """Compile (or load from numba's on-disk cache) the F/T kernels now by running a tiny
    model: a parent calls it before forking workers, which then inherit them instead of
    each compiling them."""
    model = FTSensorModel(
        FTSensorParams(payload_mass_kg=1.0, payload_com_m=(0.0, 0.0, 0.0)),
        np.random.default_rng(0),
    )
    for k in range(12):
        model.update(0.01 + k * 0.004, (0.0,) * 6, ((1.0, 0.0, 0.0),) * 3, (0.0, 0.0, 0.0))
    model.samples_after(-math.inf)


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
    """Internal samples drawn ahead for whole output *periods*: their white noise and
    drift, ``(n, 6)``."""

    periods: int
    noise: FloatArray
    drift: FloatArray

    @staticmethod
    def empty() -> _Block:
        return _Block(0, np.empty((0, 6)), np.empty((0, 6)))
