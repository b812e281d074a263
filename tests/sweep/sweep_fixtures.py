"""Helpers of the sweep tests: small scenario files, a finished sweep, a replay of its runs."""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from latsim.data import read_episode
from latsim.sim.devices import RunOutcome
from latsim.sim.runs import DemoResult, RunResult
from latsim.trace import read_trace

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


def write_scenario(path: Path, extra: str = "", *, base: Path | None = None) -> Path:
    """A scenario file extending *base* (default: smoke.toml, cut to 1 demo and 1 rollout)."""
    if base is None:
        path.write_text(
            f'extends = "{SCENARIOS / "smoke.toml"}"\nname = "one"\n'
            "[experiment]\ndemos = 1\nstrategies = ['be']\nlatencies_ms = [300.0]\n"
            f"rollouts = 1\n{extra}"
        )
    else:
        path.write_text(f'extends = "{base}"\n{extra}')
    return path


@dataclass(frozen=True)
class Finished:
    """A finished sweep: its scenario file and directory (copy it before changing it)."""

    scenario: Path
    root: Path

    def copy(self, target: Path) -> Path:
        shutil.copytree(self.root, target)
        return target


@dataclass
class Replay:
    """Stands in for the simulator: returns the finished sweep's runs, noting which ran."""

    root: Path
    executed: list[str] = field(default_factory=list)

    def _result(self, run_id: str) -> RunResult:
        trace = read_trace(self.root / "runs" / f"{run_id}.parquet")
        outcome = RunOutcome(
            trace.metadata["success"],
            trace.metadata["onset_s"],
            trace.metadata["completion_s"],
            trace.metadata["end_s"],
            trace.metadata["reason"],
        )
        return RunResult(outcome, trace.table, trace.metadata)

    def record_demo(self, scenario: Any, index: int) -> DemoResult:
        self.executed.append(f"demo-{index:06d}")
        episodes = next((self.root / "cache").iterdir()) / "demos" / "episodes"
        episode = read_episode(episodes / f"demo_{index:06d}")
        return DemoResult(episode, self._result(f"demo-{index:06d}"))

    def run_rollout(self, scenario: Any, strategy: str, seed: int, policy: Any, **kw: Any) -> Any:
        run_id = f"rollout-{strategy}-300ms-seed{seed:03d}"
        self.executed.append(run_id)
        return self._result(run_id)
