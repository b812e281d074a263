"""`latsim demos` and `latsim rollout` from the command line."""

from __future__ import annotations

from pathlib import Path

import pytest

from latsim.cli import main
from latsim.data import list_episodes
from latsim.trace import read_trace

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


def test_rollout_command_writes_a_trace_and_reports_the_outcome(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "lae.parquet"
    code = main(
        [
            "rollout",
            str(SCENARIOS / "smoke.toml"),
            "--strategy",
            "lae",
            "--latency-ms",
            "100",
            "--seed",
            "2",
            "--policy",
            "path",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    captured = capsys.readouterr()
    assert captured.out.startswith("seated: task duration")
    assert "lae at 100.0 ms, seed 2" in captured.err
    trace = read_trace(out)
    assert (trace.metadata["seed"], trace.metadata["strategy"]) == (2, "lae")


def test_demos_command_records_and_resumes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scenario = tmp_path / "one.toml"
    scenario.write_text(f'extends = "{SCENARIOS / "smoke.toml"}"\n[experiment]\ndemos = 1\n')
    out = tmp_path / "demos"
    assert main(["demos", str(scenario), "--out", str(out)]) == 0
    assert "[1/1] demo 0: seated in" in capsys.readouterr().err
    assert len(list_episodes(out)) == 1
    assert main(["demos", str(scenario), "--out", str(out)]) == 0
    assert "already recorded, kept" in capsys.readouterr().err


def test_rollout_reports_a_bad_scenario(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[controler]\n")
    code = main(
        [
            "rollout",
            str(bad),
            "--strategy",
            "be",
            "--policy",
            "path",
            "--out",
            str(tmp_path / "x.parquet"),
        ]
    )
    assert code == 2
    assert "bad.toml" in capsys.readouterr().err
