"""The sweep fits its policy with the scenario's ``[policy] horizon`` and ``dt_s``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from sweep_fixtures import SCENARIOS, write_scenario

from latsim.data import DemoProcessing
from latsim.sim.scenario import load
from latsim.sweep.runner import SweepPaths, _fitted_policy


def _fit_calls(monkeypatch: pytest.MonkeyPatch) -> list[dict[str, Any]]:
    calls: list[dict[str, Any]] = []
    monkeypatch.setattr(
        "latsim.sweep.runner.fit_knn_policy", lambda *args, **kwargs: calls.append(kwargs)
    )
    monkeypatch.setattr("latsim.sweep.runner.policy_sha256", lambda path: "0" * 64)
    return calls


def test_the_sweep_fits_with_the_scenario_s_horizon_and_grid(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls = _fit_calls(monkeypatch)
    scenario = load(
        write_scenario(tmp_path / "s.toml", "[policy]\nhorizon = 10\ndt_s = 0.2\nk = 3")
    )
    _fitted_policy(scenario, SweepPaths.of(tmp_path / "sweep", scenario), lambda message: None)
    (call,) = calls
    assert call["processing"] == DemoProcessing(dt=0.2, horizon=10)
    assert call["k"] == 3


def test_the_paper_scenario_processes_its_demos_as_latsim_fit_does_by_default(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """So the paper's policy is the one ``latsim fit`` fits with its defaults."""
    calls = _fit_calls(monkeypatch)
    paper = load(SCENARIOS / "paper.toml")
    _fitted_policy(paper, SweepPaths.of(tmp_path / "sweep", paper), lambda message: None)
    assert calls[0]["processing"] == DemoProcessing()
