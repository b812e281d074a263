"""The sans-IO EGM session, h11-style: datagram bytes and times in, events and bytes out.

The device (us) is the UDP server; the controller sends an EgmRobot every sample period and
the device answers each with one EgmSensor. :class:`EgmSession` owns the protocol state of
that exchange and nothing else: no socket, no clock, no thread. The caller passes every time
(``now``, float seconds on its own clock) and does the sending.

::

    session = EgmSession(RobotWare.RW7)
    event = session.receive(datagram, now)          # Feedback | Stale | Malformed, never raises
    if isinstance(event, Feedback):
        reply = session.command(now, target_pose)   # Reply (EgmSensor bytes) or None
        if reply is not None:
            sock.sendto(reply.data, sender)

Rules (see ``shared/reference/egm.md`` for the protocol):

- Units: events are SI (metres, unit quaternion ``(w, x, y, z)``, seconds); the wire is mm,
  degrees and ms. Joints stay in degrees (``*_deg``), as ABB defines them.
- Sequence numbers (uint32, wrapping): a seqno ahead of the last accepted one is new
  feedback (a jump counts a gap and the messages it skipped); the same seqno is a duplicate.
  Duplicates and reordered datagrams give :class:`Stale` and never count as new feedback.
- Sessions: a session starts with the first datagram, and when the controller's seqno goes
  backwards because EGM restarted rather than because a datagram was reordered:

  * by ``reorder_window`` seqnos or more: a restart;
  * else, if both datagrams carry ``tm``: a restart if ``tm`` moved forward or back by more
    than ``reorder_window_ms`` (a controller restart), reordered if it is slightly older;
  * else (no ``tm``): a restart if the seqno is 0 (abb_libegm's rule), reordered otherwise.

  A new session resets our seqno to 0, and its first reply holds the fed-back pose,
  whatever target is passed. (A restart whose first seqnos were all lost and that lands
  ahead of the old seqno cannot be told from a gap; abb_libegm misses it too.)
- Replies: seqno 0, 1, 2, ... within a session, ``tm`` = ``floor(now * 1000) mod 2**32``,
  mtype CORRECTION, ``planned.cartesian`` = position in mm and quaternion ``(u0..u3)``
  (``u0`` scalar), optional ``speedRef.cartesians`` (mm/s, deg/s). A missing or non-finite
  target holds the last commanded pose. Once a speed was sent, every later reply carries one
  (zero when holding), so the controller never keeps a stale feed-forward.
- Nothing that arrives raises: malformed datagrams, a missing header seqno, a wrong mtype,
  seqno gaps, duplicates and reordering are counted in :class:`SessionStats` and returned
  as events. The RobotWare generation is configuration; fields of the other generation's
  schema are counted (``schema_mismatches``) and named in ``Feedback.schema_warning``.
"""

from __future__ import annotations

import enum
import math
from dataclasses import asdict, dataclass

from latsim_egm.codec import (
    Floats,
    Header,
    MalformedDatagram,
    MciState,
    MessageType,
    Motion,
    MotorState,
    Quat,
    RapidExecState,
    RobotMessage,
    RobotWare,
    SensorMessage,
    SpeedRef,
    Vec3,
    WirePose,
    decode_robot,
    encode_sensor,
    schema_mismatch,
)

__all__ = [
    "CartesianPose",
    "CartesianVelocity",
    "EgmSession",
    "Feedback",
    "HoldReason",
    "Malformed",
    "Reply",
    "SessionStart",
    "SessionStats",
    "Stale",
]

_SEQNO_MOD = 1 << 32
_HALF = 1 << 31
_MIN_QUATERNION_NORM = 1e-6


@dataclass(frozen=True)
class CartesianPose:
    """A pose in metres with a unit quaternion ``(w, x, y, z)``, scalar first."""

    position: Vec3
    orientation: Quat

    def is_valid(self) -> bool:
        """Finite, with a quaternion that can be normalised."""
        return all(math.isfinite(v) for v in (*self.position, *self.orientation)) and (
            math.hypot(*self.orientation) >= _MIN_QUATERNION_NORM
        )

    def normalised(self) -> CartesianPose:
        """The same pose with its quaternion scaled to unit length (call on valid poses)."""
        norm = math.hypot(*self.orientation)
        w, x, y, z = self.orientation
        return CartesianPose(self.position, (w / norm, x / norm, y / norm, z / norm))

    @classmethod
    def from_wire(cls, pose: WirePose | None) -> CartesianPose | None:
        """From an EgmPose (mm, quaternion as sent); ``None`` if incomplete or not valid.

        Euler angles are not converted: ABB's controllers send the quaternion.
        """
        if pose is None or pose.pos is None or pose.orient is None:
            return None
        x, y, z = pose.pos
        candidate = cls((x / 1000.0, y / 1000.0, z / 1000.0), pose.orient)
        return candidate.normalised() if candidate.is_valid() else None

    def to_wire(self) -> WirePose:
        """As an EgmPose: position in mm, the quaternion as is, no Euler angles."""
        x, y, z = self.position
        return WirePose(pos=(x * 1000.0, y * 1000.0, z * 1000.0), orient=self.orientation)


@dataclass(frozen=True)
class CartesianVelocity:
    """A Cartesian speed: ``linear`` in m/s, ``angular`` in rad/s (about the base axes)."""

    linear: Vec3 = (0.0, 0.0, 0.0)
    angular: Vec3 = (0.0, 0.0, 0.0)

    def is_finite(self) -> bool:
        """All six values finite."""
        return all(math.isfinite(v) for v in (*self.linear, *self.angular))

    def to_wire(self) -> Floats:
        """``EgmCartesianSpeed.value``: mm/s for x, y, z, then deg/s."""
        return (
            *(v * 1000.0 for v in self.linear),
            *(math.degrees(v) for v in self.angular),
        )


class SessionStart(enum.Enum):
    """Why a feedback message started a new session."""

    FIRST_MESSAGE = "first message"
    SEQNO_RESET = "controller seqno reset to 0"
    SEQNO_BACKWARDS = "controller seqno went backwards"


class HoldReason(enum.Enum):
    """Why a reply holds instead of sending the caller's target."""

    SESSION_START = "first reply of a session holds the fed-back pose"
    NO_TARGET = "no target: holds the last command"
    INVALID_TARGET = "target not finite: holds the last command"


@dataclass(frozen=True)
class Feedback:
    """A new EgmRobot: the controller's state, in SI units.

    ``pose`` / ``planned_pose``: ``feedBack`` / ``planned`` Cartesian pose (``None`` if not
    sent or not valid). ``feedback_time`` / ``planned_time``: EgmClock seconds since 1970 on
    the controller's clock; ``*_timestamp``: the RobotWare 7.16 PTP time. ``missed``: seqnos
    skipped just before this one. ``message``: everything that arrived, in wire units.
    """

    received_at: float
    seqno: int
    tm_ms: int | None
    session_start: SessionStart | None
    missed: int
    pose: CartesianPose | None
    planned_pose: CartesianPose | None
    joints_deg: Floats | None
    planned_joints_deg: Floats | None
    feedback_time: float | None
    planned_time: float | None
    feedback_timestamp: float | None
    planned_timestamp: float | None
    motor_state: MotorState | None
    rapid_state: RapidExecState | None
    mci_state: MciState | None
    convergence_met: bool | None
    utilization_rate: float | None
    measured_force: Floats | None
    force_control_active: bool | None
    schema_warning: str | None
    message: RobotMessage

    @property
    def motion_allowed(self) -> bool:
        """abb_libegm's "controller state OK": motors on, EGM (MCI) running, RAPID running
        or undefined. A state that was not sent counts as not OK for motors and MCI.
        """
        return (
            self.motor_state is MotorState.ON
            and self.mci_state is MciState.RUNNING
            and self.rapid_state in (None, RapidExecState.RUNNING, RapidExecState.UNDEFINED)
        )


@dataclass(frozen=True)
class Stale:
    """A duplicate or reordered EgmRobot: not new feedback, do not answer it as such."""

    received_at: float
    seqno: int
    last_seqno: int
    reason: str  # "duplicate" or "reordered"


@dataclass(frozen=True)
class Malformed:
    """A datagram that was rejected: undecodable, no header seqno, or not a DATA message."""

    received_at: float
    size: int
    reason: str


@dataclass(frozen=True)
class Reply:
    """One EgmSensor to send: ``data`` and what it says (``pose`` in metres)."""

    data: bytes
    seqno: int
    tm_ms: int
    in_reply_to: int
    pose: CartesianPose
    speed: CartesianVelocity | None
    hold: HoldReason | None


@dataclass(frozen=True)
class SessionStats:
    """Counters since the session object was made (a snapshot).

    Incoming: ``datagrams`` = ``accepted`` + ``duplicates`` + ``reordered`` + ``malformed`` +
    ``missing_header`` + ``wrong_mtype`` + ``internal_errors``. ``gaps``: forward jumps of the
    controller's seqno; ``missed``: the seqnos they skipped. ``sessions``: sessions started.
    Outgoing: ``replies`` sent, of which ``holds``; ``repeated_replies``: replies to feedback
    already answered; ``unanswerable``: :meth:`EgmSession.command` calls that returned
    ``None`` (no feedback or no valid fed-back pose yet).
    """

    datagrams: int = 0
    accepted: int = 0
    duplicates: int = 0
    reordered: int = 0
    malformed: int = 0
    missing_header: int = 0
    wrong_mtype: int = 0
    internal_errors: int = 0
    gaps: int = 0
    missed: int = 0
    sessions: int = 0
    schema_mismatches: int = 0
    invalid_poses: int = 0
    replies: int = 0
    holds: int = 0
    rejected_targets: int = 0
    rejected_speeds: int = 0
    repeated_replies: int = 0
    unanswerable: int = 0

    @property
    def rejected(self) -> int:
        """Datagrams that were not EgmRobot messages we could use at all."""
        return self.malformed + self.missing_header + self.wrong_mtype + self.internal_errors

    @property
    def stale(self) -> int:
        """Duplicates plus reordered datagrams."""
        return self.duplicates + self.reordered


@dataclass
class _Counters:
    """Mutable twin of :class:`SessionStats` (same fields; plain increments on the hot path)."""

    datagrams: int = 0
    accepted: int = 0
    duplicates: int = 0
    reordered: int = 0
    malformed: int = 0
    missing_header: int = 0
    wrong_mtype: int = 0
    internal_errors: int = 0
    gaps: int = 0
    missed: int = 0
    sessions: int = 0
    schema_mismatches: int = 0
    invalid_poses: int = 0
    replies: int = 0
    holds: int = 0
    rejected_targets: int = 0
    rejected_speeds: int = 0
    repeated_replies: int = 0
    unanswerable: int = 0

    def snapshot(self) -> SessionStats:
        return SessionStats(**asdict(self))


def tm_ms(now: float) -> int:
    """The EgmHeader ``tm`` for time ``now`` (seconds): whole ms, modulo 2**32.

    :raises ValueError: if ``now`` is not finite.
    """
    if not math.isfinite(now):
        raise ValueError(f"now: expected a finite time in seconds, got {now!r}")
    return math.floor(now * 1000.0) % _SEQNO_MOD


class EgmSession:
    """The protocol state of one EGM channel (one controller motion task).

    Not thread-safe: one thread (the EGM loop) owns it.

    :param robotware: the controller's RobotWare generation (selects the schema).
    :param reorder_window: a seqno this far or further behind the last accepted one starts
        a new session (250 = 1 s at 4 ms); nearer ones may be reordered datagrams.
    :param reorder_window_ms: a backwards seqno whose ``tm`` is older than the last one by
        at most this much was reordered; by more, or newer, the controller restarted.
    """

    def __init__(
        self, robotware: RobotWare, *, reorder_window: int = 250, reorder_window_ms: int = 1000
    ) -> None:
        if reorder_window < 1:
            raise ValueError(f"reorder_window: expected >= 1, got {reorder_window}")
        if reorder_window_ms < 0:
            raise ValueError(f"reorder_window_ms: expected >= 0, got {reorder_window_ms}")
        self._robotware = RobotWare(robotware)
        self._reorder_window = reorder_window
        self._reorder_window_ms = reorder_window_ms
        self._c = _Counters()
        self._last_seqno: int | None = None
        self._last_tm: int | None = None
        self._feedback: Feedback | None = None
        self._fed_back_pose: CartesianPose | None = None
        self._answered = True
        self._hold_pending = False
        self._out_seqno = 0
        self._last_sent: CartesianPose | None = None
        self._speed_sent = False

    @property
    def robotware(self) -> RobotWare:
        """The configured RobotWare generation."""
        return self._robotware

    @property
    def stats(self) -> SessionStats:
        """A snapshot of the counters."""
        return self._c.snapshot()

    @property
    def last_feedback(self) -> Feedback | None:
        """The newest accepted feedback, or ``None`` before the first one."""
        return self._feedback

    @property
    def awaiting_reply(self) -> bool:
        """Whether the newest accepted feedback has not been answered yet."""
        return not self._answered

    @property
    def next_seqno(self) -> int:
        """The seqno the next reply will carry."""
        return self._out_seqno

    # --- incoming ---------------------------------------------------------------------------

    def receive(self, data: bytes, now: float) -> Feedback | Stale | Malformed:
        """Take one datagram received at ``now``; never raises for any ``data``."""
        c = self._c
        c.datagrams += 1
        try:
            return self._receive(bytes(data), now)
        except Exception as exc:  # a bug here must not stop the EGM loop; tests keep it at 0
            c.internal_errors += 1
            return Malformed(now, len(data), f"internal error: {type(exc).__name__}: {exc}")

    def _receive(self, data: bytes, now: float) -> Feedback | Stale | Malformed:
        c = self._c
        try:
            message = decode_robot(data, self._robotware)
        except MalformedDatagram as exc:
            c.malformed += 1
            return Malformed(now, len(data), str(exc))
        header = message.header
        if header is None or header.seqno is None:
            c.missing_header += 1
            return Malformed(now, len(data), "EgmRobot without header.seqno")
        if header.mtype is not None and header.mtype is not MessageType.DATA:
            c.wrong_mtype += 1
            return Malformed(
                now, len(data), f"EgmRobot header.mtype is {header.mtype.name}, expected DATA"
            )
        seqno = header.seqno
        start: SessionStart | None = None
        missed = 0
        last = self._last_seqno
        if last is None:
            start = SessionStart.FIRST_MESSAGE
        else:
            delta = (seqno - last) % _SEQNO_MOD
            if delta == 0:
                c.duplicates += 1
                return Stale(now, seqno, last, "duplicate")
            if delta < _HALF:
                missed = delta - 1
            elif self._restarted(_SEQNO_MOD - delta, seqno, header.tm):
                start = SessionStart.SEQNO_RESET if seqno == 0 else SessionStart.SEQNO_BACKWARDS
            else:
                c.reordered += 1
                return Stale(now, seqno, last, "reordered")
        feedback = self._feedback_event(message, header, now, start, missed)
        c.accepted += 1
        if missed:
            c.gaps += 1
            c.missed += missed
        if start is not None:
            c.sessions += 1
            self._hold_pending = True
            self._out_seqno = 0
            self._last_sent = None
            self._speed_sent = False
            self._fed_back_pose = None
        self._last_seqno = seqno
        if header.tm is not None:
            self._last_tm = header.tm
        if feedback.pose is not None:
            self._fed_back_pose = feedback.pose
        self._feedback = feedback
        self._answered = False
        return feedback

    def _restarted(self, back: int, seqno: int, tm: int | None) -> bool:
        """Whether a seqno ``back`` behind the last accepted one starts a new session."""
        if back >= self._reorder_window:
            return True
        if tm is None or self._last_tm is None:
            return seqno == 0
        older = (self._last_tm - tm) % _SEQNO_MOD
        return older > self._reorder_window_ms

    def _feedback_event(
        self,
        message: RobotMessage,
        header: Header,
        now: float,
        start: SessionStart | None,
        missed: int,
    ) -> Feedback:
        assert header.seqno is not None
        fb = message.feedback or Motion()
        planned = message.planned or Motion()
        pose = CartesianPose.from_wire(fb.cartesian)
        planned_pose = CartesianPose.from_wire(planned.cartesian)
        invalid = (fb.cartesian is not None and pose is None) + (
            planned.cartesian is not None and planned_pose is None
        )
        self._c.invalid_poses += invalid
        warning = schema_mismatch(message.unknown_fields, self._robotware)
        if warning is not None:
            self._c.schema_mismatches += 1
        force = message.measured_force
        return Feedback(
            received_at=now,
            seqno=header.seqno,
            tm_ms=header.tm,
            session_start=start,
            missed=missed,
            pose=pose,
            planned_pose=planned_pose,
            joints_deg=fb.joints,
            planned_joints_deg=planned.joints,
            feedback_time=fb.time.seconds if fb.time is not None else None,
            planned_time=planned.time.seconds if planned.time is not None else None,
            feedback_timestamp=fb.timestamp.seconds if fb.timestamp is not None else None,
            planned_timestamp=planned.timestamp.seconds if planned.timestamp is not None else None,
            motor_state=message.motor_state,
            rapid_state=message.rapid_exec_state,
            mci_state=message.mci_state,
            convergence_met=message.mci_convergence_met,
            utilization_rate=message.utilization_rate,
            measured_force=force.force if force is not None else None,
            force_control_active=force.fc_active if force is not None else None,
            schema_warning=warning,
            message=message,
        )

    # --- outgoing ---------------------------------------------------------------------------

    def command(
        self,
        now: float,
        pose: CartesianPose | None = None,
        speed: CartesianVelocity | None = None,
    ) -> Reply | None:
        """The EgmSensor answering the newest feedback: ``pose`` (or a hold), sent at ``now``.

        The first reply of a session holds the fed-back pose; ``pose=None`` or a non-finite
        pose holds the last commanded one. Returns ``None`` (counted as ``unanswerable``)
        before any feedback or while no valid fed-back pose is known: there is nothing safe
        to send. Call once per :class:`Feedback` (extra calls are counted, not refused).

        :raises ValueError: if ``now`` is not finite.
        """
        c = self._c
        stamp = tm_ms(now)
        feedback = self._feedback
        if feedback is None:
            c.unanswerable += 1
            return None
        hold: HoldReason | None = None
        target: CartesianPose | None
        if self._hold_pending:
            hold, target = HoldReason.SESSION_START, self._fed_back_pose
        elif pose is None:
            hold, target = HoldReason.NO_TARGET, self._last_sent
        elif not pose.is_valid():
            c.rejected_targets += 1
            hold, target = HoldReason.INVALID_TARGET, self._last_sent
        else:
            target = pose.normalised()
        if target is None:
            c.unanswerable += 1
            return None
        speed_out: CartesianVelocity | None = speed
        if speed is not None and not speed.is_finite():
            c.rejected_speeds += 1
            speed_out = CartesianVelocity()
        if hold is not None and speed_out is not None:
            speed_out = CartesianVelocity()
        if speed_out is None and self._speed_sent:
            speed_out = CartesianVelocity()
        seqno = self._out_seqno
        data = encode_sensor(
            SensorMessage(
                header=Header(seqno=seqno, tm=stamp, mtype=MessageType.CORRECTION),
                planned=Motion(cartesian=target.to_wire()),
                speed_ref=(
                    SpeedRef(cartesians=speed_out.to_wire()) if speed_out is not None else None
                ),
            ),
            self._robotware,
        )
        if self._answered:
            c.repeated_replies += 1
        c.replies += 1
        c.holds += hold is not None
        self._out_seqno = (seqno + 1) % _SEQNO_MOD
        self._last_sent = target
        self._speed_sent = self._speed_sent or speed_out is not None
        self._hold_pending = False
        self._answered = True
        return Reply(data, seqno, stamp, feedback.seqno, target, speed_out, hold)
