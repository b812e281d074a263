"""latsim_egm.codec: exact round trips in both schemas, and what decoding rejects."""

from __future__ import annotations

import math
import struct

import pytest
from egm_strategies import robot_messages, sensor_messages
from hypothesis import given, settings
from hypothesis import strategies as st
from latsim.errors import ConfigError

from latsim_egm.codec import (
    Clock,
    Header,
    MalformedDatagram,
    MeasuredForce,
    MessageType,
    Motion,
    RapidData,
    RobotMessage,
    RobotWare,
    SensorMessage,
    Timestamp,
    UnknownField,
    WirePose,
    decode_robot,
    decode_sensor,
    encode_robot,
    encode_sensor,
    schema_mismatch,
)
from latsim_egm.proto import rw6, rw7

BOTH = pytest.mark.parametrize("rw", list(RobotWare), ids=["rw6", "rw7"])


@BOTH
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_robot_message_round_trips_exactly(rw: RobotWare, data: st.DataObject) -> None:
    message = data.draw(robot_messages(rw))
    wire = encode_robot(message, rw)
    decoded = decode_robot(wire, rw)
    assert decoded == message
    assert decoded.unknown_fields == ()
    assert encode_robot(decoded, rw) == wire  # bit for bit, -0.0 and all


@BOTH
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_sensor_message_round_trips_exactly(rw: RobotWare, data: st.DataObject) -> None:
    message = data.draw(sensor_messages(rw))
    wire = encode_sensor(message, rw)
    decoded = decode_sensor(wire, rw)
    assert decoded == message
    assert decoded.unknown_fields == ()
    assert encode_sensor(decoded, rw) == wire


@BOTH
@settings(max_examples=50, deadline=None)
@given(data=st.data())
def test_nan_payloads_survive_bit_for_bit(rw: RobotWare, data: st.DataObject) -> None:
    robot = data.draw(robot_messages(rw, allow_nan=True))
    wire = encode_robot(robot, rw)
    assert encode_robot(decode_robot(wire, rw), rw) == wire
    sensor = data.draw(sensor_messages(rw, allow_nan=True))
    wire = encode_sensor(sensor, rw)
    assert encode_sensor(decode_sensor(wire, rw), rw) == wire


@BOTH
def test_presence_is_kept_for_empty_messages(rw: RobotWare) -> None:
    message = RobotMessage(
        header=Header(),
        feedback=Motion(joints=(), cartesian=WirePose()),
        measured_force=MeasuredForce(),
        test_signals=(),
    )
    assert decode_robot(encode_robot(message, rw), rw) == message
    assert decode_robot(b"", rw) == RobotMessage()


def test_rw6_mode_refuses_rw7_fields() -> None:
    for message, name in [
        (RobotMessage(move_index=1), "moveIndex"),
        (RobotMessage(torque_ref=(1.0,)), "torqueRef"),
        (RobotMessage(rapid_from_robot=RapidData()), "RAPIDfromRobot"),
        (RobotMessage(measured_force=MeasuredForce(fc_active=True)), "fcActive"),
        (RobotMessage(feedback=Motion(timestamp=Timestamp(1, 2))), "feedBack.timeStamp"),
    ]:
        with pytest.raises(ValueError, match=name):
            encode_robot(message, RobotWare.RW6)
    with pytest.raises(ValueError, match="RAPIDtoRobot"):
        encode_sensor(SensorMessage(rapid_to_robot=RapidData()), RobotWare.RW6)
    with pytest.raises(ValueError, match="timeStamp"):
        encode_sensor(SensorMessage(planned=Motion(timestamp=Timestamp())), RobotWare.RW6)


def test_rw6_utilization_rate_is_field_10_as_robotware_6_10_sends_it() -> None:
    wire = encode_robot(RobotMessage(utilization_rate=42.5), RobotWare.RW6)
    assert wire == b"\x51" + struct.pack("<d", 42.5)  # tag (10 << 3) | 1, then the double
    assert wire == encode_robot(RobotMessage(utilization_rate=42.5), RobotWare.RW7)
    decoded = decode_robot(wire, RobotWare.RW6)
    assert decoded.utilization_rate == 42.5
    assert decoded.unknown_fields == ()
    # The last occurrence wins, as for any proto2 scalar.
    twice = wire + b"\x51" + struct.pack("<d", 7.0)
    assert decode_robot(twice, RobotWare.RW6).utilization_rate == 7.0
    assert decode_robot(twice, RobotWare.RW7).utilization_rate == 7.0


@pytest.mark.parametrize(
    "data",
    [
        b"\xff",  # a truncated varint tag
        b"\x0a\x05\x08",  # header claims 5 bytes, has 1
        b"\x0b",  # start group without end
        b"\x00",  # field number 0
        bytes(range(256)),
    ],
)
@BOTH
def test_undecodable_bytes_raise_malformed_only(rw: RobotWare, data: bytes) -> None:
    with pytest.raises(MalformedDatagram):
        decode_robot(data, rw)
    with pytest.raises(MalformedDatagram):
        decode_sensor(data, rw)


@BOTH
def test_missing_required_fields_are_malformed_not_zero(rw: RobotWare) -> None:
    # feedBack { cartesian { pos { x: 1.0 } } }: y and z are required and absent.
    pos = b"\x09" + struct.pack("<d", 1.0)
    cartesian = b"\x0a" + bytes([len(pos)]) + pos
    feedback = b"\x12" + bytes([len(cartesian)]) + cartesian
    robot = b"\x12" + bytes([len(feedback)]) + feedback
    with pytest.raises(MalformedDatagram, match="required"):
        decode_robot(robot, rw)
    # motorState {} without its required state.
    with pytest.raises(MalformedDatagram, match="required"):
        decode_robot(b"\x22\x00", rw)


@BOTH
def test_unknown_enum_value_of_a_required_state_is_malformed(rw: RobotWare) -> None:
    # motorState { state: 7 }: closed proto2 enum, so the value is unknown and state missing.
    with pytest.raises(MalformedDatagram):
        decode_robot(b"\x22\x02\x08\x07", rw)


def test_measured_force_is_lost_across_schemas_and_named() -> None:
    force = (1.5, -2.0, 3.25, 0.0, 0.5, -0.125)
    rw6_wire = encode_robot(RobotMessage(measured_force=MeasuredForce(force)), RobotWare.RW6)
    seen_by_rw7 = decode_robot(rw6_wire, RobotWare.RW7)
    assert seen_by_rw7.measured_force == MeasuredForce(force=(), fc_active=None)
    assert set(seen_by_rw7.unknown_fields) == {UnknownField("measuredForce", 1, "fixed64")}
    warning = schema_mismatch(seen_by_rw7.unknown_fields, RobotWare.RW7)
    assert warning is not None
    assert "RobotWare 6 measured-force layout" in warning

    rw7_wire = encode_robot(
        RobotMessage(measured_force=MeasuredForce(force, fc_active=True)), RobotWare.RW7
    )
    seen_by_rw6 = decode_robot(rw7_wire, RobotWare.RW6)
    assert seen_by_rw6.measured_force == MeasuredForce(force=(), fc_active=None)
    assert {(u.path, u.number) for u in seen_by_rw6.unknown_fields} == {
        ("measuredForce", 1),
        ("measuredForce", 2),
    }
    warning = schema_mismatch(seen_by_rw6.unknown_fields, RobotWare.RW6)
    assert warning is not None
    assert "RobotWare 7 schema" in warning


def test_rw7_fields_seen_by_rw6_are_reported() -> None:
    wire = encode_robot(
        RobotMessage(move_index=3, torque_ref=(1.0,), feedback=Motion(timestamp=Timestamp(1))),
        RobotWare.RW7,
    )
    decoded = decode_robot(wire, RobotWare.RW6)
    assert {(u.path, u.number) for u in decoded.unknown_fields} == {
        ("", 11),
        ("", 14),
        ("feedBack", 5),
    }
    assert "RobotWare 7" in (schema_mismatch(decoded.unknown_fields, RobotWare.RW6) or "")
    sensor = encode_sensor(SensorMessage(rapid_to_robot=RapidData(True)), RobotWare.RW7)
    unknown = decode_sensor(sensor, RobotWare.RW6).unknown_fields
    assert "RobotWare 7" in (schema_mismatch(unknown, RobotWare.RW6, "EgmSensor") or "")


@BOTH
def test_egm_v1_feedback_is_named_unsupported(rw: RobotWare) -> None:
    # EGM V1.0 (RobotWare < 6.07): EgmFeedBack field 4 is `uint32 test`, a varint.
    wire = b"\x12\x02\x20\x05"
    decoded = decode_robot(wire, rw)
    assert decoded.feedback == Motion()
    assert "V1.0" in (schema_mismatch(decoded.unknown_fields, rw) or "")


def test_schema_mismatch_is_none_without_unknown_fields() -> None:
    assert schema_mismatch((), RobotWare.RW6) is None


def test_clock_and_timestamp_seconds() -> None:
    assert Clock(1_700_000_000, 123_456).seconds == pytest.approx(1_700_000_000.123456, abs=1e-7)
    assert round(Clock(1_700_000_000, 123_456).seconds % 1 * 1e6) == 123_456
    assert Timestamp(5, 250_000_000).seconds == 5.25
    assert Timestamp(None, 3).seconds is None
    assert Timestamp(2).seconds == 2.0


@pytest.mark.parametrize(("text", "expected"), [("6", 6), (7, 7), ("rw6", 6), (" RW7 ", 7)])
def test_robotware_parse(text: object, expected: int) -> None:
    assert RobotWare.parse(text) == expected


@pytest.mark.parametrize("text", ["5", "8", "", "rw", "six", 6.5])
def test_robotware_parse_names_the_flag(text: object) -> None:
    with pytest.raises(ConfigError, match=r"--robotware: expected 6 or 7"):
        RobotWare.parse(text, "--robotware")


def test_header_mtype_values_are_abbs() -> None:
    for mtype in MessageType:
        assert rw6.EgmHeader.MessageType.Value(f"MSGTYPE_{mtype.name}") == mtype
        assert rw7.EgmHeader.MessageType.Value(f"MSGTYPE_{mtype.name}") == mtype


def test_decoded_doubles_are_python_floats() -> None:
    wire = encode_robot(RobotMessage(test_signals=(math.inf, -0.0)), RobotWare.RW7)
    signals = decode_robot(wire, RobotWare.RW7).test_signals
    assert signals is not None
    assert all(type(v) is float for v in signals)
    assert math.copysign(1.0, signals[1]) == -1.0
