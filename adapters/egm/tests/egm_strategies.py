"""Hypothesis strategies for EGM messages in either RobotWare schema (wire units)."""

from __future__ import annotations

from hypothesis import strategies as st

from latsim_egm.codec import (
    Clock,
    CollisionInfo,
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
)

UINT32 = st.integers(0, 2**32 - 1)
UINT64 = st.integers(0, 2**64 - 1)


def doubles(allow_nan: bool = False) -> st.SearchStrategy[float]:
    """Any double (infinities, -0.0, subnormals); NaN only if asked (NaN != NaN)."""
    return st.floats(allow_nan=allow_nan, allow_infinity=True)


def _opt(strategy: st.SearchStrategy[object]) -> st.SearchStrategy[object]:
    return st.none() | strategy


def _floats(max_size: int = 8, allow_nan: bool = False) -> st.SearchStrategy[tuple[float, ...]]:
    return st.lists(doubles(allow_nan), max_size=max_size).map(tuple)


def headers() -> st.SearchStrategy[Header]:
    return st.builds(
        Header, seqno=_opt(UINT32), tm=_opt(UINT32), mtype=_opt(st.sampled_from(MessageType))
    )


def poses(allow_nan: bool = False) -> st.SearchStrategy[WirePose]:
    d = doubles(allow_nan)
    return st.builds(
        WirePose,
        pos=_opt(st.tuples(d, d, d)),
        orient=_opt(st.tuples(d, d, d, d)),
        euler=_opt(st.tuples(d, d, d)),
    )


def motions(rw: RobotWare, allow_nan: bool = False) -> st.SearchStrategy[Motion]:
    timestamps = st.builds(Timestamp, sec=_opt(UINT64), nsec=_opt(UINT64))
    return st.builds(
        Motion,
        joints=_opt(_floats(allow_nan=allow_nan)),
        cartesian=_opt(poses(allow_nan)),
        external_joints=_opt(_floats(allow_nan=allow_nan)),
        time=_opt(st.builds(Clock, sec=UINT64, usec=UINT64)),
        timestamp=_opt(timestamps) if rw is RobotWare.RW7 else st.none(),
    )


def rapid_data(allow_nan: bool = False) -> st.SearchStrategy[RapidData]:
    return st.builds(RapidData, dig_val=_opt(st.booleans()), dnum=_floats(40, allow_nan=allow_nan))


def robot_messages(rw: RobotWare, allow_nan: bool = False) -> st.SearchStrategy[RobotMessage]:
    """Any EgmRobot the ``rw`` schema can carry (RW6: no RobotWare 7 fields, but
    ``utilization_rate``, which RobotWare >= 6.10 sends as field 10)."""
    rw7 = rw is RobotWare.RW7
    force = st.builds(
        MeasuredForce,
        force=_floats(allow_nan=allow_nan),
        fc_active=_opt(st.booleans()) if rw7 else st.none(),
    )

    def rw7_only(strategy: st.SearchStrategy[object]) -> st.SearchStrategy[object]:
        return _opt(strategy) if rw7 else st.none()

    return st.builds(
        RobotMessage,
        header=_opt(headers()),
        feedback=_opt(motions(rw, allow_nan)),
        planned=_opt(motions(rw, allow_nan)),
        motor_state=_opt(st.sampled_from(MotorState)),
        mci_state=_opt(st.sampled_from(MciState)),
        mci_convergence_met=_opt(st.booleans()),
        test_signals=_opt(_floats(allow_nan=allow_nan)),
        rapid_exec_state=_opt(st.sampled_from(RapidExecState)),
        measured_force=_opt(force),
        utilization_rate=_opt(doubles(allow_nan)),
        move_index=rw7_only(UINT32),
        collision_info=rw7_only(
            st.builds(
                CollisionInfo,
                triggered=_opt(st.booleans()),
                quota=_floats(allow_nan=allow_nan),
            )
        ),
        rapid_from_robot=rw7_only(rapid_data(allow_nan)),
        torque_ref=rw7_only(_floats(allow_nan=allow_nan)),
    )


def sensor_messages(rw: RobotWare, allow_nan: bool = False) -> st.SearchStrategy[SensorMessage]:
    """Any EgmSensor the ``rw`` schema can carry."""
    speed = st.builds(
        SpeedRef,
        joints=_opt(_floats(allow_nan=allow_nan)),
        cartesians=_opt(_floats(allow_nan=allow_nan)),
        external_joints=_opt(_floats(allow_nan=allow_nan)),
    )
    return st.builds(
        SensorMessage,
        header=_opt(headers()),
        planned=_opt(motions(rw, allow_nan)),
        speed_ref=_opt(speed),
        rapid_to_robot=_opt(rapid_data(allow_nan)) if rw is RobotWare.RW7 else st.none(),
    )
