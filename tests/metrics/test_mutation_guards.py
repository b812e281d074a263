"""Tests that catch mutations the rest of the metrics suite let through (issue 9, 11 and 12).

- The jerk filter's default window (9 samples) and the task interval of motion smoothness are
  checked on signals whose jerk depends on the window (noise) and whose motion outside
  ``[onset, completion]`` has large jerk, against an independent least-squares computation.
- Significance stars come from the Bonferroni-corrected p, checked where the uncorrected p
  is below a star threshold and the corrected one is not.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from latsim.metrics import compare_strategies
from latsim.metrics.signals import motion_smoothness, tcp_jerk
from latsim.metrics.trace_metrics import metrics_from_trace
from latsim.trace import Trace, TraceRecorder

PERIOD = 0.012
ONSET_INDEX, COMPLETION_INDEX = 100, 400


def reference_jerk(t: np.ndarray, positions: np.ndarray, window: int) -> np.ndarray:
    """Savitzky-Golay jerk without scipy: third derivative of the least-squares cubic on the
    *window* samples centred on each sample (the edge window for the first and last half
    windows); a cubic's third derivative is the same everywhere in its window."""
    n, half = len(t), window // 2
    jerk = np.empty_like(positions)
    for i in range(n):
        lo = min(max(i - half, 0), n - window)
        tt = t[lo : lo + window] - t[lo + half]
        for axis in range(positions.shape[1]):
            jerk[i, axis] = 6.0 * np.polyfit(tt, positions[lo : lo + window, axis], 3)[0]
    return jerk


def reference_rms(t: np.ndarray, x: np.ndarray, lo: int, hi: int) -> float:
    """RMS of the linear interpolant of *x* over ``[t[lo], t[hi]]`` (sample-aligned ends)."""
    a, b, dt = x[lo:hi], x[lo + 1 : hi + 1], np.diff(t[lo : hi + 1])
    return math.sqrt(float(np.sum(dt * (a * a + a * b + b * b) / 3.0)) / (t[hi] - t[lo]))


def task_motion(n: int = 501) -> tuple[np.ndarray, np.ndarray]:
    """TCP samples every 12 ms: a slow descent with 20 um noise (its jerk depends strongly on
    the filter window) inside the task interval, a 2 mm shake at 5 Hz outside it."""
    rng = np.random.default_rng(11)
    t = np.arange(n) * PERIOD
    p = np.zeros((n, 3))
    p[:, 0] = -0.15 + 0.004 * np.sin(2.0 * t)
    p[:, 2] = 0.25 - 0.01 * t
    p += rng.normal(0.0, 2e-5, p.shape)
    shake = 2e-3 * np.sin(2.0 * np.pi * 5.0 * t)
    outside = (np.arange(n) < ONSET_INDEX) | (np.arange(n) > COMPLETION_INDEX)
    p[outside, 1] += shake[outside]
    return t, p


def test_default_jerk_window_is_nine_samples() -> None:
    t, p = task_motion()
    grid, jerk = tcp_jerk(t, p)
    np.testing.assert_array_equal(grid, t)
    np.testing.assert_allclose(jerk, reference_jerk(t, p, 9), rtol=1e-7, atol=1e-6)
    # the signal tells the windows apart: five samples give a very different jerk
    five = np.linalg.norm(reference_jerk(t, p, 5), axis=1)
    nine = np.linalg.norm(reference_jerk(t, p, 9), axis=1)
    lo, hi = ONSET_INDEX, COMPLETION_INDEX
    assert reference_rms(t, five, lo, hi) > 2.0 * reference_rms(t, nine, lo, hi)


def test_motion_smoothness_is_the_rms_over_the_given_interval_only() -> None:
    t, p = task_motion()
    magnitude = np.linalg.norm(reference_jerk(t, p, 9), axis=1)
    inside = reference_rms(t, magnitude, ONSET_INDEX, COMPLETION_INDEX)
    whole = reference_rms(t, magnitude, 0, len(t) - 1)
    assert whole > 3.0 * inside  # the shake outside dominates the whole trace
    got = motion_smoothness(t, p, t[ONSET_INDEX], t[COMPLETION_INDEX])
    assert got == pytest.approx(inside, rel=1e-7)
    assert motion_smoothness(t, p) == pytest.approx(whole, rel=1e-7)


def _trace(t: np.ndarray, p: np.ndarray, success: bool) -> Trace:
    recorder = TraceRecorder()
    for time, (x, y, z) in zip(t, p, strict=True):
        recorder.add("feedback", float(time), x=x, y=y, z=z, phase="free", seated=False)
    for k in range(int(t[-1] * 60) + 1):
        recorder.add("wrench", k / 60, fx=0.0, fy=0.0, fz=-10.0, tx=0.0, ty=0.0, tz=0.0)
    metadata = {
        "kind": "rollout",
        "strategy": "lae",
        "inference_latency_ms": 100.0,
        "seed": 0,
        "success": success,
        "onset_s": float(t[ONSET_INDEX]),
        "completion_s": float(t[COMPLETION_INDEX]) if success else None,
        "end_s": float(t[-1]) if success else float(t[COMPLETION_INDEX]),
    }
    return Trace(recorder.to_frame(), metadata)


def test_trace_motion_smoothness_is_over_onset_to_completion_with_the_default_filter() -> None:
    t, p = task_motion()
    magnitude = np.linalg.norm(reference_jerk(t, p, 9), axis=1)
    expected = reference_rms(t, magnitude, ONSET_INDEX, COMPLETION_INDEX)
    metrics = metrics_from_trace(_trace(t, p, success=True))
    assert metrics.motion_smoothness_m_per_s3 == pytest.approx(expected, rel=1e-7)


def _summary(n: int, latency: float = 100.0) -> pd.DataFrame:
    """*n* rollouts per strategy; LAE's values all below BE's and NAE's (fully separated)."""
    rows = []
    for strategy, base in (("lae", 0.0), ("be", 10.0), ("nae", 20.0)):
        for k in range(n):
            rows.append(
                {
                    "kind": "rollout",
                    "strategy": strategy,
                    "inference_latency_ms": latency,
                    "seed": k,
                    "success": True,
                    "task_duration_s": base + k,
                }
            )
    return pd.DataFrame(rows)


@pytest.mark.parametrize(
    ("n", "p_raw", "stars"),
    [
        # exact two-sided p of fully separated groups: 2 / C(2n, n); two comparisons
        (4, 2 / 70, "ns"),  # raw 0.029 < 0.05, corrected 0.057
        (5, 2 / 252, "*"),  # raw 0.0079 < 0.01, corrected 0.016
        (7, 2 / 3432, "**"),  # raw 0.00058 < 0.001, corrected 0.0012
    ],
)
def test_stars_follow_the_corrected_p_not_the_raw_one(n: int, p_raw: float, stars: str) -> None:
    stats = compare_strategies(_summary(n), metrics=("task_duration_s",))
    assert len(stats) == 2
    for row in stats.itertuples(index=False):
        assert row.p_raw == pytest.approx(p_raw, rel=1e-9)
        assert row.p_bonferroni == pytest.approx(2 * p_raw, rel=1e-9)
        assert row.stars == stars
