"""Scenario values that used to pass the loader and fail (or misbehave) only at run time:
each is now a load-time error in the loader's format ``<file>: <dotted.key>: ...``."""

from __future__ import annotations

from pathlib import Path

import pytest

from latsim.errors import ConfigError
from latsim.sim.scenario import MAX_LATENCY_MS, Scenario, load

SMOKE = Path(__file__).resolve().parents[2] / "scenarios" / "smoke.toml"


def variant(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "variant.toml"
    path.write_text(f'extends = "{SMOKE}"\n{body}\n')
    return path


def load_error(path: Path) -> str:
    with pytest.raises(ConfigError) as info:
        load(path)
    return str(info.value)


@pytest.mark.parametrize(
    ("body", "key", "fragment"),
    [
        pytest.param(
            "[experiment]\nlatencies_ms = [300.0, 1e9]",
            "experiment.latencies_ms[1]",
            "<= 10000 ms, got 1000000000",
            id="sweep-latency-above-the-inference-bound",
        ),
        pytest.param("[inference]\nstd_ms = 1e12", "inference.std_ms", "<= 10000 ms", id="std-ms"),
        pytest.param(
            "[inference]\nspike_ms = 1e9", "inference.spike_ms", "<= 10000 ms", id="spike-ms"
        ),
        pytest.param(
            "[inference]\nkind = 'empirical'\nsamples_ms = [100.0, -5.0]",
            "inference.samples_ms[1]",
            ">= 0 ms",
            id="negative-sample",
        ),
        pytest.param(
            "[setup]\nseat_dwell_s = 5.0\ntimeout_s = 1.0",
            "setup.seat_dwell_s, setup.timeout_s",
            "expected seat_dwell_s < timeout_s, got 5 s and 1 s",
            id="dwell-longer-than-timeout",
        ),
        pytest.param(
            "[execution]\nn_exec = 20",
            "execution.n_exec, policy.horizon",
            "expected n_exec <= horizon (BE executes at most the actions of one chunk), got 20 "
            "and 16",
            id="n-exec-above-horizon",
        ),
        pytest.param(
            "[policy]\nhorizon = 4",
            "execution.n_exec, policy.horizon",
            "got 8 and 4",
            id="horizon-below-n-exec",
        ),
        pytest.param(
            "[inference]\nkind = 'empirical'",
            "inference.kind, inference.samples_ms",
            "expected a non-empty samples_ms (measured latencies in ms) for kind 'empirical'",
            id="empirical-without-samples",
        ),
        pytest.param(
            "[execution]\nworkspace_lower_m = [0.3, -0.2, -0.03]",
            "execution.workspace_lower_m, execution.workspace_upper_m",
            "expected lower < upper on every axis (x, y, z), got [0.3, -0.2, -0.03] and "
            "[0.2, 0.2, 0.5] (not on x)",
            id="reversed-workspace",
        ),
        pytest.param(
            "[execution]\nworkspace_upper_m = [0.2, -0.2, 0.5]",
            "execution.workspace_lower_m, execution.workspace_upper_m",
            "(not on y)",
            id="empty-workspace-axis",
        ),
        pytest.param('name = "../../x"', "name", "got '../../x'", id="name-escapes-reports"),
        pytest.param('name = "/tmp/abs"', "name", "got '/tmp/abs'", id="name-absolute"),
        pytest.param('name = ".hidden"', "name", "not starting with '.'", id="name-hidden"),
        pytest.param('name = ""', "name", "got ''", id="name-empty"),
        pytest.param('name = "a b"', "name", "letters, digits", id="name-space"),
    ],
)
def test_invalid_values_are_load_errors_naming_file_and_key(
    tmp_path: Path, body: str, key: str, fragment: str
) -> None:
    path = variant(tmp_path, body)
    message = load_error(path)
    assert message.startswith(f"{path}: {key}: "), message
    assert fragment in message
    assert "\n" not in message


def test_problems_of_several_sections_are_reported_together(tmp_path: Path) -> None:
    body = "[inference]\nkind = 'empirical'\n[execution]\nworkspace_lower_m = [0.3, 0.3, 0.6]"
    lines = load_error(variant(tmp_path, body)).splitlines()
    assert lines[0] == "2 problems in the scenario:"
    assert "inference.kind" in lines[1]
    assert "execution.workspace_lower_m" in lines[2]
    assert "(not on x, y, z)" in lines[2]


@pytest.mark.parametrize(
    "body",
    [
        'name = "paper-factory_gain.v2"',
        f"[experiment]\nlatencies_ms = [0.0, {MAX_LATENCY_MS}]",
        "[inference]\nkind = 'empirical'\nsamples_ms = [49.0, 466.0]",
        "[execution]\nn_exec = 16",
        "[setup]\nseat_dwell_s = 0.5\ntimeout_s = 0.6",
    ],
)
def test_values_at_the_limits_are_accepted(tmp_path: Path, body: str) -> None:
    assert isinstance(load(variant(tmp_path, body)), Scenario)
