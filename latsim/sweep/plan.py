"""What a sweep runs: the demonstrations, and strategies x latencies x seeds of rollouts."""

from __future__ import annotations

from dataclasses import dataclass

from latsim.sim.keys import demos_key, policy_key
from latsim.sim.scenario import Scenario

__all__ = ["RunSpec", "demo_specs", "demos_key", "policy_key", "rollout_specs"]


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
        return f"rollout-{self.strategy}-{self.latency_ms:g}ms-seed{self.seed:03d}"


def demo_specs(scenario: Scenario) -> list[RunSpec]:
    """The scenario's demonstrations."""
    base = scenario.experiment.demo_seed
    return [
        RunSpec("demo", "demo", None, base + i, demo_index=i)
        for i in range(scenario.experiment.demos)
    ]


def rollout_specs(scenario: Scenario) -> list[RunSpec]:
    """Every rollout: strategies x latencies x seeds ``0 .. rollouts - 1``."""
    experiment = scenario.experiment
    return [
        RunSpec("rollout", strategy, float(latency), seed)
        for latency in experiment.latencies_ms
        for strategy in experiment.strategies
        for seed in range(experiment.rollouts)
    ]
