"""The runtime's observations: assemble_observation's, bit for bit, and refused as before."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pytest

from latsim.chunk import ActionChunk
from latsim.clock import ManualClock
from latsim.errors import DataError
from latsim.execution import NaiveAsyncExecutor
from latsim.policy import Observation
from latsim.runtime import InferenceRequest, Runtime
from latsim.sensing import PAPER_LAYOUT, StreamBuffer, assemble_observation
from latsim.trace import TraceRecorder


class Sensors:
    """Poses every 12 ms and wrenches every 20 ms, each received 4 ms after capture."""

    def __init__(self, quaternion: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0)) -> None:
        self.quaternion = quaternion
        self.sent = {"pose": 0, "wrench": 0}

    def receive(self, now: float, buffers: Mapping[str, StreamBuffer]) -> None:
        for name, buffer in buffers.items():
            period = 0.012 if name == "pose" else 0.02
            while (self.sent[name] * period) + 0.004 <= now + 1e-12:
                k = self.sent[name]
                t = k * period
                if name == "pose":
                    value = (0.001 * k, -0.002 * k, 0.3, *self.quaternion)
                else:
                    value = (0.1 * k, 0.0, -0.3 * k, 0.01, 0.0, 0.02 * k)
                buffer.append_sample(t, t + 0.004, value)
                self.sent[name] += 1


class Policy:
    obs_horizon, pred_horizon, dt = 1, 4, 0.1

    def predict(self, history: Sequence[Observation]) -> ActionChunk:
        (observation,) = history
        actions = np.zeros((self.pred_horizon, 9))
        return ActionChunk(observation.t_obs, self.dt, observation.anchor, actions)


def _runtime(sensors: Sensors) -> Runtime:
    return Runtime(
        NaiveAsyncExecutor(),
        Policy(),
        sensors,
        clock=ManualClock(),
        trace=TraceRecorder(),
        blank=("image",),
    )


def test_every_request_observes_what_assemble_observation_assembles() -> None:
    runtime = _runtime(Sensors(quaternion=(0.5, 0.5, -0.5, 0.5)))
    requests = 0
    pending = None  # (arrival, request, result): the chunk arrives 50 ms after its request

    def start(request: InferenceRequest | None, now: float) -> None:
        nonlocal pending, requests
        if request is None:
            return
        requests += 1
        expected = assemble_observation(
            now, runtime.buffers, PAPER_LAYOUT, fixed={"image": np.zeros(600)}
        )
        observation = request.observation
        assert isinstance(observation, Observation)
        assert observation.vector.tobytes() == expected.vector.tobytes()
        assert observation.anchor.tobytes() == expected.anchor.tobytes()
        assert observation.t_obs == expected.t_obs
        assert dict(request.capture_times) == dict(expected.capture_times)
        assert not observation.vector.flags.writeable
        assert not observation.anchor.flags.writeable
        pending = (now + 0.05, request, runtime.infer(request))

    for k in range(60):
        now = 0.012 * k
        if pending is not None and pending[0] <= now:
            arrival, request, result = pending
            pending = None
            start(runtime.on_chunk(request, result, arrival), arrival)
        start(runtime.on_cycle(now).inference, now)
    assert requests > 5


def test_a_pose_that_is_not_a_rotation_is_refused_as_encode_pose_refuses_it() -> None:
    runtime = _runtime(Sensors(quaternion=(1.0, 1.0, 0.0, 0.0)))
    runtime.on_cycle(0.0)  # nothing received yet: no observation
    with pytest.raises(DataError, match=r"quaternion .* must have unit norm"):
        runtime.on_cycle(0.024)
