"""The sweep's plan: exact run ids and a de-duplicated grid."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st
from sweep_fixtures import SCENARIOS, write_scenario

from latsim.sim.keys import demo_parameters_key, demos_key
from latsim.sim.scenario import load
from latsim.sweep import RunSpec, rollout_specs
from latsim.sweep.plan import duplicate_entries, latency_label


def rollout(latency: float, strategy: str = "lae", seed: int = 7) -> RunSpec:
    return RunSpec("rollout", strategy, latency, seed)


def test_integer_latencies_keep_their_ids() -> None:
    assert rollout(300.0).run_id == "rollout-lae-300ms-seed007"
    assert rollout(0.0).run_id == "rollout-lae-0ms-seed007"
    assert rollout(-0.0).run_id == "rollout-lae-0ms-seed007"
    assert RunSpec("demo", "demo", None, 1003, demo_index=3).run_id == "demo-000003"


def test_close_latencies_get_distinct_exact_ids() -> None:
    assert rollout(300.0000001).run_id == "rollout-lae-300.0000001ms-seed007"
    assert rollout(12.5).run_id == "rollout-lae-12.5ms-seed007"
    assert rollout(1e-7).run_id != rollout(0.0).run_id


@given(
    st.floats(min_value=0, max_value=1e4, allow_nan=False),
    st.floats(min_value=0, max_value=1e4, allow_nan=False),
)
def test_run_ids_are_equal_exactly_when_latencies_are(a: float, b: float) -> None:
    assert (latency_label(a) == latency_label(b)) == (a == b)
    assert float(latency_label(a)) == a


@pytest.mark.parametrize(
    ("grid", "rows", "message"),
    [
        (
            "strategies = ['be', 'lae', 'be']\nlatencies_ms = [300.0]",
            [("be", 300.0), ("lae", 300.0)],
            "experiment.strategies: 'be' is listed 2 times; it is run once",
        ),
        (
            "strategies = ['be']\nlatencies_ms = [300.0, 100, 300]",
            [("be", 300.0), ("be", 100.0)],
            "experiment.latencies_ms: 300.0 is listed 2 times; it is run once",
        ),
    ],
)
def test_duplicate_grid_entries_are_run_once_and_named(
    tmp_path: Path, grid: str, rows: list[tuple[str, float]], message: str
) -> None:
    scenario = load(
        write_scenario(
            tmp_path / "dup.toml",
            f"[experiment]\n{grid}\n",
            base=(write_scenario(tmp_path / "one.toml")),
        )
    )
    specs = rollout_specs(scenario)
    assert [(s.strategy, s.latency_ms) for s in specs] == rows
    assert len({s.run_id for s in specs}) == len(specs)
    assert duplicate_entries(scenario) == [message]


def test_distinct_close_latencies_are_both_run(tmp_path: Path) -> None:
    one = write_scenario(tmp_path / "one.toml")
    scenario = load(
        write_scenario(
            tmp_path / "close.toml", "[experiment]\nlatencies_ms = [300.0, 300.0000001]\n", base=one
        )
    )
    assert [s.run_id for s in rollout_specs(scenario)] == [
        "rollout-be-300ms-seed000",
        "rollout-be-300.0000001ms-seed000",
    ]
    assert duplicate_entries(scenario) == []


def test_the_demo_grid_period_is_part_of_the_demos_key() -> None:
    # an episode keeps only the frames its policy.dt_s grid uses (latsim.sim.runs._episode)
    scenario = load(SCENARIOS / "smoke.toml")
    other = replace(scenario, policy=replace(scenario.policy, dt_s=0.2))
    assert demos_key(other) != demos_key(scenario)
    assert demo_parameters_key(other) != demo_parameters_key(scenario)
