"""The workstation's side of the simulated sensors: the runtime's measurement source.

Every measurement reaches the workstation its stream's observation latency after capture
and is stamped with its capture time (paper, "Sensor integration"):

- pose: the EGM feedback of every cycle (captured by the cell's EGM loop), received
  ``streams.proprio_s`` later, as ``(x, y, z, qw, qx, qy, qz)`` with the constant tool
  orientation;
- wrench: the F/T sensor's 60 Hz samples, read from the plant in one batch whenever the
  runtime asks (never advancing the plant past ``now``), received ``streams.wrench_s``
  later, gravity-compensated with the plant's constant payload wrench. A sample needs the
  load of the cycle containing it, so one captured in the cycle still running at ``now``
  is read at the next call; it can be visible by ``now`` only if the wrench latency is
  shorter than one controller cycle (4 ms; the paper's cell has exactly 4 ms), and then it
  arrives up to a cycle late;
- image: the camera frames filmed by the cell's frame process (60 Hz), received
  ``camera.latency_s`` later, as :class:`~latsim.sensing.LazyFrame` objects: a frame is
  rendered only if an observation uses it.

A delivery time within 1e-12 s after ``now`` counts as received (float error of capture
plus latency), and a frame within 1e-9 frame periods.
"""

from __future__ import annotations

import math
import operator
from collections import deque
from collections.abc import Mapping
from functools import partial
from itertools import repeat

import numpy as np
import numpy.typing as npt

from latsim.chunk import FloatArray
from latsim.errors import ConfigError
from latsim.plant import TOOL_QUATERNION, CameraShot, Plant
from latsim.plant.camera import UInt8Array
from latsim.sensing import LazyFrame, StreamBuffer
from latsim.ticks import TICKS_PER_SECOND

Vec3 = tuple[float, float, float]
BoolArray = npt.NDArray[np.bool_]

_RECEIVED_TOLERANCE_S = 1e-12


class SimulatedSensors:
    """The delayed measurement streams of one simulated run.

    :param plant: the plant the F/T samples and frames come from.
    :param proprio_s: pose stream latency (s).
    :param wrench_s: wrench stream latency (s).
    :param camera_latency_s: camera latency (s).
    :param camera: whether there is a frame stream.
    """

    def __init__(
        self,
        plant: Plant,
        proprio_s: float,
        wrench_s: float,
        camera_latency_s: float,
        *,
        camera: bool,
    ) -> None:
        self._plant = plant
        self.proprio_s = proprio_s
        self.wrench_s = wrench_s
        self.camera_latency_s = camera_latency_s
        self.camera = camera
        self.pose_times: list[float] = []
        """Capture times of every EGM feedback so far (s)."""
        self.pose_values: list[Vec3] = []
        """The TCP position of every EGM feedback so far (m)."""
        self._poses_sent = 0
        self._wrench_pending: deque[tuple[float, float, tuple[float, ...]]] = deque()
        self._ft_read_until = -math.inf
        self.frame_ticks: list[int] = []
        """Capture tick of every frame so far, by frame index."""
        self.frame_times: list[float] = []
        """Capture time of every frame so far (s), by frame index."""
        # what each frame is filmed from, as plain tuples: the CameraShot (a camera pose, a
        # 4x4 array) is built only for the frames rendered (about one in six, at 10 Hz)
        self._frame_tcp: list[Vec3] = []
        self._frame_stud: list[Vec3] = []
        self._frames_sent = 0
        self._frame_s = plant.frame_ticks / TICKS_PER_SECOND
        self._gravity: tuple[float, ...] = tuple(plant.gravity_in_sensor.tolist())
        self._rendered: dict[int, None] = {}

    # -- capture (called by the cell's processes) ---------------------------------------

    def capture_pose(self, t: float, tcp: Vec3) -> None:
        """The EGM feedback of the cycle at *t*."""
        self.pose_times.append(t)
        self.pose_values.append(tcp)

    def capture_frame(self, tick: int) -> None:
        """A camera frame instant: note what the frame is filmed from."""
        tcp, stud = self._plant.film(tick)
        self.frame_ticks.append(tick)
        self.frame_times.append(tick / TICKS_PER_SECOND)
        self._frame_tcp.append(tcp)
        self._frame_stud.append(stud)

    def shot(self, index: int) -> CameraShot:
        """What frame *index* was filmed from."""
        return self._plant.shot(
            self.frame_ticks[index], self._frame_tcp[index], self._frame_stud[index]
        )

    @property
    def shots(self) -> list[CameraShot]:
        """What every frame so far was filmed from, by frame index (built when asked)."""
        return [self.shot(index) for index in range(len(self.frame_ticks))]

    # -- the runtime's port ------------------------------------------------------------

    def receive(self, now: float, buffers: Mapping[str, StreamBuffer]) -> None:
        """Append to each buffer what its stream has delivered by *now* (see the module)."""
        for name, buffer in buffers.items():
            if name == "pose":
                self._receive_poses(now, buffer)
            elif name == "wrench":
                self._receive_wrenches(now, buffer)
            elif name == "image" and self.camera:
                self._receive_frames(now, buffer)
            else:
                streams = ["pose", "wrench", *(["image"] if self.camera else [])]
                raise ConfigError(f"the simulated cell has streams {streams}, not {name!r}")

    def _receive_poses(self, now: float, buffer: StreamBuffer) -> None:
        times, latency = self.pose_times, self.proprio_s
        first = last = self._poses_sent
        limit, count = now + _RECEIVED_TOLERANCE_S, len(times)
        while last < count and times[last] + latency <= limit:
            last += 1
        if last > first:
            captured = times[first:last]
            # map over builtins, not comprehensions: the same sums and tuples, fewer steps
            received = list(map(operator.add, captured, repeat(latency)))
            rows = list(map(operator.add, self.pose_values[first:last], repeat(TOOL_QUATERNION)))
            buffer.extend(captured, received, rows)
            self._poses_sent = last

    def _receive_wrenches(self, now: float, buffer: StreamBuffer) -> None:
        samples = self._plant.read_ft(now, self._ft_read_until)
        pending = self._wrench_pending
        if samples:
            latency = self.wrench_s
            # plain float subtraction: the same IEEE numbers as numpy's, fewer calls
            g0, g1, g2, g3, g4, g5 = self._gravity
            for sample in samples:
                t, w = sample.t_capture, sample.wrench
                compensated = (w[0] - g0, w[1] - g1, w[2] - g2, w[3] - g3, w[4] - g4, w[5] - g5)
                pending.append((t + latency, t, compensated))
            self._ft_read_until = samples[-1].t_capture
        limit = now + _RECEIVED_TOLERANCE_S
        count = 0
        for delivery, _, _ in pending:
            if not delivery <= limit:
                break
            count += 1
        if count:
            received = [pending.popleft() for _ in range(count)]
            t_receive, t_capture, wrenches = (
                list(column) for column in zip(*received, strict=True)
            )
            buffer.extend(t_capture, t_receive, wrenches)

    def latest_frame_index(self, now: float) -> int | None:
        """The newest frame received by *now* (captured at or before now - camera latency)."""
        t_capture = now - self.camera_latency_s
        if t_capture < 0:
            return None
        index = min(math.floor(t_capture / self._frame_s + 1e-9), len(self.frame_ticks) - 1)
        return index if index >= 0 else None

    def _receive_frames(self, now: float, buffer: StreamBuffer) -> None:
        index = self.latest_frame_index(now)
        if index is None:
            return
        latency = self.camera_latency_s
        times = self.frame_times
        for i in range(self._frames_sent, index + 1):
            t = times[i]
            buffer.append(LazyFrame("image", t, t + latency, partial(self._render, i)))
        self._frames_sent = max(self._frames_sent, index + 1)

    def _render(self, index: int) -> UInt8Array:
        self._rendered[index] = None
        return self.frame_image(index)

    # -- what the run recorded ---------------------------------------------------------

    def frame_image(self, index: int) -> UInt8Array:
        """Render frame *index* from the camera pose it was captured at."""
        return self._plant.render(self.shot(index))

    @property
    def rendered_frames(self) -> list[int]:
        """Indices of the frames rendered for observations so far."""
        return list(self._rendered)

    def wrench_table(self) -> tuple[FloatArray, FloatArray, BoolArray]:
        """Every F/T sample up to the plant's current state, gravity-compensated: capture
        times, ``(n, 6)`` wrenches and whether each sample saturated (an internal sample
        since the previous output was clipped at the sensor's range)."""
        samples = self._plant.ft.samples_after(-math.inf)
        times = np.array([s.t_capture for s in samples])
        raw = np.array([s.wrench for s in samples]).reshape(-1, 6)
        saturated = np.array([s.saturated for s in samples], dtype=np.bool_)
        return times, raw - self._plant.gravity_in_sensor, saturated


__all__ = ["BoolArray", "SimulatedSensors"]
