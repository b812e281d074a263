"""The session's fast paths give what the generic codec path gave, value for value, bit for bit.

The reference here is the session as it was before the fast paths: ``codec.decode_robot`` into
the typed mirror, then :class:`Feedback` from the mirror; ``codec.encode_sensor`` of a
:class:`SensorMessage` for every reply; the genexpr versions of the pose helpers.
"""

from __future__ import annotations

import math
import pickle
import struct
from dataclasses import fields, is_dataclass
from typing import Any

import pytest
from egm_strategies import doubles, robot_messages
from hypothesis import given, settings
from hypothesis import strategies as st

from latsim_egm.codec import (
    CorrectionEncoder,
    Header,
    MalformedDatagram,
    MessageType,
    Motion,
    RobotMessage,
    RobotWare,
    SensorMessage,
    SpeedRef,
    WirePose,
    decode_robot,
    encode_robot,
    encode_sensor,
    schema_mismatch,
)
from latsim_egm.session import (
    CartesianPose,
    CartesianVelocity,
    EgmSession,
    Feedback,
    Malformed,
    SessionStart,
)

BOTH = pytest.mark.parametrize("rw", list(RobotWare), ids=["rw6", "rw7"])
OTHER = {RobotWare.RW6: RobotWare.RW7, RobotWare.RW7: RobotWare.RW6}


def canon(value: object) -> object:
    """A comparable form in which floats compare by their bits (NaN payloads, -0.0)."""
    if isinstance(value, float):
        return ("f", struct.pack("<d", value))
    if isinstance(value, dict):
        return tuple((k, canon(v)) for k, v in value.items())
    if isinstance(value, tuple | list):
        return tuple(canon(v) for v in value)
    if is_dataclass(value) and not isinstance(value, type):
        parts = ((f.name, canon(getattr(value, f.name))) for f in fields(value))
        return (type(value).__name__, *parts)
    return (type(value).__name__, value)


# --- the reference: the pre-fast-path session, written against the typed mirror ------------


def _old_is_valid(pose: CartesianPose) -> bool:
    return all(math.isfinite(v) for v in (*pose.position, *pose.orientation)) and (
        math.hypot(*pose.orientation) >= 1e-6
    )


def _old_normalised(pose: CartesianPose) -> CartesianPose:
    norm = math.hypot(*pose.orientation)
    w, x, y, z = pose.orientation
    return CartesianPose(pose.position, (w / norm, x / norm, y / norm, z / norm))


def _old_from_wire(pose: WirePose | None) -> CartesianPose | None:
    if pose is None or pose.pos is None or pose.orient is None:
        return None
    x, y, z = pose.pos
    candidate = CartesianPose((x / 1000.0, y / 1000.0, z / 1000.0), pose.orient)
    return _old_normalised(candidate) if _old_is_valid(candidate) else None


def reference_receive(data: bytes, rw: RobotWare, now: float) -> tuple[Any, int, int]:
    """A fresh session's first event, the old way: (event fields, invalid poses, mismatches);
    for a Feedback, the fields without ``message`` and the mirror itself."""
    try:
        message = decode_robot(data, rw)
    except MalformedDatagram as exc:
        return Malformed(now, len(data), str(exc)), 0, 0
    header = message.header
    if header is None or header.seqno is None:
        return Malformed(now, len(data), "EgmRobot without header.seqno"), 0, 0
    if header.mtype is not None and header.mtype is not MessageType.DATA:
        reason = f"EgmRobot header.mtype is {header.mtype.name}, expected DATA"
        return Malformed(now, len(data), reason), 0, 0
    fb = message.feedback or Motion()
    planned = message.planned or Motion()
    pose = _old_from_wire(fb.cartesian)
    planned_pose = _old_from_wire(planned.cartesian)
    invalid = (fb.cartesian is not None and pose is None) + (
        planned.cartesian is not None and planned_pose is None
    )
    warning = schema_mismatch(message.unknown_fields, rw)
    force = message.measured_force
    rapid = message.rapid_from_robot
    values = {
        "received_at": now,
        "seqno": header.seqno,
        "tm_ms": header.tm,
        "session_start": SessionStart.FIRST_MESSAGE,
        "missed": 0,
        "pose": pose,
        "planned_pose": planned_pose,
        "joints_deg": fb.joints,
        "planned_joints_deg": planned.joints,
        "feedback_time": fb.time.seconds if fb.time is not None else None,
        "planned_time": planned.time.seconds if planned.time is not None else None,
        "feedback_timestamp": fb.timestamp.seconds if fb.timestamp is not None else None,
        "planned_timestamp": planned.timestamp.seconds if planned.timestamp is not None else None,
        "motor_state": message.motor_state,
        "rapid_state": message.rapid_exec_state,
        "mci_state": message.mci_state,
        "convergence_met": message.mci_convergence_met,
        "utilization_rate": message.utilization_rate,
        "measured_force": force.force if force is not None else None,
        "force_control_active": force.fc_active if force is not None else None,
        "schema_warning": warning,
        "rapid_dig_val": rapid.dig_val if rapid is not None else None,
    }
    return (values, message), invalid, int(warning is not None)


def assert_same_first_event(data: bytes, rw: RobotWare) -> None:
    session = EgmSession(rw)
    event = session.receive(data, 12.5)
    expected, invalid, mismatches = reference_receive(data, rw, 12.5)
    stats = session.stats
    assert stats.internal_errors == 0
    assert stats.invalid_poses == invalid
    assert stats.schema_mismatches == mismatches
    if isinstance(expected, Malformed):
        assert event == expected
        return
    assert isinstance(event, Feedback)
    values, message = expected
    got = {f.name: getattr(event, f.name) for f in fields(event) if f.name != "_message"}
    assert canon(got) == canon(values)
    assert canon(event.message) == canon(message)
    assert event.message.unknown_fields == message.unknown_fields


def _varint(value: int) -> bytes:
    out = bytearray()
    while True:
        low, value = value & 0x7F, value >> 7
        out.append(low | (0x80 if value else 0))
        if not value:
            return bytes(out)


def _unknown_tail(draw: st.DrawFn) -> bytes:
    """Zero to three fields the schemas do not declare (numbers 20..40), any wire type."""
    tail = b""
    for _ in range(draw(st.integers(0, 3))):
        number = draw(st.integers(20, 40))
        kind = draw(st.sampled_from([0, 1, 2, 5]))  # varint, fixed64, bytes, fixed32
        tail += _varint(number << 3 | kind)
        if kind == 0:
            tail += _varint(draw(st.integers(0, 2**64 - 1)))
        elif kind == 1:
            tail += struct.pack("<d", draw(doubles(True)))
        elif kind == 2:
            payload = draw(st.binary(max_size=5))
            tail += _varint(len(payload)) + payload
        else:
            tail += draw(st.binary(min_size=4, max_size=4))
    return tail


@st.composite
def robot_datagrams(draw: st.DrawFn, rw: RobotWare) -> bytes:
    """EgmRobot bytes of either schema (so the other one's fields arrive as unknown), any
    field missing, NaN anywhere, unknown fields appended, or a truncated / bit-flipped one."""
    schema = draw(st.sampled_from([rw, OTHER[rw]]))
    data = encode_robot(draw(robot_messages(schema, allow_nan=True)), schema)
    data += _unknown_tail(draw)
    mangle = draw(st.sampled_from(["none", "none", "truncate", "flip"]))
    if mangle == "truncate" and data:
        data = data[: draw(st.integers(0, len(data) - 1))]
    elif mangle == "flip" and data:
        bit = draw(st.integers(0, 8 * len(data) - 1))
        flipped = bytearray(data)
        flipped[bit // 8] ^= 1 << (bit % 8)
        data = bytes(flipped)
    return data


@BOTH
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_fast_receive_equals_the_generic_decode(rw: RobotWare, data: st.DataObject) -> None:
    assert_same_first_event(data.draw(robot_datagrams(rw)), rw)


@BOTH
@settings(max_examples=200, deadline=None)
@given(data=st.binary(max_size=200))
def test_fast_receive_equals_the_generic_decode_for_any_bytes(rw: RobotWare, data: bytes) -> None:
    assert_same_first_event(data, rw)


@BOTH
def test_feedback_message_is_the_decoded_mirror_and_survives_pickle(rw: RobotWare) -> None:
    rw7 = rw is RobotWare.RW7
    message = RobotMessage(
        header=Header(seqno=3, tm=12, mtype=MessageType.DATA),
        feedback=Motion(cartesian=WirePose(pos=(1.0, 2.0, 3.0), orient=(1.0, 0.0, 0.0, 0.0))),
        move_index=9 if rw7 else None,
    )
    data = encode_robot(message, rw)
    first = EgmSession(rw).receive(data, 1.0)
    second = EgmSession(rw).receive(data, 1.0)
    assert isinstance(first, Feedback)
    assert first.message == decode_robot(data, rw)
    assert first == second
    assert hash(first) == hash(second)
    assert "move_index" in repr(first)
    assert pickle.loads(pickle.dumps(first)) == first


# --- replies ----------------------------------------------------------------------------------


def _maybe_nan_doubles() -> st.SearchStrategy[float]:
    return doubles(allow_nan=True)


@BOTH
@settings(max_examples=200, deadline=None)
@given(
    calls=st.lists(
        st.tuples(
            st.integers(0, 2**32 - 1),
            st.integers(0, 2**32 - 1),
            st.tuples(*[_maybe_nan_doubles()] * 3),
            st.tuples(*[_maybe_nan_doubles()] * 4),
            st.none() | st.tuples(*[_maybe_nan_doubles()] * 6),
        ),
        min_size=1,
        max_size=4,
    )
)
def test_reused_encoder_gives_encode_sensors_bytes(rw: RobotWare, calls: list[Any]) -> None:
    encoder = CorrectionEncoder(rw)  # one encoder for all calls: the reuse is what is tested
    for seqno, tm, pos, orient, speed in calls:
        expected = encode_sensor(
            SensorMessage(
                header=Header(seqno=seqno, tm=tm, mtype=MessageType.CORRECTION),
                planned=Motion(cartesian=WirePose(pos=pos, orient=orient)),
                speed_ref=SpeedRef(cartesians=speed) if speed is not None else None,
            ),
            rw,
        )
        assert encoder.encode(seqno, tm, pos, orient, speed) == expected


FINITE = st.floats(-1e3, 1e3)


@BOTH
@settings(max_examples=100, deadline=None)
@given(
    steps=st.lists(
        st.tuples(
            st.none() | st.tuples(*[doubles(True)] * 3),
            st.tuples(*[doubles(True)] * 4),
            st.none() | st.tuples(st.tuples(*[doubles(True)] * 3), st.tuples(*[FINITE] * 3)),
        ),
        min_size=1,
        max_size=5,
    )
)
def test_command_bytes_are_encode_sensor_of_what_the_reply_says(
    rw: RobotWare, steps: list[Any]
) -> None:
    session = EgmSession(rw)
    for k, (position, orientation, speed) in enumerate(steps):
        data = encode_robot(
            RobotMessage(
                header=Header(seqno=k, tm=4 * k, mtype=MessageType.DATA),
                feedback=Motion(cartesian=WirePose((1.0, 2.0, 3.0), (0.0, 1.0, 0.0, 0.0))),
            ),
            rw,
        )
        assert isinstance(session.receive(data, k * 0.004), Feedback)
        target = None if position is None else CartesianPose(position, orientation)
        velocity = None if speed is None else CartesianVelocity(*speed)
        reply = session.command(k * 0.004 + 1e-4, target, velocity)
        assert reply is not None
        expected = encode_sensor(
            SensorMessage(
                header=Header(seqno=reply.seqno, tm=reply.tm_ms, mtype=MessageType.CORRECTION),
                planned=Motion(cartesian=reply.pose.to_wire()),
                speed_ref=(
                    SpeedRef(cartesians=reply.speed.to_wire()) if reply.speed is not None else None
                ),
            ),
            rw,
        )
        assert reply.data == expected


# --- pose helpers -----------------------------------------------------------------------------


@settings(max_examples=300, deadline=None)
@given(
    pos=st.none() | st.tuples(*[doubles(True)] * 3),
    orient=st.none()
    | st.tuples(*[doubles(True)] * 4)
    | st.tuples(*[st.sampled_from([0.0, -0.0, 1e-7, 5e-7, 1e-6, 1.0])] * 4),
)
def test_pose_helpers_equal_the_genexpr_versions(
    pos: tuple[float, float, float] | None, orient: tuple[float, float, float, float] | None
) -> None:
    wire = WirePose(pos=pos, orient=orient)
    assert canon(CartesianPose.from_wire(wire)) == canon(_old_from_wire(wire))
    if pos is not None and orient is not None:
        pose = CartesianPose(pos, orient)
        assert pose.is_valid() == _old_is_valid(pose)
        if pose.is_valid():
            assert canon(pose.normalised()) == canon(_old_normalised(pose))


@settings(max_examples=100, deadline=None)
@given(linear=st.tuples(*[doubles(True)] * 3), angular=st.tuples(*[doubles(True)] * 3))
def test_velocity_to_wire_equals_the_genexpr_version(
    linear: tuple[float, float, float], angular: tuple[float, float, float]
) -> None:
    speed = CartesianVelocity(linear, angular)
    old = (*(v * 1000.0 for v in linear), *(math.degrees(v) for v in angular))
    assert canon(speed.to_wire()) == canon(old)
