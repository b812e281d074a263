"""The report against the sweep's summary.json: the table it records, the runs it lists,
and report.json recording what produced the report."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import pytest

from latsim.cli import main
from latsim.errors import DataError
from latsim.report import build_report
from latsim.report.sweep_data import load_progress, read_summary_record


def _record(root: Path) -> None:
    """Write summary.json the way the sweep does, for the table and traces in *root*."""
    summary = (root / "summary.csv").read_bytes()
    runs = {p.stem: "k" for p in (root / "runs").glob("*.parquet") if not p.stem.startswith(".")}
    (root / "summary.json").write_text(
        json.dumps(
            {
                "summary_sha256": hashlib.sha256(summary).hexdigest(),
                "run_keys": runs,
                "code_version": "test",
            }
        )
    )


@pytest.fixture
def sweep(synthetic_sweep: Path, tmp_path: Path) -> Path:
    root = tmp_path / "sweep"
    shutil.copytree(synthetic_sweep, root)
    _record(root)
    return root


def test_a_summary_cut_at_a_line_end_is_refused(
    sweep: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # cut after a complete row: the CSV itself is well formed, only the record can tell
    lines = (sweep / "summary.csv").read_text().splitlines(keepends=True)
    (sweep / "summary.csv").write_text("".join(lines[:-3]))
    with pytest.raises(DataError, match=r"summary\.csv: its bytes .* summary\.json records"):
        read_summary_record(sweep)


def test_an_edited_summary_is_refused(sweep: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # a valid table with one metric changed: only the record can tell
    text = (sweep / "summary.csv").read_text()
    head, last = text.rstrip("\n").rsplit("\n", 1)
    fields = last.split(",")
    fields[5] = str(float(fields[5]) + 1.0)
    (sweep / "summary.csv").write_text(f"{head}\n{','.join(fields)}\n")
    assert main(["report", str(sweep)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "summary.json" in err[0]


def test_a_malformed_record_is_refused(sweep: Path) -> None:
    (sweep / "summary.json").write_text('{"summary_sha256": 3}')
    with pytest.raises(DataError, match="summary_sha256"):
        read_summary_record(sweep)


def test_without_a_record_the_report_reads_every_trace(synthetic_sweep: Path) -> None:
    assert read_summary_record(synthetic_sweep) is None
    assert len(load_progress(synthetic_sweep)) == len(
        list((synthetic_sweep / "runs").glob("[!.]*.parquet"))
    )


def test_traces_of_runs_not_in_the_sweep_are_left_out(sweep: Path) -> None:
    # a trace left from an earlier grid: its run is not in summary.json
    leftover = sweep / "runs" / "rollout-be-900ms-seed000.parquet"
    shutil.copy(sweep / "runs" / "rollout-be-100ms-seed000.parquet", leftover)
    record = read_summary_record(sweep)
    assert record is not None
    assert leftover.stem not in record.run_ids
    paths = {r.path.name for r in load_progress(sweep, record.run_ids)}
    assert leftover.name not in paths
    assert leftover.name in {r.path.name for r in load_progress(sweep)}


def test_report_json_records_what_produced_the_report(sweep: Path) -> None:
    files = build_report(sweep)
    record = json.loads((sweep / "report.json").read_text())
    summary = (sweep / "summary.csv").read_bytes()
    assert record["summary_sha256"] == hashlib.sha256(summary).hexdigest()
    assert record["code_version"].startswith("0.") or "+src." in record["code_version"]
    for path in files.paths():
        name = path.relative_to(sweep).as_posix()
        assert record["files"][name] == hashlib.sha256(path.read_bytes()).hexdigest()
