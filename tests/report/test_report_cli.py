"""`latsim report` errors: one line and exit 2, no traceback (issue 9, finding 9)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from latsim.cli import main


def test_an_unwritable_figures_location_is_one_line_naming_the_path(
    synthetic_sweep: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root = tmp_path / "sweep"
    shutil.copytree(synthetic_sweep, root)
    (root / "figures").write_text("a file where the figures directory goes\n")
    assert main(["report", str(root)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert err.count("\n") == 1
    assert err.startswith(f"latsim: error: {root / 'figures'}: ")
