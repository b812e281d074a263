"""Our schemas are ABB's, field for field: a table and a hand-written wire encoder.

Both are independent of the .proto files: the table is transcribed from the EGM notes
(shared/reference/egm.md §1, itself from ABB's manual and the shipped files), and the
encoder writes protobuf's wire format by hand, so a renumbered, renamed or retyped field in
our files, or in protoc's output, fails here.
"""

from __future__ import annotations

import struct
from typing import Any

import pytest
from google.protobuf.descriptor import Descriptor, FieldDescriptor

from latsim_egm.codec import (
    Clock,
    Header,
    MciState,
    MeasuredForce,
    MessageType,
    Motion,
    MotorState,
    RapidData,
    RapidExecState,
    RobotMessage,
    RobotWare,
    SensorMessage,
    SpeedRef,
    Timestamp,
    WirePose,
    decode_robot,
    decode_sensor,
    encode_robot,
    encode_sensor,
)
from latsim_egm.proto import rw6, rw7

# (message, field, number, label, type): label o/r/+ = optional/required/repeated; type is a
# scalar name, "enum Name" or a message name.
COMMON: list[tuple[str, str, int, str, str]] = [
    ("EgmHeader", "seqno", 1, "o", "uint32"),
    ("EgmHeader", "tm", 2, "o", "uint32"),
    ("EgmHeader", "mtype", 3, "o", "enum EgmHeader.MessageType"),
    ("EgmCartesian", "x", 1, "r", "double"),
    ("EgmCartesian", "y", 2, "r", "double"),
    ("EgmCartesian", "z", 3, "r", "double"),
    ("EgmQuaternion", "u0", 1, "r", "double"),
    ("EgmQuaternion", "u1", 2, "r", "double"),
    ("EgmQuaternion", "u2", 3, "r", "double"),
    ("EgmQuaternion", "u3", 4, "r", "double"),
    ("EgmEuler", "x", 1, "r", "double"),
    ("EgmEuler", "y", 2, "r", "double"),
    ("EgmEuler", "z", 3, "r", "double"),
    ("EgmClock", "sec", 1, "r", "uint64"),
    ("EgmClock", "usec", 2, "r", "uint64"),
    ("EgmPose", "pos", 1, "o", "EgmCartesian"),
    ("EgmPose", "orient", 2, "o", "EgmQuaternion"),
    ("EgmPose", "euler", 3, "o", "EgmEuler"),
    ("EgmCartesianSpeed", "value", 1, "+", "double"),
    ("EgmJoints", "joints", 1, "+", "double"),
    ("EgmExternalJoints", "joints", 1, "+", "double"),
    ("EgmPlanned", "joints", 1, "o", "EgmJoints"),
    ("EgmPlanned", "cartesian", 2, "o", "EgmPose"),
    ("EgmPlanned", "externalJoints", 3, "o", "EgmJoints"),
    ("EgmPlanned", "time", 4, "o", "EgmClock"),
    ("EgmSpeedRef", "joints", 1, "o", "EgmJoints"),
    ("EgmSpeedRef", "cartesians", 2, "o", "EgmCartesianSpeed"),
    ("EgmSpeedRef", "externalJoints", 3, "o", "EgmJoints"),
    ("EgmPathCorr", "pos", 1, "r", "EgmCartesian"),
    ("EgmPathCorr", "age", 2, "r", "uint32"),
    ("EgmFeedBack", "joints", 1, "o", "EgmJoints"),
    ("EgmFeedBack", "cartesian", 2, "o", "EgmPose"),
    ("EgmFeedBack", "externalJoints", 3, "o", "EgmJoints"),
    ("EgmFeedBack", "time", 4, "o", "EgmClock"),
    ("EgmMotorState", "state", 1, "r", "enum EgmMotorState.MotorStateType"),
    ("EgmMCIState", "state", 1, "r", "enum EgmMCIState.MCIStateType"),
    ("EgmRapidCtrlExecState", "state", 1, "r", "enum EgmRapidCtrlExecState.RapidCtrlExecStateType"),
    ("EgmTestSignals", "signals", 1, "+", "double"),
    ("EgmRobot", "header", 1, "o", "EgmHeader"),
    ("EgmRobot", "feedBack", 2, "o", "EgmFeedBack"),
    ("EgmRobot", "planned", 3, "o", "EgmPlanned"),
    ("EgmRobot", "motorState", 4, "o", "EgmMotorState"),
    ("EgmRobot", "mciState", 5, "o", "EgmMCIState"),
    ("EgmRobot", "mciConvergenceMet", 6, "o", "bool"),
    ("EgmRobot", "testSignals", 7, "o", "EgmTestSignals"),
    ("EgmRobot", "rapidExecState", 8, "o", "EgmRapidCtrlExecState"),
    ("EgmRobot", "measuredForce", 9, "o", "EgmMeasuredForce"),
    ("EgmSensor", "header", 1, "o", "EgmHeader"),
    ("EgmSensor", "planned", 2, "o", "EgmPlanned"),
    ("EgmSensor", "speedRef", 3, "o", "EgmSpeedRef"),
    ("EgmSensorPathCorr", "header", 1, "o", "EgmHeader"),
    ("EgmSensorPathCorr", "pathCorr", 2, "o", "EgmPathCorr"),
]
RW6_ONLY = [("EgmMeasuredForce", "force", 1, "+", "double")]
RW7_ONLY = [
    ("EgmTimestamp", "sec", 1, "o", "uint64"),
    ("EgmTimestamp", "nsec", 2, "o", "uint64"),
    ("EgmPlanned", "timeStamp", 5, "o", "EgmTimestamp"),
    ("EgmFeedBack", "timeStamp", 5, "o", "EgmTimestamp"),
    ("EgmMeasuredForce", "fcActive", 1, "o", "bool"),
    ("EgmMeasuredForce", "force", 2, "+", "double"),
    ("EgmCollisionInfo", "collsionTriggered", 1, "o", "bool"),
    ("EgmCollisionInfo", "collDetQuota", 2, "+", "double"),
    ("EgmRAPIDdata", "digVal", 1, "o", "bool"),
    ("EgmRAPIDdata", "dnum", 2, "+", "double"),
    ("EgmRobot", "utilizationRate", 10, "o", "double"),
    ("EgmRobot", "moveIndex", 11, "o", "uint32"),
    ("EgmRobot", "CollisionInfo", 12, "o", "EgmCollisionInfo"),
    ("EgmRobot", "RAPIDfromRobot", 13, "o", "EgmRAPIDdata"),
    ("EgmRobot", "torqueRef", 14, "o", "EgmJoints"),
    ("EgmSensor", "RAPIDtoRobot", 4, "o", "EgmRAPIDdata"),
]
TABLES = {"rw6": COMMON + RW6_ONLY, "rw7": COMMON + RW7_ONLY}
MODULES = {"rw6": rw6, "rw7": rw7}
ENUMS = {
    "EgmHeader.MessageType": {
        "MSGTYPE_UNDEFINED": 0,
        "MSGTYPE_COMMAND": 1,
        "MSGTYPE_DATA": 2,
        "MSGTYPE_CORRECTION": 3,
        "MSGTYPE_PATH_CORRECTION": 4,
    },
    "EgmMotorState.MotorStateType": {"MOTORS_UNDEFINED": 0, "MOTORS_ON": 1, "MOTORS_OFF": 2},
    "EgmMCIState.MCIStateType": {
        "MCI_UNDEFINED": 0,
        "MCI_ERROR": 1,
        "MCI_STOPPED": 2,
        "MCI_RUNNING": 3,
    },
    "EgmRapidCtrlExecState.RapidCtrlExecStateType": {
        "RAPID_UNDEFINED": 0,
        "RAPID_STOPPED": 1,
        "RAPID_RUNNING": 2,
    },
}
DEFAULTS = {  # the [default = ...] options ABB's files carry
    ("EgmHeader", "mtype"): "MSGTYPE_UNDEFINED",
    ("EgmMCIState", "state"): "MCI_UNDEFINED",
    ("EgmRapidCtrlExecState", "state"): "RAPID_UNDEFINED",
}
_LABELS = {"o": "optional", "r": "required", "+": "repeated"}
_SCALARS = {
    "double": FieldDescriptor.TYPE_DOUBLE,
    "uint32": FieldDescriptor.TYPE_UINT32,
    "uint64": FieldDescriptor.TYPE_UINT64,
    "bool": FieldDescriptor.TYPE_BOOL,
}


def _describe(field: FieldDescriptor) -> tuple[str, str, int, str, str]:
    label = "+" if field.is_repeated else ("r" if field.is_required else "o")
    if field.message_type is not None:
        kind = field.message_type.name
    elif field.enum_type is not None:
        kind = f"enum {field.enum_type.containing_type.name}.{field.enum_type.name}"
    else:
        kind = {v: k for k, v in _SCALARS.items()}[field.type]
    return (field.containing_type.name, field.name, field.number, label, kind)


@pytest.mark.parametrize("generation", ["rw6", "rw7"])
def test_every_field_is_abbs(generation: str) -> None:
    module = MODULES[generation]
    ours = sorted(
        _describe(field)
        for message in module.DESCRIPTOR.message_types_by_name.values()
        for field in message.fields
    )
    assert ours == sorted(TABLES[generation])
    assert module.DESCRIPTOR.package == "abb.egm"


@pytest.mark.parametrize("generation", ["rw6", "rw7"])
def test_enums_and_defaults_are_abbs(generation: str) -> None:
    module = MODULES[generation]
    for qualified, values in ENUMS.items():
        outer, inner = qualified.split(".")
        enum = module.DESCRIPTOR.message_types_by_name[outer].enum_types_by_name[inner]
        assert {v.name: v.number for v in enum.values} == values
    for message in module.DESCRIPTOR.message_types_by_name.values():
        for field in message.fields:
            expected = DEFAULTS.get((message.name, field.name))
            if field.enum_type is not None:
                assert field.has_default_value == (expected is not None), field.full_name
                if expected is not None:
                    assert field.enum_type.values_by_number[field.default_value].name == expected


# --- a hand-written wire encoder -------------------------------------------------------------


def varint(value: int) -> bytes:
    out = bytearray()
    while True:
        byte, value = value & 0x7F, value >> 7
        out.append(byte | (0x80 if value else 0))
        if not value:
            return bytes(out)


def tag(number: int, wire_type: int) -> bytes:
    return varint(number << 3 | wire_type)


def uint(number: int, value: int) -> bytes:
    return tag(number, 0) + varint(value)


def double(number: int, value: float) -> bytes:
    return tag(number, 1) + struct.pack("<d", value)


def sub(number: int, *parts: bytes) -> bytes:
    body = b"".join(parts)
    return tag(number, 2) + varint(len(body)) + body


def doubles(number: int, values: tuple[float, ...]) -> bytes:
    return b"".join(double(number, v) for v in values)  # proto2: unpacked


def test_known_header_bytes() -> None:
    assert encode_sensor(
        SensorMessage(header=Header(seqno=1, tm=2, mtype=MessageType.CORRECTION)), RobotWare.RW6
    ) == bytes.fromhex("0a06080110021803")
    assert varint(300) == b"\xac\x02"
    assert encode_sensor(SensorMessage(header=Header(seqno=300)), RobotWare.RW7) == (
        b"\x0a\x03\x08\xac\x02"
    )


POSE_MM = (1234.5, -0.25, 987.0)
QUAT = (0.5, 0.5, -0.5, 0.5)
JOINTS = (10.0, -20.0, 30.5, 0.0, 45.0, -90.0)
FORCE = (1.0, 2.0, -3.0, 0.1, 0.2, 0.3)


def _motion_bytes(timestamp: bool) -> bytes:
    parts = [
        sub(1, doubles(1, JOINTS)),
        sub(
            2,
            sub(1, double(1, POSE_MM[0]), double(2, POSE_MM[1]), double(3, POSE_MM[2])),
            sub(2, *(double(i + 1, q) for i, q in enumerate(QUAT))),
            sub(3, double(1, 0.0), double(2, 90.0), double(3, -180.0)),
        ),
        sub(3, doubles(1, (5.0,))),
        sub(4, uint(1, 1_700_000_000), uint(2, 999_999)),
    ]
    if timestamp:
        parts.append(sub(5, uint(1, 1_700_000_001), uint(2, 123_456_789)))
    return b"".join(parts)


def _motion_value(timestamp: bool) -> Motion:
    return Motion(
        joints=JOINTS,
        cartesian=WirePose(pos=POSE_MM, orient=QUAT, euler=(0.0, 90.0, -180.0)),
        external_joints=(5.0,),
        time=Clock(1_700_000_000, 999_999),
        timestamp=Timestamp(1_700_000_001, 123_456_789) if timestamp else None,
    )


def _robot(rw: RobotWare) -> tuple[bytes, RobotMessage]:
    """An EgmRobot with every field of the ``rw`` schema, by hand and as a value."""
    rw7_mode = rw is RobotWare.RW7
    force = sub(9, uint(1, 1), doubles(2, FORCE)) if rw7_mode else sub(9, doubles(1, FORCE))
    parts = [
        sub(1, uint(1, 4_000_000_000), uint(2, 123_456), uint(3, 2)),
        sub(2, _motion_bytes(rw7_mode)),
        sub(3, _motion_bytes(rw7_mode)),
        sub(4, uint(1, 1)),
        sub(5, uint(1, 3)),
        uint(6, 1),
        sub(7, doubles(1, (0.5, -0.5))),
        sub(8, uint(1, 2)),
        force,
    ]
    if rw7_mode:
        parts += [
            double(10, 37.5),
            uint(11, 17),
            sub(12, uint(1, 1), doubles(2, (0.25, 0.75))),
            sub(13, uint(1, 1), doubles(2, tuple(float(i) for i in range(40)))),
            sub(14, doubles(1, (1.5, -1.5))),
        ]
    value = RobotMessage(
        header=Header(seqno=4_000_000_000, tm=123_456, mtype=MessageType.DATA),
        feedback=_motion_value(rw7_mode),
        planned=_motion_value(rw7_mode),
        motor_state=MotorState.ON,
        mci_state=MciState.RUNNING,
        mci_convergence_met=True,
        test_signals=(0.5, -0.5),
        rapid_exec_state=RapidExecState.RUNNING,
        measured_force=MeasuredForce(FORCE, fc_active=True if rw7_mode else None),
    )
    if rw7_mode:
        from latsim_egm.codec import CollisionInfo

        value = RobotMessage(
            **{
                **value.__dict__,
                "utilization_rate": 37.5,
                "move_index": 17,
                "collision_info": CollisionInfo(True, (0.25, 0.75)),
                "rapid_from_robot": RapidData(True, tuple(float(i) for i in range(40))),
                "torque_ref": (1.5, -1.5),
            }
        )
    return b"".join(parts), value


@pytest.mark.parametrize("rw", list(RobotWare), ids=["rw6", "rw7"])
def test_hand_encoded_egm_robot_parses_field_for_field_and_back(rw: RobotWare) -> None:
    wire, value = _robot(rw)
    assert decode_robot(wire, rw) == value
    assert decode_robot(wire, rw).unknown_fields == ()
    assert encode_robot(value, rw) == wire  # protobuf writes fields in number order, as we do


@pytest.mark.parametrize("rw", list(RobotWare), ids=["rw6", "rw7"])
def test_hand_encoded_egm_sensor_parses_field_for_field_and_back(rw: RobotWare) -> None:
    rw7_mode = rw is RobotWare.RW7
    parts = [
        sub(1, uint(1, 0), uint(2, 4_294_967_295), uint(3, 3)),
        sub(2, _motion_bytes(rw7_mode)),
        sub(
            3,
            sub(1, doubles(1, (1.0,))),
            sub(2, doubles(1, (10.0, 20.0, 30.0, 1.0, 2.0, 3.0))),
            sub(3, doubles(1, ())),
        ),
    ]
    if rw7_mode:
        parts.append(sub(4, uint(1, 0), doubles(2, (3.0,))))
    wire = b"".join(parts)
    value = SensorMessage(
        header=Header(seqno=0, tm=4_294_967_295, mtype=MessageType.CORRECTION),
        planned=_motion_value(rw7_mode),
        speed_ref=SpeedRef((1.0,), (10.0, 20.0, 30.0, 1.0, 2.0, 3.0), ()),
        rapid_to_robot=RapidData(False, (3.0,)) if rw7_mode else None,
    )
    assert decode_sensor(wire, rw) == value
    assert encode_sensor(value, rw) == wire


def _scalar_bytes(number: int, kind: str) -> tuple[bytes, Any]:
    if kind == "double":
        return double(number, 2.5), 2.5
    if kind == "bool":
        return uint(number, 1), True
    if kind.startswith("enum"):
        return uint(number, 2), 2
    return uint(number, 2**32 - 5), 2**32 - 5  # uint32 / uint64


@pytest.mark.parametrize(
    ("generation", "row"),
    [(g, row) for g, rows in TABLES.items() for row in rows],
    ids=lambda x: x if isinstance(x, str) else f"{x[0]}.{x[1]}",
)
def test_each_field_number_lands_in_its_named_field(
    generation: str, row: tuple[str, str, int, str, str]
) -> None:
    message_name, field_name, number, label, kind = row
    cls = getattr(MODULES[generation], message_name)
    descriptor: Descriptor = cls.DESCRIPTOR
    msg = cls()
    if kind in _SCALARS or kind.startswith("enum"):
        data, expected = _scalar_bytes(number, kind)
        msg.MergeFromString(data + data if label == "+" else data)
        got = getattr(msg, field_name)
        assert (list(got) == [expected, expected]) if label == "+" else (got == expected)
    else:
        msg.MergeFromString(sub(number))
        assert msg.HasField(field_name)
    assert descriptor.fields_by_number[number].name == field_name
