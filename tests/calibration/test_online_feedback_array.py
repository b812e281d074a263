"""``OnlineLatencyEstimator.add_feedback_array`` (issue 14): a pose array's first three
numbers, through ``add_feedback_xyz``. State, fits, estimates and errors must be those of the
general ``add_feedback`` of those numbers, bit for bit, for arrays shorter than three too."""

from __future__ import annotations

import math

import numpy as np
import pytest
from estimator_oracle import PARAMS, fit_bits
from hypothesis import given, settings
from hypothesis import strategies as st

from latsim.calibration.online import OnlineLatencyEstimator
from latsim.errors import DataError, TimeWentBackwards


def _outcome(call: object, *args: object) -> tuple[str, str]:
    try:
        call(*args)  # type: ignore[operator]
    except (DataError, TimeWentBackwards, ValueError) as error:
        return type(error).__name__, str(error)
    return "ok", ""


def _reference(estimator: OnlineLatencyEstimator, t: float, pose: np.ndarray) -> None:
    # the general path, with its checks and errors (a tuple: the errors name what it got)
    estimator.add_feedback(t, tuple(pose[:3].tolist()))


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**16))
def test_array_feedback_is_add_feedback_bit_for_bit(seed: int) -> None:
    fast = OnlineLatencyEstimator(0.1, PARAMS)
    slow = OnlineLatencyEstimator(0.1, PARAMS)
    rng = np.random.default_rng(seed)
    t, x, y = 0.0, np.zeros(3), np.zeros(3)
    for _ in range(int(rng.integers(50, 300))):
        t += float(rng.choice([0.0, 0.004, 0.012, 0.012, 0.3]))
        x = x + rng.normal(0.0, 3e-3, 3)
        y = y + (x - y) * 0.2
        fast.add_command(t, tuple(x.tolist()))
        slow.add_command(t, tuple(x.tolist()))
        kind = rng.random()
        t_fb = t - float(rng.choice([0.0, 0.004, 1.0])) if kind < 0.97 else math.nan
        if kind < 0.8:
            pose = np.concatenate([y, rng.normal(size=6)])
        elif kind < 0.9:
            pose = y.copy()
        elif kind < 0.95:
            pose = y[:2].copy()
        else:
            pose = np.array([y[0], math.inf, y[2]])
        assert _outcome(fast.add_feedback_array, t_fb, pose) == _outcome(
            _reference, slow, t_fb, pose
        )
        assert fast.estimate_s.hex() == slow.estimate_s.hex()
    assert [fit_bits(f) for f in fast.fits] == [fit_bits(f) for f in slow.fits]
    assert list(fast._fb_t) == list(slow._fb_t)
    assert list(fast._fb_x) == list(slow._fb_x)


def test_array_feedback_raises_add_feedbacks_errors() -> None:
    estimator = OnlineLatencyEstimator(0.1)
    estimator.add_feedback_array(1.0, np.zeros(9))
    with pytest.raises(TimeWentBackwards, match="add_feedback"):
        estimator.add_feedback_array(0.5, np.zeros(9))
    with pytest.raises(DataError, match="add_feedback: position must be finite"):
        estimator.add_feedback_array(2.0, np.array([0.0, math.nan, 0.0]))
