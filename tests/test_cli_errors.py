"""Every user error of the command line is one line on stderr naming the flag, key or file,
exit 2, found before any expensive work; interruptions exit 130 / 143 with one line
(issue 9, findings 9 and 10).

Unwritable locations: the tests run as root, for whom permission bits do not stop a write
and ``os.access`` says yes. ``/sys`` refuses file creation even to root (EACCES), so it
stands for a read-only ``--out``; where it does not, those cases are skipped.
"""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from types import FrameType
from typing import Any, NoReturn

import pytest

from latsim.cli import build_parser, main
from latsim.errors import Interrupted

SMOKE = Path(__file__).resolve().parents[1] / "scenarios" / "smoke.toml"
EXPENSIVE = (
    "latsim.sim.runs.run_rollout",
    "latsim.sim.runs.record_demos",
    "latsim.sweep.run_sweep",
    "latsim.fitting.fit_knn_policy",
    "latsim.report.build_report",
)


def _refuse(*args: Any, **kwargs: Any) -> NoReturn:
    pytest.fail("the expensive work started before the arguments were checked")


@pytest.fixture
def no_work(monkeypatch: pytest.MonkeyPatch) -> None:
    """Fail the test if any simulation, fit, sweep or report starts."""
    for target in EXPENSIVE:
        monkeypatch.setattr(target, _refuse)


@pytest.fixture(scope="session")
def read_only() -> Path:
    """A directory no one can create files in, root included."""
    directory = Path("/sys")
    try:
        handle, probe = tempfile.mkstemp(dir=directory)
    except OSError:
        return directory
    os.close(handle)
    os.unlink(probe)
    pytest.skip("/sys accepts new files here; no read-only location to test with")


def run(args: list[object], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code = main([str(a) for a in args])
    return code, capsys.readouterr().err


def assert_user_error(code: int, err: str, *names: object) -> None:
    assert code == 2, err
    assert "Traceback" not in err
    assert err.count("\n") == 1, err
    assert err.endswith("\n")
    for name in names:
        assert str(name) in err, err


def _variant(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "variant.toml"
    path.write_text(f'extends = "{SMOKE}"\n{body}\n')
    return path


ROLLOUT = ["rollout", SMOKE, "--strategy", "be", "--policy", "path"]

# --- finding 9: output locations, checked before any work ----------------------------------

READ_ONLY: list[tuple[str, Callable[[Path, Path], list[object]], str]] = [
    ("fit", lambda tmp, ro: ["fit", tmp, "--out", ro / "policy"], "--out"),
    ("demos", lambda tmp, ro: ["demos", SMOKE, "--out", ro / "demos"], "--out"),
    ("rollout", lambda tmp, ro: [*ROLLOUT, "--out", ro / "run.parquet"], "--out"),
    ("sweep", lambda tmp, ro: ["sweep", SMOKE, "--out", ro / "sweep"], "--out"),
    ("report", lambda tmp, ro: ["report", ro], "DIR"),
]


@pytest.mark.parametrize(("command", "argv", "flag"), READ_ONLY, ids=[c[0] for c in READ_ONLY])
@pytest.mark.usefixtures("no_work")
def test_read_only_output_is_one_line_before_any_work(
    tmp_path: Path,
    read_only: Path,
    capsys: pytest.CaptureFixture[str],
    command: str,
    argv: Callable[[Path, Path], list[object]],
    flag: str,
) -> None:
    code, err = run(argv(tmp_path, read_only), capsys)
    assert_user_error(code, err, flag, read_only, "expected a writable location")


def _file(tmp_path: Path) -> Path:
    path = tmp_path / "a-file"
    path.write_text("not a directory\n")
    return path


WRONG_KIND: list[tuple[str, Callable[[Path], list[object]], str]] = [
    ("rollout-dir", lambda tmp: [*ROLLOUT, "--out", tmp], "expected a file name, found a dir"),
    (
        "rollout-below-file",
        lambda tmp: [*ROLLOUT, "--out", _file(tmp) / "run.parquet"],
        "is a file",
    ),
    (
        "demos-file",
        lambda tmp: ["demos", SMOKE, "--out", _file(tmp)],
        "expected a directory, found a file",
    ),
    (
        "sweep-file",
        lambda tmp: ["sweep", SMOKE, "--out", _file(tmp)],
        "expected a directory, found a file",
    ),
    (
        "sweep-below-file",
        lambda tmp: ["sweep", SMOKE, "--out", _file(tmp) / "sub"],
        "is a file",
    ),
    (
        "fit-file",
        lambda tmp: ["fit", tmp, "--out", _file(tmp), "--overwrite"],
        "expected a directory, found a file",
    ),
    (
        "fit-exists",
        lambda tmp: ["fit", tmp, "--out", tmp],
        "already exists; pass --overwrite",
    ),
    ("fit-no-dataset", lambda tmp: ["fit", tmp / "none", "--out", tmp / "p"], "DEMOS_DIR"),
    ("report-no-dir", lambda tmp: ["report", tmp / "none"], "expected a sweep directory"),
]


@pytest.mark.parametrize(
    ("argv", "fragment"), [c[1:] for c in WRONG_KIND], ids=[c[0] for c in WRONG_KIND]
)
@pytest.mark.usefixtures("no_work")
def test_output_of_the_wrong_kind_is_one_line_before_any_work(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    argv: Callable[[Path], list[object]],
    fragment: str,
) -> None:
    code, err = run(argv(tmp_path), capsys)
    assert_user_error(code, err, fragment)
    assert err.startswith("latsim: error: --out ") or "DEMOS_DIR" in err or "DIR " in err


# --- findings 9 and 10: flag values ----------------------------------------------------------

FLAGS: list[tuple[str, list[object], str]] = [
    ("seed-negative", [*ROLLOUT, "--out", "x.parquet", "--seed", "-1"], "argument --seed"),
    ("seed-text", [*ROLLOUT, "--out", "x.parquet", "--seed", "one"], "argument --seed"),
    ("jobs-zero", ["sweep", SMOKE, "--jobs", "0"], "argument --jobs: expected an integer >= 1"),
    ("jobs-negative", ["sweep", SMOKE, "--jobs", "-3"], "argument --jobs"),
    (
        "latency-huge",
        [*ROLLOUT, "--out", "x.parquet", "--latency-ms", "1e9"],
        "argument --latency-ms: expected a number of ms >= 0 and <= 10000",
    ),
    ("latency-negative", [*ROLLOUT, "--out", "x.parquet", "--latency-ms", "-1"], "--latency-ms"),
    ("latency-nan", [*ROLLOUT, "--out", "x.parquet", "--latency-ms", "nan"], "--latency-ms"),
    ("k-zero", ["fit", ".", "--out", "p", "-k", "0"], "argument -k"),
    ("missing-flag", ["rollout", SMOKE, "--strategy", "be"], "--policy, --out"),
    ("unknown-strategy", [*ROLLOUT[:3], "fast", "--policy", "path", "--out", "x"], "--strategy"),
]


@pytest.mark.parametrize(("argv", "fragment"), [c[1:] for c in FLAGS], ids=[c[0] for c in FLAGS])
@pytest.mark.usefixtures("no_work")
def test_bad_flag_values_are_one_line_naming_the_flag(
    capsys: pytest.CaptureFixture[str], argv: list[object], fragment: str
) -> None:
    code, err = run(argv, capsys)
    assert_user_error(code, err, fragment)


def test_zero_latency_and_seed_zero_remain_valid() -> None:
    args = build_parser().parse_args(
        ["rollout", str(SMOKE), "--strategy", "lae", "--policy", "path", "--out", "x.parquet",
         "--latency-ms", "0", "--seed", "0"]
    )  # fmt: skip
    assert (args.latency_ms, args.seed) == (0.0, 0)
    assert build_parser().parse_args(["sweep", str(SMOKE), "--jobs", "1"]).jobs == 1


# --- finding 10: scenario problems found at load, before any work ----------------------------


@pytest.mark.usefixtures("no_work")
def test_empirical_latency_without_samples_fails_before_the_demos(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scenario = _variant(tmp_path, "[inference]\nkind = 'empirical'")
    code, err = run(["demos", scenario, "--out", tmp_path / "demos"], capsys)
    assert_user_error(code, err, scenario, "inference.kind, inference.samples_ms")


@pytest.mark.usefixtures("no_work")
def test_reversed_workspace_fails_before_the_rollout(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scenario = _variant(tmp_path, "[execution]\nworkspace_upper_m = [-0.5, 0.2, 0.5]")
    argv = ["rollout", scenario, "--strategy", "be", "--policy", "path", "--out", tmp_path / "r"]
    code, err = run(argv, capsys)
    assert_user_error(code, err, scenario, "execution.workspace_lower_m")


@pytest.mark.parametrize("name", ["../../escaped", "/tmp/latsim-absolute"])
@pytest.mark.usefixtures("no_work")
def test_a_scenario_name_cannot_send_the_default_out_outside_reports(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], name: str
) -> None:
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    monkeypatch.chdir(work)
    scenario = _variant(tmp_path, f'name = "{name}"')
    code, err = run(["sweep", scenario], capsys)
    assert_user_error(code, err, scenario, ": name: expected letters, digits")
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["a", "b", "variant.toml"]


# --- finding 9: errors left for the boundary, and interruptions ------------------------------


def _demos_raising(monkeypatch: pytest.MonkeyPatch, error: BaseException) -> None:
    def record_demos(*args: Any, **kwargs: Any) -> NoReturn:
        raise error

    monkeypatch.setattr("latsim.sim.runs.record_demos", record_demos)


OS_ERRORS = [
    pytest.param(
        PermissionError(errno.EACCES, "Permission denied", "/data/d/episodes"),
        "/data/d/episodes: Permission denied",
        id="one-path",
    ),
    pytest.param(
        OSError(errno.EXDEV, "Invalid cross-device link", "/data/d", None, "/data/e"),
        "/data/d -> /data/e: Invalid cross-device link",
        id="two-paths",
    ),
    pytest.param(OSError("disk on fire"), "disk on fire", id="no-path"),
]


@pytest.mark.parametrize(("error", "line"), OS_ERRORS)
def test_an_os_error_is_one_line_naming_the_path(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    error: OSError,
    line: str,
) -> None:
    _demos_raising(monkeypatch, error)
    code, err = run(["demos", SMOKE, "--out", tmp_path / "d"], capsys)
    assert_user_error(code, err, f"latsim: error: {line}")


def test_a_programming_error_is_not_hidden(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    _demos_raising(monkeypatch, TypeError("a bug"))
    with pytest.raises(TypeError, match="a bug"):
        main(["demos", str(SMOKE), "--out", str(tmp_path / "d")])


def _main_catching_interrupt(argv: list[object]) -> int:
    try:
        return main([str(a) for a in argv])
    except KeyboardInterrupt:
        pytest.fail("KeyboardInterrupt escaped main()")


@pytest.mark.parametrize("command", ["demos", "rollout"])
def test_ctrl_c_is_one_line_saying_what_was_kept_and_exit_130(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    command: str,
) -> None:
    def interrupted(*args: Any, **kwargs: Any) -> NoReturn:
        raise KeyboardInterrupt

    if command == "demos":
        monkeypatch.setattr("latsim.sim.runs.record_demos", interrupted)
        argv: list[object] = ["demos", SMOKE, "--out", tmp_path / "d"]
        kept = f"the demos recorded so far are kept in {tmp_path / 'd'}; rerun to resume"
    else:
        monkeypatch.setattr("latsim.sim.runs.run_rollout", interrupted)
        argv = [*ROLLOUT, "--out", tmp_path / "r.parquet"]
        kept = f"the rollout did not finish, nothing was written to {tmp_path / 'r.parquet'}"
    assert _main_catching_interrupt(argv) == 130
    assert capsys.readouterr().err.splitlines()[-1] == f"latsim: interrupted; {kept}"


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_interrupted_from_a_command_exits_with_its_code_and_message(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], signum: int
) -> None:
    message = "interrupted: 3 of 8 runs finished; rerun the same command to resume"

    def run_sweep(*args: Any, **kwargs: Any) -> NoReturn:
        raise Interrupted(signum, message)

    monkeypatch.setattr("latsim.sweep.run_sweep", run_sweep)
    code, err = run(["sweep", SMOKE, "--out", tmp_path / "s"], capsys)
    assert code == 128 + signum
    assert err == f"latsim: {message}\n"


class _TermReachedTheTest(Exception):
    pass


@pytest.fixture
def term_guard() -> Iterator[Callable[[int, FrameType | None], None]]:
    """A SIGTERM handler of the test's own, so a SIGTERM main() does not catch fails the
    test instead of killing pytest; restored afterwards."""

    def handler(signum: int, frame: FrameType | None) -> None:
        raise _TermReachedTheTest

    previous = signal.signal(signal.SIGTERM, handler)
    yield handler
    signal.signal(signal.SIGTERM, previous)


def test_sigterm_exits_143_in_one_line_and_main_restores_the_previous_handler(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    term_guard: Callable[[int, FrameType | None], None],
) -> None:
    def record_demos(*args: Any, **kwargs: Any) -> NoReturn:
        assert signal.getsignal(signal.SIGTERM) is not term_guard
        os.kill(os.getpid(), signal.SIGTERM)
        for _ in range(10_000_000):  # the handler runs between bytecodes, long before the end
            pass
        pytest.fail("SIGTERM did not interrupt the command")

    monkeypatch.setattr("latsim.sim.runs.record_demos", record_demos)
    code, err = run(["demos", SMOKE, "--out", tmp_path / "d"], capsys)
    assert code == 143
    assert err == (
        f"latsim: interrupted by SIGTERM; the demos recorded so far are kept in "
        f"{tmp_path / 'd'}; rerun to resume\n"
    )
    assert signal.getsignal(signal.SIGTERM) is term_guard


@pytest.mark.parametrize(("signum", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_to_a_real_rollout_exits_cleanly(tmp_path: Path, signum: int, code: int) -> None:
    out = tmp_path / "run.parquet"
    argv = [*ROLLOUT, "--no-camera", "--out", out]
    process = subprocess.Popen(
        [sys.executable, "-m", "latsim.cli", *map(str, argv)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # a shell without job control starts background children with SIGINT ignored
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    assert process.stderr is not None
    first = process.stderr.readline()  # printed right before the simulation starts
    assert first.startswith("latsim rollout: be at 300.0 ms, seed 0"), first
    process.send_signal(signum)
    _, rest = process.communicate(timeout=60)
    assert process.returncode == code, rest
    assert "Traceback" not in rest
    name = "interrupted" if signum == signal.SIGINT else "interrupted by SIGTERM"
    assert rest == f"latsim: {name}; the rollout did not finish, nothing was written to {out}\n"
    assert not out.exists()
