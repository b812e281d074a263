"""Closed-loop policy execution in the simulated cell: the runtime plus simulated inference.

:class:`ExecutorDevice` answers EGM with a :class:`~latsim.runtime.Runtime` (observation,
executor, trace) and turns every inference request into two SimPy events (its start, at
once, and its chunk's arrival; callbacks, :mod:`latsim.sim.events`): the policy really
runs on the observation at its start, and its chunk arrives after a latency drawn from the
scenario's latency model (plus, optionally, the measured compute time), rounded up to the
next tick.
"""

from __future__ import annotations

from latsim.chunk import FloatArray
from latsim.clock import Clock, WallClock
from latsim.execution import ExecutorBase
from latsim.policy import Policy
from latsim.runtime import InferenceRequest, InferenceResult, Runtime
from latsim.sim.devices import CellPort, RobotView
from latsim.sim.events import call_later, call_now
from latsim.sim.latency import LatencyModel
from latsim.ticks import ceil_ticks


class ExecutorDevice:
    """Closed-loop policy execution: an executor, the policy and the simulated inference.

    :param executor: BE, NAE, LAE or any :class:`latsim.execution.ExecutorBase`.
    :param policy: runs for real on every observation.
    :param latency: simulated inference latency model.
    :param add_compute_time: add the measured compute time of the policy to the latency.
    :param clock: times the policy (default :class:`~latsim.clock.WallClock`: real time).
    """

    def __init__(
        self,
        executor: ExecutorBase,
        policy: Policy,
        latency: LatencyModel,
        *,
        add_compute_time: bool = False,
        clock: Clock | None = None,
    ) -> None:
        self.executor = executor
        self.policy = policy
        self.latency = latency
        self.add_compute_time = add_compute_time
        self._clock = WallClock() if clock is None else clock
        self._port: CellPort | None = None
        self._runtime: Runtime | None = None

    @property
    def finished(self) -> bool:
        return False

    @property
    def runtime(self) -> Runtime:
        """The run loop (exists once the device is attached to a cell)."""
        if self._runtime is None:
            raise RuntimeError("ExecutorDevice.runtime: the device is not attached to a cell")
        return self._runtime

    @property
    def inferences(self) -> int:
        """Chunks that have arrived so far."""
        return 0 if self._runtime is None else self._runtime.inferences

    def attach(self, port: CellPort) -> None:
        self._port = port
        self._runtime = Runtime(
            self.executor,
            self.policy,
            port.sensors,
            clock=self._clock,
            trace=port.trace,
            blank=() if port.camera else ("image",),
        )

    def on_cycle(self, now: float, view: RobotView) -> FloatArray | None:
        runtime = self._runtime
        assert runtime is not None, "ExecutorDevice.on_cycle before attach"
        cycle = runtime.on_cycle(now)
        if cycle.inference is not None:
            self._start(cycle.inference)
        target = cycle.command.target
        return None if target is None else target[:3]

    def _start(self, request: InferenceRequest) -> None:
        # where a process per inference would start (its URGENT Initialize, at now)
        assert self._port is not None
        call_now(self._port.env, lambda _: self._infer(request))

    def _infer(self, request: InferenceRequest) -> None:
        """Run the policy now; its chunk arrives after the drawn latency."""
        port, runtime = self._port, self.runtime
        assert port is not None
        result = runtime.infer(request)
        latency = self.latency.sample(port.rng)
        if self.add_compute_time:
            latency += result.compute_s
        env = port.env
        start_tick = int(env.now)
        finish = ceil_ticks(request.t_request + latency, what="inference finish")
        delay = max(finish - start_tick, 0)
        call_later(env, delay, lambda _: self._arrive(request, result, latency))

    def _arrive(self, request: InferenceRequest, result: InferenceResult, latency: float) -> None:
        port, runtime = self._port, self.runtime
        assert port is not None
        following = runtime.on_chunk(
            request,
            result,
            port.clock.now(),
            latency_s=latency,
            compute_s=result.compute_s if self.add_compute_time else None,
            execute=not port.finished(),
        )
        if following is not None:
            self._start(following)


__all__ = ["ExecutorDevice"]
