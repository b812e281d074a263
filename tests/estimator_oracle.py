"""Shared by the online estimator's bit-for-bit tests (tests/calibration, tests/execution):
small estimator settings that fit often, and a fit as comparable bits."""

from __future__ import annotations

import dataclasses

from latsim.calibration.online import LagFit, OnlineEstimatorParams

PARAMS = OnlineEstimatorParams(
    window_s=0.5,
    update_period_s=0.05,
    keep_s=1.0,
    max_lag_s=0.3,
    time_constant_step_s=0.05,
    max_time_constant_s=0.2,
)
"""A short window and frequent fits: many fits in a short drive."""


def fit_bits(fit: LagFit) -> tuple[object, ...]:
    """Every field of *fit*, floats as their exact hex form (NaN and -0.0 compare)."""
    return tuple(
        v.hex() if isinstance(v, float) else v
        for v in (getattr(fit, f.name) for f in dataclasses.fields(fit))
    )
