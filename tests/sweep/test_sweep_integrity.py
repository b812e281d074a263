"""A sweep never reuses stale or invalid results, never double-counts, and records what
produced its summary."""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pandas as pd
import pytest
from sweep_fixtures import Finished, Replay, write_scenario

from latsim.data import list_episodes, read_dataset_info
from latsim.policy import KNNPolicy
from latsim.provenance import code_version
from latsim.sim.keys import demos_key, policy_key
from latsim.sim.runs import RunResult
from latsim.sim.scenario import load
from latsim.sweep import RunSpec, SweepPaths, run_sweep
from latsim.sweep.results import RUN_KEY, policy_sha256
from latsim.sweep.runner import RunInputs, _worker_state, execute_run
from latsim.trace import read_trace

ROLLOUT = "rollout-be-300ms-seed000"


class Log:
    """Collects a sweep's messages and which runs it skipped and ran."""

    def __init__(self) -> None:
        self.messages: list[str] = []
        self.skipped: list[str] = []
        self.ran: list[str] = []

    def notify(self, message: str) -> None:
        self.messages.append(message)

    def progress(self, done: int, total: int, spec: RunSpec, row: Any) -> None:
        (self.skipped if row is None else self.ran).append(spec.run_id)

    def sweep(self, scenario: Path, root: Path) -> pd.DataFrame:
        return run_sweep(scenario, root, jobs=1, progress=self.progress, notify=self.notify)


def test_a_finished_sweep_reruns_nothing_and_records_its_provenance(
    finished: Finished, tmp_path: Path
) -> None:
    root = finished.copy(tmp_path / "sweep")
    before = (root / "summary.csv").read_bytes()
    log = Log()
    log.sweep(finished.scenario, root)
    assert (log.ran, log.messages) == ([], [])
    assert log.skipped == ["demo-000000", ROLLOUT]
    csv = (root / "summary.csv").read_bytes()
    assert csv == before
    scenario = load(finished.scenario)
    paths = SweepPaths.of(root, scenario)
    record = json.loads((root / "summary.json").read_text())
    assert record["summary_sha256"] == hashlib.sha256(csv).hexdigest()
    assert record["scenario_sha256"] == scenario.digest()
    assert record["code_version"] == code_version()
    assert record["demos_key"] == demos_key(scenario)
    assert record["policy_key"] == policy_key(scenario)
    assert record["policy_sha256"] == policy_sha256(paths.policy)
    assert record["run_count"] == 2
    rows = {r: json.loads((root / "runs" / f"{r}.json").read_text()) for r in record["run_keys"]}
    assert record["run_keys"] == {r: row[RUN_KEY] for r, row in rows.items()}
    trace = read_trace(root / "runs" / f"{ROLLOUT}.parquet")
    assert trace.metadata[RUN_KEY] == rows[ROLLOUT][RUN_KEY]
    assert trace.metadata["policy_sha256"] == rows[ROLLOUT]["policy_sha256"]


def test_an_edited_policy_and_executor_rerun_the_rollouts(
    finished: Finished, tmp_path: Path
) -> None:
    """Finding 1: [policy] k and [execution] n_exec edited; the stale rollout is rerun with
    the newly fitted policy and the result equals a fresh sweep of the edited scenario."""
    edited = write_scenario(
        tmp_path / "edited.toml",
        "[policy]\nk = 1\n[execution]\nn_exec = 2\n",
        base=finished.scenario,
    )
    root = finished.copy(tmp_path / "sweep")
    log = Log()
    resumed = log.sweep(edited, root)
    assert log.skipped == ["demo-000000"]  # the demos do not depend on policy or executor
    assert log.ran == [ROLLOUT]
    assert log.messages == [
        "1 rollout run stale (scenario, policy or code changed since it ran), rerunning"
    ]
    policy = SweepPaths.of(root, load(edited)).policy
    assert json.loads((policy / "policy.json").read_text())["policy"]["k"] == 1
    row = json.loads((root / "runs" / f"{ROLLOUT}.json").read_text())
    assert row["policy_sha256"] == policy_sha256(policy)
    fresh = run_sweep(edited, tmp_path / "fresh", jobs=1, notify=lambda m: None)
    pd.testing.assert_frame_equal(resumed, fresh)
    assert (root / "summary.csv").read_bytes() == (tmp_path / "fresh" / "summary.csv").read_bytes()


def test_an_edited_controller_rerecords_the_demos_into_a_new_cache(
    finished: Finished, tmp_path: Path
) -> None:
    """Finding 1: editing [controller] used to fail with 'expected 1 demo episodes, found 0'
    because the stale demo runs were taken as done."""
    edited = write_scenario(
        tmp_path / "edited.toml", "[controller]\nkp_per_s = 15.0\n", base=finished.scenario
    )
    root = finished.copy(tmp_path / "sweep")
    log = Log()
    log.sweep(edited, root)
    assert log.ran == ["demo-000000", ROLLOUT]
    assert log.messages == [
        "1 demo run stale (scenario, policy or code changed since it ran), rerunning",
        "1 rollout run stale (scenario, policy or code changed since it ran), rerunning",
    ]
    scenario = load(edited)
    paths = SweepPaths.of(root, scenario)
    assert paths.demos != SweepPaths.of(root, load(finished.scenario)).demos
    assert len(list_episodes(paths.demos)) == 1
    assert read_dataset_info(paths.demos).extra["demos_key"] == demos_key(scenario)
    assert json.loads((root / "runs" / "demo-000000.json").read_text())["demos_key"] == (
        demos_key(scenario)
    )


def truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[:2000])


CORRUPTIONS: dict[str, tuple[str, Callable[[Path], object], str]] = {
    # finding 2: both used to be taken as done
    "empty JSON object": (".json", lambda p: p.write_text("{}\n"), "missing keys"),
    "truncated trace": (".parquet", truncate, "not a readable Parquet trace"),
    # finding 15: a trace without its row, and a row that is not JSON
    "metrics row missing": (".json", Path.unlink, "missing (its trace has no metrics row)"),
    "corrupt JSON": (".json", lambda p: p.write_text('{"kind": '), "not valid JSON"),
}


@pytest.mark.parametrize("corruption", list(CORRUPTIONS))
def test_invalid_run_files_are_rerun_naming_the_file(
    finished: Finished, replay: Replay, tmp_path: Path, corruption: str
) -> None:
    suffix, corrupt, reason = CORRUPTIONS[corruption]
    root = finished.copy(tmp_path / "sweep")
    path = root / "runs" / f"{ROLLOUT}{suffix}"
    corrupt(path)
    log = Log()
    summary = log.sweep(finished.scenario, root)
    assert replay.executed == [ROLLOUT]
    assert len(log.messages) == 1
    assert log.messages[0].startswith(f"{path}: {reason}")
    assert log.messages[0].endswith(f"; rerunning {ROLLOUT}")
    assert (root / "summary.csv").read_bytes() == (finished.root / "summary.csv").read_bytes()
    assert summary["seed"].dtype == "int64"
    assert list(summary["strategy"]) == ["demo", "be"]


def test_a_demo_whose_episode_is_gone_is_recorded_again(
    finished: Finished, replay: Replay, tmp_path: Path
) -> None:
    root = finished.copy(tmp_path / "sweep")
    paths = SweepPaths.of(root, load(finished.scenario))
    for episode in list_episodes(paths.demos):
        for file in sorted(episode.rglob("*"), reverse=True):
            file.rmdir() if file.is_dir() else file.unlink()
        episode.rmdir()
    log = Log()
    log.sweep(finished.scenario, root)
    assert replay.executed == ["demo-000000"]
    assert log.messages == [f"{paths.demos}: has no episode 0; rerunning demo-000000"]
    assert len(list_episodes(paths.demos)) == 1


def test_duplicate_grid_entries_are_run_and_counted_once(
    finished: Finished, replay: Replay, tmp_path: Path
) -> None:
    """Finding 5: ['be', 'be'] x [300, 300.0] used to give 4 rollout rows from one file."""
    doubled = write_scenario(
        tmp_path / "doubled.toml",
        "[experiment]\nstrategies = ['be', 'be']\nlatencies_ms = [300.0, 300]\n",
        base=finished.scenario,
    )
    root = finished.copy(tmp_path / "sweep")
    log = Log()
    summary = log.sweep(doubled, root)
    assert list(summary["kind"]) == ["demo", "rollout"]
    assert replay.executed == []
    assert log.messages == [
        f"{doubled}: experiment.strategies: 'be' is listed 2 times; it is run once",
        f"{doubled}: experiment.latencies_ms: 300.0 is listed 2 times; it is run once",
    ]
    assert (root / "summary.csv").read_bytes() == (finished.root / "summary.csv").read_bytes()


def test_the_metrics_row_is_written_only_after_the_trace(
    finished: Finished, replay: Replay, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Finding 15c: a run whose trace write fails leaves no metrics row (which would make
    it count as done without its trace)."""
    scenario = load(finished.scenario)
    paths = SweepPaths.of(finished.root, scenario)
    runs = tmp_path / "runs"
    runs.mkdir()
    inputs = RunInputs(
        str(finished.scenario.resolve()),
        scenario.digest(),
        str(runs),
        str(paths.demos),
        str(paths.policy),
        policy_sha256(paths.policy),
    )

    class DiskFull(OSError):
        pass

    def failing_write(*args: Any, **kwargs: Any) -> None:
        raise DiskFull

    monkeypatch.setattr("latsim.sweep.runner.write_trace", failing_write)
    with pytest.raises(DiskFull):
        execute_run(RunSpec("rollout", "be", 300.0, 0), inputs)
    assert replay.executed == [ROLLOUT]
    assert list(runs.iterdir()) == []


def test_a_worker_reloads_an_edited_scenario_and_refuses_an_unplanned_one(
    finished: Finished, tmp_path: Path
) -> None:
    path = write_scenario(tmp_path / "s.toml", base=finished.scenario)
    first = load(path)
    inputs = RunInputs(str(path), first.digest(), str(tmp_path), str(tmp_path))
    assert _worker_state(inputs)[0] == first
    write_scenario(path, "[execution]\nn_exec = 2\n", base=finished.scenario)
    second = load(path)
    assert _worker_state(RunInputs(str(path), second.digest(), "", ""))[0] == second
    with pytest.raises(Exception, match="changed while the sweep ran"):
        _worker_state(RunInputs(str(path), first.digest(), "", ""))


def test_a_damaged_cached_policy_is_fitted_again(
    finished: Finished, replay: Replay, tmp_path: Path
) -> None:
    root = finished.copy(tmp_path / "sweep")
    policy = SweepPaths.of(root, load(finished.scenario)).policy
    (policy / "arrays.npz").unlink()
    log = Log()
    log.sweep(finished.scenario, root)
    assert log.messages[0].startswith(str(policy))
    assert log.messages[0].endswith("; fitting the policy again")
    assert KNNPolicy.load(policy).describe()["policy"]["k"] == 5
    row = json.loads((root / "runs" / f"{ROLLOUT}.json").read_text())
    assert row["policy_sha256"] == policy_sha256(policy)


def test_a_metric_that_is_not_a_number_is_recorded_as_null_and_reused(
    finished: Finished, replay: Replay, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A rollout without contact has no contact force (NaN); its row used to be unwritable."""
    replayed = replay.run_rollout

    def without_contact(*args: Any, **kwargs: Any) -> RunResult:
        result = replayed(*args, **kwargs)
        table = result.table.copy()
        table.loc[table["stream"] == "wrench", ["fx", "fy", "fz"]] = 0.0
        return RunResult(result.outcome, table, result.metadata)

    monkeypatch.setattr("latsim.sweep.runner.run_rollout", without_contact)
    root = finished.copy(tmp_path / "sweep")
    (root / "runs" / f"{ROLLOUT}.json").unlink()
    first = Log()
    summary = first.sweep(finished.scenario, root)
    assert first.ran == [ROLLOUT]
    assert (
        json.loads((root / "runs" / f"{ROLLOUT}.json").read_text())["contact_force_rms_n"] is None
    )
    assert math.isnan(summary.loc[1, "contact_force_rms_n"])
    csv = (root / "summary.csv").read_bytes()
    again = Log()
    pd.testing.assert_frame_equal(again.sweep(finished.scenario, root), summary)
    assert (again.ran, again.messages) == ([], [])
    assert (root / "summary.csv").read_bytes() == csv


@pytest.mark.parametrize("stop", [KeyboardInterrupt, "sigterm"], ids=["sigint", "sigterm"])
def test_a_stop_while_the_policy_is_fitted_summarises_the_demos(
    stop: Any, finished: Finished, replay: Replay, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import signal

    from latsim.errors import Interrupted

    out = finished.copy(tmp_path / "sweep")
    for old in (out / "summary.csv", out / "summary.json"):
        old.unlink()

    def fit_interrupted(*args: Any, **kwargs: Any) -> str:
        if stop == "sigterm":
            raise Interrupted(signal.SIGTERM, "interrupted by SIGTERM")
        raise KeyboardInterrupt

    monkeypatch.setattr("latsim.sweep.runner._fitted_policy", fit_interrupted)
    with pytest.raises(Interrupted) as raised:
        run_sweep(finished.scenario, out, jobs=1, notify=lambda message: None)
    expected = signal.SIGTERM if stop == "sigterm" else signal.SIGINT
    assert raised.value.exit_code == 128 + expected
    assert "1 of 2 runs done" in str(raised.value)
    summary = pd.read_csv(out / "summary.csv")
    assert summary["kind"].tolist() == ["demo"]
    record = json.loads((out / "summary.json").read_text())
    assert record["complete"] is False
    assert list(record["run_keys"]) == ["demo-000000"]
    written = (out / "summary.csv").read_bytes()
    assert record["summary_sha256"] == hashlib.sha256(written).hexdigest()
