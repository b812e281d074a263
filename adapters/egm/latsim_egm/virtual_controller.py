"""A virtual IRC5 / OmniCore EGM channel: a UDP client that moves ``latsim.plant`` in real time.

:class:`VirtualController` speaks the real protocol at the real rate: once per EGM sample
period (``--sample-rate-ms``, 12 ms by default, a whole number of 4 ms controller cycles) it

1. reads every EgmSensor that has arrived since the last sample and takes the newest one
   that decodes (header seqno jumps and late answers are served all the same: only the
   newest arrival counts, as on the controller, which uses the latest data it has);
2. sets the plant's setpoint from it (position in mm -> m, ``speedRef`` mm/s -> m/s as feed
   forward); with none, the last reference is held;
3. advances the plant to this sample's instant (the plant is on its own exact 3 kHz tick
   grid: sample *k* is plant time ``k * period``);
4. sends one EgmRobot (RobotWare 7 wire format by default): header seqno +1 per message from
   0, ``tm`` in ms; feedback and planned Cartesian pose (mm, scalar-first quaternion) and
   ``time``; motor, MCI and RAPID states; convergence; utilisation rate; the F/T sensor's
   newest gravity-compensated sample as ``measuredForce``; and, RobotWare 7 only,
   ``RAPIDfromRobot.digVal`` = the stud is seated (a stand-in for a seat sensor wired to
   a RAPID signal).

It then sleeps until the next sample on its :class:`~latsim.clock.Clock` (a
:class:`~latsim.clock.ScaledWallClock` shared with the runner lets a test run faster than
real time, with real sockets and threads). Sample *k* is due at ``start + k * period``
(deadlines, no drift); a wake-up a whole period or more late skips the samples it slept
through (counted in ``skipped_samples``) instead of sending them back to back: a real
controller's hardware clock never sends a catch-up pair, and a pair would make the sensor
supersede one of them.

Its own timing is measured, not hidden: ``late_sends`` / ``max_send_lateness_s`` (EgmRobot
sent more than :data:`LATE_SEND_S` after its due time), and every sample is classified
(:mod:`latsim_egm.misses`, from the kernel's receive timestamps of the replies on Linux)
as answered, a ``runner_misses`` (no reply within a period of the send) or a
``controller_misses`` (the reply was in time but this process read the next sample before
it arrived, having sent late). ``samples_without_reply`` stays what the controller saw.

Fault injection (:class:`Faults`), on the controller -> sensor direction: drop probability,
duplication, reordering (a datagram held back and sent after the next one), delay jitter
(each datagram delayed uniformly up to ``jitter_s``), garbage datagrams (random bytes before
a real message), silent periods (no EgmRobot at all), motors-off and RAPID-stopped periods
(the robot stops: the setpoint is its own position, every EgmSensor is ignored, and the
states are reported). :class:`VirtualControllerStats` counts what happened, and
:attr:`VirtualController.received` logs every decoded EgmSensor for the contract tests.

Fidelity limits (what a real controller does that this one does not):

- Motion is the plant's translational model (P gain + low-pass + speed clamp + pipeline delay,
  :mod:`latsim.plant.controller`); no joints, no kinematics, no singularities, no
  orientation tracking (the orientation is constant and the commanded one is ignored), no
  ramp-in/ramp-out, no ``\\CondTime`` / ``\\CommTimeout`` (a silent sensor raises no 41822:
  the robot just holds the last reference forever), no convergence supervision beyond a
  1 mm / 0 speed test.
- Motors off stops the plant through its own dynamics (the setpoint becomes the current
  position), not with a brake; MCI is RUNNING unless RAPID is stopped.
- The controller reads the newest EgmSensor per sample; a real one "reads the next message"
  of its queue, so a sensor that sends several per cycle sees a backlog there and not here.
- Timing is as good as the host's sleep (measured, see above): no 4.032 ms cycle, no
  real-time scheduling.
  ``feedBack.time`` is the controller's clock reading (seconds since its start, not 1970).
- joint values, ``testSignals``, ``torqueRef``, collision info and ``moveIndex`` are not sent.
"""

from __future__ import annotations

import heapq
import math
import os
import socket
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from latsim.clock import Clock
from latsim.errors import ConfigError
from latsim.plant import TOOL_QUATERNION, Plant, PlantParams

from latsim_egm.codec import (
    Clock as EgmClock,
)
from latsim_egm.codec import (
    Header,
    MalformedDatagram,
    MciState,
    MeasuredForce,
    MessageType,
    Motion,
    MotorState,
    RapidData,
    RapidExecState,
    RobotMessage,
    RobotWare,
    WirePose,
    decode_sensor,
    encode_robot,
)
from latsim_egm.misses import MissClassifier
from latsim_egm.session import tm_ms
from latsim_egm.transport import MAX_DATAGRAM, Address, enable_arrival_stamps, recv_stamped

LATE_SEND_S = 0.001
"""An EgmRobot sent more than this after its due time counts as a late send (s)."""

Interval = tuple[float, float]
"""``(start_s, duration_s)`` on the controller's run time (0 = the first sample)."""


def _in(intervals: Sequence[Interval], t: float) -> bool:
    return any(start <= t < start + duration for start, duration in intervals)


@dataclass(frozen=True, slots=True)
class Faults:
    """What to break, controller -> sensor (probabilities per EgmRobot, times in seconds).

    :param drop: probability of not sending an EgmRobot.
    :param duplicate: probability of sending it twice.
    :param reorder: probability of holding it back and sending it after the next one.
    :param jitter_s: each datagram is delayed uniformly in ``[0, jitter_s]``.
    :param garbage: probability of a random-bytes datagram before a message.
    :param silences: periods without any EgmRobot.
    :param motors_off: periods with motors off (robot stops, EgmSensor ignored).
    :param rapid_stopped: periods with RAPID stopped (robot stops, MCI STOPPED).
    """

    drop: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    jitter_s: float = 0.0
    garbage: float = 0.0
    silences: tuple[Interval, ...] = ()
    motors_off: tuple[Interval, ...] = ()
    rapid_stopped: tuple[Interval, ...] = ()

    def __post_init__(self) -> None:
        for name in ("drop", "duplicate", "reorder", "garbage"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ConfigError(f"--{name}: expected a probability in [0, 1], got {value!r}")
        if not (math.isfinite(self.jitter_s) and self.jitter_s >= 0.0):
            raise ConfigError(f"--jitter-ms: expected a finite value >= 0, got {self.jitter_s!r}")
        for name in ("silences", "motors_off", "rapid_stopped"):
            for start, duration in getattr(self, name):
                if not (start >= 0.0 and duration > 0.0):
                    flag = name.replace("_", "-")
                    raise ConfigError(
                        f"--{flag}: expected START:DURATION seconds with START >= 0 and "
                        f"DURATION > 0, got {start!r}:{duration!r}"
                    )


@dataclass(frozen=True, slots=True)
class ReceivedCommand:
    """One decoded EgmSensor as the controller read it.

    :param t: controller time it was read (s).
    :param seqno: its header seqno (``None`` if absent).
    :param position: planned position (m), or ``None``.
    :param motion_allowed: motors on and RAPID running when it was read.
    :param held_position: the plant's setpoint when it was read (m).
    """

    t: float
    seqno: int | None
    position: tuple[float, float, float] | None
    motion_allowed: bool
    held_position: tuple[float, float, float]


@dataclass
class VirtualControllerStats:
    """Counters of one run (mutable; read after :meth:`VirtualController.run`)."""

    samples: int = 0
    messages: int = 0
    sent: int = 0
    dropped: int = 0
    duplicated: int = 0
    reordered: int = 0
    garbage: int = 0
    silent_samples: int = 0
    received: int = 0
    malformed: int = 0
    applied: int = 0
    ignored_not_allowed: int = 0
    samples_without_reply: int = 0
    reply_seqno_jumps: int = 0
    reply_seqno_backwards: int = 0
    late_wakeups: int = 0
    max_lateness_s: float = 0.0
    skipped_samples: int = 0
    late_sends: int = 0
    max_send_lateness_s: float = 0.0
    runner_misses: int = 0
    controller_misses: int = 0
    kernel_timestamps: bool = False
    seated_at: float | None = None


@dataclass
class _Outgoing:
    heap: list[tuple[float, int, bytes]] = field(default_factory=list)
    counter: int = 0
    held: bytes | None = None

    def push(self, due: float, data: bytes) -> None:
        heapq.heappush(self.heap, (due, self.counter, data))
        self.counter += 1


class VirtualController:
    """One virtual EGM channel driving a :class:`~latsim.plant.Plant`.

    :param sensor: the sensor's (our runner's) ``(host, port)``.
    :param plant_params: the cell; its controller's ``sample_rate_s`` is replaced by
        *sample_rate_s*.
    :param clock: paces the samples and stamps ``tm`` and ``feedBack.time``.
    :param robotware: the wire format.
    :param sample_rate_s: EGM ``\\SampleRate`` (a whole number of 4 ms cycles).
    :param faults: what to break.
    :param seed: seeds the fault draws and the plant's sensor noise.
    """

    def __init__(
        self,
        sensor: Address,
        plant_params: PlantParams,
        clock: Clock,
        *,
        robotware: RobotWare = RobotWare.RW7,
        sample_rate_s: float = 0.012,
        faults: Faults = Faults(),
        seed: int = 0,
    ) -> None:
        params = replace(
            plant_params, controller=replace(plant_params.controller, sample_rate_s=sample_rate_s)
        )
        rng = np.random.default_rng(seed)
        ft_rng, camera_rng, self._rng = rng.spawn(3)
        self.plant = Plant(params, ft_rng=ft_rng, camera_rng=camera_rng)
        self.sensor = sensor
        self.robotware = RobotWare(robotware)
        self.period_s = sample_rate_s
        self.faults = faults
        self._clock = clock
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        loopback = sensor[0] in ("127.0.0.1", "localhost")
        self._sock.bind(("127.0.0.1" if loopback else "0.0.0.0", 0))
        self._sock.setblocking(False)
        self._stamped = enable_arrival_stamps(self._sock)  # else arrival = read time
        self.stats = VirtualControllerStats(kernel_timestamps=self._stamped)
        self.misses = MissClassifier(sample_rate_s)
        """Every sent sample classified: answered, runner miss, controller miss."""
        self._lossless = (
            faults.drop == faults.duplicate == faults.reorder == faults.garbage == 0.0
            and faults.jitter_s == 0.0
        )
        self.received: list[ReceivedCommand] = []
        """Every decoded EgmSensor, in the order read."""
        self._seqno = 0
        self._last_reply_seqno: int | None = None
        self._setpoint: tuple[float, float, float] = tuple(self.plant.position)  # type: ignore[assignment]
        self._out = _Outgoing()
        self._plant_tick = 0
        self._ft_after = -math.inf
        self._wrench: tuple[float, ...] = (0.0,) * 6
        self.stop = threading.Event()
        """Set to end :meth:`run` at the next sample."""
        self.observers: list[Callable[[float, float, Plant], None]] = []
        """Called after every sample in the controller's thread with ``(t, now, plant)``
        (controller time, clock time, the plant just advanced): virtual sensors attach here
        (:mod:`latsim_egm.devices`). They must be quick and must not keep the plant."""

    @property
    def address(self) -> Address:
        """The controller's own bound ``(host, port)``."""
        host, port = self._sock.getsockname()[:2]
        return str(host), int(port)

    def close(self) -> None:
        """Close the socket."""
        self._sock.close()

    def run(self, duration_s: float | None = None) -> VirtualControllerStats:
        """Run samples until *duration_s* (controller time) or :attr:`stop` is set."""
        clock, period = self._clock, self.period_s
        start = clock.now()
        k = 0
        try:
            while not self.stop.is_set():
                t_k = k * period
                if duration_s is not None and t_k > duration_s + 1e-9:
                    break
                self._wait_until(start + t_k)
                now = clock.now()
                lateness = now - (start + t_k)
                if lateness > period:
                    self.stats.late_wakeups += 1
                self.stats.max_lateness_s = max(self.stats.max_lateness_s, lateness)
                behind = next_slot(lateness, period)
                if behind:
                    # slept through whole periods: serve the current slot, never a burst
                    self.stats.skipped_samples += behind
                    k += behind
                    t_k = k * period
                self._sample(k, t_k, now, start + t_k)
                k += 1
        finally:
            self.close()
            self._count_misses(final=True)
        return self.stats

    def _count_misses(self, final: bool = False) -> None:
        if final:
            self.misses.flush()
        counts, stats = self.misses.counts, self.stats
        stats.runner_misses, stats.controller_misses = counts.runner, counts.controller

    # -- one sample --------------------------------------------------------------------

    def _allowed(self, t: float) -> tuple[bool, bool]:
        """(motors on, RAPID running) at controller time *t*."""
        f = self.faults
        return not _in(f.motors_off, t), not _in(f.rapid_stopped, t)

    def _sample(self, k: int, t: float, now: float, due: float) -> None:
        stats, plant = self.stats, self.plant
        stats.samples += 1
        motors_on, rapid_running = self._allowed(t)
        allowed = motors_on and rapid_running
        command = self._read(t, allowed, now)
        if not allowed:
            # the robot stops: its own position is the reference
            self._setpoint = plant.position
            plant.set_setpoint(self._setpoint)
        elif command is not None:
            position, speed = command
            self._setpoint = position
            plant.set_setpoint(position, speed)
            stats.applied += 1
        # sample by sample through skipped slots: one long jump is far slower
        step, target = plant.sample_ticks, k * plant.sample_ticks
        tick = self._plant_tick
        while tick + step < target:
            tick += step
            plant.advance_to_tick(tick)
        plant.advance_to_tick(target)
        self._plant_tick = target
        if plant.seated and stats.seated_at is None:
            stats.seated_at = t
        samples = plant.ft.samples_after(self._ft_after)
        if samples:
            self._ft_after = samples[-1].t_capture
            gravity = plant.gravity_in_sensor
            self._wrench = tuple(
                float(v - g) for v, g in zip(samples[-1].wrench, gravity, strict=True)
            )
        for observer in self.observers:
            observer(t, now, plant)
        if _in(self.faults.silences, t):
            stats.silent_samples += 1
            self._flush(now)
            return
        self._send(self._message(t, now, motors_on, rapid_running), now)
        sent = stats.sent
        # stamped before sendto: a reply can arrive before this thread runs again
        at = self._clock.now()
        self._flush(now)
        if stats.sent > sent and self._lossless:
            self.misses.sent(at)
            late = at - due
            stats.max_send_lateness_s = max(stats.max_send_lateness_s, late)
            if late > LATE_SEND_S:
                stats.late_sends += 1

    def _recv(self, now: float) -> bytes:
        """One datagram; its arrival time (on the clock) goes to :attr:`misses`."""
        if not self._stamped:
            data = self._sock.recv(MAX_DATAGRAM)
            self.misses.arrived(now)
            return data
        data, _, age = recv_stamped(self._sock)
        arrived = now
        if age is not None:
            arrived = self._clock.now() - max(0.0, age) * getattr(self._clock, "scale", 1.0)
        self.misses.arrived(arrived)
        return data

    def _read(
        self, t: float, allowed: bool, now: float
    ) -> tuple[tuple[float, float, float], tuple[float, float, float] | None] | None:
        stats = self.stats
        newest: tuple[tuple[float, float, float], tuple[float, float, float] | None] | None = None
        got = False
        while True:
            try:
                data = self._recv(now)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                continue  # ICMP unreachable from an earlier send: nobody listening yet
            stats.received += 1
            try:
                message = decode_sensor(data, self.robotware)
            except MalformedDatagram:
                stats.malformed += 1
                continue
            got = True
            seqno = message.header.seqno if message.header is not None else None
            if seqno is not None and self._last_reply_seqno is not None:
                step = (seqno - self._last_reply_seqno) % (1 << 32)
                if step == 0 or step >= 1 << 31:
                    stats.reply_seqno_backwards += 1
                elif step > 1:
                    stats.reply_seqno_jumps += 1
            if seqno is not None:
                self._last_reply_seqno = seqno
            pose = message.planned.cartesian if message.planned is not None else None
            position = None
            if pose is not None and pose.pos is not None and all(map(math.isfinite, pose.pos)):
                position = (pose.pos[0] / 1000.0, pose.pos[1] / 1000.0, pose.pos[2] / 1000.0)
            self.received.append(ReceivedCommand(t, seqno, position, allowed, self._setpoint))
            if not allowed:
                stats.ignored_not_allowed += 1
                continue
            if position is not None:
                speed = None
                ref = message.speed_ref
                if ref is not None and ref.cartesians is not None and len(ref.cartesians) >= 3:
                    values = ref.cartesians[:3]
                    if all(map(math.isfinite, values)):
                        speed = (values[0] / 1000.0, values[1] / 1000.0, values[2] / 1000.0)
                newest = (position, speed)
        if not got and stats.sent:
            stats.samples_without_reply += 1
        self.misses.read(self._clock.now())  # after the drain: what it found was there
        self._count_misses()
        return newest

    def _message(self, t: float, now: float, motors_on: bool, rapid_running: bool) -> bytes:
        plant = self.plant
        fb = plant.feedback()
        x, y, z = fb.position
        speed = math.sqrt(sum(v * v for v in fb.velocity))
        sx, sy, sz = self._setpoint
        converged = math.dist(fb.position, self._setpoint) < 0.001 and speed < 1e-4
        whole = max(math.floor(now), 0)
        clock = EgmClock(whole, min(max(int((now - whole) * 1e6), 0), 999_999))
        rw7 = self.robotware is RobotWare.RW7
        message = RobotMessage(
            header=Header(seqno=self._seqno, tm=tm_ms(now), mtype=MessageType.DATA),
            feedback=Motion(
                cartesian=WirePose(
                    pos=(x * 1000.0, y * 1000.0, z * 1000.0), orient=TOOL_QUATERNION
                ),
                time=clock,
            ),
            planned=Motion(
                cartesian=WirePose(
                    pos=(sx * 1000.0, sy * 1000.0, sz * 1000.0), orient=TOOL_QUATERNION
                ),
                time=clock,
            ),
            motor_state=MotorState.ON if motors_on else MotorState.OFF,
            mci_state=MciState.RUNNING if rapid_running else MciState.STOPPED,
            mci_convergence_met=converged,
            rapid_exec_state=RapidExecState.RUNNING if rapid_running else RapidExecState.STOPPED,
            measured_force=MeasuredForce(force=self._wrench, fc_active=False if rw7 else None),
            utilization_rate=10.0,
            rapid_from_robot=RapidData(dig_val=bool(plant.seated)) if rw7 else None,
        )
        self._seqno = (self._seqno + 1) % (1 << 32)
        self.stats.messages += 1
        return encode_robot(message, self.robotware)

    def _send(self, data: bytes, now: float) -> None:
        f, rng, stats, out = self.faults, self._rng, self.stats, self._out
        if f.garbage and rng.random() < f.garbage:
            stats.garbage += 1
            out.push(now, os.urandom(int(rng.integers(1, 64))))
        if f.drop and rng.random() < f.drop:
            stats.dropped += 1
            return
        copies = 1
        if f.duplicate and rng.random() < f.duplicate:
            stats.duplicated += 1
            copies = 2
        if out.held is None and f.reorder and rng.random() < f.reorder:
            stats.reordered += 1
            out.held = data
            return
        due = now
        for _ in range(copies):
            due = max(due, now + (rng.uniform(0.0, f.jitter_s) if f.jitter_s else 0.0))
            out.push(due, data)
        if out.held is not None:
            out.push(due, out.held)  # same due, pushed later: sent right after this one
            out.held = None

    def _flush(self, now: float) -> None:
        heap = self._out.heap
        while heap and heap[0][0] <= now:
            _, _, data = heapq.heappop(heap)
            try:
                self._sock.sendto(data, self.sensor)
            except OSError:
                continue
            self.stats.sent += 1

    def _wait_until(self, deadline: float) -> None:
        clock, heap = self._clock, self._out.heap
        while True:
            now = clock.now()
            self._flush(now)
            wait = clock.seconds_until(deadline)
            if wait <= 0.0:
                return
            if heap:
                wait = min(wait, clock.seconds_until(heap[0][0]))
            time.sleep(wait)


def next_slot(lateness_s: float, period_s: float) -> int:
    """Whole sample periods a wake-up *lateness_s* late has slept through (0 if on time)."""
    if not lateness_s >= period_s:
        return 0
    return int(lateness_s // period_s)


__all__ = [
    "LATE_SEND_S",
    "Faults",
    "Interval",
    "ReceivedCommand",
    "VirtualController",
    "VirtualControllerStats",
    "next_slot",
]
