"""The ``latsim-egm`` command line.

Subcommands: ``run`` (an executor against a controller, :mod:`latsim_egm.runner`; with
``--cell`` its observations come from the cell's drivers, :mod:`latsim_egm.cell_cli`),
``teleop`` (VR teleoperation with crash-safe recording, :mod:`latsim_egm.teleop`),
``virtual-controller`` (:mod:`latsim_egm.virtual_controller`) and ``calibrate execution``
(:mod:`latsim_egm.calibrate`), each a subparser with a ``handler``. Every user error is one
line on stderr (``latsim-egm: error: ...``) and exit 2, like ``latsim``.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Callable, Sequence
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from latsim.errors import LatsimError

from latsim_egm import __version__

if TYPE_CHECKING:
    from latsim_egm.runner import RunnerResult


class UsageError(Exception):
    """A command line argparse rejects; the message is one line naming the flag."""


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (no usage block)."""

    def error(self, message: str) -> NoReturn:
        raise UsageError(f"{self.prog}: error: {message} (see {self.prog} --help)")


def _version_text() -> str:
    def version_of(distribution: str) -> str:
        try:
            return metadata.version(distribution)
        except metadata.PackageNotFoundError:
            return "not installed"

    return (
        f"latsim-egm {__version__} (latsim {version_of('latsim')}, "
        f"protobuf {version_of('protobuf')})"
    )


def build_parser() -> argparse.ArgumentParser:
    """The argument parser; subcommands register a ``handler(args) -> int`` default."""
    parser = _Parser(
        prog="latsim-egm",
        description=(
            "ABB Externally Guided Motion (EGM) adapter for latsim: runs latsim's executors "
            "against an IRC5 / OmniCore controller or a virtual one."
        ),
    )
    parser.add_argument("--version", action="version", version=_version_text())
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    _add_run(commands)
    _add_teleop(commands)
    _add_virtual_controller(commands)
    _add_calibrate(commands)
    return parser


def _number(minimum: float, maximum: float = math.inf) -> Callable[[str], float]:
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and minimum <= value <= maximum):
            raise argparse.ArgumentTypeError(
                f"expected a number in [{minimum:g}, {maximum:g}], got {text!r}"
            )
        return value

    parse.__name__ = "number"
    return parse


def _interval(text: str) -> tuple[float, float]:
    start, sep, duration = text.partition(":")
    try:
        value = (float(start), float(duration)) if sep else (math.nan, math.nan)
    except ValueError:
        value = (math.nan, math.nan)
    if not (value[0] >= 0.0 and value[1] > 0.0 and math.isfinite(sum(value))):
        raise argparse.ArgumentTypeError(
            f"expected START:DURATION in seconds (START >= 0, DURATION > 0), got {text!r}"
        )
    return value


def _add_scenario(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--scenario",
        default="scenarios/paper.toml",
        metavar="FILE",
        help="latsim scenario TOML: the cell (virtual controller) or the executor settings, "
        "seat dwell and workspace (runner) (default scenarios/paper.toml)",
    )
    parser.add_argument(
        "--robotware", choices=["6", "7"], default="7", help="wire format (default 7)"
    )


def _add_run(commands: argparse._SubParsersAction[_Parser]) -> None:
    from latsim.execution import STRATEGIES

    from latsim_egm.inference import CHILD_NICE, CHILD_THREADS, WORKER_KINDS

    run = commands.add_parser(
        "run",
        help="run an executor against an EGM controller (real or virtual)",
        description="Serve one EGM channel: the policy in a worker (a child process by "
        "default), the executor and the safety limits on every reply, the run recorded as a "
        "latsim trace.",
    )
    run.add_argument(
        "--listen",
        default=None,
        metavar="HOST:PORT",
        help="UDP address to bind (required without --cell; with it, overrides robot.listen)",
    )
    run.add_argument("--strategy", required=True, choices=list(STRATEGIES))
    run.add_argument(
        "--policy",
        required=True,
        metavar="POLICY_DIR|path",
        help="a fitted policy directory, or 'path' for the hand-specified insertion path",
    )
    run.add_argument(
        "--inference-latency-ms",
        type=_number(0.0, 10_000.0),
        default=0.0,
        help="simulated latency added to each inference (default 0)",
    )
    run.add_argument(
        "--inference-worker",
        choices=list(WORKER_KINDS),
        default=WORKER_KINDS[0],
        help="where the policy runs: 'process' (default: a child process, loaded there from "
        "POLICY_DIR, so its Python never holds the reply path's GIL) or 'thread' (in the "
        "runner's process)",
    )
    run.add_argument(
        "--inference-nice",
        type=int,
        choices=range(20),
        default=CHILD_NICE,
        metavar="N",
        help=f"os.nice increment of the inference process, 0..19 (default {CHILD_NICE}: the "
        "reply path wins a contended core; 0 if other load slows inference too much)",
    )
    run.add_argument(
        "--inference-threads",
        type=int,
        choices=range(1, (os.cpu_count() or 1) + 1),
        default=CHILD_THREADS,
        metavar="N",
        help=f"BLAS / OpenMP threads of the inference process, 1..{os.cpu_count() or 1} "
        f"(default {CHILD_THREADS}: a core stays free for the reply path; a policy spinning "
        "on every core of a virtual machine makes the host steal the loop's vCPU)",
    )
    run.add_argument(
        "--realtime-priority",
        type=int,
        choices=range(1, 100),
        default=None,
        metavar="N",
        help="run the EGM reply loop under SCHED_FIFO at priority 1..99 (Linux; needs "
        "CAP_SYS_NICE or an rtprio limit, else a warning and normal priority; default off)",
    )
    run.add_argument("--out", required=True, metavar="TRACE.parquet")
    run.add_argument(
        "--duration-s",
        type=_number(0.001),
        default=None,
        help="end the run after this (default the scenario's setup.timeout_s)",
    )
    run.add_argument(
        "--watchdog-ms",
        type=_number(1.0),
        default=250.0,
        help="controller silence that faults and holds (default 250 ms)",
    )
    _add_safety(run)
    run.add_argument(
        "--speed-feedforward",
        action="store_true",
        help="send speedRef: the slope of the executor's interpolation (off by default; "
        "calibrate LAE's delta with `calibrate execution --speed-feedforward`)",
    )
    run.add_argument(
        "--allow-mismatch",
        action="store_true",
        help="run a fitted policy whose demos do not match the scenario (prints a warning)",
    )
    _add_scenario(run)
    _add_cell(run)
    run.set_defaults(handler=_run)


def _add_safety(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--max-speed", type=_number(1e-6), default=0.25, help="m/s (default 0.25)")
    parser.add_argument(
        "--max-step-mm", type=_number(1e-6), default=5.0, help="per reply (default 5 mm)"
    )
    parser.add_argument(
        "--force-limit-n", type=_number(1e-6), default=300.0, help="stop and hold (default 300 N)"
    )


def _add_cell(parser: argparse.ArgumentParser, *, required: bool = False) -> None:
    parser.add_argument(
        "--cell",
        type=Path,
        required=required,
        default=None,
        metavar="CELL.toml",
        help="a cell file (cells/virtual.toml, cells/paper.toml): its devices give the "
        "observations and its scenario the settings (--scenario is then ignored)",
    )
    parser.add_argument(
        "--time-scale",
        type=_number(1e-3, 1000.0),
        default=1.0,
        metavar="X",
        help="run an all-virtual cell X times faster than real time (default 1)",
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="seeds a virtual cell's plant and operator"
    )


def _add_teleop(commands: argparse._SubParsersAction[_Parser]) -> None:
    teleop = commands.add_parser(
        "teleop",
        help="teleoperate over EGM with the cell's VR controller, recording every stream",
        description="Stream VR teleoperation setpoints (the paper's clutch mapping) over EGM "
        "while recording pose, wrench, frames, commands and VR readings crash-safe into a "
        "latsim dataset.",
    )
    _add_cell(teleop, required=True)
    teleop.add_argument(
        "--record", type=Path, default=None, metavar="DIR", help="dataset to record into"
    )
    teleop.add_argument(
        "--episodes", type=int, default=1, help="takes, one after the other (default 1)"
    )
    teleop.add_argument(
        "--alpha", type=_number(1e-6, 100.0), default=None, help="rotation scale (cell: vr.alpha)"
    )
    teleop.add_argument(
        "--beta", type=_number(1e-6, 100.0), default=None, help="translation scale (cell: vr.beta)"
    )
    teleop.add_argument(
        "--duration-s",
        type=_number(0.001),
        default=None,
        help="longest take (default the scenario's setup.timeout_s)",
    )
    _add_safety(teleop)
    teleop.set_defaults(handler=_teleop)


def _add_virtual_controller(commands: argparse._SubParsersAction[_Parser]) -> None:
    vc = commands.add_parser(
        "virtual-controller",
        help="a virtual EGM controller: the latsim plant over UDP, with fault injection",
        description="A UDP client that speaks EGM at the real rate and moves latsim's plant "
        "in real time (see latsim_egm.virtual_controller for its fidelity limits).",
    )
    vc.add_argument("--sensor", required=True, metavar="HOST:PORT", help="the runner's address")
    vc.add_argument(
        "--sample-rate-ms",
        type=_number(4.0, 1000.0),
        default=12.0,
        help="EGM SampleRate, a multiple of 4 ms (default 12)",
    )
    vc.add_argument("--duration-s", type=_number(0.001), default=None, help="default: forever")
    vc.add_argument("--seed", type=int, default=0)
    vc.add_argument(
        "--realtime-priority",
        type=int,
        choices=range(1, 100),
        default=None,
        metavar="N",
        help="send under SCHED_FIFO at priority 1..99, closer to an IRC5's hardware clock "
        "(Linux; needs CAP_SYS_NICE or an rtprio limit, else a warning; default off)",
    )
    vc.add_argument("--drop", type=_number(0.0, 1.0), default=0.0, help="loss probability")
    vc.add_argument("--duplicate", type=_number(0.0, 1.0), default=0.0)
    vc.add_argument("--reorder", type=_number(0.0, 1.0), default=0.0)
    vc.add_argument("--jitter-ms", type=_number(0.0, 10_000.0), default=0.0)
    vc.add_argument("--garbage", type=_number(0.0, 1.0), default=0.0)
    for name in ("silence", "motors-off", "rapid-stopped"):
        vc.add_argument(
            f"--{name}",
            type=_interval,
            action="append",
            default=[],
            metavar="START:DURATION",
            help="seconds from the first sample (repeatable)",
        )
    _add_scenario(vc)
    vc.set_defaults(handler=_virtual_controller)


def _add_calibrate(commands: argparse._SubParsersAction[_Parser]) -> None:
    calibrate = commands.add_parser(
        "calibrate",
        help="latency calibrations over EGM (one JSON line on stdout, like latsim calibrate)",
        description="Latency calibrations of a real (or virtual) cell over EGM.",
    )
    calibrations = calibrate.add_subparsers(
        dest="calibration", metavar="CALIBRATION", parser_class=_Parser
    )
    execution = calibrations.add_parser(
        "execution",
        help="execution latency by trajectory alignment: command a ramp, fit lines",
        description="Serve one EGM channel with a constant-velocity Cartesian ramp from the "
        "pose the controller reports (then hold its end), fit lines to the sent and the "
        "fed-back positions, and print one JSON line like `latsim calibrate execution`: "
        "execution_latency_s, stderr_s, method, cross_correlation_s. THE ROBOT MOVES by "
        "--speed-mm-s x --ramp-s along --direction.",
    )
    execution.add_argument(
        "--listen", required=True, metavar="HOST:PORT", help="UDP address to bind"
    )
    execution.add_argument(
        "--speed-mm-s", type=_number(1e-3, 250.0), default=50.0, help="ramp speed (default 50)"
    )
    execution.add_argument(
        "--ramp-s", type=_number(0.1, 600.0), default=6.0, help="ramp duration (default 6 s)"
    )
    execution.add_argument(
        "--hold-s",
        type=_number(0.0, 600.0),
        default=3.0,
        help="hold the end pose this long after the ramp (default 3 s)",
    )
    execution.add_argument(
        "--direction",
        type=_direction,
        default=(1.0, 0.0, 0.0),
        metavar="X,Y,Z",
        help="direction of the ramp, base frame (default 1,0,0)",
    )
    execution.add_argument(
        "--speed-feedforward",
        action="store_true",
        help="send the ramp's slope as speedRef (EGM's feed-forward; off by default)",
    )
    execution.add_argument(
        "--feedback-latency-ms",
        type=_number(0.0, 1000.0),
        default=0.0,
        help="subtracted from each feedback's receive time (default 0)",
    )
    execution.add_argument(
        "--timeout-s",
        type=_number(0.001),
        default=30.0,
        help="fail if no EgmRobot arrives within this (default 30 s)",
    )
    execution.add_argument(
        "--watchdog-ms",
        type=_number(1.0),
        default=250.0,
        help="controller silence that voids the ramp (default 250 ms)",
    )
    execution.add_argument(
        "--out", default=None, metavar="TRACE.parquet", help="also write the recording"
    )
    execution.add_argument("--max-speed", type=_number(1e-6), default=0.25, help="m/s")
    execution.add_argument("--max-step-mm", type=_number(1e-6), default=5.0, help="per reply")
    _add_scenario(execution)
    execution.set_defaults(handler=_calibrate_execution)
    calibrate.set_defaults(handler=_no_calibration)


def _direction(text: str) -> tuple[float, float, float]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(map(math.isfinite, values)) or not any(values):
        raise argparse.ArgumentTypeError(
            f"expected X,Y,Z: three finite numbers, not all 0, got {text!r}"
        )
    return (values[0], values[1], values[2])


def _no_calibration(args: argparse.Namespace) -> int:
    print("latsim-egm: error: calibrate: expected a CALIBRATION (execution)", file=sys.stderr)
    return 2


def _calibrate_execution(args: argparse.Namespace) -> int:
    import json

    from latsim.calibration import latency_report
    from latsim.clock import WallClock
    from latsim.sim.scenario import Scenario

    from latsim_egm.calibrate import RampCalibration, RampConfig
    from latsim_egm.codec import RobotWare
    from latsim_egm.safety import SafetyLimits
    from latsim_egm.session import EgmSession
    from latsim_egm.transport import EgmServer, parse_address

    scenario = _load_scenario(args.scenario)
    assert isinstance(scenario, Scenario)
    listen = parse_address(args.listen, "--listen")
    config = RampConfig(
        direction=args.direction,
        speed_m_per_s=args.speed_mm_s / 1000.0,
        duration_s=args.ramp_s,
        hold_after_s=args.hold_s,
        speed_feedforward=args.speed_feedforward,
        feedback_latency_s=args.feedback_latency_ms / 1000.0,
        first_message_timeout_s=args.timeout_s,
        watchdog_s=args.watchdog_ms / 1000.0,
    )
    execution = scenario.execution
    limits = SafetyLimits(
        workspace_lower_m=execution.workspace_lower_m,
        workspace_upper_m=execution.workspace_upper_m,
        max_speed_m_per_s=args.max_speed,
        max_step_m=args.max_step_mm / 1000.0,
    )
    clock = WallClock()
    with EgmServer(EgmSession(RobotWare.parse(args.robotware)), listen, clock) as server:
        host, port = server.address
        print(f"latsim-egm calibrate execution: listening on {host}:{port}", file=sys.stderr)
        calibration = RampCalibration(server, config, limits, clock)
        try:
            result = calibration.run()
        except KeyboardInterrupt:
            print("latsim-egm calibrate execution: interrupted", file=sys.stderr)
            return 130
    if args.out is not None:
        result.write(args.out)
    print(json.dumps(latency_report(result.estimate)))
    return 0


def _load_scenario(path: str) -> object:
    from pathlib import Path

    from latsim.errors import ConfigError
    from latsim.sim.scenario import load

    if not Path(path).is_file():
        raise ConfigError(f"--scenario {path}: no such file (pass --scenario FILE)")
    return load(path)


def _run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from latsim.clock import WallClock
    from latsim.errors import ConfigError
    from latsim.policy import POLICY_FILE
    from latsim.sim.path_policy import PathPolicy
    from latsim.sim.scenario import Scenario

    from latsim_egm.codec import RobotWare
    from latsim_egm.inference import PolicyDirectory, PolicySource
    from latsim_egm.runner import EgmRunner, RunnerConfig
    from latsim_egm.safety import SafetyLimits
    from latsim_egm.session import EgmSession
    from latsim_egm.transport import EgmServer, parse_address

    def policy_for(scenario: Scenario) -> PolicySource:
        if args.policy == "path":
            return PathPolicy.insertion(
                scenario.task, 0.02, start=tuple(scenario.setup.start_tcp_m)
            )
        from latsim.sim.runs import check_policy_matches

        # the worker loads the policy (in its process); here only its metadata is read, for
        # the check (an unreadable file is reported by the worker's load, naming it)
        metadata = _policy_metadata(Path(args.policy) / POLICY_FILE)
        if metadata is not None:
            for warning in check_policy_matches(
                scenario,
                metadata,
                Path(args.policy) / POLICY_FILE,
                allow_mismatch=args.allow_mismatch,
            ):
                print(f"latsim-egm: warning: {warning}", file=sys.stderr)
        return PolicyDirectory(str(args.policy))

    if args.cell is not None:
        from latsim_egm import cell_cli

        return cell_cli.run(args, policy_for)
    if args.listen is None:
        raise ConfigError("run: pass --listen HOST:PORT (or --cell CELL.toml)")
    scenario = _load_scenario(args.scenario)
    assert isinstance(scenario, Scenario)
    listen = parse_address(args.listen, "--listen")
    policy = policy_for(scenario)
    execution = scenario.execution
    limits = SafetyLimits(
        workspace_lower_m=execution.workspace_lower_m,
        workspace_upper_m=execution.workspace_upper_m,
        max_speed_m_per_s=args.max_speed,
        max_step_m=args.max_step_mm / 1000.0,
        force_limit_n=args.force_limit_n,
    )
    config = RunnerConfig(
        args.strategy,
        inference_latency_s=args.inference_latency_ms / 1000.0,
        duration_s=args.duration_s if args.duration_s is not None else scenario.setup.timeout_s,
        watchdog_s=args.watchdog_ms / 1000.0,
        limits=limits,
        speed_feedforward=args.speed_feedforward,
        inference_worker=args.inference_worker,
        inference_nice=args.inference_nice,
        inference_threads=args.inference_threads,
        realtime_priority=args.realtime_priority,
    )
    clock = WallClock()
    with EgmServer(EgmSession(RobotWare.parse(args.robotware)), listen, clock) as server:
        host, port = server.address
        print(f"latsim-egm run: listening on {host}:{port} ({args.strategy})", file=sys.stderr)
        runner = EgmRunner(server, scenario, policy, config, clock)
        try:
            startup = runner.prepare()
            print(
                f"latsim-egm run: policy ready in its {args.inference_worker} worker "
                f"({startup:.2f} s)",
                file=sys.stderr,
            )
            result = runner.run()
        except KeyboardInterrupt:
            print("latsim-egm run: interrupted", file=sys.stderr)
            return 130
        finally:
            runner.close()
    for warning in runner.warnings:
        print(f"latsim-egm run: warning: {warning}", file=sys.stderr)
    result.write(args.out)
    m = result.metadata
    print(
        f"{m['reason']}: success={m['success']}, {m['inferences']} inferences, "
        f"{m['egm_stats']['replies']} replies to {m['egm_stats']['accepted']} EgmRobot; "
        f"trace in {args.out}"
    )
    return report_failure(result)


def report_failure(result: RunnerResult) -> int:
    """0, or 2 after printing the inference worker's failure (the run held from then on;
    its trace has been written)."""
    if result.error is None:
        return 0
    print(
        f"latsim-egm: error: {result.error} (the run held the robot from then on)", file=sys.stderr
    )
    return 2


def _policy_metadata(path: Path) -> dict[str, Any] | None:
    """The ``metadata`` of a ``policy.json``, or ``None`` if it cannot be read."""
    import json

    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    found = document.get("metadata") if isinstance(document, dict) else None
    return found if isinstance(found, dict) else None


def _teleop(args: argparse.Namespace) -> int:
    from latsim.errors import ConfigError

    from latsim_egm import cell_cli

    if args.episodes < 1:
        raise ConfigError(f"--episodes: expected an integer >= 1, got {args.episodes}")
    return cell_cli.teleop(args)


def _virtual_controller(args: argparse.Namespace) -> int:
    from latsim.clock import WallClock
    from latsim.sim.cell import plant_params
    from latsim.sim.scenario import Scenario

    from latsim_egm.codec import RobotWare
    from latsim_egm.realtime import enter_fifo
    from latsim_egm.transport import parse_address
    from latsim_egm.virtual_controller import Faults, VirtualController

    scenario = _load_scenario(args.scenario)
    assert isinstance(scenario, Scenario)
    sensor = parse_address(args.sensor, "--sensor")
    faults = Faults(
        drop=args.drop,
        duplicate=args.duplicate,
        reorder=args.reorder,
        jitter_s=args.jitter_ms / 1000.0,
        garbage=args.garbage,
        silences=tuple(args.silence),
        motors_off=tuple(args.motors_off),
        rapid_stopped=tuple(args.rapid_stopped),
    )
    controller = VirtualController(
        sensor,
        plant_params(scenario),
        WallClock(),
        robotware=RobotWare.parse(args.robotware),
        sample_rate_s=args.sample_rate_ms / 1000.0,
        faults=faults,
        seed=args.seed,
    )
    scheduling = enter_fifo(args.realtime_priority)
    if scheduling.warning is not None:
        print(f"latsim-egm virtual-controller: warning: {scheduling.warning}", file=sys.stderr)
    print(f"latsim-egm virtual-controller: sending to {sensor[0]}:{sensor[1]}", file=sys.stderr)
    try:
        stats = controller.run(args.duration_s)
    except KeyboardInterrupt:
        stats = controller.stats
    print(stats)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the process exit code (0, or 2 on error)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except UsageError as exc:
        print(exc, file=sys.stderr)
        return 2
    handler: Callable[[argparse.Namespace], int] | None = getattr(args, "handler", None)
    if handler is None:
        print(parser.format_usage().rstrip(), file=sys.stderr)
        print(
            "latsim-egm: error: expected a COMMAND (run, teleop, virtual-controller, calibrate)",
            file=sys.stderr,
        )
        return 2
    try:
        return handler(args)
    except LatsimError as exc:
        print(f"latsim-egm: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
