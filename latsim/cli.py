"""The ``latsim`` command line.

Every user error is one line on stderr (``latsim: error: ...`` naming the flag, key or file
and what is allowed) and exit code 2; flags and output locations are checked before any
simulation starts. Ctrl-C exits 130 and SIGTERM 143, each with one line saying what was
kept.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import tempfile
import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from types import FrameType
from typing import NoReturn

from latsim import __version__
from latsim.cli_args import integer, number
from latsim.cli_calibrate import add_calibrate
from latsim.errors import ConfigError, Interrupted, LatsimError


class UsageError(Exception):
    """A command line argparse rejects; the message is one line naming the flag."""


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (no usage block) for :func:`main`."""

    def error(self, message: str) -> NoReturn:
        raise UsageError(f"{self.prog}: error: {message} (see {self.prog} --help)")


def _scheduler(text: str) -> str:
    from latsim.sweep.dask_backend import check_scheduler

    try:
        return check_scheduler(text)
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("--scheduler: ")) from None


_scheduler.__name__ = "scheduler"


_period_s = number(0.0, strict=True, unit="seconds")


def _latency_ms(text: str) -> float:
    from latsim.sim.scenario import MAX_LATENCY_MS

    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and 0.0 <= value <= MAX_LATENCY_MS):
        raise argparse.ArgumentTypeError(
            f"expected a number of ms >= 0 and <= {MAX_LATENCY_MS:g} "
            f"(as inference.latency_ms), got {text!r}"
        )
    return value


def _command_names(parser: argparse.ArgumentParser) -> list[str]:
    """The subcommands of *parser*, in the order they were added."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return list(action.choices)
    return []


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand."""
    from latsim.execution import STRATEGIES

    parser = _Parser(
        prog="latsim",
        description=(
            "Latency-aware execution of visuomotor policies on industrial robot arms: "
            "simulate, sweep and report BE / NAE / LAE execution under latency."
        ),
    )
    parser.add_argument("--version", action="version", version=f"latsim {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")

    fit = commands.add_parser(
        "fit",
        help="fit the k-NN policy on a demonstration dataset",
        description=(
            "Synchronise the demos to the --dt grid, remove idle segments, compute "
            "--horizon-step relative actions and fit the paper's k-NN policy (To 1; "
            "paper: 10 Hz grid, Tp 16, k 5). A sweep takes these from the scenario's "
            "[policy] section."
        ),
    )
    fit.add_argument("demos_dir", type=Path, metavar="DEMOS_DIR", help="dataset directory")
    fit.add_argument(
        "--out",
        type=Path,
        required=True,
        metavar="POLICY_DIR",
        help="directory to write the policy to",
    )
    fit.add_argument("-k", type=integer(1), default=5, help="neighbours averaged (default 5)")
    fit.add_argument(
        "--horizon",
        type=integer(1),
        default=None,
        help="actions per chunk, Tp, >= 1 (default 16, the paper's; as policy.horizon)",
    )
    fit.add_argument(
        "--dt",
        type=_period_s,
        default=None,
        help="grid period in s, > 0 (default 0.1, the paper's 10 Hz; as policy.dt_s)",
    )
    fit.add_argument("--overwrite", action="store_true", help="replace an existing POLICY_DIR")
    fit.add_argument(
        "--allow-mismatch",
        action="store_true",
        help="fit even if the episodes do not match the dataset's recorded demo parameters "
        "or episode count (prints a warning)",
    )
    fit.set_defaults(handler=_fit)

    demos = commands.add_parser(
        "demos",
        help="record the scenario's simulated VR demonstrations",
        description="Record the scenario's demonstrations (paper: 20) into a dataset "
        "directory; demos already there are kept, so a rerun resumes.",
    )
    demos.add_argument("scenario", type=Path, metavar="SCENARIO", help="scenario TOML file")
    demos.add_argument("--out", type=Path, required=True, metavar="DIR", help="dataset directory")
    demos.set_defaults(handler=_demos)

    rollout = commands.add_parser(
        "rollout",
        help="run one closed-loop rollout in the simulated cell",
        description="Run one rollout of a policy under an execution strategy and write its "
        "trace (every stream, timestamped) as a Parquet file.",
    )
    rollout.add_argument("scenario", type=Path, metavar="SCENARIO", help="scenario TOML file")
    rollout.add_argument(
        "--strategy",
        required=True,
        choices=list(STRATEGIES),
        help="; ".join(f"{name}: {spec.summary}" for name, spec in STRATEGIES.items()),
    )
    rollout.add_argument(
        "--latency-ms",
        type=_latency_ms,
        default=None,
        help="inference latency, 0 to 10000 ms (default: the scenario's)",
    )
    rollout.add_argument(
        "--seed", type=integer(0), default=0, help="seed of the run, >= 0 (default 0)"
    )
    rollout.add_argument(
        "--policy",
        required=True,
        metavar="POLICY_DIR",
        help="a fitted policy directory, or 'path' for the hand-specified insertion path",
    )
    rollout.add_argument("--out", type=Path, required=True, metavar="FILE.parquet")
    rollout.add_argument(
        "--no-camera",
        action="store_true",
        help="do not render frames (the image features are zero)",
    )
    rollout.add_argument(
        "--allow-mismatch",
        action="store_true",
        help="run a policy fitted on demos of other demo parameters than SCENARIO's "
        "(prints a warning)",
    )
    rollout.add_argument(
        "--realtime",
        action="store_true",
        help="run in wall time (simpy.rt, one simulated second per second, not strict) and "
        "print the real-time factor achieved and the EGM cycles processed late",
    )
    rollout.set_defaults(handler=_rollout)

    sweep = commands.add_parser(
        "sweep",
        help="run the scenario's experiment and write its report",
        description="Record the demos, fit the policy (both cached by scenario content), run "
        "strategies x latencies x seeds in a process pool (a rerun skips finished runs), "
        "write DIR/summary.csv and the report.",
    )
    sweep.add_argument("scenario", type=Path, metavar="SCENARIO", help="scenario TOML file")
    sweep.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="DIR",
        help="sweep directory (default reports/<scenario name>)",
    )
    sweep.add_argument(
        "--jobs", type=integer(1), default=None, help="worker processes, >= 1 (default: CPUs)"
    )
    sweep.add_argument(
        "--scheduler",
        type=_scheduler,
        default=None,
        metavar="SCHEDULER",
        help="run the rollouts on Dask: 'local-dask' starts a LocalCluster of --jobs workers, "
        "tcp://HOST:PORT uses a running scheduler (needs pip install 'latsim[dask]'); "
        "default: the local process pool. Every backend gives the same summary.csv",
    )
    sweep.add_argument("--no-report", action="store_true", help="only write summary.csv")
    sweep.set_defaults(handler=_sweep)

    sensitivity = commands.add_parser(
        "sensitivity",
        help="run the plant variants of a sensitivity spec and report the paper's claims",
        description="Run every variant of SPEC (dotted overrides of its base scenario, the "
        "gain solved where asked so the execution latency stays the base's) as a full sweep "
        "(a rerun runs only what is missing or stale), then write OUT/README.md, "
        "OUT/claims.csv and OUT/claims.json: the paper's claims holding or failing per "
        "variant.",
    )
    sensitivity.add_argument("spec", type=Path, metavar="SPEC", help="sensitivity spec TOML")
    sensitivity.add_argument(
        "--out", type=Path, required=True, metavar="DIR", help="report directory"
    )
    sensitivity.add_argument(
        "--work",
        type=Path,
        default=None,
        metavar="DIR",
        help="where the variants' sweeps are kept (default OUT/variants)",
    )
    sensitivity.add_argument(
        "--jobs", type=integer(1), default=None, help="worker processes, >= 1 (default: CPUs)"
    )
    sensitivity.set_defaults(handler=_sensitivity)

    report = commands.add_parser(
        "report",
        help="rebuild a sweep's report from its directory",
        description="Rebuild table.md, stats.csv and the figures from DIR alone. A sweep of "
        "more than 6 inference latencies (a latency curve) gets the latency-curve report "
        "instead, as with --curves.",
    )
    report.add_argument("sweep_dir", type=Path, metavar="DIR")
    report.add_argument(
        "--jobs",
        type=integer(1),
        default=None,
        help="worker processes reading the traces and drawing the figures, >= 1 "
        "(default: CPUs); the report does not depend on it",
    )
    report.add_argument(
        "--curves",
        action="store_true",
        help="write the latency-curve report from DIR/summary.csv alone: a figure per metric "
        "and the seated fraction against latency, curves.csv, curves.json and README.md "
        "(where each strategy stops seating the stud reliably); needs >= 2 latencies",
    )
    report.set_defaults(handler=_report)

    add_calibrate(commands)
    return parser


def check_output_dir(path: Path, flag: str) -> None:
    """Refuse, before any work, an output directory that cannot be made or written.

    *path* may not exist yet; its nearest existing ancestor must be a directory in which a
    file can really be created (a probe, since ``os.access`` says yes to root on a
    read-only mount).

    :raises ConfigError: naming *flag* and *path*.
    """
    if os.path.lexists(path) and not path.is_dir():
        raise ConfigError(f"{flag} {path}: expected a directory, found a file")
    _check_writable(path, flag, path)


def check_output_file(path: Path, flag: str) -> None:
    """Refuse, before any work, an output file that is a directory or cannot be written.

    :raises ConfigError: naming *flag* and *path*.
    """
    if path.is_dir():
        raise ConfigError(f"{flag} {path}: expected a file name, found a directory")
    _check_writable(path.parent, flag, path)


def _check_writable(directory: Path, flag: str, shown: Path) -> None:
    existing = directory
    while not os.path.lexists(existing) and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise ConfigError(
            f"{flag} {shown}: expected a location below a directory, but {existing} is a file"
        )
    try:
        handle, probe = tempfile.mkstemp(prefix=".tmp-probe-", dir=existing)
        os.close(handle)
        os.unlink(probe)
    except OSError as exc:
        raise ConfigError(
            f"{flag} {shown}: expected a writable location, cannot create files in "
            f"{existing}: {exc.strerror}"
        ) from None


def _sweep(args: argparse.Namespace) -> int:
    import time

    from latsim.sim.scenario import load
    from latsim.sweep import print_progress, run_sweep

    out = args.out if args.out is not None else Path("reports") / load(args.scenario).name
    check_output_dir(out, "--out" if args.out is not None else "the default --out")
    started = time.perf_counter()
    summary = run_sweep(
        args.scenario, out, jobs=args.jobs, scheduler=args.scheduler, progress=print_progress()
    )
    rollouts = summary[summary["kind"] == "rollout"]
    print(
        f"{len(summary) - len(rollouts)} demos and {len(rollouts)} rollouts "
        f"({int(rollouts['success'].sum())} seated) in {time.perf_counter() - started:.1f} s; "
        f"summary in {out / 'summary.csv'}"
    )
    if not args.no_report:
        return _report(argparse.Namespace(sweep_dir=out, jobs=args.jobs))
    return 0


def _sensitivity(args: argparse.Namespace) -> int:
    import time

    from latsim.sweep.sensitivity import load_spec, run_sensitivity

    load_spec(args.spec)  # a broken spec is reported before any directory is made
    check_output_dir(args.out, "--out")
    if args.work is not None:
        check_output_dir(args.work, "--work")
    started = time.perf_counter()
    files = run_sensitivity(args.spec, args.out, work=args.work, jobs=args.jobs)
    print(
        f"sensitivity report written in {time.perf_counter() - started:.1f} s: "
        f"{', '.join(str(p) for p in files.paths())}"
    )
    return 0


def _report(args: argparse.Namespace) -> int:
    from latsim.report import TABLE_MAX_LATENCIES, build_curve_report, build_report
    from latsim.report.sweep_data import SUMMARY_FILE, read_summary, rollout_latencies

    if not args.sweep_dir.is_dir():
        raise ConfigError(f"DIR {args.sweep_dir}: expected a sweep directory, found none")
    check_output_dir(args.sweep_dir, "DIR")
    curves = bool(getattr(args, "curves", False))
    if not curves:
        latencies = rollout_latencies(read_summary(args.sweep_dir / SUMMARY_FILE))
        if len(latencies) > TABLE_MAX_LATENCIES:
            print(
                f"latsim: {args.sweep_dir} has {len(latencies)} inference latencies, more than "
                f"the Table-1 report's {TABLE_MAX_LATENCIES}: skipping table.md, stats.csv and "
                "its figures, writing the latency-curve report (as latsim report DIR --curves)",
                file=sys.stderr,
            )
            curves = True
    jobs = getattr(args, "jobs", None)
    if curves:
        paths = build_curve_report(args.sweep_dir).paths()
    else:
        paths = build_report(args.sweep_dir, jobs=jobs).paths()
    print(f"report written: {', '.join(str(p) for p in paths)}")
    return 0


def _demos(args: argparse.Namespace) -> int:
    import time

    from latsim.sim.runs import DemoResult, record_demos
    from latsim.sim.scenario import load

    scenario = load(args.scenario)
    check_output_dir(args.out, "--out")
    started = time.perf_counter()

    def progress(index: int, total: int, result: DemoResult | None) -> None:
        head = f"[{index + 1}/{total}] demo {index}"
        if result is None:
            print(f"{head}: already recorded, kept", file=sys.stderr)
            return
        o = result.run.outcome
        state = "seated" if o.success else f"FAILED ({o.reason})"
        duration = (
            f" in {o.completion_s - o.onset_s:.2f} s"
            if o.completion_s is not None and o.onset_s is not None
            else ""
        )
        print(
            f"{head}: {state}{duration} ({time.perf_counter() - started:.1f} s elapsed)",
            file=sys.stderr,
        )

    paths = record_demos(scenario, args.out, source=str(args.scenario), progress=progress)
    print(f"{len(paths)} demonstrations of {scenario.name!r} in {args.out}")
    return 0


def _rollout(args: argparse.Namespace) -> int:
    from latsim.clock import WallClock
    from latsim.policy import POLICY_FILE, KNNPolicy, Policy
    from latsim.sim.path_policy import PathPolicy
    from latsim.sim.runs import check_policy_matches, run_rollout
    from latsim.sim.scenario import load

    scenario = load(args.scenario)
    check_output_file(args.out, "--out")
    policy: Policy
    if args.policy == "path":
        policy = PathPolicy.insertion(scenario.task, 0.02, start=tuple(scenario.setup.start_tcp_m))
    else:
        knn = KNNPolicy.load(args.policy)
        for warning in check_policy_matches(
            scenario,
            knn.metadata,
            Path(args.policy) / POLICY_FILE,
            allow_mismatch=args.allow_mismatch,
        ):
            print(f"latsim: warning: {warning}", file=sys.stderr)
        policy = knn
    print(
        f"latsim rollout: {args.strategy} at "
        f"{args.latency_ms if args.latency_ms is not None else scenario.inference.latency_ms}"
        f" ms, seed {args.seed} ...",
        file=sys.stderr,
    )
    clock = WallClock()
    started = clock.now()
    result = run_rollout(
        scenario,
        args.strategy,
        args.seed,
        policy,
        latency_ms=args.latency_ms,
        render_camera=not args.no_camera,
        realtime=args.realtime,
    )
    result.write(args.out)
    o = result.outcome
    state = "seated" if o.success else f"failed ({o.reason})"
    duration = (
        f"task duration {o.completion_s - o.onset_s:.2f} s"
        if o.completion_s is not None and o.onset_s is not None
        else f"ended at {o.end_s:.2f} s"
    )
    print(
        f"{state}: {duration}, {result.metadata['inferences']} inferences, "
        f"simulated in {clock.now() - started:.2f} s; trace in {args.out}"
    )
    if result.realtime is not None:
        print(result.realtime.summary())
    return 0


def _fit(args: argparse.Namespace) -> int:
    from latsim.data import DemoProcessing
    from latsim.fitting import fit_knn_policy

    if not args.demos_dir.is_dir():
        raise ConfigError(f"DEMOS_DIR {args.demos_dir}: expected a dataset directory, found none")
    if args.out.exists() and not args.overwrite:
        raise ConfigError(f"--out {args.out}: already exists; pass --overwrite to replace it")
    check_output_dir(args.out, "--out")
    given = {"horizon": args.horizon, "dt": args.dt}
    processing = DemoProcessing(**{name: v for name, v in given.items() if v is not None})
    print(f"latsim fit: processing demos in {args.demos_dir} ...", file=sys.stderr)
    summary = fit_knn_policy(
        args.demos_dir,
        args.out,
        k=args.k,
        processing=processing,
        overwrite=args.overwrite,
        allow_mismatch=args.allow_mismatch,
    )
    for warning in summary.warnings:
        print(f"latsim: warning: {warning}", file=sys.stderr)
    print(
        f"fitted k-NN (k={summary.k}) on {summary.episodes} episodes of {summary.dataset!r}: "
        f"{summary.samples} samples ({summary.grid_rows - summary.samples} idle rows removed), "
        f"observation {summary.observation_dim}D, horizon {summary.horizon}; "
        f"saved to {summary.policy_dir}"
    )
    return 0


def _kept(args: argparse.Namespace) -> str:
    """What an interrupted command leaves behind, for the one line it prints."""
    command = getattr(args, "command", None)
    if command == "demos":
        return f"the demos recorded so far are kept in {args.out}; rerun to resume"
    if command == "rollout":
        return f"the rollout did not finish, nothing was written to {args.out}"
    if command == "fit":
        return f"no policy was written to {args.out}"
    if command == "sweep":
        return "the finished runs are kept; rerun the same command to resume"
    if command == "sensitivity":
        return "the finished runs of every variant are kept; rerun the same command to resume"
    if command == "report":
        return f"the report in {args.sweep_dir} may be incomplete; rerun latsim report"
    return "nothing was done"


@contextmanager
def _sigterm_raises(args: argparse.Namespace) -> Iterator[None]:
    """While inside: SIGTERM raises :class:`Interrupted` (exit 143) instead of killing.

    The previous handler is restored on exit, so a command may install its own inside
    (e.g. the sweep pool) and restore this one.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: FrameType | None) -> None:
        raise Interrupted(signum, f"interrupted by SIGTERM; {_kept(args)}")

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _os_error_text(exc: OSError) -> str:
    if exc.filename is None:
        return str(exc)
    where = str(exc.filename)
    if exc.filename2 is not None:
        where += f" -> {exc.filename2}"
    return f"{where}: {exc.strerror or exc}"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the process exit code.

    Exit codes: 0 success, 2 a user error (one line on stderr), 130 Ctrl-C, 143 SIGTERM.
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except UsageError as exc:
        print(exc, file=sys.stderr)
        return 2
    handler: Callable[[argparse.Namespace], int] | None = getattr(args, "handler", None)
    if handler is None:
        commands = ", ".join(_command_names(parser))
        print(parser.format_usage().rstrip(), file=sys.stderr)
        print(f"latsim: error: expected a COMMAND, one of {commands}", file=sys.stderr)
        return 2
    try:
        with _sigterm_raises(args):
            code: int = handler(args)
    except KeyboardInterrupt:
        print(f"latsim: interrupted; {_kept(args)}", file=sys.stderr)
        return 130
    except Interrupted as exc:
        print(f"latsim: {exc}", file=sys.stderr)
        return exc.exit_code
    except LatsimError as exc:
        print(f"latsim: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"latsim: error: {_os_error_text(exc)}", file=sys.stderr)
        return 2
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
