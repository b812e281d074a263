"""EGM wire codec: exact, typed mirrors of EgmRobot and EgmSensor for either RobotWare schema.

The values here are what is on the wire, in the wire's units: positions in mm, Euler angles
and joints in degrees, quaternions ``(u0, u1, u2, u3)`` (``u0`` the scalar) as sent, EgmClock
as ``sec`` / ``usec``. Every proto2 ``optional`` keeps its presence: ``None`` means absent, so
``decode(encode(m)) == m`` exactly (doubles travel as 8 bytes). SI units and the protocol's
rules (sequence numbers, first-message hold) live in :mod:`latsim_egm.session`.

The RobotWare generation is configuration (:class:`RobotWare`), never guessed: the two
schemas differ in ways that parse without error but lose data (the measured force is
renumbered). Fields the chosen schema does not declare are reported in ``unknown_fields``,
and :func:`schema_mismatch` names the likely cause. One extension: RobotWare 6.10 and later
send ``EgmRobot.utilizationRate = 10`` (a double), which the RobotWare 6.08 file does not
declare; in RW6 mode this codec reads and writes it as field 10 all the same.

Decoding raises :class:`MalformedDatagram` and nothing else for any input bytes: protobuf's
parser errors, missing ``required`` fields (which protobuf's Python parser accepts, reading
them as 0, and ABB's C++ parser rejects) and anything unexpected from the C extension are
turned into it. Encoding raises ``ValueError`` for a
value the schema cannot carry (a RobotWare 7 field in RW6 mode, an out-of-range integer).
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass, field
from typing import Any

from google.protobuf import unknown_fields as _unknown
from google.protobuf.message import Message
from latsim.errors import ConfigError, LatsimError

from latsim_egm.proto import rw6, rw7

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
Floats = tuple[float, ...]

_WIRE_TYPES = {0: "varint", 1: "fixed64", 2: "bytes", 3: "group", 5: "fixed32"}
_UTILIZATION_RATE = 10
_UTILIZATION_TAG = bytes([(_UTILIZATION_RATE << 3) | 1])
_DOUBLE = struct.Struct("<d")
_UINT64 = struct.Struct("<Q")


class RobotWare(enum.IntEnum):
    """The RobotWare generation of the controller, which selects the ``egm.proto`` schema."""

    RW6 = 6
    RW7 = 7

    @classmethod
    def parse(cls, value: object, source: str = "robotware") -> RobotWare:
        """``6``, ``7``, ``"6"``, ``"7"``, ``"rw6"`` or ``"RW7"`` as a :class:`RobotWare`.

        :param source: the flag or key the value came from, for the error message.
        :raises ConfigError: for anything else.
        """
        text = str(value).strip().lower().removeprefix("rw")
        if text in ("6", "7"):
            return cls(int(text))
        raise ConfigError(
            f"{source}: expected 6 or 7 (the controller's RobotWare generation), got {value!r}"
        )


class MessageType(enum.IntEnum):
    """``EgmHeader.MessageType``."""

    UNDEFINED = 0
    COMMAND = 1
    DATA = 2
    CORRECTION = 3
    PATH_CORRECTION = 4


class MotorState(enum.IntEnum):
    """``EgmMotorState.MotorStateType``."""

    UNDEFINED = 0
    ON = 1
    OFF = 2


class MciState(enum.IntEnum):
    """``EgmMCIState.MCIStateType``: the state of EGM motion (MCI) on the controller."""

    UNDEFINED = 0
    ERROR = 1
    STOPPED = 2
    RUNNING = 3


class RapidExecState(enum.IntEnum):
    """``EgmRapidCtrlExecState.RapidCtrlExecStateType``."""

    UNDEFINED = 0
    STOPPED = 1
    RUNNING = 2


class MalformedDatagram(LatsimError, ValueError):
    """A datagram that is not a valid message of the configured schema."""


@dataclass(frozen=True)
class UnknownField:
    """A field the schema did not declare: where (dotted field names), number, wire type."""

    path: str
    number: int
    wire_type: str

    def __str__(self) -> str:
        where = f"{self.path}." if self.path else ""
        return f"{where}{self.number} ({self.wire_type})"


@dataclass(frozen=True)
class Header:
    """``EgmHeader``: ``seqno`` (+1 per message), ``tm`` (ms), ``mtype``."""

    seqno: int | None = None
    tm: int | None = None
    mtype: MessageType | None = None


@dataclass(frozen=True)
class Clock:
    """``EgmClock``: seconds and microseconds since 1970-01-01 (both required)."""

    sec: int
    usec: int

    @property
    def seconds(self) -> float:
        """The time as float seconds since 1970 (microsecond resolution survives)."""
        return self.sec + self.usec * 1e-6


@dataclass(frozen=True)
class Timestamp:
    """``EgmTimestamp`` (RobotWare 7.16, IEEE 1588): seconds and nanoseconds."""

    sec: int | None = None
    nsec: int | None = None

    @property
    def seconds(self) -> float | None:
        """Float seconds, or ``None`` if ``sec`` is absent."""
        if self.sec is None:
            return None
        return self.sec + (self.nsec or 0) * 1e-9


@dataclass(frozen=True)
class WirePose:
    """``EgmPose``: ``pos`` in mm, ``orient`` quaternion ``(u0, u1, u2, u3)``, ``euler`` in deg.

    If a sensor sends both ``orient`` and ``euler``, the controller uses ``euler``.
    """

    pos: Vec3 | None = None
    orient: Quat | None = None
    euler: Vec3 | None = None


@dataclass(frozen=True)
class Motion:
    """``EgmPlanned`` or ``EgmFeedBack`` (same layout): joints (deg), pose, external joints.

    ``time`` is when the robot will be (planned) or was (feedback) there; ``timestamp`` is
    RobotWare 7 only.
    """

    joints: Floats | None = None
    cartesian: WirePose | None = None
    external_joints: Floats | None = None
    time: Clock | None = None
    timestamp: Timestamp | None = None


@dataclass(frozen=True)
class SpeedRef:
    """``EgmSpeedRef``: joint (deg/s) or Cartesian (mm/s, deg/s) speed feed-forward."""

    joints: Floats | None = None
    cartesians: Floats | None = None
    external_joints: Floats | None = None


@dataclass(frozen=True)
class MeasuredForce:
    """``EgmMeasuredForce``: force/torque values (N, Nm); ``fc_active`` is RobotWare 7 only."""

    force: Floats = ()
    fc_active: bool | None = None


@dataclass(frozen=True)
class CollisionInfo:
    """``EgmCollisionInfo`` (RobotWare 7): ``collsionTriggered`` and ``collDetQuota``."""

    triggered: bool | None = None
    quota: Floats = ()


@dataclass(frozen=True)
class RapidData:
    """``EgmRAPIDdata`` (RobotWare 7): ``digVal`` and up to 40 ``dnum``."""

    dig_val: bool | None = None
    dnum: Floats = ()


@dataclass(frozen=True)
class RobotMessage:
    """``EgmRobot``, controller to sensor. ``unknown_fields`` is filled by decoding only."""

    header: Header | None = None
    feedback: Motion | None = None
    planned: Motion | None = None
    motor_state: MotorState | None = None
    mci_state: MciState | None = None
    mci_convergence_met: bool | None = None
    test_signals: Floats | None = None
    rapid_exec_state: RapidExecState | None = None
    measured_force: MeasuredForce | None = None
    utilization_rate: float | None = None
    move_index: int | None = None
    collision_info: CollisionInfo | None = None
    rapid_from_robot: RapidData | None = None
    torque_ref: Floats | None = None
    unknown_fields: tuple[UnknownField, ...] = field(default=(), compare=False)


@dataclass(frozen=True)
class SensorMessage:
    """``EgmSensor``, sensor to controller. ``unknown_fields`` is filled by decoding only."""

    header: Header | None = None
    planned: Motion | None = None
    speed_ref: SpeedRef | None = None
    rapid_to_robot: RapidData | None = None
    unknown_fields: tuple[UnknownField, ...] = field(default=(), compare=False)


# --- decoding -------------------------------------------------------------------------------


def decode_robot(data: bytes, robotware: RobotWare) -> RobotMessage:
    """Parse an EgmRobot datagram with the ``robotware`` schema.

    :raises MalformedDatagram: if it does not parse (and for nothing else).
    """
    return robot_from_proto(parse_robot(data, robotware), robotware)


def parse_robot(data: bytes, robotware: RobotWare) -> Any:
    """The first half of :func:`decode_robot`: the parsed, ``required``-checked protobuf
    EgmRobot of the ``robotware`` schema (for readers that take only a few fields from it).

    :raises MalformedDatagram: if it does not parse (and for nothing else).
    """
    return _parse(data, rw7.EgmRobot if robotware is RobotWare.RW7 else rw6.EgmRobot)


def robot_unknown_fields(
    msg: Any, robotware: RobotWare
) -> tuple[float | None, tuple[UnknownField, ...]]:
    """The RobotWare 6 ``utilizationRate`` (``None`` in RW7 mode or if absent) and the
    unknown fields of a :func:`parse_robot` message, as :func:`decode_robot` reports them."""
    unknown = _unknown_fields(
        (msg, ""),
        (msg.feedBack, "feedBack"),
        (msg.planned, "planned"),
        (msg.measuredForce, "measuredForce"),
    )
    if robotware is not RobotWare.RW7 and unknown:
        return _rw6_utilization(msg, unknown)
    return None, unknown


def robot_from_proto(msg: Any, robotware: RobotWare) -> RobotMessage:
    """The second half of :func:`decode_robot`: the typed mirror of a :func:`parse_robot`
    message.

    :raises MalformedDatagram: if a value has no typed counterpart (and for nothing else).
    """
    rw7_mode = robotware is RobotWare.RW7
    try:
        get = {d.name: v for d, v in msg.ListFields()}.get
        rw6_utilization, unknown = robot_unknown_fields(msg, robotware)
        utilization = get("utilizationRate") if rw7_mode else rw6_utilization
        header, feedback, planned = get("header"), get("feedBack"), get("planned")
        motor, mci, rapid = get("motorState"), get("mciState"), get("rapidExecState")
        signals, force, torque = get("testSignals"), get("measuredForce"), get("torqueRef")
        collision = get("CollisionInfo")
        return RobotMessage(
            header=_header(header) if header is not None else None,
            feedback=_motion(feedback, rw7_mode) if feedback is not None else None,
            planned=_motion(planned, rw7_mode) if planned is not None else None,
            motor_state=MotorState(motor.state) if motor is not None else None,
            mci_state=MciState(mci.state) if mci is not None else None,
            mci_convergence_met=get("mciConvergenceMet"),
            test_signals=tuple(signals.signals) if signals is not None else None,
            rapid_exec_state=RapidExecState(rapid.state) if rapid is not None else None,
            measured_force=(
                MeasuredForce(
                    force=tuple(force.force),
                    fc_active=force.fcActive if rw7_mode and force.HasField("fcActive") else None,
                )
                if force is not None
                else None
            ),
            utilization_rate=utilization,
            move_index=get("moveIndex"),
            collision_info=(
                CollisionInfo(
                    triggered=(
                        collision.collsionTriggered
                        if collision.HasField("collsionTriggered")
                        else None
                    ),
                    quota=tuple(collision.collDetQuota),
                )
                if collision is not None
                else None
            ),
            rapid_from_robot=_rapid_data(get("RAPIDfromRobot")),
            torque_ref=tuple(torque.joints) if torque is not None else None,
            unknown_fields=unknown,
        )
    except Exception as exc:  # a datagram must never escape as anything else
        raise MalformedDatagram(f"EgmRobot: {type(exc).__name__}: {exc}") from exc


def decode_sensor(data: bytes, robotware: RobotWare) -> SensorMessage:
    """Parse an EgmSensor datagram with the ``robotware`` schema.

    :raises MalformedDatagram: if it does not parse (and for nothing else).
    """
    rw7_mode = robotware is RobotWare.RW7
    msg = _parse(data, rw7.EgmSensor if rw7_mode else rw6.EgmSensor)
    try:
        speed_ref = None
        if msg.HasField("speedRef"):
            ref = msg.speedRef
            speed_ref = SpeedRef(
                joints=tuple(ref.joints.joints) if ref.HasField("joints") else None,
                cartesians=(tuple(ref.cartesians.value) if ref.HasField("cartesians") else None),
                external_joints=(
                    tuple(ref.externalJoints.joints) if ref.HasField("externalJoints") else None
                ),
            )
        return SensorMessage(
            header=_header(msg.header) if msg.HasField("header") else None,
            planned=_motion(msg.planned, rw7_mode) if msg.HasField("planned") else None,
            speed_ref=speed_ref,
            rapid_to_robot=_rapid_data(msg.RAPIDtoRobot)
            if rw7_mode and msg.HasField("RAPIDtoRobot")
            else None,
            unknown_fields=_unknown_fields((msg, ""), (msg.planned, "planned")),
        )
    except Exception as exc:  # a datagram must never escape as anything else
        raise MalformedDatagram(f"EgmSensor: {type(exc).__name__}: {exc}") from exc


def _parse(data: bytes, cls: Any) -> Any:
    msg = cls()
    try:
        msg.ParseFromString(data)
    except Exception as exc:  # DecodeError, or anything the C parser raises
        raise MalformedDatagram(
            f"{cls.DESCRIPTOR.name}: {len(data)} bytes do not parse: {exc}"
        ) from exc
    # protobuf's Python parser does not enforce proto2 `required` (ABB's C++ parser does):
    # a pose without its z would otherwise read as z = 0.
    if not msg.IsInitialized():
        missing = ", ".join(msg.FindInitializationErrors())
        raise MalformedDatagram(f"{cls.DESCRIPTOR.name}: required fields missing: {missing}")
    return msg


def _header(h: Any) -> Header:
    get = {d.name: v for d, v in h.ListFields()}.get
    mtype = get("mtype")
    return Header(
        seqno=get("seqno"), tm=get("tm"), mtype=MessageType(mtype) if mtype is not None else None
    )


def _motion(m: Any, rw7_mode: bool) -> Motion:
    present = {d.name: v for d, v in m.ListFields()}
    cartesian = None
    c = present.get("cartesian")
    if c is not None:
        parts = {d.name: v for d, v in c.ListFields()}
        p, q, e = parts.get("pos"), parts.get("orient"), parts.get("euler")
        cartesian = WirePose(
            pos=(p.x, p.y, p.z) if p is not None else None,
            orient=(q.u0, q.u1, q.u2, q.u3) if q is not None else None,
            euler=(e.x, e.y, e.z) if e is not None else None,
        )
    timestamp = None
    t = present.get("timeStamp") if rw7_mode else None
    if t is not None:
        timestamp = Timestamp(
            sec=t.sec if t.HasField("sec") else None,
            nsec=t.nsec if t.HasField("nsec") else None,
        )
    joints, external, clock = (
        present.get("joints"),
        present.get("externalJoints"),
        present.get("time"),
    )
    return Motion(
        joints=tuple(joints.joints) if joints is not None else None,
        cartesian=cartesian,
        external_joints=tuple(external.joints) if external is not None else None,
        time=Clock(clock.sec, clock.usec) if clock is not None else None,
        timestamp=timestamp,
    )


def _rapid_data(r: Any) -> RapidData | None:
    if r is None:
        return None
    return RapidData(dig_val=r.digVal if r.HasField("digVal") else None, dnum=tuple(r.dnum))


def _unknown_fields(*where: tuple[Message, str]) -> tuple[UnknownField, ...]:
    """Unknown fields of the messages where the RobotWare schemas differ (cheap when none)."""
    found: list[UnknownField] = []
    for msg, path in where:
        fields = _unknown.UnknownFieldSet(msg)
        for i in range(len(fields)):
            f = fields[i]
            found.append(
                UnknownField(path, f.field_number, _WIRE_TYPES.get(f.wire_type, str(f.wire_type)))
            )
    return tuple(found)


def _rw6_utilization(
    msg: Message, unknown: tuple[UnknownField, ...]
) -> tuple[float | None, tuple[UnknownField, ...]]:
    """RobotWare >= 6.10's ``utilizationRate = 10`` from the 6.08 schema's unknown fields."""
    rate = None
    fields = _unknown.UnknownFieldSet(msg)
    for i in range(len(fields)):
        f = fields[i]
        if f.field_number == _UTILIZATION_RATE and f.wire_type == 1:
            rate = _DOUBLE.unpack(_UINT64.pack(f.data))[0]  # the last one wins, as in proto2
    rest = tuple(
        u
        for u in unknown
        if not (u.path == "" and u.number == _UTILIZATION_RATE and u.wire_type == "fixed64")
    )
    return rate, rest


def schema_mismatch(
    unknown: tuple[UnknownField, ...], robotware: RobotWare, message: str = "EgmRobot"
) -> str | None:
    """Why a decoded message carried ``unknown`` fields, or ``None`` if it carried none.

    Points at the other RobotWare schema when the fields are the ones it declares there:
    the schema must match the controller, or those fields (the measured force above all)
    are silently lost.
    """
    if not unknown:
        return None
    names = ", ".join(dict.fromkeys(str(u) for u in unknown))
    keys = {(u.path, u.number, u.wire_type) for u in unknown}
    if any(
        path in ("feedBack", "planned") and number == 4 and wire == "varint"
        for path, number, wire in keys
    ):
        return (
            f"{message} has fields of the EGM V1.0 schema (RobotWare < 6.07, not supported): "
            f"{names}"
        )
    if robotware is RobotWare.RW6:
        rw7_only = {("", n) for n in (11, 12, 13, 14)} | {
            ("measuredForce", 1),
            ("measuredForce", 2),
            ("feedBack", 5),
            ("planned", 5),
        }
        if message == "EgmSensor":
            rw7_only = {("", 4), ("planned", 5)}
        if any((u.path, u.number) in rw7_only for u in unknown):
            return (
                f"{message} has fields of the RobotWare 7 schema, which the configured "
                f"RobotWare 6 schema drops (is the controller RobotWare 7?): {names}"
            )
    elif ("measuredForce", 1, "fixed64") in keys:
        return (
            f"{message} has the RobotWare 6 measured-force layout (force = 1), which the "
            f"configured RobotWare 7 schema drops (is the controller RobotWare 6?): {names}"
        )
    return f"{message} has fields the RobotWare {int(robotware)} schema does not declare: {names}"


# --- encoding -------------------------------------------------------------------------------


def encode_robot(message: RobotMessage, robotware: RobotWare) -> bytes:
    """Serialise an EgmRobot with the ``robotware`` schema.

    :raises ValueError: for a field the schema does not have (RobotWare 7 fields in RW6 mode,
        except ``utilization_rate``) or a value out of its type's range.
    """
    rw7_mode = robotware is RobotWare.RW7
    if not rw7_mode:
        _reject_rw7_robot_fields(message)
    msg: Any = (rw7 if rw7_mode else rw6).EgmRobot()
    if message.header is not None:
        _set_header(msg.header, message.header)
    if message.feedback is not None:
        _set_motion(msg.feedBack, message.feedback)
    if message.planned is not None:
        _set_motion(msg.planned, message.planned)
    if message.motor_state is not None:
        msg.motorState.state = int(message.motor_state)
    if message.mci_state is not None:
        msg.mciState.state = int(message.mci_state)
    if message.mci_convergence_met is not None:
        msg.mciConvergenceMet = message.mci_convergence_met
    if message.test_signals is not None:
        msg.testSignals.SetInParent()
        msg.testSignals.signals.extend(message.test_signals)
    if message.rapid_exec_state is not None:
        msg.rapidExecState.state = int(message.rapid_exec_state)
    if message.measured_force is not None:
        msg.measuredForce.SetInParent()
        msg.measuredForce.force.extend(message.measured_force.force)
        if message.measured_force.fc_active is not None:
            msg.measuredForce.fcActive = message.measured_force.fc_active
    if rw7_mode:
        if message.utilization_rate is not None:
            msg.utilizationRate = message.utilization_rate
        if message.move_index is not None:
            msg.moveIndex = message.move_index
        if message.collision_info is not None:
            msg.CollisionInfo.SetInParent()
            if message.collision_info.triggered is not None:
                msg.CollisionInfo.collsionTriggered = message.collision_info.triggered
            msg.CollisionInfo.collDetQuota.extend(message.collision_info.quota)
        if message.rapid_from_robot is not None:
            _set_rapid_data(msg.RAPIDfromRobot, message.rapid_from_robot)
        if message.torque_ref is not None:
            msg.torqueRef.SetInParent()
            msg.torqueRef.joints.extend(message.torque_ref)
    data: bytes = msg.SerializeToString()
    if not rw7_mode and message.utilization_rate is not None:
        # Fields may come in any order on the wire; RobotWare >= 6.10 sends this one.
        data += _UTILIZATION_TAG + _DOUBLE.pack(message.utilization_rate)
    return data


def encode_sensor(message: SensorMessage, robotware: RobotWare) -> bytes:
    """Serialise an EgmSensor with the ``robotware`` schema.

    :raises ValueError: for a field the schema does not have (``rapid_to_robot`` or a
        ``timestamp`` in RW6 mode) or a value out of its type's range.
    """
    rw7_mode = robotware is RobotWare.RW7
    if not rw7_mode:
        if message.rapid_to_robot is not None:
            raise ValueError("EgmSensor.RAPIDtoRobot is not in the RobotWare 6 schema")
        if message.planned is not None and message.planned.timestamp is not None:
            raise ValueError("EgmPlanned.timeStamp is not in the RobotWare 6 schema")
    msg: Any = (rw7 if rw7_mode else rw6).EgmSensor()
    if message.header is not None:
        _set_header(msg.header, message.header)
    if message.planned is not None:
        _set_motion(msg.planned, message.planned)
    if message.speed_ref is not None:
        ref = message.speed_ref
        msg.speedRef.SetInParent()
        if ref.joints is not None:
            msg.speedRef.joints.SetInParent()
            msg.speedRef.joints.joints.extend(ref.joints)
        if ref.cartesians is not None:
            msg.speedRef.cartesians.SetInParent()
            msg.speedRef.cartesians.value.extend(ref.cartesians)
        if ref.external_joints is not None:
            msg.speedRef.externalJoints.SetInParent()
            msg.speedRef.externalJoints.joints.extend(ref.external_joints)
    if message.rapid_to_robot is not None:
        _set_rapid_data(msg.RAPIDtoRobot, message.rapid_to_robot)
    data: bytes = msg.SerializeToString()
    return data


_CORRECTION = int(MessageType.CORRECTION)


class CorrectionEncoder:
    """The session's reply, fast: one reused protobuf EgmSensor, cleared and set per call.

    :meth:`encode` gives the same bytes as :func:`encode_sensor` of
    ``SensorMessage(header=Header(seqno, tm, MessageType.CORRECTION),
    planned=Motion(cartesian=WirePose(pos=pos, orient=orient)),
    speed_ref=SpeedRef(cartesians=speed) if speed is not None else None)``, without the
    typed mirror in between. Not thread-safe (one per session).
    """

    def __init__(self, robotware: RobotWare) -> None:
        self._msg: Any = (rw7 if robotware is RobotWare.RW7 else rw6).EgmSensor()

    def encode(self, seqno: int, tm: int, pos: Vec3, orient: Quat, speed: Floats | None) -> bytes:
        """The EgmSensor bytes (``pos`` mm, ``orient`` ``(u0..u3)``, ``speed`` mm/s, deg/s).

        :raises ValueError: for a ``seqno`` or ``tm`` outside uint32.
        """
        msg = self._msg
        msg.Clear()
        header = msg.header
        header.seqno = seqno
        header.tm = tm
        header.mtype = _CORRECTION
        cartesian = msg.planned.cartesian
        p = cartesian.pos
        p.x, p.y, p.z = pos
        q = cartesian.orient
        q.u0, q.u1, q.u2, q.u3 = orient
        if speed is not None:
            cartesians = msg.speedRef.cartesians
            cartesians.SetInParent()
            cartesians.value.extend(speed)
        data: bytes = msg.SerializeToString()
        return data


def _reject_rw7_robot_fields(message: RobotMessage) -> None:
    present = [
        name
        for name, value in (
            ("moveIndex", message.move_index),
            ("CollisionInfo", message.collision_info),
            ("RAPIDfromRobot", message.rapid_from_robot),
            ("torqueRef", message.torque_ref),
        )
        if value is not None
    ]
    if message.measured_force is not None and message.measured_force.fc_active is not None:
        present.append("measuredForce.fcActive")
    for name, motion in (("feedBack", message.feedback), ("planned", message.planned)):
        if motion is not None and motion.timestamp is not None:
            present.append(f"{name}.timeStamp")
    if present:
        raise ValueError(f"EgmRobot fields not in the RobotWare 6 schema: {', '.join(present)}")


def _set_header(h: Any, header: Header) -> None:
    h.SetInParent()
    if header.seqno is not None:
        h.seqno = header.seqno
    if header.tm is not None:
        h.tm = header.tm
    if header.mtype is not None:
        h.mtype = int(header.mtype)


def _set_motion(m: Any, motion: Motion) -> None:
    m.SetInParent()
    if motion.joints is not None:
        m.joints.SetInParent()
        m.joints.joints.extend(motion.joints)
    if motion.cartesian is not None:
        c = m.cartesian
        c.SetInParent()
        pose = motion.cartesian
        if pose.pos is not None:
            c.pos.x, c.pos.y, c.pos.z = pose.pos
        if pose.orient is not None:
            c.orient.u0, c.orient.u1, c.orient.u2, c.orient.u3 = pose.orient
        if pose.euler is not None:
            c.euler.x, c.euler.y, c.euler.z = pose.euler
    if motion.external_joints is not None:
        m.externalJoints.SetInParent()
        m.externalJoints.joints.extend(motion.external_joints)
    if motion.time is not None:
        m.time.sec = motion.time.sec
        m.time.usec = motion.time.usec
    if motion.timestamp is not None:
        m.timeStamp.SetInParent()
        if motion.timestamp.sec is not None:
            m.timeStamp.sec = motion.timestamp.sec
        if motion.timestamp.nsec is not None:
            m.timeStamp.nsec = motion.timestamp.nsec


def _set_rapid_data(r: Any, data: RapidData) -> None:
    r.SetInParent()
    if data.dig_val is not None:
        r.digVal = data.dig_val
    r.dnum.extend(data.dnum)
