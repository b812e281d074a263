"""The ``latsim-egm`` command: --version, --help, one-line errors."""

from __future__ import annotations

import shutil
import subprocess
import sys

import pytest

from latsim_egm import __version__
from latsim_egm.cli import main


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"latsim-egm {__version__} (latsim ")
    assert "protobuf 7." in out


def test_help(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["--help"])
    assert exit_info.value.code == 0
    assert "usage: latsim-egm" in capsys.readouterr().out


def test_no_command_and_bad_flags_are_one_line_errors(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([]) == 2
    assert "latsim-egm: error: expected a COMMAND" in capsys.readouterr().err
    assert main(["--bogus"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "unrecognized arguments: --bogus" in err


def test_console_script_and_module_run() -> None:
    script = shutil.which("latsim-egm", path=str(__import__("pathlib").Path(sys.executable).parent))
    assert script is not None, "latsim-egm console script not installed"
    for command in ([script, "--version"], [sys.executable, "-m", "latsim_egm", "--version"]):
        out = subprocess.run(command, capture_output=True, text=True, check=True, timeout=60)
        assert out.stdout.startswith(f"latsim-egm {__version__}")
