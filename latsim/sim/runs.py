"""Whole runs of the simulated cell: one rollout of a policy, one recorded demonstration.

Both go through the same :class:`~latsim.sim.cell.Cell` (same plant, sensing and trace);
only the device answering EGM differs. A rollout may run in wall time (``realtime=True``).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from latsim import __version__
from latsim.chunk import FloatArray
from latsim.data import (
    DEMO_NAME_FORMAT,
    POSE7_COLUMNS,
    WRENCH_COLUMNS,
    Episode,
    FrameStream,
    VectorStream,
)
from latsim.errors import DataError
from latsim.execution import ExecutorBase, Workspace, strategy_spec
from latsim.geometry import project_pose9
from latsim.plant import TOOL_QUATERNION
from latsim.policy import Policy
from latsim.provenance import KEY_LENGTH, code_version, differences
from latsim.sensing import grid_times
from latsim.sim.cell import Cell
from latsim.sim.devices import CellPort, RobotView, RunOutcome, spawn_generators
from latsim.sim.inference import ExecutorDevice
from latsim.sim.keys import dataset_provenance, demo_parameters, demo_parameters_key
from latsim.sim.operator import OperatorView, SimulatedOperator
from latsim.sim.realtime import RealtimeMonitor, RealtimeReport, realtime_environment
from latsim.sim.scenario import Scenario
from latsim.sim.sensors import BoolArray
from latsim.teleop import TeleopMapping
from latsim.trace import RowWriter, write_trace

TELEOP_COMMAND_COLUMNS = ("x", "y", "z", "hold", "reason", "phase")
"""Columns of a demonstration's ``command`` rows (:func:`~latsim.runtime.record_command`
with the extra ``phase``, the simulated operator's)."""


class TeleopDevice:
    """The VR teleoperation path: simulated operator -> clutch mapping -> EGM setpoints."""

    def __init__(self, operator: SimulatedOperator, start: FloatArray) -> None:
        self.operator = operator
        self.mapping = TeleopMapping(beta=operator.params.translation_scale)
        self._start = np.eye(4)
        self._start[:3, 3] = start
        self._command_row: RowWriter | None = None

    @property
    def finished(self) -> bool:
        return self.operator.done

    def attach(self, port: CellPort) -> None:
        self._command_row = port.trace.writer("command", TELEOP_COMMAND_COLUMNS)

    def on_cycle(self, now: float, view: RobotView) -> FloatArray | None:
        write = self._command_row
        assert write is not None, "TeleopDevice.on_cycle before attach"
        seen = OperatorView(now, view.tcp, view.contacts > 0, view.contact_force)
        sample = self.operator.sample(now, seen)
        held = self.mapping.last_target
        target = self.mapping.update(
            sample.controller_pose, sample.trigger, self._start if held is None else held
        )
        # the row record_command(trace, now, position, ..., phase=...) writes, as a tuple
        if target is None:
            write(
                (
                    float(now),
                    np.nan,
                    np.nan,
                    np.nan,
                    True,
                    "clutch-released",
                    str(self.operator.phase),
                )
            )
            return None
        position = target[:3, 3]
        x, y, z = position.tolist()
        write((float(now), x, y, z, False, "teleop", str(self.operator.phase)))
        return position


@dataclass(frozen=True, slots=True)
class RunResult:
    """A finished run: how it ended, its trace and the facts that identify it.

    :param realtime: how a run in wall time kept pace (``None`` for virtual time).
    """

    outcome: RunOutcome
    table: pd.DataFrame
    metadata: dict[str, Any] = field(default_factory=dict)
    realtime: RealtimeReport | None = None

    def write(self, path: str | os.PathLike[str]) -> None:
        """Write the trace as one Parquet file (atomically)."""
        write_trace(path, self.table, self.metadata)


def _metadata(cell: Cell, kind: str, **extra: Any) -> dict[str, Any]:
    outcome = cell.outcome
    assert outcome is not None
    return {
        "kind": kind,
        "latsim_version": __version__,
        "scenario": cell.scenario.name,
        "scenario_sha256": cell.scenario.digest(),
        "seed": cell.seed,
        "success": outcome.success,
        "reason": outcome.reason,
        "onset_s": outcome.onset_s,
        "completion_s": outcome.completion_s,
        "end_s": outcome.end_s,
        "protective_stop": None if cell.plant.stop is None else cell.plant.stop.as_dict(),
        "render_camera": cell.render_camera,
        # the mass the F/T's gravity compensation uses: the metrics' inertia contact rule
        "payload_mass_kg": cell.scenario.ft.payload_mass_kg,
        **extra,
    }


WRENCH_TRACE_COLUMNS = ("t_receive", "fx", "fy", "fz", "tx", "ty", "tz", "saturated")
"""Columns of the ``wrench`` rows (capture time ``t``; docs/traces.md)."""


def _finish_trace(
    cell: Cell, times: FloatArray, wrench: FloatArray, saturated: BoolArray
) -> pd.DataFrame:
    """Add the gravity-compensated F/T samples (with their saturation flags) and the
    rendered frames; the union table."""
    latency = cell.scenario.streams.wrench_s
    if len(times):
        # t + latency in numpy: the same IEEE sums as in Python floats
        columns = [times.tolist(), (times + latency).tolist(), *wrench.T.tolist()]
        cell.trace.extend("wrench", WRENCH_TRACE_COLUMNS, [*columns, saturated.tolist()])
    sensors = cell.sensors
    frames = sorted(sensors.rendered_frames)
    if frames:
        captured = [sensors.frame_times[index] for index in frames]
        received = [t + sensors.camera_latency_s for t in captured]
        cell.trace.extend("frame", ("index", "t_receive"), [captured, frames, received])
    return cell.trace.to_frame()


def make_rollout_executor(scenario: Scenario, strategy: str) -> ExecutorBase:
    """The executor for *strategy* with the scenario's ``[execution]`` settings (those its
    :class:`~latsim.execution.StrategySpec` names), on 9-D pose targets."""
    execution = scenario.execution
    workspace = Workspace(
        np.array(execution.workspace_lower_m), np.array(execution.workspace_upper_m)
    )
    return strategy_spec(strategy).build(execution, workspace=workspace, project=project_pose9)


def run_rollout(
    scenario: Scenario,
    strategy: str,
    seed: int,
    policy: Policy,
    *,
    latency_ms: float | None = None,
    render_camera: bool = True,
    realtime: bool = False,
) -> RunResult:
    """One closed-loop rollout: *policy* under *strategy* at the scenario's inference latency
    (or *latency_ms*), from the fixed start pose, until seated or the timeout.

    :param realtime: run in wall time (:mod:`latsim.sim.realtime`): the same trace, paced
        at one simulated second per wall second; the result reports the pacing and the
        metadata records ``realtime_factor`` and ``late_cycles``.
    """
    if latency_ms is not None:
        scenario = scenario.with_latency_ms(latency_ms)
    executor = make_rollout_executor(scenario, strategy)
    device = ExecutorDevice(
        executor,
        policy,
        scenario.inference.model(),
        add_compute_time=scenario.inference.add_compute_time,
    )
    env = realtime_environment() if realtime else None
    monitor = None if env is None else RealtimeMonitor(env, scenario.controller.sample_rate_s)
    cell = Cell(scenario, seed, device, env=env, render_camera=render_camera, realtime=monitor)
    outcome = cell.run()
    report = None if monitor is None else monitor.report(outcome.end_s)
    table = _finish_trace(cell, *cell.wrench_table())
    extra: dict[str, Any] = {}
    if report is not None:
        extra = {"realtime_factor": report.factor, "late_cycles": report.late_cycles}
    metadata = _metadata(
        cell,
        "rollout",
        strategy=strategy,
        inference_latency_ms=scenario.inference.latency_ms,
        inferences=device.inferences,
        **extra,
    )
    return RunResult(outcome, table, metadata, report)


@dataclass(frozen=True, slots=True)
class DemoResult:
    """A recorded demonstration: its episode (for training) and its run (for metrics)."""

    episode: Episode
    run: RunResult


def demo_seed(scenario: Scenario, index: int) -> int:
    """Seed of demonstration *index* of *scenario*."""
    return scenario.experiment.demo_seed + index


def record_demo(scenario: Scenario, index: int) -> DemoResult:
    """Record demonstration *index*: the simulated operator teleoperates the cell."""
    seed = demo_seed(scenario, index)
    start = np.array(scenario.setup.start_tcp_m, dtype=np.float64)
    # the operator's own generator is one of the run's children, like every other draw
    operator_rng = spawn_generators(seed)["operator"]
    operator = SimulatedOperator(
        scenario.operator, scenario.task, tuple(start.tolist()), operator_rng
    )
    device = TeleopDevice(operator, start)
    # the demonstrations are recorded on the nominal cell: [drift] is for rollouts
    cell = Cell(scenario.without_drift(), seed, device)
    outcome = cell.run()
    wrench_t, wrench, saturated = cell.wrench_table()
    episode = _episode(cell, outcome, wrench_t, wrench)
    table = _finish_trace(cell, wrench_t, wrench, saturated)
    run = RunResult(
        outcome,
        table,
        _metadata(
            cell,
            "demo",
            strategy="demo",
            demo_index=index,
            demo_parameters_key=episode.extra["demo_parameters_key"],
            code_version=episode.extra["code_version"],
        ),
    )
    return DemoResult(episode, run)


def _episode(cell: Cell, outcome: RunOutcome, wrench_t: FloatArray, wrench: FloatArray) -> Episode:
    """The raw streams in the episode format; frames only where the 10 Hz grid uses them."""
    sensors = cell.sensors
    pose_t = np.array(sensors.pose_times)
    tcp = np.array(sensors.pose_values)
    pose7 = np.hstack([tcp, np.tile(TOOL_QUATERNION, (len(tcp), 1))])
    frame_t = np.array(sensors.frame_times)
    # The synchroniser takes, per grid time, the newest frame at or before it; frame 0 is
    # kept too so the grid starts where it would with every frame on disk.
    dt = cell.scenario.policy.dt_s
    start = max(pose_t[0], wrench_t[0], frame_t[0])
    grid = grid_times(start, min(pose_t[-1], wrench_t[-1]), dt)
    used = np.searchsorted(frame_t, grid + 1e-12, side="right") - 1
    indices = sorted({0, *used[used >= 0].tolist()})
    images = [sensors.frame_image(i) for i in indices]
    latency = cell.scenario.streams
    return Episode(
        vectors={
            "pose": VectorStream(pose_t, pose_t + latency.proprio_s, pose7, POSE7_COLUMNS),
            "wrench": VectorStream(wrench_t, wrench_t + latency.wrench_s, wrench, WRENCH_COLUMNS),
        },
        frames={
            "frames": FrameStream.from_images(
                frame_t[indices], frame_t[indices] + sensors.camera_latency_s, images, "raw"
            )
        },
        seed=cell.seed,
        success=outcome.success,
        extra={
            "onset_s": outcome.onset_s,
            "completion_s": outcome.completion_s,
            "scenario": cell.scenario.name,
            "scenario_sha256": cell.scenario.digest(),
            "demo_parameters_key": demo_parameters_key(cell.scenario),
            "code_version": code_version(),
        },
    )


def demo_name(index: int) -> str:
    """Directory name of demonstration *index* in a dataset."""
    return DEMO_NAME_FORMAT.format(index=index)


def record_demos(
    scenario: Scenario,
    out: str | os.PathLike[str],
    *,
    source: str | None = None,
    progress: Callable[[int, int, DemoResult | None], None] | None = None,
) -> list[Path]:
    """Record the scenario's demonstrations into the dataset *out* (created if missing).

    Demos already on disk are kept (a rerun resumes); each new one is written atomically as
    an episode, with its full trace beside it in ``traces/``. The dataset records the
    scenario's provenance (:func:`~latsim.sim.keys.dataset_provenance`).

    :param progress: called after each demo with (index, total, result or None if skipped).
    :raises DataError: *out* is a dataset of demos with other parameters (or of an older
        latsim); the message names both keys and the parameters that differ.
    """
    from latsim.data import create_dataset, list_episodes, write_episode

    directory = Path(out)
    create_dataset(
        directory,
        f"{scenario.name}-demos",
        source_scenario=source,
        extra={"scenario_sha256": scenario.digest(), **dataset_provenance(scenario)},
        exist_ok=True,
    )
    done = {p.name for p in list_episodes(directory)}
    total = scenario.experiment.demos
    paths = []
    for index in range(total):
        name = demo_name(index)
        trace = directory / "traces" / f"{name}.parquet"
        if name in done and trace.exists():
            paths.append(directory / "episodes" / name)
            if progress is not None:
                progress(index, total, None)
            continue
        result = record_demo(scenario, index)
        result.run.write(trace)
        if name not in done:
            paths.append(write_episode(directory, result.episode, name))
        if progress is not None:
            progress(index, total, result)
    return paths


def check_policy_matches(
    scenario: Scenario,
    metadata: Mapping[str, Any],
    policy_file: str | os.PathLike[str],
    *,
    allow_mismatch: bool = False,
) -> list[str]:
    """Check that a fitted policy was fitted on demos of *scenario*'s demo parameters.

    The policy's recorded ``demo_parameters_key`` must equal
    :func:`~latsim.sim.keys.demo_parameters_key` of *scenario*; a policy that records none
    (fitted by an older latsim, or on a dataset without provenance) does not match either.
    A differing code version alone is only a warning: the demo parameters match, and old
    policies stay usable across latsim releases.

    :param metadata: the policy's metadata (``KNNPolicy.metadata``).
    :param policy_file: the ``policy.json`` the metadata came from (named in messages).
    :param allow_mismatch: return a mismatch as a warning instead of raising.
    :returns: warning lines (empty when everything matches).
    :raises DataError: the keys differ (or the policy records none) and not
        *allow_mismatch*; one line naming *policy_file*, both keys, the scenario parameters
        that differ and ``--allow-mismatch``.
    """
    warnings: list[str] = []
    current = demo_parameters_key(scenario)
    recorded = metadata.get("demo_parameters_key")
    problem: str | None = None
    if not isinstance(recorded, str):
        problem = (
            f"{policy_file}: the policy records no demo_parameters_key (fitted by an older "
            f"latsim or on demos without provenance), so it cannot be matched to scenario "
            f"{scenario.name!r} (demo_parameters_key {current[:KEY_LENGTH]})"
        )
    elif recorded != current:
        params = metadata.get("demo_parameters")
        if isinstance(params, Mapping):
            changed = "; ".join(differences(params, demo_parameters(scenario), limit=8))
        else:
            changed = "the policy records no demo_parameters to compare"
        problem = (
            f"{policy_file}: the policy was fitted on demos with demo_parameters_key "
            f"{recorded[:KEY_LENGTH]}, scenario {scenario.name!r} has "
            f"{current[:KEY_LENGTH]} ({changed})"
        )
    if problem is not None:
        if not allow_mismatch:
            raise DataError(f"{problem}; pass --allow-mismatch to run anyway")
        warnings.append(f"{problem}; running anyway (--allow-mismatch)")
    fitted_by = metadata.get("code_version")
    if isinstance(fitted_by, str) and fitted_by != code_version():
        warnings.append(
            f"{policy_file}: the policy was fitted by latsim {fitted_by}, this is "
            f"{code_version()}; its demo parameters match, so it is used"
        )
    problems = metadata.get("provenance_problems")
    if isinstance(problems, list) and problems:
        warnings.append(
            f"{policy_file}: the policy was fitted with --allow-mismatch on a dataset that "
            f"did not match its provenance: {'; '.join(str(p) for p in problems)}"
        )
    return warnings
