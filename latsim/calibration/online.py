"""Online execution-latency estimation from (command, feedback) pairs as they happen.

The offline calibration (:mod:`latsim.calibration.execution_latency`) measures the
command-to-motion lag once, on a dedicated ramp. A real cell's lag changes with gain
settings, load and network, so :class:`OnlineLatencyEstimator` keeps measuring it during
normal operation: it is fed every command sent (send time, position) and every feedback
sample (capture time, position), and every ``update_period_s`` of feedback it fits a
first-order lag ``T`` behind a dead time ``D`` (FOPDT) that best explains the last
``window_s`` of feedback as the command through that model:

    T y'(t) = p_cmd(t - D) - y(t),   minimise over (D, T, y(t_0))   sum_k | p_fb(t_k) - y(t_k) |^2

with ``p_cmd`` the commanded positions linearly interpolated between their send times (the
same convention as the offline line fit) and the lag's state at the window start a free
offset per axis (it decays as ``exp(-(t - t_0) / T)``: closed-form least squares). The
reported lag is ``L = D + T``: the centroid of the model's impulse response, which for any
linear loop is the lag of a constant-velocity ramp (what LAE's delta is, and what the
offline calibration measures: pipeline delay + 1/k + the servo's 2 zeta / wn + half a
sample of hold on the simulated EGM controller). A pure delay (``T = 0``, the estimator's
former model, ``max_time_constant_s = 0``) measures the same lag on a ramp, but on
accelerating motion through a P-loop-dominated controller it is biased (a first-order
loop's phase lag is frequency dependent: 11-22 ms on the default cell's free motion, and
Kp 3 /s never converges); the dead time absorbs the short stages (delay, servo, speed
filter, hold), the time constant the P loop. The search runs on a grid of ``lag_step_s``
in ``L`` over ``[min_lag_s, max_lag_s]`` and ``time_constant_step_s`` in ``T`` over
``[0, max_time_constant_s]``, coarse to fine (every other T row and every third L column,
then the cells around the coarse best), and the best cell is refined by parabolas along
``L`` and across ``T``. The commands are filtered once, as they come in, for every ``T``.

A fit is *accepted* only when it is informative and the robot follows its commands:

- **excitation**: the commanded path over the window (shifted by the fitted lag) is at
  least ``min_speed_m_per_s * window_s`` long. A robot that is stopped, or pressing with a
  nearly static command, gives no fit: with a static command every lag fits equally well,
  which is exactly where a naive estimator drifts;
- **tracking**: the RMS residual at the best fit is at most ``max_relative_residual`` of the
  RMS spread of the modelled feedback over the window. A robot blocked by contact (its
  feedback stops while the command moves on, or keeps an offset) fails this and gives no
  fit. An offset orthogonal to the motion that stays within the tolerance adds the same
  cost at every lag and does not bias the fit;
- **interior minimum**: the best lag is not at the end of the search range and the best
  time constant not at its largest (the model cannot explain the motion inside the grid).

The fit's arithmetic runs in compiled kernels (:mod:`latsim.calibration._online_kernel`,
numba, cached on disk; :func:`compile_kernels` before forking workers, and once when the
first estimator of a process is made), bit-identical to the numpy code they replaced, which
is kept as their oracle (``_fill_cost_numpy``, ``_summary_numpy``): the per-fit numpy rows
took about 5 ms and a megabyte of temporaries, which pushed an executor's per-cycle data out
of the cache. The commands are kept in growing arrays that a fit reads as views.

The current estimate is the median of the last ``history`` accepted fits (one outlier
among them moves it not at all), and the prior (the offline value) until the first fit is
accepted. The estimator reads no clock: every time comes in with its sample, and times of
both streams must be on one clock.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass
from itertools import islice
from typing import Final

import numpy as np
import numpy.typing as npt

from latsim.chunk import FloatArray
from latsim.errors import ConfigError, DataError, TimeWentBackwards

_EPS: Final[float] = 1e-12
FITS_KEPT: Final[int] = 1000
"""Fits an estimator keeps for diagnostics (a long session must not grow without bound)."""


def _check(name: str, value: float, low: float, high: float, *, open_low: bool = False) -> None:
    ok = math.isfinite(value) and (value > low if open_low else value >= low) and value <= high
    if not ok:
        side = "(" if open_low else "["
        raise ConfigError(
            f"OnlineEstimatorParams.{name} must be in {side}{low}, {high}], got {value!r}"
        )


@dataclass(frozen=True, slots=True, kw_only=True)
class OnlineEstimatorParams:
    """How the online estimator fits and gates (defaults assumed, ranges below).

    :param window_s: feedback span of one fit (s), (0, 10]; long enough to hold motion at
        both ends of a lag of ``max_lag_s`` (assumed 1 s).
    :param update_period_s: feedback time between fits (s), (0, window]; assumed 0.1 s.
    :param min_lag_s: smallest lag searched (s), >= 0.
    :param max_lag_s: largest lag searched (s), > min_lag_s, <= 2; assumed 0.6 s (the paper
        cell's lag is about 0.225 s).
    :param lag_step_s: grid step of the search (s), refined by a parabola; assumed 4 ms.
    :param min_speed_m_per_s: excitation gate: least mean commanded speed over the window
        (m/s); assumed 10 mm/s (the demos move at tens of mm/s).
    :param max_relative_residual: tracking gate: largest RMS residual at the best lag as a
        fraction of the command's RMS spread over the window, (0, 1]; assumed 0.1.
    :param history: accepted fits the estimate is the median of, >= 1; assumed 5.
    :param keep_s: command and feedback history kept (s), >= window + max lag.
    :param max_time_constant_s: largest first-order time constant searched (s), in
        [0, max_lag_s]; 0 fits a pure delay (the former model). Assumed 0.5 s: EGM's gain
        down to Kp = 2 /s (1/k = 0.5 s) on the default arm.
    :param time_constant_step_s: grid step of the time constant (s), (0, max]; refined by
        a parabola; assumed 20 ms.
    """

    window_s: float = 1.0
    update_period_s: float = 0.1
    min_lag_s: float = 0.0
    max_lag_s: float = 0.6
    lag_step_s: float = 0.004
    min_speed_m_per_s: float = 0.01
    max_relative_residual: float = 0.1
    history: int = 5
    keep_s: float = 3.0
    max_time_constant_s: float = 0.5
    time_constant_step_s: float = 0.02

    def __post_init__(self) -> None:
        _check("window_s", self.window_s, 0.0, 10.0, open_low=True)
        _check("update_period_s", self.update_period_s, 0.0, self.window_s, open_low=True)
        _check("min_lag_s", self.min_lag_s, 0.0, 2.0)
        _check("max_lag_s", self.max_lag_s, self.min_lag_s, 2.0, open_low=True)
        _check(
            "lag_step_s", self.lag_step_s, 0.0, (self.max_lag_s - self.min_lag_s) / 2, open_low=True
        )
        _check("min_speed_m_per_s", self.min_speed_m_per_s, 0.0, 10.0, open_low=True)
        _check("max_relative_residual", self.max_relative_residual, 0.0, 1.0, open_low=True)
        if isinstance(self.history, bool) or not isinstance(self.history, int) or self.history < 1:
            raise ConfigError(
                f"OnlineEstimatorParams.history must be an integer >= 1, got {self.history!r}"
            )
        _check("keep_s", self.keep_s, self.window_s + self.max_lag_s, 1e6)
        _check("max_time_constant_s", self.max_time_constant_s, 0.0, self.max_lag_s)
        if self.max_time_constant_s > 0.0:
            _check(
                "time_constant_step_s",
                self.time_constant_step_s,
                0.0,
                self.max_time_constant_s,
                open_low=True,
            )

    @property
    def time_constants_s(self) -> FloatArray:
        """The grid of first-order time constants searched (s); ``[0]`` is a pure delay."""
        if self.max_time_constant_s == 0.0:
            return np.zeros(1)
        step = self.time_constant_step_s
        return np.arange(0.0, self.max_time_constant_s + step / 2, step)


@dataclass(frozen=True, slots=True)
class LagFit:
    """One fit over a window of feedback.

    :param t_s: capture time of the window's newest feedback sample.
    :param lag_s: the best lag ``D + T`` (s), or NaN when the fit could not be made.
    :param relative_residual: RMS residual at the best lag over the RMS spread of the
        modelled feedback.
    :param path_m: commanded path length over the (shifted) window.
    :param accepted: whether the fit passed every gate and entered the estimate.
    :param reason: ``"accepted"``, ``"no-excitation"``, ``"not-tracking"``, ``"range-end"``
        or ``"too-few-samples"``.
    :param time_constant_s: the fitted first-order time constant ``T`` (s; the lag is
        ``D + T``), NaN when no fit was made.
    """

    t_s: float
    lag_s: float
    relative_residual: float
    path_m: float
    accepted: bool
    reason: str
    time_constant_s: float = math.nan


class OnlineLatencyEstimator:
    """Execution latency from streamed commands and feedback; see the module docstring.

    :param prior_s: the estimate until a fit is accepted (the offline calibration), >= 0.
    :param params: fitting and gating parameters.
    """

    def __init__(self, prior_s: float, params: OnlineEstimatorParams | None = None) -> None:
        prior = float(prior_s)
        if not (math.isfinite(prior) and prior >= 0.0):
            raise ConfigError(
                f"OnlineLatencyEstimator prior_s must be a finite time >= 0 s, got {prior_s!r}"
            )
        self.params = OnlineEstimatorParams() if params is None else params
        self.prior_s = prior
        p = self.params
        self._lags = np.arange(p.min_lag_s, p.max_lag_s + p.lag_step_s / 2, p.lag_step_s)
        self._taus = p.time_constants_s
        # the grid's dead times D = L - T, which are >= 0, and its coarse cells
        self._dead = self._lags[None, :] - self._taus[:, None]
        self._dead_ok = self._dead >= -_EPS
        self._coarse = np.zeros_like(self._dead_ok)
        self._coarse[::_COARSE_TAU, ::_COARSE_LAG] = True
        self._coarse[-1, ::_COARSE_LAG] = True
        self._cmd_t: deque[float] = deque()
        # the kept commands (time, position, and through a first-order lag of every searched
        # time constant) are rows lo:hi of growing arrays, in step with _cmd_t: a fit reads
        # them as views, with nothing to convert or stack. Commands wait in _incoming
        # (checked, in order) until a fit is due or too many wait: the per-command path is
        # one append, the history and the filters are brought up to date once per fit,
        # command by command as before (the filter in a compiled kernel)
        self._ring_t = np.empty(_RING_START)
        self._ring_x = np.empty((_RING_START, 3))
        self._ring_f = np.empty((self._taus.size, _RING_START, 3))
        self._lo = 0
        self._hi = 0
        self._incoming: list[tuple[float, tuple[float, float, float] | FloatArray]] = []
        self._last_cmd_t = -math.inf
        self._filtered_any = False
        self._prev_t = -math.inf
        self._zero_tau = self._taus == 0.0
        # filter coefficients (a, 1 - a, c) by step length: rows of a table the kernel reads
        self._coefficient_rows: dict[float, int] = {}
        self._coefficient_table = np.empty((_COEFFICIENTS_KEPT, 3, self._taus.size))
        self._fb_t: deque[float] = deque()
        self._fb_x: deque[tuple[float, float, float]] = deque()
        self._last_fb_t = -math.inf
        self._keep_s = p.keep_s
        self._accepted: deque[float] = deque(maxlen=p.history)
        self._next_fit = -math.inf
        self._estimate = prior
        self.fits: deque[LagFit] = deque(maxlen=FITS_KEPT)
        """The last :data:`FITS_KEPT` fits attempted, oldest first (diagnostics)."""
        self.accepted_fits = 0
        """How many fits have been accepted so far."""
        if not _compiled:
            compile_kernels()

    @property
    def estimate_s(self) -> float:
        """The current estimate (s): median of the last accepted fits, else the prior."""
        return self._estimate

    def add_command(self, t_s: float, position: FloatArray | tuple[float, ...]) -> None:
        """A command sent at *t_s* (s) with TCP *position* (its first three numbers, m)."""
        t, x, y, z = self._checked(self._last_cmd_t, t_s, position, "add_command")
        self._last_cmd_t = t
        incoming = self._incoming
        incoming.append((t, (x, y, z)))
        if len(incoming) >= _INCOMING_MAX:
            self._take_commands()

    def add_command_array(self, t_s: float, target: FloatArray) -> None:
        """:meth:`add_command` of a target array's first three numbers, read when a fit is
        next due (the caller must not change it): for an executor's per-cycle path, whose
        targets are read-only and finite. The time is checked at once (the same errors);
        a non-finite position raises :class:`DataError` when the commands are taken in."""
        if (t_s - t_s) == 0.0 and t_s >= self._last_cmd_t:  # finite and in order
            self._last_cmd_t = t_s
            incoming = self._incoming
            incoming.append((t_s, target))
            if len(incoming) >= _INCOMING_MAX:
                self._take_commands()
        else:
            self.add_command(t_s, target)  # raises the check's error

    def add_feedback(self, t_s: float, position: FloatArray | tuple[float, ...]) -> None:
        """A feedback sample captured at *t_s* (s), TCP *position* (first three numbers, m);
        fits when ``update_period_s`` has passed since the last fit."""
        t, x, y, z = self._checked(self._last_fb_t, t_s, position, "add_feedback")
        self._add_feedback(t_s, t, (x, y, z))

    def add_feedback_xyz(self, t_s: float, x: float, y: float, z: float) -> None:
        """:meth:`add_feedback` of a position given as three floats (the same checks, errors
        and state)."""
        if t_s >= self._last_fb_t and (t_s + x + y + z) * 0.0 == 0.0:
            self._add_feedback(t_s, t_s, (x, y, z))
        else:
            self.add_feedback(t_s, (x, y, z))

    def add_feedback_array(self, t_s: float, pose: FloatArray) -> None:
        """:meth:`add_feedback` of a 1-D float64 array's first three numbers (the same
        checks, errors and state): :meth:`add_feedback_xyz` when it has three."""
        values = pose[:3].tolist()
        if len(values) == 3:
            x, y, z = values
            self.add_feedback_xyz(t_s, x, y, z)
        else:
            self.add_feedback(t_s, pose[:3])

    # -- internals -------------------------------------------------------------------------

    def _checked(
        self, last: float, t_s: float, position: FloatArray | tuple[float, ...], method: str
    ) -> tuple[float, float, float, float]:
        """*t_s* and the first three numbers of *position* as floats, or the error."""
        t = float(t_s)
        if not math.isfinite(t):
            raise DataError(f"OnlineLatencyEstimator.{method}: time must be finite, got {t_s!r}")
        if t < last:
            raise TimeWentBackwards(
                f"OnlineLatencyEstimator.{method}: t = {t!r} s is earlier than {last!r} s"
            )
        x, y, z = (float(v) for v in list(position)[:3])
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            raise DataError(
                f"OnlineLatencyEstimator.{method}: position must be finite, got {position!r}"
            )
        return t, x, y, z

    def _add_feedback(self, t_s: float, t: float, point: tuple[float, float, float]) -> None:
        """Keep a checked feedback sample (*t* is *t_s* as a float) and fit if one is due."""
        self._last_fb_t = t
        times, values = self._fb_t, self._fb_x
        times.append(t)
        values.append(point)
        horizon = t - self._keep_s
        while len(times) > 2 and times[1] < horizon:
            times.popleft()
            values.popleft()
        if t_s >= self._next_fit:
            self._fit_due(t_s)

    def _fit_due(self, t_s: float) -> None:
        """Fit the window ending at *t_s* (a fit is due) and update the estimate."""
        self._next_fit = t_s + self.params.update_period_s
        fit = self._fit(t_s)
        if fit is not None:
            self.fits.append(fit)
            if fit.accepted:
                self.accepted_fits += 1
                self._accepted.append(fit.lag_s)
                self._estimate = _median(self._accepted)

    @property
    def _cmd_f(self) -> list[FloatArray]:
        """The kept commands through the filters, one ``(n_tau, 3)`` array per command
        (diagnostics and tests; the fit reads the arrays)."""
        return [self._ring_f[:, r, :] for r in range(self._lo, self._hi)]

    def _take_commands(self) -> None:
        """Move the waiting commands into the history and through the filters, one by one
        in order (the history dropping what is older than ``keep_s`` after each, as it
        did when each command was taken as it came), and keep the filtered history in step
        with the kept commands. A non-finite array command raises after the ones before it
        have been taken in."""
        incoming = self._incoming
        self._make_room(len(incoming))
        times, ring_t, ring_x = self._cmd_t, self._ring_t, self._ring_x
        keep = self.params.keep_s
        rows, table = self._coefficient_rows, self._coefficient_table
        lo = self._lo
        r = first = self._hi
        prev = self._prev_t
        which: list[int] = []  # per command, its coefficient row (-1: a step h <= 0)
        # the rows' times and positions, written into the arrays in one slice each before
        # they are filtered (the same numbers: floats copied into float64)
        written = r
        new_t: list[float] = []
        new_x: list[tuple[float, float, float]] = []
        try:
            for t, position in incoming:
                if isinstance(position, tuple):
                    point = position
                else:  # an array of add_command_array
                    x, y, z = position[:3].tolist()
                    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
                        raise DataError(
                            f"OnlineLatencyEstimator.add_command_array: position must be "
                            f"finite, got {position!r} at t = {t!r} s"
                        )
                    point = (x, y, z)
                h = t - prev  # inf for the very first command, which has no step
                if h > 0.0 and h not in rows and prev > -math.inf:
                    if len(rows) >= _COEFFICIENTS_KEPT:  # the table is full: filter what
                        if new_t:  # has its rows, then start afresh
                            ring_t[written:r], ring_x[written:r] = new_t, new_x
                            written, new_t, new_x = r, [], []
                        self._filter(first, r, which)
                        first, which = r, []
                        rows.clear()
                    row = len(rows)
                    table[row] = self._coefficients_for(h)
                    rows[h] = row
                which.append(rows[h] if h > 0.0 and prev > -math.inf else -1)
                new_t.append(t)
                new_x.append(point)
                r += 1
                prev = t
                times.append(t)
                horizon = t - keep
                while len(times) > 2 and times[1] < horizon:
                    times.popleft()
                    lo += 1
        finally:
            incoming.clear()
            if new_t:
                ring_t[written:r], ring_x[written:r] = new_t, new_x
            self._filter(first, r, which)
            self._lo, self._hi, self._prev_t = lo, r, prev

    def _make_room(self, count: int) -> None:
        """Make room for *count* more commands after the kept ones: move them to the start
        of the arrays, or into arrays twice as long when they fill half."""
        lo, hi, size = self._lo, self._hi, self._ring_t.size
        if hi + count <= size:
            return
        kept = hi - lo
        if kept + count > size // 2:
            size = 2 * max(size, kept + count)
            ring_t, ring_x = np.empty(size), np.empty((size, 3))
            ring_f = np.empty((self._taus.size, size, 3))
        else:
            ring_t, ring_x, ring_f = self._ring_t, self._ring_x, self._ring_f
        # (numpy copies overlapping ranges as if through a temporary)
        ring_t[:kept] = self._ring_t[lo:hi]
        ring_x[:kept] = self._ring_x[lo:hi]
        ring_f[:, :kept] = self._ring_f[:, lo:hi]
        self._ring_t, self._ring_x, self._ring_f = ring_t, ring_x, ring_f
        self._lo, self._hi = 0, kept

    def _filter(self, first: int, stop: int, which: list[int]) -> None:
        """Advance the command's first-order lags (one per time constant) through the
        commands in rows ``first:stop`` (*which*: each one's coefficient row): the command
        is linear between its samples, so the update is exact,
        ``y <- a y + (1 - a) u0 + (1 - T (1 - a) / h) (u1 - u0)`` with ``a = exp(-h / T)``
        (``y = u1`` for ``T = 0``; ``y`` unchanged for ``h = 0``), numpy's expression
        element by element (:func:`latsim.calibration._online_kernel.filter_commands`)."""
        if first >= stop:
            return
        if not self._filtered_any:  # the very first command: every lag starts on it
            self._filtered_any = True
            self._ring_f[:, first, :] = self._ring_x[first]
            first += 1
            which = which[1:]
            if first >= stop:
                return
        from latsim.calibration._online_kernel import filter_commands  # numba: not at import

        filter_commands(
            self._ring_t,
            self._ring_x,
            self._ring_f,
            first,
            stop,
            self._coefficient_table,
            np.array(which, dtype=np.int64),
            self._zero_tau,
        )

    def _coefficients_for(self, h: float) -> FloatArray:
        """``(a, 1 - a, c)`` of :meth:`_filter` for a step *h* > 0, one row each."""
        taus = self._taus
        positive = taus > 0.0
        a = np.zeros(taus.size)
        a[positive] = np.exp(-h / taus[positive])
        c = np.ones(taus.size)
        c[positive] = 1.0 - taus[positive] * (1.0 - a[positive]) / h
        return np.stack((a, 1.0 - a, c))

    def _fit(self, t_end: float) -> LagFit | None:
        p = self.params
        if self._incoming:
            self._take_commands()
        if len(self._cmd_t) < 2:
            return None
        fb_t = np.fromiter(self._fb_t, float)
        # the window is a suffix (the times are in order): its first sample is the first
        # at or after its start
        start = int(np.searchsorted(fb_t, t_end - p.window_s, side="left"))
        if fb_t.size - start < 5:
            return LagFit(t_end, math.nan, math.nan, 0.0, False, "too-few-samples")
        tk = fb_t[start:]
        xk = np.array(list(islice(self._fb_x, start, None)), dtype=np.float64)
        lo, hi = self._lo, self._hi
        ring_t, ring_f = self._ring_t, self._ring_f
        ct = ring_t[lo:hi]
        taus, lags, dead = self._taus, self._lags, self._dead
        # a cell (T, L) of the grid has dead time D = L - T >= 0 and a shifted window that
        # starts after the first command kept (else the command before it is unknown)
        valid = self._dead_ok & (tk[0] - dead >= ct[0])
        usable = valid.any(axis=0)
        if int(usable.sum()) < 3:
            return LagFit(t_end, math.nan, math.nan, 0.0, False, "too-few-samples")
        cost = np.full(dead.shape, math.inf)
        decays = _Decays(tk, taus.size)
        # coarse to fine: every COARSE-th cell, then the fine cells around the coarse best
        _fill_cost(cost, valid & self._coarse, ring_t, ring_f, lo, hi, tk, xk, taus, dead, decays)
        if np.isfinite(cost).any():
            row, col = (int(v) for v in np.unravel_index(int(np.argmin(cost)), cost.shape))
            near = np.zeros_like(valid)
            near[
                max(row - _COARSE_TAU, 0) : row + _COARSE_TAU + 1,
                max(col - _COARSE_LAG, 0) : col + _COARSE_LAG + 1,
            ] = True
        else:  # the few valid cells all lie between the coarse ones
            near = valid
        fine = valid & near & ~np.isfinite(cost)
        _fill_cost(cost, fine, ring_t, ring_f, lo, hi, tk, xk, taus, dead, decays)
        i_tau, best = (int(v) for v in np.unravel_index(int(np.argmin(cost)), cost.shape))
        lag, tau, i_model = _refine(cost, lags, taus, i_tau)
        grid_tau = float(taus[i_model])
        dead_model = max(lag - grid_tau, 0.0)
        # the commanded path over the shifted window, command samples included
        path_from, path_to = float(tk[0] - lag), float(tk[-1] - lag)
        residual, spread, path = _summary(
            ring_t,
            ring_f,
            self._ring_x,
            lo,
            hi,
            i_model,
            tk,
            xk,
            grid_tau,
            dead_model,
            path_from,
            path_to,
        )
        relative = residual / spread if spread > _EPS else math.inf
        first, last = int(np.argmax(usable)), int(usable.size - 1 - np.argmax(usable[::-1]))
        if path < p.min_speed_m_per_s * p.window_s:
            reason = "no-excitation"
        elif best in (first, last) or (taus.size > 1 and i_tau == taus.size - 1):
            reason = "range-end"
        elif relative > p.max_relative_residual:
            reason = "not-tracking"
        else:
            reason = "accepted"
        return LagFit(t_end, lag, relative, path, reason == "accepted", reason, tau)


_INCOMING_MAX: Final[int] = 256
"""Commands that may wait to be taken in (bounds the memory when no feedback comes)."""
_COEFFICIENTS_KEPT: Final[int] = 64
"""Step lengths whose filter coefficients are kept."""
_RING_START: Final[int] = 512
"""Commands the history's arrays hold at first (they grow when half full)."""
_COARSE_TAU: Final[int] = 2
"""Time-constant grid steps between the cells of the coarse search."""
_COARSE_LAG: Final[int] = 3
"""Lag grid steps between the cells of the coarse search."""


def _median(values: Iterable[float]) -> float:
    """``float(np.median(values))`` of a few floats, bit for bit, without numpy's per-call
    work: the middle one, or the mean of the two middle ones, summed as numpy's ``mean``
    sums (from -0.0 after its initial 0.0); NaN if any is NaN."""
    ordered = sorted(values)
    n = len(ordered)
    if n == 0 or any(v != v for v in ordered):
        return math.nan
    half = n // 2
    if n % 2:
        return (0.0 + (-0.0 + ordered[half])) / 1
    return (0.0 + ((-0.0 + ordered[half - 1]) + ordered[half])) / 2


def _parabola(c0: float, c1: float, c2: float) -> tuple[float, float]:
    """Offset (in grid steps, within [-1, 1]) and value of the minimum of the parabola
    through three equally spaced costs; (0, c1) when they are not convex."""
    curvature = c0 - 2.0 * c1 + c2
    if not (math.isfinite(curvature) and curvature > _EPS):
        return 0.0, c1
    offset = min(max(0.5 * (c0 - c2) / curvature, -1.0), 1.0)
    return offset, c1 - 0.25 * (c0 - c2) * offset


def _row_minimum(row: FloatArray, lags: FloatArray) -> tuple[float, float]:
    """The lag and cost at the minimum of one time constant's row, parabola-refined."""
    j = int(np.argmin(row))
    if 0 < j < row.size - 1:
        offset, value = _parabola(float(row[j - 1]), float(row[j]), float(row[j + 1]))
        return float(lags[j]) + offset * float(lags[1] - lags[0]), value
    return float(lags[j]), float(row[j])


def _refine(
    cost: FloatArray, lags: FloatArray, taus: FloatArray, i_tau: int
) -> tuple[float, float, int]:
    """The best (lag, time constant) between grid cells, and the grid row nearest to it.

    Each neighbouring row's minimum is refined along the lag by a parabola; a parabola
    through the three rows' minima then places the time constant, and the lag is
    interpolated (quadratically) along the valley of minima to it. Without the grid's
    refinement along T, a time constant between two rows leaves a bias in L = D + T."""
    lag, value = _row_minimum(cost[i_tau], lags)
    tau = float(taus[i_tau])
    if not (0 < i_tau < taus.size - 1):
        return lag, tau, i_tau
    below, c0 = _row_minimum(cost[i_tau - 1], lags)
    above, c2 = _row_minimum(cost[i_tau + 1], lags)
    offset, _ = _parabola(c0, value, c2)
    if offset == 0.0:
        return lag, tau, i_tau
    lag += 0.5 * offset * (above - below) + 0.5 * offset**2 * (above - 2.0 * lag + below)
    tau += offset * float(taus[1] - taus[0])
    return lag, tau, i_tau


def _interp(ct: FloatArray, values: FloatArray, query: FloatArray) -> FloatArray:
    """*values* (n_cmd, 3), linear between the times *ct*, at *query* (clamped ends)."""
    j = np.clip(np.searchsorted(ct, query, side="right") - 1, 0, ct.size - 2)
    span = ct[j + 1] - ct[j]
    w = np.divide(query - ct[j], span, out=np.zeros_like(query), where=span > 0.0)
    w = np.clip(w, 0.0, 1.0)[..., None]
    out: FloatArray = values[j] + (values[j + 1] - values[j]) * w
    return out


def _decay(tk: FloatArray, tau: float) -> FloatArray:
    """``exp(-(t_k - t_0) / T)``: how an initial-state error of the lag fades (0 at T = 0)."""
    if tau <= 0.0:
        return np.zeros(tk.size)
    out: FloatArray = np.exp(-(tk - tk[0]) / tau)
    return out


class _Decays:
    """The initial offset's decay per time-constant row of one fit window and its squared
    norm, each computed once (by :func:`_decay`'s numpy expression, the norm by the BLAS dot
    the numpy code uses per row) and kept in a table for the kernel."""

    def __init__(self, tk: FloatArray, n_tau: int) -> None:
        self._since = -(tk - tk[0])
        self.table = np.zeros((n_tau, tk.size))
        self.norms = np.zeros(n_tau)
        self._done = np.zeros(n_tau, dtype=np.bool_)

    def fill(self, rows: npt.NDArray[np.intp], taus: FloatArray) -> None:
        """Compute the rows *rows* not yet computed (numpy's ``exp`` and ``/`` are element
        by element, so one call on the rows gives each row's values; the norms per row)."""
        new = rows[~self._done[rows]]
        self._done[new] = True
        new = new[taus[new] > 0.0]  # the others have none: zeros, norm 0
        if new.size:
            rows_new = np.exp(self._since[None, :] / taus[new][:, None])
            self.table[new] = rows_new
            # each row's decay @ decay in one batched matmul: numpy computes every vector
            # product of a stack by the same BLAS dot as a single one (bit for bit)
            n, size = rows_new.shape
            self.norms[new] = (rows_new.reshape(n, 1, size) @ rows_new.reshape(n, size, 1)).reshape(
                n
            )


def _fill_cost(
    cost: FloatArray,
    cells: npt.NDArray[np.bool_],
    ring_t: FloatArray,
    ring_f: FloatArray,
    lo: int,
    hi: int,
    tk: FloatArray,
    xk: FloatArray,
    taus: FloatArray,
    dead: FloatArray,
    decays: _Decays,
) -> None:
    """Mean squared residual of the first-order-plus-dead-time model in every chosen cell
    of the (T, L) grid, with the lag's unknown state at the window start fitted per axis as
    a decaying offset (least squares, closed form): the compiled kernel
    (:func:`latsim.calibration._online_kernel.grid_cost`, bit-identical to
    :func:`_fill_cost_numpy` on ``ring_t[lo:hi]`` and ``ring_f[:, lo:hi]``)."""
    from latsim.calibration._online_kernel import grid_cost  # numba: not at import

    rows = np.flatnonzero(cells.any(axis=1))
    decays.fill(rows, taus)
    grid_cost(cost, cells, rows, ring_t, ring_f, lo, hi, tk, xk, dead, decays.table, decays.norms)


def _fill_cost_numpy(
    cost: FloatArray,
    cells: npt.NDArray[np.bool_],
    ct: FloatArray,
    filtered: FloatArray,
    tk: FloatArray,
    xk: FloatArray,
    taus: FloatArray,
    dead: FloatArray,
) -> None:
    """:func:`_fill_cost` in numpy, row by row: the code the compiled kernel replaced, kept
    as its oracle (tests/calibration/test_online_kernel.py)."""
    for i in np.flatnonzero(cells.any(axis=1)):
        cols = np.flatnonzero(cells[i])
        d = dead[i, cols]
        model = _interp(ct, filtered[i], tk[None, :] - d[:, None])  # (n_cells, n_k, 3)
        residual = xk[None, :, :] - model
        sq = (residual**2).sum(axis=(1, 2))
        decay = _decay(tk, float(taus[i]))
        norm = float(decay @ decay)
        if norm > 0.0:
            proj = np.einsum("lka,k->la", residual, decay)
            sq = sq - (proj**2).sum(axis=1) / norm
        cost[i, cols] = sq / tk.size


def _model(
    ct: FloatArray, filtered: FloatArray, tk: FloatArray, xk: FloatArray, tau: float, dead: float
) -> FloatArray:
    """The fitted model's positions at *tk*, its initial offset included."""
    model = _interp(ct, filtered, tk - dead)
    decay = _decay(tk, tau)
    norm = float(decay @ decay)
    if norm > 0.0:
        model = model + np.outer(decay, decay @ (xk - model) / norm)
    return model


def _summary(
    ring_t: FloatArray,
    ring_f: FloatArray,
    ring_x: FloatArray,
    lo: int,
    hi: int,
    row: int,
    tk: FloatArray,
    xk: FloatArray,
    tau: float,
    dead: float,
    start: float,
    stop: float,
) -> tuple[float, float, float]:
    """The fitted model's RMS residual, the RMS spread of the model and the commanded path
    from *start* to *stop* (the fit's gates), bit-identical to :func:`_summary_numpy` on
    ``ring_t[lo:hi]``, ``ring_f[row, lo:hi]`` and ``ring_x[lo:hi]``: the interpolation and
    the sums in compiled kernels, the decaying offset's ``exp`` and BLAS products numpy's."""
    from latsim.calibration import _online_kernel as kernel  # numba: not at import

    model = np.empty((tk.size, 3))
    kernel.interpolate(model, ring_t, ring_f, row, lo, hi, tk, dead)
    decay = _decay(tk, tau)
    norm = float(decay @ decay)
    if norm > 0.0:
        model = model + np.outer(decay, decay @ (xk - model) / norm)
    return kernel.summary(xk, model, ring_t, ring_x, lo, hi, start, stop)


def _summary_numpy(
    ct: FloatArray,
    filtered: FloatArray,
    cx: FloatArray,
    tk: FloatArray,
    xk: FloatArray,
    tau: float,
    dead: float,
    start: float,
    stop: float,
) -> tuple[float, float, float]:
    """:func:`_summary` in numpy: the code the kernels replaced, kept as their oracle."""
    model = _model(ct, filtered, tk, xk, tau, dead)
    residual = float(np.sqrt(((xk - model) ** 2).sum(axis=1).mean()))
    spread = float(np.sqrt(((model - model.mean(axis=0)) ** 2).sum(axis=1).mean()))
    inside = (ct > start) & (ct < stop)
    path_points = np.vstack(
        [
            [np.interp(start, ct, cx[:, a]) for a in range(3)],
            cx[inside],
            [np.interp(stop, ct, cx[:, a]) for a in range(3)],
        ]
    )
    path = float(np.linalg.norm(np.diff(path_points, axis=0), axis=1).sum())
    return residual, spread, path


_compiled = False


def compile_kernels() -> None:
    """Compile (or load from numba's on-disk cache) the estimator's kernel now by running a
    few fits on a ramp: a parent calls it before forking workers, which then inherit it
    instead of each compiling it. An estimator calls it when it is made (once per process),
    so that its first fit in a real-time loop does not stop to import and load."""
    global _compiled
    if _compiled:
        return
    _compiled = True
    estimator = OnlineLatencyEstimator(
        0.1,
        OnlineEstimatorParams(
            window_s=0.2,
            max_lag_s=0.1,
            keep_s=0.4,
            update_period_s=0.05,
            lag_step_s=0.01,
            max_time_constant_s=0.04,
        ),
    )
    for k in range(40):
        t = k * 0.01
        estimator.add_command(t, (0.01 * t, 0.0, 0.0))
        estimator.add_feedback(t, (0.01 * max(t - 0.03, 0.0), 0.0, 0.0))


__all__ = [
    "FITS_KEPT",
    "LagFit",
    "OnlineEstimatorParams",
    "OnlineLatencyEstimator",
    "compile_kernels",
]
