"""Quantile normalisation of observations and actions (paper, "Normalization").

Each dimension ``j`` is mapped affinely with its lower and upper training quantiles::

    x_hat = 2 (x - q_l) / (q_u - q_l) - 1          x = (x_hat + 1) / 2 (q_u - q_l) + q_l

so ``q_l -> -1`` and ``q_u -> +1``. Values outside the quantile band map outside [-1, 1]:
nothing is clipped, so the inverse is exact (up to float rounding) for every input.

Action chunks ``(N, Tp, d)`` are normalised per action dimension ``d``, with the quantiles
pooled over all ``N * Tp`` entries of that dimension: the paper normalises "each
observation and action dimension", and an action ``a_{t+i}`` is a ``d``-vector. Pooling
keeps one map per dimension whatever ``Tp`` is, and keeps a chunk's shape (a straight,
evenly timed offset sequence stays straight and even in normalised space) instead of
stretching the small early offsets of every chunk to the full range. For the k-NN policy
the choice does not change the output: the map is affine, so the mean of normalised
chunks de-normalises to the mean of the raw chunks either way.

Degenerate dimensions: if ``q_u - q_l`` is at or below ``1e-12 * max(1, |q_l|, |q_u|)`` the
quantile band is empty (at least ~98 % of the values are equal) and the full range
``[min, max]`` replaces it, so rare deviations stay distinguishable. If that range is
degenerate too (a constant dimension), ``lower == upper`` is stored and the map becomes
the shift ``x_hat = x - lower``: the constant maps to 0, ``inverse(0) == lower``, and the
inverse stays exact for any input. (A constant training dimension adds the same term to
every distance, so it can never change which neighbours a k-NN query finds.)
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from latsim.chunk import FloatArray
from latsim.errors import ConfigError, DataError
from latsim.policy.fields import require_float, require_float_array, require_str

PAPER_QUANTILES = (0.01, 0.99)
"""``(q_l, q_u)`` of the paper's policy instantiation."""

BoolArray = npt.NDArray[np.bool_]

_DEGENERATE_RTOL = 1e-12
_KIND = "quantile"


def _degenerate(lower: FloatArray, upper: FloatArray) -> BoolArray:
    magnitude = np.maximum(1.0, np.maximum(np.abs(lower), np.abs(upper)))
    result: BoolArray = (upper - lower) <= _DEGENERATE_RTOL * magnitude
    return result


def _check_quantiles(q_lower: float, q_upper: float) -> tuple[float, float]:
    ql, qu = float(q_lower), float(q_upper)
    if not (0.0 <= ql < qu <= 1.0):
        raise ConfigError(
            f"quantiles must satisfy 0 <= q_lower < q_upper <= 1, got q_lower={q_lower!r}, "
            f"q_upper={q_upper!r}"
        )
    return ql, qu


def _as_data(data: Any, what: str) -> FloatArray:
    try:
        array = np.asarray(data, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DataError(f"{what} must be a numeric array, got {type(data).__name__}") from exc
    return array


@dataclass(frozen=True, slots=True, eq=False)
class QuantileNormalizer:
    """Per-dimension affine map of the quantile band ``[lower, upper]`` onto ``[-1, 1]``.

    Build it with :meth:`fit`; construct directly only from stored bounds.

    :param lower: per-dimension lower bound (the ``q_lower`` quantile), shape ``(d,)``.
    :param upper: per-dimension upper bound (the ``q_upper`` quantile), ``>= lower``.
    :param q_lower: the quantile level ``lower`` was taken at (kept for the record).
    :param q_upper: the quantile level ``upper`` was taken at.

    :meth:`transform` and :meth:`inverse` act on the last axis of arrays ``(..., d)``.
    """

    lower: FloatArray
    upper: FloatArray
    q_lower: float = PAPER_QUANTILES[0]
    q_upper: float = PAPER_QUANTILES[1]
    _scale: FloatArray = field(init=False, repr=False)
    _half_range: FloatArray = field(init=False, repr=False)
    _shift: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        ql, qu = _check_quantiles(self.q_lower, self.q_upper)
        lower = np.array(self.lower, dtype=np.float64)
        upper = np.array(self.upper, dtype=np.float64)
        if lower.ndim != 1 or lower.size == 0 or upper.shape != lower.shape:
            raise DataError(
                f"QuantileNormalizer bounds must be two arrays of shape (d,) with d >= 1, "
                f"got lower {lower.shape} and upper {upper.shape}"
            )
        if not (np.isfinite(lower).all() and np.isfinite(upper).all()):
            raise DataError("QuantileNormalizer bounds must be finite")
        if (upper < lower).any():
            bad = int(np.argmax(upper < lower))
            raise DataError(
                f"QuantileNormalizer needs upper >= lower, found lower {float(lower[bad])!r} > "
                f"upper {float(upper[bad])!r} in dimension {bad}"
            )
        flat = _degenerate(lower, upper)
        span = np.where(flat, 2.0, upper - lower)
        for name, value in (
            ("lower", lower),
            ("upper", upper),
            ("_scale", 2.0 / span),
            ("_half_range", span / 2.0),
            ("_shift", np.where(flat, 0.0, 1.0)),
        ):
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        object.__setattr__(self, "q_lower", ql)
        object.__setattr__(self, "q_upper", qu)

    @classmethod
    def fit(
        cls,
        data: Any,
        q_lower: float = PAPER_QUANTILES[0],
        q_upper: float = PAPER_QUANTILES[1],
    ) -> QuantileNormalizer:
        """Fit per-dimension quantiles on training data.

        :param data: finite array ``(N, d)`` (observations) or ``(N, Tp, d)`` (action
            chunks); the quantiles of dimension ``j`` pool every entry ``[..., j]``.
        :param q_lower: lower quantile level, paper 0.01.
        :param q_upper: upper quantile level, paper 0.99.
        :raises DataError: on an empty, non-finite or 1-D array.
        :raises ConfigError: on quantile levels outside ``0 <= q_lower < q_upper <= 1``.
        """
        ql, qu = _check_quantiles(q_lower, q_upper)
        array = _as_data(data, "normaliser training data")
        if array.ndim < 2 or array.size == 0:
            raise DataError(
                f"normaliser training data must have shape (N, d) or (N, Tp, d) with N, d >= 1, "
                f"got {array.shape}"
            )
        flat = array.reshape(-1, array.shape[-1])
        finite = np.isfinite(flat)
        if not finite.all():
            row, col = np.argwhere(~finite)[0].tolist()
            raise DataError(
                f"normaliser training data must be finite, found {float(flat[row, col])!r} "
                f"in dimension {col}"
            )
        # Linear interpolation between order statistics (numpy's default, Hyndman-Fan 7).
        lower, upper = np.quantile(flat, [ql, qu], axis=0)
        empty_band = _degenerate(lower, upper)
        if empty_band.any():
            lower = np.where(empty_band, flat.min(axis=0), lower)
            upper = np.where(empty_band, flat.max(axis=0), upper)
            upper = np.where(_degenerate(lower, upper), lower, upper)
        return cls(lower=lower, upper=upper, q_lower=ql, q_upper=qu)

    @property
    def dim(self) -> int:
        """Number of dimensions ``d``."""
        return int(self.lower.shape[0])

    @property
    def constant(self) -> BoolArray:
        """Per dimension: ``True`` where ``lower == upper`` and the map is the plain shift."""
        result: BoolArray = self._shift == 0.0
        return result

    def _checked(self, values: Any, what: str) -> FloatArray:
        array = _as_data(values, what)
        if array.ndim == 0 or array.shape[-1] != self.dim:
            raise DataError(
                f"{what} must have shape (..., {self.dim}) for this normaliser, got {array.shape}"
            )
        return array

    def transform(self, values: Any) -> FloatArray:
        """Map physical values ``(..., d)`` to normalised values (``q_l -> -1``, ``q_u -> 1``)."""
        array = self._checked(values, "values to normalise")
        result: FloatArray = (array - self.lower) * self._scale - self._shift
        return result

    def inverse(self, normalised: Any) -> FloatArray:
        """Map normalised values ``(..., d)`` back to physical units; exact inverse."""
        array = self._checked(normalised, "normalised values")
        result: FloatArray = (array + self._shift) * self._half_range + self.lower
        return result

    def transform_checked(self, array: FloatArray) -> FloatArray:
        """:meth:`transform` of a float64 array ``(..., d)`` the caller has checked: the
        same numbers, in a new array, without the checks (a policy's per-query path)."""
        result = np.subtract(array, self.lower)
        np.multiply(result, self._scale, out=result)
        np.subtract(result, self._shift, out=result)
        return result

    def inverse_checked(self, normalised: FloatArray) -> FloatArray:
        """:meth:`inverse` of a float64 array ``(..., d)`` the caller has checked: the
        same numbers, in a new array, without the checks."""
        result = np.add(normalised, self._shift)
        np.multiply(result, self._half_range, out=result)
        np.add(result, self.lower, out=result)
        return result

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready description; :meth:`from_dict` rebuilds an identical normaliser."""
        return {
            "kind": _KIND,
            "q_lower": self.q_lower,
            "q_upper": self.q_upper,
            "lower": [float(v) for v in self.lower],
            "upper": [float(v) for v in self.upper],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "normaliser") -> QuantileNormalizer:
        """Rebuild a normaliser from :meth:`to_dict` output.

        :param where: how to name *data* in error messages (e.g. ``"policy.json: ..."``).
        :raises DataError: on a missing key, a wrong type or inconsistent bounds.
        """
        kind = require_str(data, "kind", where)
        if kind != _KIND:
            raise DataError(f"{where}.kind must be {_KIND!r}, found {kind!r}")
        q_lower = require_float(data, "q_lower", where)
        q_upper = require_float(data, "q_upper", where)
        if not (0.0 <= q_lower < q_upper <= 1.0):
            raise DataError(
                f"{where} quantiles must satisfy 0 <= q_lower < q_upper <= 1, "
                f"found {q_lower!r}, {q_upper!r}"
            )
        lower = require_float_array(data, "lower", where)
        upper = require_float_array(data, "upper", where)
        try:
            return cls(lower=lower, upper=upper, q_lower=q_lower, q_upper=q_upper)
        except DataError as exc:
            raise DataError(f"{where}: {exc}") from exc
