"""The cell-file commands of ``latsim-egm``: ``teleop --cell`` and ``run --cell``.

Both open the cell's devices (:func:`latsim_egm.cell.open_cell`), including, for a virtual
robot, a virtual controller in a thread with the virtual Net F/T, camera and VR on its plant;
``--time-scale`` runs such an all-virtual cell faster than real time on one
:class:`~latsim.clock.ScaledWallClock` (a real cell always runs at 1).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import asdict
from typing import Any

from latsim.clock import Clock, ScaledWallClock, WallClock
from latsim.errors import ConfigError

from latsim_egm.cell import Cell, CellMeasurements, load_cell, open_cell
from latsim_egm.safety import SafetyLimits
from latsim_egm.session import EgmSession
from latsim_egm.transport import EgmServer


def _clock(cell: Cell, scale: float) -> Clock:
    if scale != 1.0 and not cell.virtual_robot:
        raise ConfigError(
            f"--time-scale {scale:g}: only an all-virtual cell runs faster than real time; "
            f"{cell.path} has robot.kind {cell.config.robot.kind!r}"
        )
    return WallClock() if scale == 1.0 else ScaledWallClock(scale)


def _limits(args: argparse.Namespace, cell: Cell) -> SafetyLimits:
    execution = cell.scenario.execution
    return SafetyLimits(
        workspace_lower_m=execution.workspace_lower_m,
        workspace_upper_m=execution.workspace_upper_m,
        max_speed_m_per_s=args.max_speed,
        max_step_m=args.max_step_mm / 1000.0,
        force_limit_n=args.force_limit_n,
    )


def teleop(args: argparse.Namespace) -> int:
    """``latsim-egm teleop --cell CELL.toml [--record DIR]``: one or more teleoperated takes."""
    from latsim.data import create_dataset
    from latsim.data.recorder import EpisodeRecorder
    from latsim.sim.runs import demo_seed

    from latsim_egm.teleop import TELEOP_STREAMS, TeleopConfig, TeleopSession

    cell = load_cell(args.cell)
    scenario = cell.scenario
    vr = cell.config.vr
    config = TeleopConfig(
        alpha=vr.alpha if args.alpha is None else args.alpha,
        beta=vr.beta if args.beta is None else args.beta,
        duration_s=args.duration_s if args.duration_s is not None else scenario.setup.timeout_s,
        seat_dwell_s=scenario.setup.seat_dwell_s,
        record_fps=cell.config.camera.record_fps,
        limits=_limits(args, cell),
    )
    if args.record is not None:
        create_dataset(
            args.record,
            f"{cell.config.name}-teleop",
            TELEOP_STREAMS,
            source_scenario=str(cell.path),
            exist_ok=True,
        )
    for take in range(args.episodes):
        clock = _clock(cell, args.time_scale)
        seed = args.seed + take
        with EgmServer(EgmSession(cell.robotware), cell.listen, clock) as server:
            host, port = server.address
            print(
                f"latsim-egm teleop: take {take + 1}/{args.episodes} on {host}:{port}",
                file=sys.stderr,
            )
            devices = open_cell(
                cell,
                clock,
                server.address,
                seed=seed,
                operator_seed=demo_seed(scenario, seed),
                with_vr=True,
                beta=config.beta,
            )
            recorder = None if args.record is None else EpisodeRecorder(args.record)
            try:
                session = TeleopSession(server, devices, config, clock, recorder)
                try:
                    result = session.run()
                except KeyboardInterrupt:
                    print(
                        "latsim-egm teleop: interrupted; the recording stays incomplete in "
                        f"{None if recorder is None else recorder.path}",
                        file=sys.stderr,
                    )
                    return 130
            finally:
                devices.close()
        where = f"episode {result.episode}" if result.episode is not None else "not recorded"
        print(
            f"take {take + 1}: {result.reason}, success={result.success}, "
            f"{result.replies} replies, {result.stats['ft']['lost']} F/T packets lost; {where}"
        )
    return 0


def run(args: argparse.Namespace, policy_for: Any) -> int:
    """``latsim-egm run --cell CELL.toml``: the runner with its observations from the cell's
    drivers (pose from EGM, wrench from the F/T, frames from the camera)."""
    from latsim_egm.runner import EgmRunner, RunnerConfig

    cell = load_cell(args.cell)
    scenario = cell.scenario
    policy = policy_for(scenario)
    listen = cell.listen
    if args.listen is not None:
        from latsim_egm.transport import parse_address

        listen = parse_address(args.listen, "--listen")
    config = RunnerConfig(
        args.strategy,
        inference_latency_s=args.inference_latency_ms / 1000.0,
        duration_s=args.duration_s if args.duration_s is not None else scenario.setup.timeout_s,
        watchdog_s=args.watchdog_ms / 1000.0,
        limits=_limits(args, cell),
        inference_worker=args.inference_worker,
        inference_nice=args.inference_nice,
        inference_threads=args.inference_threads,
        realtime_priority=args.realtime_priority,
    )
    clock = _clock(cell, args.time_scale)
    with EgmServer(EgmSession(cell.robotware), listen, clock) as server:
        host, port = server.address
        print(
            f"latsim-egm run: {cell.path} listening on {host}:{port} ({args.strategy})",
            file=sys.stderr,
        )
        devices = open_cell(cell, clock, server.address, seed=args.seed)
        try:
            runner = EgmRunner(
                server,
                scenario,
                policy,
                config,
                clock,
                measurements=CellMeasurements(devices),
                blank=(),
            )
            try:
                result = runner.run()
            except KeyboardInterrupt:
                print("latsim-egm run: interrupted", file=sys.stderr)
                return 130
        finally:
            devices.close()
    result.metadata["cell"] = str(cell.path)
    result.metadata["ft_stats"] = asdict(devices.ft.stats)
    for warning in runner.warnings:
        print(f"latsim-egm run: warning: {warning}", file=sys.stderr)
    result.write(args.out)
    m = result.metadata
    print(
        f"{m['reason']}: success={m['success']}, {m['inferences']} inferences, "
        f"{m['egm_stats']['replies']} replies to {m['egm_stats']['accepted']} EgmRobot, "
        f"{m['ft_stats']['lost']} F/T packets lost; trace in {args.out}"
    )
    from latsim_egm.cli import report_failure

    return report_failure(result)


__all__ = ["run", "teleop"]
