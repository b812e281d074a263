"""What a sweep runs: the demonstrations, and strategies x latencies x seeds of rollouts.

Run ids are exact: equal latencies give equal ids and distinct ones distinct ids (an
integer latency is written as an integer, ``300ms``; any other as its shortest exact
``repr``, ``300.0000001ms``). A strategy or latency listed twice in the scenario is run
once: the grid is de-duplicated (first occurrence kept) and :func:`duplicate_entries` says
what was dropped. A duplicate changes no result, so it is a warning rather than an error;
rejecting it in the scenario loader would also refuse the file for ``latsim rollout`` and
``latsim demos``, which do not use the grid.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import TypeVar

from latsim.sim.keys import demos_key, policy_key
from latsim.sim.scenario import Scenario

__all__ = [
    "RunSpec",
    "demo_specs",
    "demos_key",
    "duplicate_entries",
    "latency_label",
    "policy_key",
    "rollout_specs",
]

_T = TypeVar("_T")


def latency_label(latency_ms: float) -> str:
    """The latency as written in a run id: ``300`` for 300.0, ``300.0000001`` otherwise.

    Injective on finite floats (``-0.0`` and ``0.0``, being equal, both give ``0``).
    """
    value = float(latency_ms)
    if value.is_integer():
        return str(int(value))
    return repr(value)


@dataclass(frozen=True, slots=True, order=True)
class RunSpec:
    """One run of a sweep: a demonstration (strategy ``demo``) or a rollout."""

    kind: str
    strategy: str
    latency_ms: float | None
    seed: int
    demo_index: int | None = None

    @property
    def run_id(self) -> str:
        """File stem under ``runs/``: ``demo-000003`` or ``rollout-lae-300ms-seed007``."""
        if self.kind == "demo":
            return f"demo-{self.demo_index:06d}"
        assert self.latency_ms is not None
        return f"rollout-{self.strategy}-{latency_label(self.latency_ms)}ms-seed{self.seed:03d}"


def demo_specs(scenario: Scenario) -> list[RunSpec]:
    """The scenario's demonstrations."""
    base = scenario.experiment.demo_seed
    return [
        RunSpec("demo", "demo", None, base + i, demo_index=i)
        for i in range(scenario.experiment.demos)
    ]


def _unique(values: Iterable[_T]) -> list[_T]:
    """*values* without repeats (by equality), first occurrences in order."""
    kept: list[_T] = []
    for value in values:
        if value not in kept:
            kept.append(value)
    return kept


def rollout_specs(scenario: Scenario) -> list[RunSpec]:
    """Every rollout: strategies x latencies x seeds ``0 .. rollouts - 1``, each once."""
    experiment = scenario.experiment
    return [
        RunSpec("rollout", strategy, latency, seed)
        for latency in _unique(float(v) for v in experiment.latencies_ms)
        for strategy in _unique(experiment.strategies)
        for seed in range(experiment.rollouts)
    ]


def duplicate_entries(scenario: Scenario) -> list[str]:
    """One line per grid entry listed more than once (which :func:`rollout_specs` drops).

    ``experiment.latencies_ms: 300.0 is listed 2 times; it is run once``.
    """
    experiment = scenario.experiment
    lines = []
    grids: list[tuple[str, list[object]]] = [
        ("experiment.strategies", list(experiment.strategies)),
        ("experiment.latencies_ms", [float(v) for v in experiment.latencies_ms]),
    ]
    for key, values in grids:
        for value in _unique(values):
            count = values.count(value)
            if count > 1:
                lines.append(f"{key}: {value!r} is listed {count} times; it is run once")
    return lines
