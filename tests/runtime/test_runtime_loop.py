"""The sans-IO runtime driven by hand: a ManualClock, a fake plant and fake sensors, no SimPy.

The driver below is what any driver of the runtime does: an event list of command cycles
(every 12 ms) and chunk arrivals (a fixed latency after each request), in time order, an
arrival before a cycle at the same instant. Times are whole microseconds, so the expected
deliveries are integer arithmetic: pose feedback each cycle, received 8 ms later; the
wrench at 50 Hz, received 4 ms later; frames at 25 Hz, received 50 ms later.
"""

from __future__ import annotations

import heapq
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import partial

import numpy as np
import numpy.typing as npt
import pytest

from latsim.chunk import ActionChunk
from latsim.clock import ManualClock
from latsim.errors import ConfigError
from latsim.execution import BlockingExecutor, ExecutorBase, NaiveAsyncExecutor
from latsim.policy import Observation
from latsim.runtime import Cycle, InferenceRequest, InferenceResult, Runtime
from latsim.sensing import LazyFrame, StreamBuffer, encode_image_hog, encode_pose
from latsim.trace import TraceRecorder

CYCLE_US = 12_000
POSE_US, WRENCH_US, CAMERA_US = 8_000, 4_000, 50_000
WRENCH_PERIOD_US, FRAME_PERIOD_US = 20_000, 40_000
LATENCY_US = 107_000
COMPUTE_S = 0.003
TOOL = (0.0, 1.0, 0.0, 0.0)


def us(now: float) -> int:
    return round(now * 1e6)


def wrench_value(j: int) -> tuple[float, ...]:
    return (0.1 * j, -0.05 * j, 2.0, 0.0, 0.01 * j, 0.0)


def frame_image(j: int) -> npt.NDArray[np.uint8]:
    """A 24 x 32 frame with an edge that moves with the frame number (HOG sees it)."""
    image = np.zeros((24, 32), dtype=np.uint8)
    image[:, : 4 + j % 24] = 200
    image[j % 20 :, :] //= 2
    return image


class FakePlant:
    """Three axes, each moving half-way to its setpoint per 12 ms cycle."""

    def __init__(self) -> None:
        self.position = [0.0, 0.0, 0.3]
        self.setpoint: list[float] | None = None

    def step(self) -> None:
        if self.setpoint is not None:
            pairs = zip(self.position, self.setpoint, strict=True)
            self.position = [x + 0.5 * (r - x) for x, r in pairs]


@dataclass
class FakeSensors:
    """A MeasurementSource over the fake plant's feedback, a wrench and a camera."""

    poses: list[tuple[int, tuple[float, ...]]] = field(default_factory=list)
    sent: dict[str, int] = field(default_factory=lambda: {"pose": 0, "wrench": 0, "image": 0})
    rendered: list[int] = field(default_factory=list)
    calls: list[tuple[int, tuple[str, ...]]] = field(default_factory=list)

    def capture(self, t_us: int, position: Sequence[float]) -> None:
        self.poses.append((t_us, (*position, *TOOL)))

    def receive(self, now: float, buffers: Mapping[str, StreamBuffer]) -> None:
        now_us = us(now)
        self.calls.append((now_us, tuple(buffers)))
        for name, buffer in buffers.items():
            i = self.sent[name]
            if name == "pose":
                while i < len(self.poses) and self.poses[i][0] + POSE_US <= now_us:
                    t, value = self.poses[i]
                    buffer.append_sample(t / 1e6, (t + POSE_US) / 1e6, value)
                    i += 1
            elif name == "wrench":
                while i * WRENCH_PERIOD_US + WRENCH_US <= now_us:
                    t = i * WRENCH_PERIOD_US
                    buffer.append_sample(t / 1e6, (t + WRENCH_US) / 1e6, wrench_value(i))
                    i += 1
            else:
                while i * FRAME_PERIOD_US + CAMERA_US <= now_us:
                    t = i * FRAME_PERIOD_US
                    make = partial(self._render, i)
                    buffer.append(LazyFrame("image", t / 1e6, (t + CAMERA_US) / 1e6, make))
                    i += 1
            self.sent[name] = i

    def _render(self, j: int) -> npt.NDArray[np.uint8]:
        self.rendered.append(j)
        return frame_image(j)


class FakePolicy:
    """Actions a_i = (2 mm * i, 0, -1 mm * i, 0...) from the anchor; costs 3 ms on the clock."""

    obs_horizon = 1
    pred_horizon = 16
    dt = 0.1

    def __init__(self, clock: ManualClock) -> None:
        self.clock = clock
        self.seen: list[Observation] = []

    def predict(self, history: Sequence[Observation]) -> ActionChunk:
        (observation,) = history
        self.seen.append(observation)
        self.clock.advance(COMPUTE_S)
        steps = np.arange(1, self.pred_horizon + 1, dtype=np.float64)[:, None]
        actions = np.zeros((self.pred_horizon, 9))
        actions[:, :1] = 0.002 * steps
        actions[:, 2:3] = -0.001 * steps
        return ActionChunk(observation.t_obs, self.dt, observation.anchor, actions)


@dataclass
class Run:
    """Everything a hand-driven run saw, per cycle and per inference."""

    cycles: list[tuple[int, Cycle]] = field(default_factory=list)
    requests: list[tuple[int, str, InferenceRequest]] = field(default_factory=list)
    arrivals: list[tuple[int, InferenceRequest, InferenceResult]] = field(default_factory=list)


def drive(
    executor: ExecutorBase, cycles: int, *, defer: bool = False
) -> tuple[Run, FakeSensors, Runtime, TraceRecorder]:
    """A hand-driven run; *defer*: each cycle's observation is assembled after its
    command is applied (``defer_observation``), as the EGM runner does."""
    clock = ManualClock()
    plant, sensors, trace = FakePlant(), FakeSensors(), TraceRecorder()
    runtime = Runtime(executor, FakePolicy(clock), sensors, clock=clock, trace=trace)
    run = Run()
    # (time in us, 0 = arrival / 1 = cycle, sequence, payload)
    events: list[tuple[int, int, int, object]] = [(0, 1, 0, None)]
    sequence = 1

    def start(t_us: int, origin: str, request: InferenceRequest) -> None:
        nonlocal sequence
        run.requests.append((t_us, origin, request))
        result = runtime.infer(request)  # the fake policy moves the clock on by 3 ms
        heapq.heappush(events, (t_us + LATENCY_US, 0, sequence, (request, result)))
        sequence += 1

    end_us = cycles * CYCLE_US
    while events:
        t_us, kind, _, payload = heapq.heappop(events)
        if t_us >= end_us:
            break  # the run ends after its last cycle
        now = t_us / 1e6
        clock.set(max(now, clock.now()))
        if kind == 0:
            assert isinstance(payload, tuple)
            request, result = payload
            run.arrivals.append((t_us, request, result))
            following = runtime.on_chunk(request, result, now)
            if following is not None:
                start(t_us, "arrival", following)
            continue
        k = t_us // CYCLE_US
        sensors.capture(t_us, plant.position)
        cycle = runtime.on_cycle(now, defer_observation=defer)
        if cycle.command.target is not None:
            plant.setpoint = cycle.command.target[:3].tolist()
        if defer:
            assert cycle.inference is None
            cycle = Cycle(cycle.command, runtime.take_deferred_request())
            assert runtime.take_deferred_request() is None  # taken once
        run.cycles.append((t_us, cycle))
        if cycle.inference is not None:
            start(t_us, "cycle", cycle.inference)
        plant.step()
        if k + 1 < cycles:
            heapq.heappush(events, ((k + 1) * CYCLE_US, 1, sequence, None))
            sequence += 1
    return run, sensors, runtime, trace


def newest(period_us: int, latency_us: int, now_us: int) -> int:
    """Index of the newest sample of a periodic stream received by *now_us*."""
    return (now_us - latency_us) // period_us


def check_observation(request: InferenceRequest, sensors: FakeSensors) -> None:
    """The observation is the newest *received* pose, wrench and frame at the request."""
    t = us(request.t_request)
    pose_k = newest(CYCLE_US, POSE_US, t)
    wrench_j = newest(WRENCH_PERIOD_US, WRENCH_US, t)
    frame_j = newest(FRAME_PERIOD_US, CAMERA_US, t)
    observation = request.observation
    assert us(observation.t_obs) == pose_k * CYCLE_US
    captured_t, pose = sensors.poses[pose_k]
    assert captured_t == pose_k * CYCLE_US
    np.testing.assert_array_equal(observation.anchor, encode_pose(np.array(pose)))
    np.testing.assert_array_equal(observation.vector[:9], observation.anchor)
    np.testing.assert_array_equal(observation.vector[9:15], wrench_value(wrench_j))
    np.testing.assert_array_equal(observation.vector[15:], encode_image_hog(frame_image(frame_j)))
    assert us(request.capture_times["wrench"]) == wrench_j * WRENCH_PERIOD_US
    assert us(request.capture_times["image"]) == frame_j * FRAME_PERIOD_US


def test_naive_async_cycle_by_cycle() -> None:
    run, sensors, runtime, trace = drive(NaiveAsyncExecutor(), 400)
    assert len(run.cycles) == 400
    # The first request waits for every stream: the first frame (t = 0) is received at
    # 50 ms, so the first cycle that can infer is the one at 60 ms. From then on NAE infers
    # back to back: each request is made as the previous chunk arrives.
    first_t, first_origin, _ = run.requests[0]
    assert (first_t, first_origin) == (5 * CYCLE_US, "cycle")
    assert [t for t, _, _ in run.requests] == [
        5 * CYCLE_US + n * LATENCY_US for n in range(len(run.requests))
    ]
    assert all(origin == "arrival" for _, origin, _ in run.requests[1:])
    assert len(run.requests) == 1 + (400 * CYCLE_US - CYCLE_US - 5 * CYCLE_US) // LATENCY_US
    for _, _, request in run.requests:
        check_observation(request, sensors)
    # Until all streams had delivered, only the empty ones were asked for.
    everything = ("pose", "wrench", "image")
    assert sensors.calls[:5] == [
        (0, everything),  # nothing has arrived at t = 0
        (CYCLE_US, everything),
        (2 * CYCLE_US, ("image",)),  # pose and wrench are in, the first frame is not
        (3 * CYCLE_US, ("image",)),
        (4 * CYCLE_US, ("image",)),
    ]
    assert sensors.calls[5] == (5 * CYCLE_US, ("image",))  # the frame is in: ready
    assert sensors.calls[6] == (5 * CYCLE_US, everything)  # the observation
    # Commands, cycle by cycle: nothing before the first chunk; then the newest chunk's
    # targets one per cycle, a_1 first.
    arrivals = iter(run.arrivals)
    pending = next(arrivals)
    chunk: ActionChunk | None = None
    index = 0
    for t_us, cycle in run.cycles:
        request_here = cycle.inference is not None
        assert request_here == (t_us == 5 * CYCLE_US)
        while pending is not None and pending[0] <= t_us:
            chunk, index = pending[2].chunk, 0
            pending = next(arrivals, None)
        command = cycle.command
        assert command.issued_at == t_us / 1e6
        if chunk is None:
            assert (command.target, command.hold, command.reason) == (None, True, "no-chunk")
            continue
        assert (command.hold, command.reason) == (False, "new")
        np.testing.assert_array_equal(command.target, chunk.targets[index])
        index += 1
    # Only the frames the observations used were rendered, each once.
    used = [newest(FRAME_PERIOD_US, CAMERA_US, us(r.t_request)) for _, _, r in run.requests]
    assert sensors.rendered == sorted(set(used))
    # The trace: one command row per cycle, one inference and one chunk row per arrival.
    commands = trace.frame("command")
    assert len(commands) == 400
    assert commands["reason"].iloc[0] == "no-chunk"
    assert commands["in_flight"].iloc[5:].all()
    assert not commands["in_flight"].iloc[:5].any()
    inference = trace.frame("inference")
    assert len(inference) == len(run.arrivals) == runtime.inferences
    np.testing.assert_allclose(inference["latency_s"], LATENCY_US / 1e6, rtol=0, atol=1e-12)
    assert inference["compute_s"].isna().all()  # recorded only when asked
    assert all(result.compute_s == pytest.approx(COMPUTE_S) for _, _, result in run.arrivals)


def test_blocking_cycle_by_cycle() -> None:
    n_exec, cycles = 3, 300
    run, sensors, runtime, trace = drive(BlockingExecutor(n_exec=n_exec), cycles)
    # BE asks at a cycle: first when every stream has delivered, then at the first cycle
    # at or after t_arrival + n_exec * dt; never while its inference is in flight.
    expected: list[int] = [5 * CYCLE_US]
    while True:
        arrival = expected[-1] + LATENCY_US
        following = -(-(arrival + n_exec * 100_000) // CYCLE_US) * CYCLE_US
        if following >= cycles * CYCLE_US:
            break
        expected.append(following)
    assert [(t, origin) for t, origin, _ in run.requests] == [(t, "cycle") for t in expected]
    for _, _, request in run.requests:
        check_observation(request, sensors)
    chunks = {us(request.t_request): result.chunk for _, request, result in run.arrivals}
    for t_us, cycle in run.cycles:
        assert (cycle.inference is not None) == (t_us in expected)
        command = cycle.command
        flying = [r for r in expected if r <= t_us < r + LATENCY_US]
        done = [r for r in expected if r + LATENCY_US <= t_us]
        if flying:
            assert (command.hold, command.reason) == (True, "inference-in-flight")
        elif not done:
            assert (command.target, command.reason) == (None, "no-chunk")
        else:
            # points stamped t_arrival + (i - 1) dt, i <= n_exec, sampled at now
            arrival = done[-1] + LATENCY_US
            targets = chunks[done[-1]].targets
            s = min((t_us - arrival) / 100_000, n_exec - 1)
            expected_target = targets[0] + s * (targets[1] - targets[0])
            np.testing.assert_allclose(command.target, expected_target, rtol=0, atol=1e-12)
            assert command.reason in {"new", "buffer-end"}
    assert len(run.requests) == len(expected) >= 8
    assert trace.count("inference") == runtime.inferences == len(run.arrivals)


def test_a_chunk_after_the_run_ended_is_recorded_not_executed() -> None:
    clock = ManualClock()
    sensors, trace = FakeSensors(), TraceRecorder()
    executor = NaiveAsyncExecutor()
    runtime = Runtime(executor, FakePolicy(clock), sensors, clock=clock, trace=trace)
    request = None
    for k in range(6):
        sensors.capture(k * CYCLE_US, (0.0, 0.0, 0.3))
        request = runtime.on_cycle(k * CYCLE_US / 1e6).inference or request
    assert request is not None
    result = runtime.infer(request)
    assert runtime.on_chunk(request, result, 0.2, execute=False) is None
    assert executor.chunks_accepted == 0
    assert trace.count("chunk") == 1
    assert runtime.inferences == 1


def test_an_arrival_at_the_request_instant_is_not_re_requested() -> None:
    clock = ManualClock()
    sensors, trace = FakeSensors(), TraceRecorder()
    runtime = Runtime(NaiveAsyncExecutor(), FakePolicy(clock), sensors, clock=clock, trace=trace)
    for k in range(5):
        sensors.capture(k * CYCLE_US, (0.0, 0.0, 0.3))
        assert runtime.on_cycle(k * CYCLE_US / 1e6).inference is None
    sensors.capture(5 * CYCLE_US, (0.0, 0.0, 0.3))
    request = runtime.on_cycle(0.06).inference
    assert request is not None
    # zero latency: nothing has changed, so the same inference again would never end
    assert runtime.on_chunk(request, runtime.infer(request), 0.06) is None
    # the next cycle asks again
    sensors.capture(6 * CYCLE_US, (0.0, 0.0, 0.3))
    assert runtime.on_cycle(0.072).inference is not None


def test_a_blank_modality_is_zeros_and_needs_no_stream() -> None:
    clock = ManualClock()
    sensors, trace = FakeSensors(), TraceRecorder()
    runtime = Runtime(
        NaiveAsyncExecutor(), FakePolicy(clock), sensors, clock=clock, trace=trace, blank=("image",)
    )
    assert set(runtime.buffers) == {"pose", "wrench"}
    sensors.capture(0, (0.0, 0.0, 0.3))
    assert runtime.on_cycle(0.0).inference is None
    sensors.capture(CYCLE_US, (0.0, 0.0, 0.3))
    request = runtime.on_cycle(0.012).inference  # no frame to wait for
    assert request is not None
    assert not request.observation.vector[15:].any()
    assert "image" not in request.capture_times
    runtime.on_chunk(request, runtime.infer(request), 0.119)
    assert np.isnan(trace.frame("inference")["t_frame"].iloc[0])
    with pytest.raises(ConfigError, match="blank modalities"):
        Runtime(
            NaiveAsyncExecutor(),
            FakePolicy(clock),
            sensors,
            clock=clock,
            trace=trace,
            blank=("camera",),
        )


class FeedbackRecorder(NaiveAsyncExecutor):
    """NAE that wants feedback and records every pose measurement forwarded to it."""

    wants_feedback = True

    def __init__(self) -> None:
        super().__init__()
        self.feedback: list[tuple[float, tuple[float, ...], float]] = []

    def _feedback(self, t_capture: float, pose: npt.NDArray[np.float64], now: float) -> None:
        self.feedback.append((t_capture, tuple(pose.tolist()), now))


def test_an_executor_that_wants_feedback_gets_every_pose_once_in_order() -> None:
    """Issue 13: each pose measurement received by a cycle reaches the executor once, in
    capture order, before that cycle's command; the values are the pose stream's."""
    executor = FeedbackRecorder()
    run, sensors, _, _ = drive(executor, 40)
    times = [t for t, _, _ in executor.feedback]
    assert times == sorted(set(times))
    last_cycle_us = run.cycles[-1][0]
    received = [(t, v) for t, v in sensors.poses if t + POSE_US <= last_cycle_us]
    assert [(us(t), v) for t, v, _ in executor.feedback] == received
    for t, _, now in executor.feedback:
        assert us(now) - us(t) >= POSE_US  # delivered only once received
    # the pose is received at every cycle, not only when an observation is assembled
    pose_calls = [t for t, names in sensors.calls if names == ("pose",)]
    assert len(pose_calls) == len(run.cycles)


def test_the_paper_strategies_get_no_feedback_and_no_extra_sensor_reads() -> None:
    run, sensors, _, _ = drive(NaiveAsyncExecutor(), 40)
    assert not NaiveAsyncExecutor.wants_feedback
    assert all(names != ("pose",) for _, names in sensors.calls)
    assert run.cycles


def test_an_executor_that_wants_feedback_without_a_pose_stream_is_refused_at_construction() -> None:
    clock = ManualClock()
    with pytest.raises(ConfigError, match="needs robot feedback, but the layout has no 'pose'"):
        Runtime(
            FeedbackRecorder(),
            FakePolicy(clock),
            FakeSensors(),
            clock=clock,
            trace=TraceRecorder(),
            blank=("pose",),
        )


@pytest.mark.parametrize(
    "make", [NaiveAsyncExecutor, lambda: BlockingExecutor(n_exec=4)], ids=["nae", "be"]
)
def test_a_deferred_observation_is_the_request_the_cycle_would_have_returned(
    make: object,
) -> None:
    # the EGM runner sends the command first and assembles the observation after
    cycles = 200
    now_run, _, _, now_trace = drive(make(), cycles)  # type: ignore[operator]
    later_run, _, _, later_trace = drive(make(), cycles, defer=True)  # type: ignore[operator]
    assert len(now_run.requests) == len(later_run.requests) > 2
    for (t1, o1, r1), (t2, o2, r2) in zip(now_run.requests, later_run.requests, strict=True):
        assert (t1, o1, r1.t_request) == (t2, o2, r2.t_request)
        assert r1.observation.t_obs == r2.observation.t_obs
        np.testing.assert_array_equal(r1.observation.vector, r2.observation.vector)
        np.testing.assert_array_equal(r1.observation.anchor, r2.observation.anchor)
        assert dict(r1.capture_times) == dict(r2.capture_times)
    pd_testing = pytest.importorskip("pandas.testing")
    pd_testing.assert_frame_equal(now_trace.to_frame(), later_trace.to_frame(), check_exact=True)
