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
from typing import Any

from latsim_egm.codec import (
    CorrectionEncoder,
    Floats,
    MalformedDatagram,
    MciState,
    MessageType,
    MotorState,
    Quat,
    RapidExecState,
    RobotMessage,
    RobotWare,
    Vec3,
    WirePose,
    parse_robot,
    robot_from_proto,
    robot_unknown_fields,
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
        x, y, z = self.position
        w, i, j, k = self.orientation
        isfinite = math.isfinite
        return (
            isfinite(x)
            and isfinite(y)
            and isfinite(z)
            and isfinite(w)
            and isfinite(i)
            and isfinite(j)
            and isfinite(k)
            and math.hypot(w, i, j, k) >= _MIN_QUATERNION_NORM
        )

    def normalised(self) -> CartesianPose:
        """The same pose with its quaternion scaled to unit length (call on valid poses)."""
        w, x, y, z = self.orientation
        norm = math.hypot(w, x, y, z)
        return CartesianPose(self.position, (w / norm, x / norm, y / norm, z / norm))

    @classmethod
    def from_wire(cls, pose: WirePose | None) -> CartesianPose | None:
        """From an EgmPose (mm, quaternion as sent); ``None`` if incomplete or not valid.

        Euler angles are not converted: ABB's controllers send the quaternion.
        """
        if pose is None or pose.pos is None or pose.orient is None:
            return None
        x, y, z = pose.pos
        w, i, j, k = pose.orient
        return _pose_from_wire(x, y, z, w, i, j, k)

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
        x, y, z = self.linear
        a, b, c = self.angular
        degrees = math.degrees
        return (x * 1000.0, y * 1000.0, z * 1000.0, degrees(a), degrees(b), degrees(c))


def _pose_from_wire(
    x: float, y: float, z: float, w: float, i: float, j: float, k: float
) -> CartesianPose | None:
    """:meth:`CartesianPose.from_wire` of an EgmPose's pos (mm) and orient, unpacked."""
    px, py, pz = x / 1000.0, y / 1000.0, z / 1000.0
    isfinite = math.isfinite
    if not (
        isfinite(px)
        and isfinite(py)
        and isfinite(pz)
        and isfinite(w)
        and isfinite(i)
        and isfinite(j)
        and isfinite(k)
    ):
        return None
    norm = math.hypot(w, i, j, k)
    if not norm >= _MIN_QUATERNION_NORM:
        return None
    return CartesianPose((px, py, pz), (w / norm, i / norm, j / norm, k / norm))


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


class _LazyMessage:
    """A :func:`~latsim_egm.codec.parse_robot` message whose typed mirror is built on first
    use; compares, hashes and prints as that mirror (so :class:`Feedback` does as before)."""

    __slots__ = ("_message", "_proto", "_robotware")

    def __init__(
        self, proto: Any, robotware: RobotWare, message: RobotMessage | None = None
    ) -> None:
        self._proto = proto
        self._robotware = robotware
        self._message = message

    def get(self) -> RobotMessage:
        message = self._message
        if message is None:
            message = self._message = robot_from_proto(self._proto, self._robotware)
            self._proto = None
        return message

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, _LazyMessage):
            return NotImplemented
        return self.get() == other.get()

    def __hash__(self) -> int:
        return hash(self.get())

    def __repr__(self) -> str:
        return repr(self.get())

    def __reduce__(self) -> tuple[Any, ...]:
        return (_LazyMessage, (None, self._robotware, self.get()))


@dataclass(frozen=True)
class Feedback:
    """A new EgmRobot: the controller's state, in SI units.

    ``pose`` / ``planned_pose``: ``feedBack`` / ``planned`` Cartesian pose (``None`` if not
    sent or not valid). ``feedback_time`` / ``planned_time``: EgmClock seconds since 1970 on
    the controller's clock; ``*_timestamp``: the RobotWare 7.16 PTP time. ``missed``: seqnos
    skipped just before this one. ``rapid_dig_val``: ``RAPIDfromRobot.digVal`` (RobotWare 7;
    ``None`` if not sent), the same as ``message.rapid_from_robot.dig_val`` without building
    ``message``. ``message``: everything that arrived, in wire units (built on first use).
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
    rapid_dig_val: bool | None
    _message: _LazyMessage

    @property
    def message(self) -> RobotMessage:
        """The EgmRobot as decoded by :func:`~latsim_egm.codec.decode_robot` (typed mirror,
        wire units), built on first access: the reply path does not need it."""
        return self._message.get()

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
        self._encoder = CorrectionEncoder(self._robotware)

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
        robotware = self._robotware
        try:
            msg, wire = decode_robot(data, robotware)
        except MalformedDatagram as exc:
            c.malformed += 1
            return Malformed(now, len(data), str(exc))
        seqno, tm, mtype = wire[0], wire[1], wire[2]
        if seqno is None:
            c.missing_header += 1
            return Malformed(now, len(data), "EgmRobot without header.seqno")
        if mtype is not None and mtype is not MessageType.DATA:
            c.wrong_mtype += 1
            return Malformed(
                now, len(data), f"EgmRobot header.mtype is {mtype.name}, expected DATA"
            )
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
            elif self._restarted(_SEQNO_MOD - delta, seqno, tm):
                start = SessionStart.SEQNO_RESET if seqno == 0 else SessionStart.SEQNO_BACKWARDS
            else:
                c.reordered += 1
                return Stale(now, seqno, last, "reordered")
        feedback = self._feedback_event(msg, wire, now, start, missed)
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
        if tm is not None:
            self._last_tm = tm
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
        msg: Any,
        wire: _RobotWire,
        now: float,
        start: SessionStart | None,
        missed: int,
    ) -> Feedback:
        (
            seqno,
            tm,
            _,
            fb,
            planned,
            motor,
            mci,
            convergence,
            rapid,
            force,
            fc_active,
            utilization,
            unknown,
            dig_val,
        ) = wire
        pose, fb_invalid, joints, fb_time, fb_timestamp = fb
        planned_pose, planned_invalid, planned_joints, planned_time, planned_timestamp = planned
        self._c.invalid_poses += fb_invalid + planned_invalid
        warning = schema_mismatch(unknown, self._robotware)
        if warning is not None:
            self._c.schema_mismatches += 1
        assert seqno is not None
        return Feedback(
            received_at=now,
            seqno=seqno,
            tm_ms=tm,
            session_start=start,
            missed=missed,
            pose=pose,
            planned_pose=planned_pose,
            joints_deg=joints,
            planned_joints_deg=planned_joints,
            feedback_time=fb_time,
            planned_time=planned_time,
            feedback_timestamp=fb_timestamp,
            planned_timestamp=planned_timestamp,
            motor_state=motor,
            rapid_state=rapid,
            mci_state=mci,
            convergence_met=convergence,
            utilization_rate=utilization,
            measured_force=force,
            force_control_active=fc_active,
            schema_warning=warning,
            rapid_dig_val=dig_val,
            _message=_LazyMessage(msg, self._robotware),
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
        x, y, z = target.position
        data = self._encoder.encode(
            seqno,
            stamp,
            (x * 1000.0, y * 1000.0, z * 1000.0),  # CartesianPose.to_wire
            target.orientation,
            speed_out.to_wire() if speed_out is not None else None,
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


_Motion = tuple[CartesianPose | None, bool, Floats | None, float | None, float | None]
"""A motion as the session reads it: pose, whether a sent pose was invalid, joints (deg),
EgmClock time and PTP timestamp (s)."""
_RobotWire = tuple[
    int | None,
    int | None,
    MessageType | None,
    _Motion,
    _Motion,
    MotorState | None,
    MciState | None,
    bool | None,
    RapidExecState | None,
    Floats | None,
    bool | None,
    float | None,
    tuple[Any, ...],
    bool | None,
]
"""What :class:`Feedback` takes from an EgmRobot, in :func:`_read_robot`'s order."""

_MESSAGE_TYPES = {int(m): m for m in MessageType}
_MOTOR_STATES = {int(m): m for m in MotorState}
_MCI_STATES = {int(m): m for m in MciState}
_RAPID_STATES = {int(m): m for m in RapidExecState}
_NO_MOTION: _Motion = (None, False, None, None, None)


def _read_motion(m: Any, rw7_mode: bool) -> _Motion:
    """The :class:`Feedback` values of an EgmFeedBack / EgmPlanned, read straight from the
    protobuf message (the values :func:`~latsim_egm.codec.decode_robot`'s
    :class:`~latsim_egm.codec.Motion` would give, without building it)."""
    has = m.HasField
    pose: CartesianPose | None = None
    invalid = False
    if has("cartesian"):
        c = m.cartesian
        if c.HasField("pos") and c.HasField("orient"):
            p, q = c.pos, c.orient
            pose = _pose_from_wire(p.x, p.y, p.z, q.u0, q.u1, q.u2, q.u3)
        invalid = pose is None
    joints = tuple(m.joints.joints) if has("joints") else None
    time: float | None = None
    if has("time"):
        clock = m.time
        time = clock.sec + clock.usec * 1e-6  # codec.Clock.seconds
    timestamp: float | None = None
    if rw7_mode and has("timeStamp"):
        stamp = m.timeStamp
        if stamp.HasField("sec"):  # codec.Timestamp.seconds
            timestamp = stamp.sec + (stamp.nsec if stamp.HasField("nsec") else 0) * 1e-9
    return pose, invalid, joints, time, timestamp


def decode_robot(data: bytes, robotware: RobotWare) -> tuple[Any, _RobotWire]:
    """The session's decode of an EgmRobot datagram: the parsed protobuf message (for
    :attr:`Feedback.message`, built from it on first use) and what :class:`Feedback` takes
    from it, the values :func:`latsim_egm.codec.decode_robot` would give.

    :raises MalformedDatagram: exactly where :func:`latsim_egm.codec.decode_robot` does.
    """
    msg = parse_robot(data, robotware)
    try:
        return msg, _read_robot(msg, robotware)
    except Exception:
        # The fast reader only fails where the typed mirror does: let that say why.
        robot_from_proto(msg, robotware)
        raise


def _read_robot(msg: Any, robotware: RobotWare) -> _RobotWire:
    """Everything :class:`Feedback` needs from a :func:`~latsim_egm.codec.parse_robot`
    message, without the typed mirror (the reply path's decode). Raises only where
    :func:`~latsim_egm.codec.robot_from_proto` does."""
    rw7_mode = robotware is RobotWare.RW7
    has = msg.HasField
    seqno = tm = mtype = None
    if has("header"):
        h = msg.header
        hhas = h.HasField
        seqno = h.seqno if hhas("seqno") else None
        tm = h.tm if hhas("tm") else None
        mtype = _MESSAGE_TYPES[h.mtype] if hhas("mtype") else None
    force: Floats | None = None
    fc_active: bool | None = None
    if has("measuredForce"):
        f = msg.measuredForce
        force = tuple(f.force)
        fc_active = f.fcActive if rw7_mode and f.HasField("fcActive") else None
    rw6_utilization, unknown = robot_unknown_fields(msg, robotware)
    dig_val: bool | None = None
    if rw7_mode:
        utilization = msg.utilizationRate if has("utilizationRate") else None
        if has("RAPIDfromRobot"):
            r = msg.RAPIDfromRobot
            dig_val = r.digVal if r.HasField("digVal") else None
    else:
        utilization = rw6_utilization
    return (
        seqno,
        tm,
        mtype,
        _read_motion(msg.feedBack, rw7_mode) if has("feedBack") else _NO_MOTION,
        _read_motion(msg.planned, rw7_mode) if has("planned") else _NO_MOTION,
        _MOTOR_STATES[msg.motorState.state] if has("motorState") else None,
        _MCI_STATES[msg.mciState.state] if has("mciState") else None,
        msg.mciConvergenceMet if has("mciConvergenceMet") else None,
        _RAPID_STATES[msg.rapidExecState.state] if has("rapidExecState") else None,
        force,
        fc_active,
        utilization,
        unknown,
        dig_val,
    )
