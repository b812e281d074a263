"""The scenario: every parameter of the simulated cell and of the experiment, from TOML.

A scenario file (``scenarios/*.toml``) holds one table per section below; every key has its
unit and source in a comment there. :func:`load` validates the file strictly (unknown keys,
wrong types and out-of-range values are errors naming the file, the key and what is
allowed); omitted keys take the defaults documented here.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

from latsim.config import content_hash, load_scenario, param, section
from latsim.errors import ConfigError
from latsim.plant.camera import CameraParams
from latsim.plant.contact import ContactParams, TaskGeometry
from latsim.plant.controller import ControllerParams
from latsim.plant.ft_sensor import FTSensorParams
from latsim.sim.latency import (
    EmpiricalLatency,
    FixedLatency,
    LatencyModel,
    LognormalLatency,
    NormalLatency,
    SpikeLatency,
)
from latsim.sim.operator import OperatorParams

LatencyKind = Literal["fixed", "normal", "lognormal", "empirical"]


@dataclass(frozen=True, slots=True, kw_only=True)
class StreamLatencies:
    """Observation latencies of the low-bandwidth streams (camera latency is in ``camera``).

    Measurements are stamped with their capture time (receive time minus the calibrated
    latency, paper "Sensor integration"); these delays decide when a measurement becomes
    available to the workstation.
    """

    proprio_s: float = param(
        0.008, unit="s", minimum=0.0, maximum=1.0, doc="EGM feedback -> PLC -> ROS 2 -> workstation"
    )
    wrench_s: float = param(
        0.004, unit="s", minimum=0.0, maximum=1.0, doc="Net F/T -> PLC -> ROS 2 -> workstation"
    )


@dataclass(frozen=True, slots=True, kw_only=True)
class SetupParams:
    """Where the robot starts and how the tool is mounted (task frame, metres)."""

    start_tcp_m: tuple[float, float, float] = param(
        (-0.15, 0.0, 0.25), unit="m", doc="TCP (stud tip) at the start, fixed"
    )
    camera_offset_m: tuple[float, float, float] = param(
        (-0.10, 0.0, 0.30), unit="m", doc="eye-in-hand camera position relative to the TCP"
    )
    camera_look_at_m: tuple[float, float, float] = param(
        (0.05, 0.0, 0.0), unit="m", doc="point (relative to the TCP) the camera looks at"
    )
    seat_dwell_s: float = param(
        0.2,
        unit="s",
        minimum=0.0,
        maximum=5.0,
        doc="the stud must stay seated this long to count as done",
    )
    timeout_s: float = param(
        40.0, unit="s", exclusive_minimum=0.0, doc="a run not seated by then is a failure"
    )


@dataclass(frozen=True, slots=True, kw_only=True)
class InferenceParams:
    """Simulated inference latency (paper "Experimental conditions": fixed 100/300/500 ms)."""

    kind: LatencyKind = param("fixed", doc="latency distribution")
    latency_ms: float = param(
        300.0,
        unit="ms",
        minimum=0.0,
        maximum=10_000.0,
        doc="fixed value, normal mean, lognormal median",
    )
    std_ms: float = param(0.0, unit="ms", minimum=0.0, doc="normal: standard deviation")
    sigma: float = param(0.0, minimum=0.0, maximum=3.0, doc="lognormal: sigma of log latency")
    samples_ms: tuple[float, ...] = param((), unit="ms", doc="empirical: measured latencies")
    spike_probability: float = param(
        0.0, minimum=0.0, maximum=1.0, doc="chance per inference of an extra spike"
    )
    spike_ms: float = param(0.0, unit="ms", minimum=0.0, doc="extra latency of a spike")
    add_compute_time: bool = param(
        False, doc="add the policy's measured compute time (breaks bit-identical traces)"
    )

    def model(self) -> LatencyModel:
        """The latency model these parameters describe (seconds)."""
        base: LatencyModel
        value = self.latency_ms / 1000.0
        if self.kind == "fixed":
            base = FixedLatency(value)
        elif self.kind == "normal":
            base = NormalLatency(value, self.std_ms / 1000.0)
        elif self.kind == "lognormal":
            base = LognormalLatency(value, self.sigma)
        else:
            if not self.samples_ms:
                raise ConfigError("inference.samples_ms must list latencies for kind 'empirical'")
            base = EmpiricalLatency(tuple(s / 1000.0 for s in self.samples_ms))
        if self.spike_probability > 0.0:
            return SpikeLatency(base, self.spike_probability, FixedLatency(self.spike_ms / 1000))
        return base


@dataclass(frozen=True, slots=True, kw_only=True)
class ExecutionParams:
    """The executors' parameters (paper "Latency-aware execution", "Baseline strategies")."""

    execution_latency_s: float = param(
        0.225,
        unit="s",
        minimum=0.0,
        maximum=2.0,
        doc="LAE's delta: the calibrated execution latency",
    )
    n_exec: int = param(8, minimum=1, maximum=64, doc="BE: actions executed per chunk")
    workspace_lower_m: tuple[float, float, float] = param((-0.40, -0.20, -0.03), unit="m")
    workspace_upper_m: tuple[float, float, float] = param((0.20, 0.20, 0.50), unit="m")


@dataclass(frozen=True, slots=True, kw_only=True)
class PolicyParams:
    """The policy fitted on the demos (paper "Policy instantiation")."""

    k: int = param(5, minimum=1, maximum=100)
    horizon: int = param(16, minimum=1, maximum=256, doc="Tp")
    dt_s: float = param(0.1, unit="s", exclusive_minimum=0.0, doc="10 Hz grid")


@dataclass(frozen=True, slots=True, kw_only=True)
class ExperimentParams:
    """The sweep: strategies x latencies x seeds, and the demonstrations."""

    demos: int = param(20, minimum=1, maximum=1000)
    demo_seed: int = param(1000, minimum=0, doc="demo i uses seed demo_seed + i")
    strategies: tuple[str, ...] = param(("be", "nae", "lae"))
    latencies_ms: tuple[float, ...] = param((100.0, 300.0, 500.0), unit="ms")
    rollouts: int = param(20, minimum=1, maximum=10_000, doc="seeds 0..rollouts-1 per cell")

    def __post_init__(self) -> None:
        from latsim.execution import STRATEGIES

        unknown = [s for s in self.strategies if s not in STRATEGIES]
        if unknown or not self.strategies:
            raise ConfigError(
                f"experiment.strategies must be a non-empty list of {sorted(STRATEGIES)}, "
                f"got {list(self.strategies)}"
            )
        if not self.latencies_ms or any(v < 0 for v in self.latencies_ms):
            raise ConfigError(
                f"experiment.latencies_ms must be a non-empty list of values >= 0 ms, "
                f"got {list(self.latencies_ms)}"
            )


@dataclass(frozen=True, slots=True, kw_only=True)
class Scenario:
    """One simulated cell and experiment."""

    name: str = param("unnamed")
    description: str = param("")
    controller: ControllerParams = section(ControllerParams)
    task: TaskGeometry = section(TaskGeometry)
    contact: ContactParams = section(ContactParams)
    ft: FTSensorParams = param(doc="F/T sensor; payload mass and centre of mass are required")
    camera: CameraParams = section(CameraParams)
    streams: StreamLatencies = section(StreamLatencies)
    setup: SetupParams = section(SetupParams)
    operator: OperatorParams = section(OperatorParams)
    inference: InferenceParams = section(InferenceParams)
    execution: ExecutionParams = section(ExecutionParams)
    policy: PolicyParams = section(PolicyParams)
    experiment: ExperimentParams = section(ExperimentParams)

    def with_latency_ms(self, latency_ms: float) -> Scenario:
        """The same scenario at another inference latency (fixed value, mean or median)."""
        return replace(self, inference=replace(self.inference, latency_ms=float(latency_ms)))

    def digest(self) -> str:
        """Content hash: equal for equal parameters, whatever the file's layout."""
        return content_hash(self)


def load(path: str | os.PathLike[str]) -> Scenario:
    """Load and validate a scenario file."""
    return load_scenario(Path(path), Scenario)
