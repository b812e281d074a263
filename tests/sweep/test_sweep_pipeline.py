"""The sweep's pipeline (issue 14): each demo's training rows are computed by the worker
that recorded it and handed to the fit, which reads only episodes recorded earlier; the
policy is the one a fit from the episodes on disk gives, byte for byte."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from sweep_fixtures import Finished, Replay

import latsim.data.demos as demos_module
import latsim.sweep.runner as runner
from latsim.data import read_dataset_info
from latsim.errors import DataError
from latsim.fitting import fit_knn_policy
from latsim.policy import ARRAYS_FILE
from latsim.sim.scenario import load
from latsim.sweep import SweepPaths, run_sweep
from latsim.sweep.pool import InterruptiblePool
from latsim.sweep.results import policy_sha256


def _count_reads(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Episodes the demo processing reads from disk (the fit's reads; not the replay's)."""
    reads: list[str] = []
    real = demos_module.read_episode

    def counting(path: Path) -> object:
        reads.append(Path(path).name)
        return real(path)

    monkeypatch.setattr(demos_module, "read_episode", counting)
    return reads


def test_the_policy_is_the_one_a_fit_from_the_episodes_on_disk_gives(
    finished: Finished, tmp_path: Path
) -> None:
    scenario = load(finished.scenario)
    paths = SweepPaths.of(finished.root, scenario)
    fit_knn_policy(
        paths.demos,
        tmp_path / "policy",
        k=scenario.policy.k,
        processing=scenario.policy.demo_processing(),
    )
    assert (tmp_path / "policy" / ARRAYS_FILE).read_bytes() == (
        paths.policy / ARRAYS_FILE
    ).read_bytes()


def test_the_fit_reads_no_episode_the_sweep_has_just_recorded(
    finished: Finished, replay: Replay, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    reads = _count_reads(monkeypatch)
    run_sweep(finished.scenario, tmp_path / "sweep", jobs=1, notify=lambda message: None)
    assert replay.executed[0] == "demo-000000"
    assert reads == []
    scenario = load(finished.scenario)
    mine, theirs = (
        SweepPaths.of(tmp_path / "sweep", scenario),
        SweepPaths.of(finished.root, scenario),
    )
    assert (mine.policy / ARRAYS_FILE).read_bytes() == (theirs.policy / ARRAYS_FILE).read_bytes()
    # the dataset summary is refreshed once, after the demos
    info = read_dataset_info(mine.demos)
    assert info.episode_count == 1
    assert info.sample_counts == read_dataset_info(theirs.demos).sample_counts


def test_a_resumed_sweep_fits_on_the_episodes_recorded_before(
    finished: Finished, replay: Replay, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    root = finished.copy(tmp_path / "sweep")
    scenario = load(finished.scenario)
    paths = SweepPaths.of(root, scenario)
    shutil.rmtree(paths.policy)
    reads = _count_reads(monkeypatch)
    run_sweep(finished.scenario, root, jobs=1, notify=lambda message: None)
    assert "demo-000000" not in replay.executed
    assert reads == ["demo_000000"]
    assert (paths.policy / ARRAYS_FILE).read_bytes() == (
        SweepPaths.of(finished.root, scenario).policy / ARRAYS_FILE
    ).read_bytes()


def _started_with(key: tuple[object, ...]) -> bool:
    """In a pool worker: were the scenario and policy loaded before it forked?"""
    return bool(runner._WORKER.get("key") == key)


def test_workers_start_with_the_scenario_and_policy_loaded(
    finished: Finished, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(runner, "_WORKER", {})
    scenario = load(finished.scenario)
    paths = SweepPaths.of(finished.root, scenario)
    inputs = runner.RunInputs(
        str(finished.scenario.resolve()),
        scenario.digest(),
        str(paths.runs),
        str(paths.demos),
        str(paths.policy),
        policy_sha256(paths.policy),
    )
    runner._prime_workers(inputs, runner.Dispatch(2))
    key = (inputs.scenario_path, inputs.scenario_sha256, inputs.policy_dir, inputs.policy_sha256)
    with InterruptiblePool(2) as pool:
        started = [ok for _, ok in pool.imap_unordered(_started_with, [(key,), (key,)])]
    assert started == [True, True]


def test_a_demo_the_worker_cannot_process_is_processed_by_the_fit(
    finished: Finished, replay: Replay, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def failing(*args: object, **kwargs: object) -> object:
        raise DataError("cannot process")

    monkeypatch.setattr(runner, "process_episode", failing)
    reads = _count_reads(monkeypatch)
    summary = run_sweep(finished.scenario, tmp_path / "sweep", jobs=1, notify=lambda m: None)
    demo = summary[summary["kind"] == "demo"].iloc[0]
    assert demo["reason"] != "error"
    assert reads == ["demo_000000"]
