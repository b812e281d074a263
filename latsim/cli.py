"""The ``latsim`` command line."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from latsim import __version__
from latsim.errors import LatsimError


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand."""
    parser = argparse.ArgumentParser(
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
            "Synchronise the demos to the 10 Hz grid, remove idle segments, compute "
            "16-step relative actions and fit the paper's k-NN policy (To 1, Tp 16, k 5)."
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
    fit.add_argument("-k", type=int, default=5, help="neighbours averaged (default 5)")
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
    rollout.add_argument("--strategy", required=True, choices=sorted(STRATEGY_NAMES))
    rollout.add_argument(
        "--latency-ms", type=float, default=None, help="inference latency (default: the scenario's)"
    )
    rollout.add_argument("--seed", type=int, default=0, help="seed of the run (default 0)")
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
    sweep.add_argument("--jobs", type=int, default=None, help="worker processes (default: CPUs)")
    sweep.add_argument("--no-report", action="store_true", help="only write summary.csv")
    sweep.set_defaults(handler=_sweep)

    report = commands.add_parser(
        "report",
        help="rebuild a sweep's report from its directory",
        description="Rebuild table.md, stats.csv and the figures from DIR alone.",
    )
    report.add_argument("sweep_dir", type=Path, metavar="DIR")
    report.set_defaults(handler=_report)
    return parser


def _sweep(args: argparse.Namespace) -> int:
    import time

    from latsim.sim.scenario import load
    from latsim.sweep import print_progress, run_sweep

    out = args.out if args.out is not None else Path("reports") / load(args.scenario).name
    started = time.perf_counter()
    summary = run_sweep(args.scenario, out, jobs=args.jobs, progress=print_progress())
    rollouts = summary[summary["kind"] == "rollout"]
    print(
        f"{len(summary) - len(rollouts)} demos and {len(rollouts)} rollouts "
        f"({int(rollouts['success'].sum())} seated) in {time.perf_counter() - started:.1f} s; "
        f"summary in {out / 'summary.csv'}"
    )
    if not args.no_report:
        return _report(argparse.Namespace(sweep_dir=out))
    return 0


def _report(args: argparse.Namespace) -> int:
    from latsim.report import build_report

    files = build_report(args.sweep_dir)
    print(f"report written: {', '.join(str(p) for p in files.paths())}")
    return 0


STRATEGY_NAMES = ("be", "nae", "lae", "nae-paced")


def _demos(args: argparse.Namespace) -> int:
    import time

    from latsim.sim.runs import DemoResult, record_demos
    from latsim.sim.scenario import load

    scenario = load(args.scenario)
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
    from latsim.fitting import fit_knn_policy

    print(f"latsim fit: processing demos in {args.demos_dir} ...", file=sys.stderr)
    summary = fit_knn_policy(
        args.demos_dir,
        args.out,
        k=args.k,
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


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    handler = getattr(args, "handler", None)
    if handler is None:
        parser.print_help()
        return 0
    try:
        code: int = handler(args)
    except LatsimError as exc:
        print(f"latsim: error: {exc}", file=sys.stderr)
        return 2
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
