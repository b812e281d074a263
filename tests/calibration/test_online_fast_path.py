"""The online estimator's per-command path (issue 14): commands wait until a fit is due and
are then taken in one by one as before, and the float / array forms of ``add_command`` and
``add_feedback`` keep the checked forms' state and errors, bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest
from estimator_oracle import PARAMS, fit_bits
from hypothesis import given, settings
from hypothesis import strategies as st

from latsim.calibration.online import OnlineEstimatorParams, OnlineLatencyEstimator
from latsim.errors import DataError, TimeWentBackwards


class EagerEstimator(OnlineLatencyEstimator):
    """The estimator as it was: each command taken into the history and filtered at once."""

    def add_command(self, t_s: float, position: object) -> None:  # type: ignore[override]
        super().add_command(t_s, position)  # type: ignore[arg-type]
        self._take_commands()


@st.composite
def streams(draw: st.DrawFn) -> list[tuple[str, float, tuple[float, float, float]]]:
    """Commands and feedback of a lagged random walk, with repeated times and gaps."""
    n = draw(st.integers(min_value=20, max_value=160))
    steps = draw(
        st.lists(st.sampled_from([0.0, 0.004, 0.012, 0.012, 0.012, 0.3]), min_size=n, max_size=n)
    )
    seed = draw(st.integers(min_value=0, max_value=2**16))
    rng = np.random.default_rng(seed)
    events: list[tuple[str, float, tuple[float, float, float]]] = []
    t, x, fb = 0.0, np.zeros(3), np.zeros(3)
    for step in steps:
        t += step
        x = x + rng.normal(0.0, 3e-3, 3)
        fb = fb + (x - fb) * 0.2
        if rng.random() < 0.8:
            events.append(("feedback", t, tuple(fb.tolist())))  # type: ignore[arg-type]
        events.append(("command", t, tuple(x.tolist())))  # type: ignore[arg-type]
    return events


@settings(max_examples=40, deadline=None)
@given(streams(), st.sampled_from(["tuple", "array"]))
def test_waiting_commands_give_the_eager_estimators_fits_bit_for_bit(
    events: list[tuple[str, float, tuple[float, float, float]]], form: str
) -> None:
    eager = EagerEstimator(0.1, PARAMS)
    lazy = OnlineLatencyEstimator(0.1, PARAMS)
    for kind, t, p in events:
        if kind == "command":
            eager.add_command(t, p)
            if form == "tuple":
                lazy.add_command(t, p)
            else:
                target = np.array([*p, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0])
                target.setflags(write=False)
                lazy.add_command_array(t, target)
        else:
            eager.add_feedback(t, p)
            if form == "tuple":
                lazy.add_feedback(t, p)
            else:
                lazy.add_feedback_xyz(t, *p)
        assert lazy.estimate_s.hex() == eager.estimate_s.hex()
    assert [fit_bits(f) for f in lazy.fits] == [fit_bits(f) for f in eager.fits]
    lazy._take_commands()
    assert list(lazy._cmd_t) == list(eager._cmd_t)
    assert [f.tobytes() for f in lazy._cmd_f] == [f.tobytes() for f in eager._cmd_f]


def _error(call: object, *args: object) -> tuple[type, str]:
    with pytest.raises((DataError, TimeWentBackwards)) as info:
        call(*args)  # type: ignore[operator]
    return type(info.value), str(info.value)


@pytest.mark.parametrize(
    ("t", "p"),
    [
        (math.nan, (0.0, 0.0, 0.0)),
        (math.inf, (0.0, 0.0, 0.0)),
        (-math.inf, (0.0, 0.0, 0.0)),
        (0.5, (0.0, 0.0, 0.0)),
        (2.0, (0.0, math.nan, 0.0)),
        (2.0, (math.inf, 0.0, 0.0)),
    ],
)
def test_the_fast_forms_raise_the_checked_forms_errors(
    t: float, p: tuple[float, float, float]
) -> None:
    def fresh() -> OnlineLatencyEstimator:
        estimator = OnlineLatencyEstimator(0.1)
        estimator.add_command(1.0, (0.0, 0.0, 0.0))
        estimator.add_feedback(1.0, (0.0, 0.0, 0.0))
        return estimator

    assert _error(fresh().add_feedback_xyz, t, *p) == _error(fresh().add_feedback, t, p)
    if all(map(math.isfinite, p)):
        assert _error(fresh().add_command_array, t, np.array(p)) == _error(
            fresh().add_command, t, p
        )


def test_a_non_finite_array_command_raises_when_taken_in() -> None:
    estimator = OnlineLatencyEstimator(0.1)
    estimator.add_command_array(1.0, np.array([0.0, math.nan, 0.0]))
    with pytest.raises(DataError, match="add_command_array: position must be finite"):
        estimator.add_feedback(1.0, (0.0, 0.0, 0.0))


def test_commands_without_feedback_stay_bounded() -> None:
    estimator = OnlineLatencyEstimator(0.1, OnlineEstimatorParams(keep_s=2.0))
    for k in range(5000):
        estimator.add_command_array(0.012 * k, np.array([0.001 * k, 0.0, 0.0]))
    assert len(estimator._cmd_t) > 0  # taken in without a fit ever being due
    assert len(estimator._cmd_t) <= 2.0 / 0.012 + 3
    assert len(estimator._cmd_f) <= len(estimator._cmd_t)
