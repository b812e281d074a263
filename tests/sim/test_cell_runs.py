"""The simulated cell end to end: demos, rollouts, traces, determinism and physical sanity."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from latsim.data import list_episodes, read_episode
from latsim.plant import FTSample, Plant
from latsim.policy import KNNPolicy
from latsim.provenance import code_version
from latsim.sim.keys import demo_parameters_key
from latsim.sim.path_policy import PathPolicy
from latsim.sim.runs import record_demo, run_rollout
from latsim.sim.scenario import Scenario
from latsim.trace import read_trace


def path_policy(scenario: Scenario) -> PathPolicy:
    """A fresh hand-specified policy (it keeps its progress, so one per rollout)."""
    return PathPolicy.insertion(scenario.task, 0.03, start=tuple(scenario.setup.start_tcp_m))


def stream(table: pd.DataFrame, name: str) -> pd.DataFrame:
    return table[table["stream"] == name].dropna(axis=1, how="all").reset_index(drop=True)


def test_same_seed_gives_an_identical_trace(smoke: Scenario) -> None:
    first = run_rollout(smoke, "lae", 3, path_policy(smoke), latency_ms=300)
    second = run_rollout(smoke, "lae", 3, path_policy(smoke), latency_ms=300)
    pd.testing.assert_frame_equal(first.table, second.table)
    assert first.metadata == second.metadata
    other = run_rollout(smoke, "lae", 4, path_policy(smoke), latency_ms=300)
    assert not stream(other.table, "wrench")["fx"].equals(stream(first.table, "wrench")["fx"])


def test_same_demo_seed_gives_an_identical_demo(smoke: Scenario) -> None:
    a, b = record_demo(smoke, 1), record_demo(smoke, 1)
    pd.testing.assert_frame_equal(a.run.table, b.run.table)
    np.testing.assert_array_equal(
        a.episode.vectors["pose"].values, b.episode.vectors["pose"].values
    )


def test_trace_holds_every_stream_and_round_trips(smoke: Scenario, tmp_path: Path) -> None:
    result = run_rollout(smoke, "be", 0, path_policy(smoke), latency_ms=100)
    path = tmp_path / "run.parquet"
    result.write(path)
    trace = read_trace(path)
    assert set(trace.table["stream"]) == {
        "feedback",
        "command",
        "wrench",
        "inference",
        "chunk",
        "frame",
    }
    assert trace.metadata["strategy"] == "be"
    assert trace.metadata["inference_latency_ms"] == 100.0
    assert trace.metadata["success"] is True
    inference = trace.stream("inference")
    np.testing.assert_allclose(inference["t_arrival"] - inference["t"], 0.1, atol=1 / 3000)
    assert (inference["t_obs"] <= inference["t"]).all()
    assert (inference["t_frame"] <= inference["t"] - 0.082 + 1e-9).all()
    commands = trace.stream("command")
    assert set(commands["reason"]) <= {"new", "inference-in-flight", "buffer-end", "no-chunk"}


def test_physical_sanity_of_a_rollout(smoke: Scenario) -> None:
    table = run_rollout(smoke, "lae", 1, path_policy(smoke), latency_ms=300).table
    feedback = stream(table, "feedback")
    wrench = stream(table, "wrench")
    for frame in (feedback, wrench):
        assert np.isfinite(frame.select_dtypes("number").to_numpy()).all()
    # contact forces come only from penetration: none without normal force
    free = feedback[feedback["normal_force"] == 0.0]
    assert len(free) > 50
    assert (free[["contact_fx", "contact_fy", "contact_fz"]] == 0.0).all().all()
    # at rest in free space the compensated F/T shows only its bias and noise
    onset = float(feedback.loc[(feedback[["x", "y", "z"]].diff().abs().sum(axis=1) > 0)].t.iloc[0])
    still = wrench[(wrench["t"] > 0.1) & (wrench["t"] < onset)]
    assert len(still) > 10
    assert float(still[["fx", "fy", "fz"]].std().max()) < 0.1
    assert float(np.linalg.norm(still[["fx", "fy", "fz"]].mean())) < 5.0
    # the stud lands: a real contact force appears, and the run seats it
    assert feedback["normal_force"].max() > 20.0
    assert bool(feedback["seated"].iloc[-1])


def test_a_timed_out_rollout_is_a_recorded_failure(smoke: Scenario) -> None:
    short = replace(smoke, setup=replace(smoke.setup, timeout_s=2.0))
    result = run_rollout(short, "be", 0, path_policy(short), latency_ms=500)
    assert not result.outcome.success
    assert result.outcome.reason == "timeout"
    assert result.metadata["success"] is False
    assert result.outcome.completion_s is None


def test_reading_the_wrench_never_runs_the_plant_past_now(
    smoke: Scenario, monkeypatch: pytest.MonkeyPatch
) -> None:
    # With a normal latency, chunks arrive between controller cycles; the observation
    # assembled then must not advance the plant beyond that instant (frames filmed later
    # would otherwise see a state from their future).
    jittered = replace(
        smoke,
        inference=replace(smoke.inference, kind="normal", latency_ms=100.0, std_ms=7.0),
        setup=replace(smoke.setup, timeout_s=3.0),
    )
    original = Plant.read_ft
    checked = []

    def read_ft(plant: Plant, until_s: float, after_s: float) -> list[FTSample]:
        samples = original(plant, until_s, after_s)
        checked.append(until_s)
        assert plant.time_s <= until_s + 1e-12
        return samples

    monkeypatch.setattr(Plant, "read_ft", read_ft)
    result = run_rollout(jittered, "lae", 0, path_policy(jittered))
    arrivals = stream(result.table, "inference")["t_arrival"].to_numpy()
    off_cycle = np.abs(arrivals / 0.004 - np.round(arrivals / 0.004)) > 1e-6
    assert off_cycle.sum() > 5  # the case this test is about did happen
    assert len(checked) >= len(arrivals)


def test_first_inference_waits_only_for_the_stream_latencies(smoke: Scenario) -> None:
    # Without the camera, inference needs a pose and a wrench: the samples captured at t = 0
    # are received after their latencies, so it starts at the first EGM instant after both.
    short = replace(smoke, setup=replace(smoke.setup, timeout_s=0.5))
    result = run_rollout(short, "lae", 0, path_policy(short), latency_ms=100, render_camera=False)
    first = stream(result.table, "inference").iloc[0]
    streams = smoke.streams
    period = smoke.controller.sample_rate_s
    expected = period * np.ceil(max(streams.proprio_s, streams.wrench_s) / period - 1e-9)
    assert first["t"] == pytest.approx(expected, abs=1e-9)
    assert first["t_obs"] == 0.0


def test_demos_are_episodes_that_seat_the_stud(smoke: Scenario, smoke_demos: Path) -> None:
    episodes = list_episodes(smoke_demos)
    assert [p.name for p in episodes] == [f"demo_{i:06d}" for i in range(smoke.experiment.demos)]
    for path in episodes:
        episode = read_episode(path)
        assert episode.success is True
        assert 6.0 < episode.extra["completion_s"] - episode.extra["onset_s"] < 25.0
        assert episode.extra["demo_parameters_key"] == demo_parameters_key(smoke)
        assert episode.extra["code_version"] == code_version()
        frames = episode.frames["frames"]
        assert 0.5 < len(frames.t_capture) / (10 * episode.duration) < 1.5  # ~10 Hz of frames
    traces = sorted((smoke_demos / "traces").glob("*.parquet"))
    assert len(traces) == smoke.experiment.demos


@pytest.mark.parametrize("latency_ms", [100.0, 300.0, 500.0])
def test_knn_policy_fitted_on_demos_seats_the_stud_under_lae(
    smoke: Scenario, smoke_policy: KNNPolicy, latency_ms: float
) -> None:
    # With the protective stop these runs stop when the F/T's Ty saturates (30 N m: the
    # lateral force while sliding against the wall, over the sensor's assumed 0.5 m above
    # the tip); without it the policy drives the stud to its seat.
    unprotected = replace(smoke, safety=replace(smoke.safety, enabled=False))
    result = run_rollout(unprotected, "lae", 0, smoke_policy, latency_ms=latency_ms)
    assert result.outcome.success, result.outcome
    assert result.metadata["inferences"] > 10
