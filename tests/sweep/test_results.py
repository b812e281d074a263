"""When a run in ``runs/`` counts as done: both files present, valid, with the expected key."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from sweep_fixtures import Finished

from latsim.sim.scenario import load
from latsim.sweep import RunSpec, SweepPaths
from latsim.sweep.results import (
    RUN_KEY,
    decode_row,
    encode_row,
    finished_run,
    policy_sha256,
    run_provenance,
)
from latsim.trace import read_trace, write_trace

ROLLOUT = RunSpec("rollout", "be", 300.0, 0)
DEMO = RunSpec("demo", "demo", None, 1000, demo_index=0)


@pytest.fixture
def runs(finished: Finished, tmp_path: Path) -> Path:
    return finished.copy(tmp_path / "sweep") / "runs"


def expected_key(finished: Finished, spec: RunSpec) -> str:
    scenario = load(finished.scenario)
    policy = SweepPaths.of(finished.root, scenario).policy
    return str(run_provenance(scenario, spec, policy_sha256(policy))[RUN_KEY])


def edit_row(path: Path, change: Callable[[dict[str, Any]], object]) -> None:
    row = json.loads(path.read_text())
    change(row)
    path.write_text(json.dumps(row))


def test_a_complete_run_is_done_with_its_row(finished: Finished, runs: Path) -> None:
    for spec in (DEMO, ROLLOUT):
        state = finished_run(runs, spec, expected_key(finished, spec))
        assert state.row is not None
        assert state.row["run_id"] == spec.run_id
        assert state.row["seed"] == spec.seed
        assert (state.stale, state.problem) == (False, None)


def test_nothing_on_disk_is_simply_not_done(finished: Finished, tmp_path: Path) -> None:
    state = finished_run(tmp_path, ROLLOUT, expected_key(finished, ROLLOUT))
    assert (state.row, state.stale, state.problem) == (None, False, None)


CORRUPTIONS: dict[str, tuple[Callable[[Path], object], str]] = {
    # a trace without its metrics row (the state a kill between the two writes leaves)
    "only the trace": (lambda p: p.with_suffix(".json").unlink(), "json: missing"),
    "only the row": (lambda p: p.with_suffix(".parquet").unlink(), "parquet: missing"),
    "corrupt JSON": (lambda p: p.with_suffix(".json").write_text('{"kind": "roll'), "valid JSON"),
    "empty object": (lambda p: p.with_suffix(".json").write_text("{}"), "missing keys"),
    "a list": (lambda p: p.with_suffix(".json").write_text("[]"), "JSON object"),
    "seed as float": (
        lambda p: edit_row(p.with_suffix(".json"), lambda r: r.update(seed=0.0)),
        "seed must be 0",
    ),
    "success as text": (
        lambda p: edit_row(p.with_suffix(".json"), lambda r: r.update(success="true")),
        "success must be",
    ),
    "metric as text": (
        lambda p: edit_row(p.with_suffix(".json"), lambda r: r.update(idle_ratio="0.2")),
        "idle_ratio must be",
    ),
    "metric missing": (
        lambda p: edit_row(p.with_suffix(".json"), lambda r: r.pop("peak_force_n")),
        "peak_force_n",
    ),
    "another run's row": (
        lambda p: edit_row(p.with_suffix(".json"), lambda r: r.update(run_id="x")),
        "run_id must be",
    ),
    "another latency": (
        lambda p: edit_row(p.with_suffix(".json"), lambda r: r.update(inference_latency_ms=100.0)),
        "inference_latency_ms must be 300.0",
    ),
    "truncated trace": (
        lambda p: p.with_suffix(".parquet").write_bytes(
            p.with_suffix(".parquet").read_bytes()[:999]
        ),
        "not a readable Parquet trace",
    ),
    "trace of another run key": (
        lambda p: write_trace(
            p.with_suffix(".parquet"),
            read_trace(p.with_suffix(".parquet")).table,
            {**read_trace(p.with_suffix(".parquet")).metadata, RUN_KEY: "0" * 64},
        ),
        "records run_key 000",
    ),
}


@pytest.mark.parametrize("corruption", list(CORRUPTIONS))
def test_an_incomplete_or_invalid_run_is_not_done(
    finished: Finished, runs: Path, corruption: str
) -> None:
    corrupt, reason = CORRUPTIONS[corruption]
    corrupt(runs / f"{ROLLOUT.run_id}.json")
    state = finished_run(runs, ROLLOUT, expected_key(finished, ROLLOUT))
    assert state.row is None
    assert not state.stale
    assert state.problem is not None
    assert reason in state.problem
    assert str(runs / ROLLOUT.run_id) in state.problem  # names the file


def test_a_run_recorded_with_another_key_is_stale(finished: Finished, runs: Path) -> None:
    state = finished_run(runs, ROLLOUT, "f" * 64)
    assert state.row is None
    assert state.stale
    assert state.recorded_code_version is not None


def test_a_row_without_a_run_key_is_stale(finished: Finished, runs: Path) -> None:
    edit_row(runs / f"{ROLLOUT.run_id}.json", lambda r: r.pop(RUN_KEY))
    assert finished_run(runs, ROLLOUT, expected_key(finished, ROLLOUT)).stale


def test_a_metric_that_is_not_a_number_is_written_as_null_and_read_back(
    finished: Finished, runs: Path
) -> None:
    path = runs / f"{ROLLOUT.run_id}.json"
    row = json.loads(path.read_text())
    row["contact_force_rms_n"] = math.nan
    encoded = encode_row(row)
    assert encoded["contact_force_rms_n"] is None
    path.write_text(json.dumps(encoded, allow_nan=False))
    state = finished_run(runs, ROLLOUT, expected_key(finished, ROLLOUT))
    assert state.row is not None
    assert math.isnan(state.row["contact_force_rms_n"])
    assert decode_row(encoded)["seed"] == row["seed"]
