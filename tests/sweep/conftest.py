"""Sweep fixtures: the smallest real sweep (1 demo, 1 rollout), run once per session, and a
replay of its runs for tests that only need a sweep to execute something, not to simulate."""

from __future__ import annotations

import pytest
from sweep_fixtures import Finished, Replay, write_scenario

from latsim.sweep import run_sweep


@pytest.fixture(scope="session")
def finished(tmp_path_factory: pytest.TempPathFactory) -> Finished:
    base = tmp_path_factory.mktemp("finished")
    scenario = write_scenario(base / "one.toml")
    run_sweep(scenario, base / "sweep", jobs=1, notify=lambda message: None)
    return Finished(scenario, base / "sweep")


@pytest.fixture
def replay(finished: Finished, monkeypatch: pytest.MonkeyPatch) -> Replay:
    """Runs of ``run_sweep(..., jobs=1)`` replay the finished sweep's instead of simulating."""
    fake = Replay(finished.root)
    monkeypatch.setattr("latsim.sweep.runner.record_demo", fake.record_demo)
    monkeypatch.setattr("latsim.sweep.runner.run_rollout", fake.run_rollout)
    return fake
