"""metrics_from_trace on hand-built traces and on a real smoke rollout."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from latsim.errors import DataError
from latsim.metrics.trace_metrics import (
    NUMBER_COLUMNS,
    SUMMARY_COLUMNS,
    RunMetrics,
    metrics_frame,
    metrics_from_trace,
    metrics_row,
)
from latsim.trace import Trace, TraceRecorder, read_trace

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


def _stop_x(t: float) -> float:
    """Rest to 0.5 s, 10 mm/s to 2.5 s, stop to 3.5 s, 10 mm/s to 4.5 s, rest."""
    moving = min(max(t - 0.5, 0.0), 2.0) + min(max(t - 3.5, 0.0), 1.0)
    return -0.15 + 0.01 * moving


def _triangle(t: float) -> float:
    return max(0.0, 20.0 - 20.0 * abs(t - 2.0))


def _stop_trace(metadata: dict[str, Any], *, wrench_samples: int = 283) -> Trace:
    recorder = TraceRecorder()
    for k in range(471):  # feedback every 10 ms to 4.7 s
        t = k / 100
        recorder.add("feedback", t, x=_stop_x(t), y=0.0, z=0.25, phase="free", seated=False)
        recorder.add("command", t, x=math.nan, y=math.nan, z=math.nan, hold=True)
    for k in range(wrench_samples):  # 60 Hz capture times
        t = k / 60
        recorder.add("wrench", t, fx=0.0, fy=0.0, fz=-_triangle(t), tx=0.0, ty=0.0, tz=0.0)
    base = {"seed": 4, "onset_s": 0.5, "end_s": 4.7}
    return Trace(recorder.to_frame(), {**base, **metadata})


ROLLOUT = {"kind": "rollout", "strategy": "be", "inference_latency_ms": 300.0}


def test_hand_built_successful_rollout() -> None:
    trace = _stop_trace({**ROLLOUT, "success": True, "completion_s": 4.5})
    m = metrics_from_trace(trace)
    assert (m.kind, m.strategy, m.inference_latency_ms, m.seed, m.success) == (
        "rollout",
        "be",
        300.0,
        4,
        True,
    )
    assert m.task_duration_s == pytest.approx(4.0)
    assert m.idle_ratio == pytest.approx(1.0 / 4.0, abs=1e-9)
    # |F| > 5 N on (1.25, 2.75): sqrt(175); slopes +-20 N/s during 2 of the 4 s
    assert m.contact_force_rms_n == pytest.approx(math.sqrt(175.0), rel=1e-9)
    assert m.peak_force_n == pytest.approx(20.0)
    assert m.force_smoothness_n_per_s == pytest.approx(math.sqrt(200.0), rel=1e-9)
    # piecewise-linear motion: the jerk is the filter's response at the four corners only
    assert 0.0 < m.motion_smoothness_m_per_s3 < 100.0


def test_failed_run_is_measured_to_its_end_and_force_to_the_last_wrench_sample() -> None:
    trace = _stop_trace({**ROLLOUT, "success": False, "completion_s": None}, wrench_samples=282)
    m = metrics_from_trace(trace)
    assert m.success is False
    assert m.task_duration_s == pytest.approx(4.2)
    assert m.idle_ratio == pytest.approx((1.0 + 0.2) / 4.2, abs=1e-9)
    last_wrench = 281 / 60
    assert m.force_smoothness_n_per_s == pytest.approx(
        math.sqrt(400.0 * 2.0 / (last_wrench - 0.5)), rel=1e-9
    )


def test_demo_has_no_latency_and_rows_have_the_summary_columns() -> None:
    trace = _stop_trace({"kind": "demo", "strategy": "demo", "success": True, "completion_s": 4.5})
    m = metrics_from_trace(trace)
    assert m.inference_latency_ms is None
    assert m.strategy == "demo"
    row = metrics_row(m)
    assert (
        list(row)
        == list(SUMMARY_COLUMNS)
        == [
            "kind",
            "strategy",
            "inference_latency_ms",
            "seed",
            "success",
            "task_duration_s",
            "idle_ratio",
            "contact_force_rms_n",
            "peak_force_n",
            "force_smoothness_n_per_s",
            "motion_smoothness_m_per_s3",
            "peak_contact_force_n",
            "reason",
        ]
    )
    frame = metrics_frame([m, m])
    assert list(frame.columns) == list(SUMMARY_COLUMNS)
    assert len(frame) == 2
    assert list(metrics_frame([]).columns) == list(SUMMARY_COLUMNS)


def test_cubic_motion_through_the_trace_gives_6c_and_finds_onset() -> None:
    c = 0.05
    recorder = TraceRecorder()
    for k in range(201):  # 12 ms feedback to 2.4 s
        t = k * 36 / 3000
        recorder.add("feedback", t, x=0.0, y=0.0, z=0.25 - c * t**3)
    for k in range(145):
        recorder.add("wrench", k / 60, fx=1.0, fy=0.0, fz=0.0)
    metadata = {**ROLLOUT, "seed": 0, "success": True, "onset_s": None}
    trace = Trace(recorder.to_frame(), {**metadata, "completion_s": 2.0, "end_s": 2.4})
    m = metrics_from_trace(trace)
    # first 12 ms sample with c t^3 > 1 mm: t = 0.276 s (0.264 s gives 0.92 mm)
    assert m.task_duration_s == pytest.approx(2.0 - 0.276)
    assert m.motion_smoothness_m_per_s3 == pytest.approx(6 * c, rel=1e-6)
    assert m.idle_ratio == 0.0
    assert math.isnan(m.contact_force_rms_n)  # 1 N never reaches contact
    assert m.peak_force_n == pytest.approx(1.0)
    assert m.force_smoothness_n_per_s == pytest.approx(0.0)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"kind": "replay"}, "kind"),
        ({"success": "yes"}, "success"),
        ({"completion_s": None}, "completion_s"),
    ],
)
def test_bad_metadata_is_a_data_error(change: dict[str, Any], message: str) -> None:
    trace = _stop_trace({**ROLLOUT, "success": True, "completion_s": 4.5, **change})
    with pytest.raises(DataError, match=message):
        metrics_from_trace(trace)


def test_missing_stream_is_a_data_error() -> None:
    trace = _stop_trace({**ROLLOUT, "success": True, "completion_s": 4.5})
    table = trace.table[trace.table["stream"] != "wrench"]
    with pytest.raises(DataError, match="wrench"):
        metrics_from_trace(Trace(table, trace.metadata))


def test_real_smoke_lae_rollout(tmp_path: Path) -> None:
    from latsim.sim.path_policy import PathPolicy
    from latsim.sim.runs import run_rollout
    from latsim.sim.scenario import load

    scenario = load(SCENARIOS / "smoke.toml")
    policy = PathPolicy.insertion(scenario.task, 0.02, start=tuple(scenario.setup.start_tcp_m))
    result = run_rollout(scenario, "lae", 0, policy, latency_ms=300.0, render_camera=False)
    result.write(tmp_path / "lae.parquet")
    trace = read_trace(tmp_path / "lae.parquet")
    m = metrics_from_trace(trace)
    meta = trace.metadata
    assert isinstance(m, RunMetrics)
    assert (m.kind, m.strategy, m.inference_latency_ms, m.seed) == ("rollout", "lae", 300.0, 0)
    assert m.success is meta["success"] is True
    assert m.task_duration_s == pytest.approx(meta["completion_s"] - meta["onset_s"])
    assert 5.0 < m.task_duration_s < 40.0
    assert 0.0 <= m.idle_ratio < 0.5
    values = [getattr(m, name) for name in NUMBER_COLUMNS]
    assert all(np.isfinite(values))
    assert 5.0 < m.contact_force_rms_n <= m.peak_force_n < 2000.0
    wrench = trace.stream("wrench")
    assert m.peak_force_n <= np.linalg.norm(wrench[["fx", "fy", "fz"]], axis=1).max()
    assert 0.0 < m.force_smoothness_n_per_s < 1e4
    assert 0.0 < m.motion_smoothness_m_per_s3 < 1e3
    row = pd.DataFrame([metrics_row(m)])
    assert row.loc[0, "strategy"] == "lae"


def _free_space_trace(contact_from_s: float | None) -> Trace:
    """A 2 s rollout whose F/T reads 20 N throughout (a payload's inertia while the TCP
    accelerates); the contact model reports contact only from *contact_from_s* (None:
    never). The true contact force is 12 N while in contact."""
    recorder = TraceRecorder()
    for t in np.arange(0.0, 2.0 + 1e-9, 0.012):
        touching = contact_from_s is not None and t >= contact_from_s
        recorder.add(
            "feedback",
            float(t),
            x=-0.15 + 0.05 * float(t) ** 2,
            y=0.0,
            z=0.25,
            contact_fx=0.0,
            contact_fy=0.0,
            contact_fz=12.0 if touching else 0.0,
            normal_force=12.0 if touching else 0.0,
            phase="contact" if touching else "free",
        )
    for t in np.arange(0.0, 2.0 + 1e-9, 1 / 60):
        recorder.add("wrench", float(t), fx=20.0, fy=0.0, fz=0.0, tx=0.0, ty=0.0, tz=0.0)
    meta = {**ROLLOUT, "seed": 0, "success": False, "completion_s": None, "onset_s": 0.0}
    meta |= {"end_s": 1.992, "reason": "timeout"}
    return Trace(recorder.to_frame(), meta)


def test_inertia_read_in_free_space_is_not_contact_force() -> None:
    free = metrics_from_trace(_free_space_trace(None))
    assert math.isnan(free.contact_force_rms_n)  # no contact sample at all
    assert free.peak_force_n == pytest.approx(20.0)  # the measured peak stays what was read
    assert free.peak_contact_force_n == 0.0
    half = metrics_from_trace(_free_space_trace(1.0))
    # only the contact half counts (its edge ramps over one sample period)
    assert half.contact_force_rms_n == pytest.approx(20.0, rel=0.01)
    assert half.peak_contact_force_n == pytest.approx(12.0)
