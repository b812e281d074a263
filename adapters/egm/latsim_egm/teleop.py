"""VR teleoperation over EGM, recording every stream crash-safe: ``latsim-egm teleop``.

:class:`TeleopSession` answers one EGM channel like the runner does (one reply per EgmRobot,
the same :class:`~latsim_egm.safety.SafetyFilter` on every command), but the targets come from
the cell's VR hand controller through :class:`latsim.teleop.TeleopMapping` (the paper's clutch:
references captured at each trigger press, the last target held while released, alpha and beta
from the cell file or the command line). Per EGM feedback it

1. stamps the fed-back pose (receive time minus the pose latency);
2. reads the VR device, maps the hand pose to a target (or holds), applies safety, replies;
3. after the reply, hands every new sample to the recorder's thread: ``pose`` (EGM feedback),
   ``wrench`` (the F/T driver), ``frames`` (the camera, at ``camera.record_fps``), ``command``
   (what was sent) and ``vr`` (the hand pose and trigger).

The recorder (:class:`latsim.data.EpisodeRecorder`) runs in its own thread (frames are
rendered / PNG-encoded there, never on the reply path) and flushes a chunk of every stream
each ``flush_s`` of wall time, so a crash keeps all but the last fraction of a second, and the
episode stays marked incomplete. Times in the episode start at 0 at the session's start, as
in a simulated demo. The session waits for the F/T tare and the first VR reading before it
follows the hand (holding the fed-back pose meanwhile), and ends when the stud is reported
seated for the scenario's dwell, when the (virtual) operator is done, or after the duration.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from latsim.clock import Clock
from latsim.data import PAPER_STREAMS, POSE7_COLUMNS, EpisodeRecorder, StreamSpec
from latsim.geometry import pose9_from_matrix, pose9_to_pose7
from latsim.teleop import TeleopMapping

from latsim_egm.cell import CellDevices
from latsim_egm.runner import ShiftedClock
from latsim_egm.safety import SafetyFilter, SafetyLimits
from latsim_egm.session import CartesianPose
from latsim_egm.transport import EgmServer

VR_COLUMNS = ("x", "y", "z", "qw", "qx", "qy", "qz", "trigger")
TELEOP_STREAMS = (
    *PAPER_STREAMS,
    StreamSpec("command", "vector", POSE7_COLUMNS),
    StreamSpec("vr", "vector", VR_COLUMNS),
)
"""What a teleop recording records: the paper's streams (``pose``, ``wrench``, ``frames``, as a
simulated demo) plus the commands sent and the VR readings."""


@dataclass(frozen=True, slots=True)
class TeleopConfig:
    """How a teleop session goes.

    :param alpha: the clutch mapping's rotation scale.
    :param beta: its translation scale.
    :param duration_s: the session ends after this (s).
    :param seat_dwell_s: seated this long ends it (s).
    :param record_fps: frames recorded per second (0: every frame).
    :param flush_s: wall seconds between recorder flushes.
    :param limits: safety limits.
    """

    alpha: float = 1.0
    beta: float = 1.0
    duration_s: float = 60.0
    seat_dwell_s: float = 0.5
    record_fps: float = 0.0
    flush_s: float = 0.25
    limits: SafetyLimits = field(default_factory=SafetyLimits)


@dataclass(frozen=True, slots=True)
class TeleopResult:
    """How a session ended and where its episode went (``None`` without recording)."""

    reason: str
    success: bool
    onset_s: float | None
    completion_s: float | None
    end_s: float
    episode: Path | None
    replies: int
    stats: Mapping[str, Any]


class _RecorderThread:
    """The recorder in its own thread: samples in through a queue, flushed periodically."""

    def __init__(self, recorder: EpisodeRecorder, flush_s: float) -> None:
        self.recorder = recorder
        self._queue: queue.Queue[tuple[str, float, float, Any] | None] = queue.Queue()
        self._flush_s = flush_s
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="latsim-egm-recorder", daemon=True)
        self._thread.start()

    def put(self, stream: str, t_capture: float, t_receive: float, value: Any) -> None:
        self._queue.put((stream, t_capture, t_receive, value))

    def _run(self) -> None:
        recorder = self.recorder
        next_flush = time.monotonic() + self._flush_s
        try:
            while True:
                try:
                    item = self._queue.get(timeout=self._flush_s)
                except queue.Empty:
                    item = ()  # type: ignore[assignment]
                if item is None:
                    recorder.flush()
                    return
                if item:
                    stream, t_capture, t_receive, value = item
                    if stream == "frames":
                        recorder.add_frame(stream, t_capture, t_receive, value.value)
                    else:
                        recorder.add_vector(stream, t_capture, t_receive, value)
                if time.monotonic() >= next_flush:
                    recorder.flush()
                    next_flush = time.monotonic() + self._flush_s
        except BaseException as exc:  # reported by the session, which stops
            self.error = exc

    def close(self) -> None:
        """Write what is queued, flush, end the thread."""
        self._queue.put(None)
        self._thread.join(120.0)


class TeleopSession:
    """One teleoperated episode on one EGM channel (see the module).

    :param server: the bound EGM server.
    :param devices: the cell's running devices (with a VR device).
    :param config: scales, limits, duration.
    :param clock: the clock the devices stamp with.
    :param recorder: where the episode goes, or ``None`` not to record.
    """

    def __init__(
        self,
        server: EgmServer,
        devices: CellDevices,
        config: TeleopConfig,
        clock: Clock,
        recorder: EpisodeRecorder | None = None,
    ) -> None:
        if devices.vr is None:
            raise ValueError("TeleopSession needs a cell opened with its VR device")
        self.server = server
        self.devices = devices
        self.config = config
        self._base = clock
        self.mapping = TeleopMapping(config.alpha, config.beta)
        self.safety = SafetyFilter(config.limits)
        self.recorder = recorder
        self.stop = threading.Event()

    def run(self) -> TeleopResult:
        """Teleoperate until seated, the operator is done, the duration or :attr:`stop`."""
        base = self._base
        origin = base.now()
        clock = ShiftedClock(base, origin)
        self.server.retime(clock)
        writer = (
            None if self.recorder is None else _RecorderThread(self.recorder, self.config.flush_s)
        )
        try:
            result = self._loop(clock, origin, writer)
        finally:
            if writer is not None:
                writer.close()
        if writer is not None and writer.error is not None:
            raise writer.error
        episode = None
        if self.recorder is not None:
            episode = self.recorder.finish(
                success=result.success,
                extra={
                    "source": "latsim-egm teleop",
                    "cell": self.devices.cell.config.name,
                    "cell_file": str(self.devices.cell.path),
                    "scenario": self.devices.cell.scenario.name,
                    "onset_s": result.onset_s,
                    "completion_s": result.completion_s,
                    "reason": result.reason,
                    "alpha": self.config.alpha,
                    "beta": self.config.beta,
                },
            )
        return TeleopResult(
            result.reason,
            result.success,
            result.onset_s,
            result.completion_s,
            result.end_s,
            episode,
            result.replies,
            result.stats,
        )

    def _loop(self, clock: Clock, origin: float, writer: _RecorderThread | None) -> TeleopResult:
        cfg, server, devices = self.config, self.server, self.devices
        session = server.session
        vr = devices.vr
        assert vr is not None
        cell = devices.cell.config
        proprio_s = cell.robot.latency_ms / 1000.0
        wrench_q = devices.ft.stream.subscribe()
        frame_q = devices.camera.stream.subscribe()
        frame_period = 1.0 / cfg.record_fps if cfg.record_fps > 0 else 0.0
        last_frame = -math.inf
        last_pose = last_wrench = last_cmd = last_vr = -math.inf
        start_xyz: tuple[float, ...] | None = None
        onset = seated_since = completion = None
        reason = "duration"
        now = clock.now()
        replies = 0
        while True:
            if self.stop.is_set():
                reason = "stopped"
                break
            if writer is not None and writer.error is not None:
                reason = "recorder-failed"
                break
            now = clock.now()
            if now >= cfg.duration_s:
                break
            poll = server.poll(clock.seconds_until(min(now + 0.02, cfg.duration_s)))
            feedback, sender = poll.feedback, poll.sender
            if feedback is None or sender is None:
                continue
            t_rx = feedback.received_at
            pose = feedback.pose
            target: CartesianPose | None = None
            sample = None
            if pose is not None:
                if devices.ready:
                    sample = vr.read(t_rx + origin)
                robot = np.eye(4)
                robot[:3, 3] = pose.position
                robot[:3, :3] = _rotation(pose.orientation)
                if sample is not None:
                    held = self.mapping.last_target
                    mapped = self.mapping.update(
                        sample.controller_pose, sample.trigger, robot if held is None else held
                    )
                    if mapped is None:
                        mapped = held
                    if mapped is not None:
                        p7 = pose9_to_pose7(pose9_from_matrix(mapped))
                        target = CartesianPose(
                            (float(p7[0]), float(p7[1]), float(p7[2])),
                            (float(p7[3]), float(p7[4]), float(p7[5]), float(p7[6])),
                        )
            decision = self.safety.check(t_rx, feedback, target)
            reply = session.command(clock.now(), decision.pose)
            if reply is not None and server.reply(reply, sender):
                replies += 1
            # -- after the reply: recording ---------------------------------------------
            if writer is not None:
                if pose is not None and t_rx - proprio_s > last_pose:
                    last_pose = t_rx - proprio_s
                    writer.put("pose", last_pose, t_rx, (*pose.position, *pose.orientation))
                if reply is not None and t_rx > last_cmd:
                    last_cmd = t_rx
                    writer.put(
                        "command", t_rx, t_rx, (*reply.pose.position, *reply.pose.orientation)
                    )
                if sample is not None and sample.time_s - origin > last_vr:
                    last_vr = sample.time_s - origin
                    p7 = pose9_to_pose7(pose9_from_matrix(sample.controller_pose))
                    writer.put(
                        "vr", last_vr, max(last_vr, t_rx), (*p7.tolist(), float(sample.trigger))
                    )
                while wrench_q:
                    s = wrench_q.popleft()
                    if s.t_capture - origin > last_wrench:
                        last_wrench = s.t_capture - origin
                        writer.put("wrench", last_wrench, s.t_receive - origin, s.value)
                while frame_q:
                    frame = frame_q.popleft()
                    t_frame = frame.t_capture - origin
                    if t_frame > last_frame and (
                        not frame_period or t_frame >= last_frame + frame_period - 1e-9
                    ):
                        last_frame = t_frame
                        writer.put("frames", t_frame, frame.t_receive - origin, frame)
            else:
                wrench_q.clear()
                frame_q.clear()
            # -- progress ----------------------------------------------------------------
            if pose is not None:
                if start_xyz is None:
                    start_xyz = pose.position
                elif onset is None and math.dist(pose.position, start_xyz) > 0.001:
                    onset = t_rx
            seated = bool(feedback.rapid_dig_val)  # without building feedback.message
            if seated:
                if seated_since is None:
                    seated_since = t_rx
                if t_rx - seated_since >= cfg.seat_dwell_s - 1e-9:
                    completion = seated_since
                    reason = "seated"
                    now = t_rx
                    break
            else:
                seated_since = None
            if vr.done:
                reason = "operator-done"
                now = t_rx
                break
        success = completion is not None or (reason == "operator-done" and seated_since is not None)
        if success and completion is None:
            completion = seated_since
        stats = {
            "egm": asdict(session.stats),
            "ft": asdict(devices.ft.stats),
            "camera_frames": getattr(devices.camera, "frames", 0),
            "safety_counts": dict(self.safety.counts),
        }
        return TeleopResult(reason, success, onset, completion, now, None, replies, stats)


def _rotation(quaternion: tuple[float, float, float, float]) -> np.ndarray:
    w, x, y, z = quaternion
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


__all__ = ["TELEOP_STREAMS", "VR_COLUMNS", "TeleopConfig", "TeleopResult", "TeleopSession"]
