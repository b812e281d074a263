"""latsim_egm.session: seqno, sessions and the first-reply hold, stale datagrams, states."""

from __future__ import annotations

import math
import struct
from dataclasses import fields

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from latsim_egm import session as session_module
from latsim_egm.codec import (
    Clock,
    Header,
    MciState,
    MeasuredForce,
    MessageType,
    Motion,
    MotorState,
    RapidExecState,
    RobotMessage,
    RobotWare,
    Timestamp,
    WirePose,
    decode_sensor,
    encode_robot,
)
from latsim_egm.session import (
    CartesianPose,
    CartesianVelocity,
    EgmSession,
    Feedback,
    HoldReason,
    Malformed,
    SessionStart,
    SessionStats,
    Stale,
    tm_ms,
)

BOTH = pytest.mark.parametrize("rw", list(RobotWare), ids=["rw6", "rw7"])
FED_BACK_MM = (1200.0, -300.0, 850.0)
FED_BACK_Q = (0.0, 1.0, 0.0, 0.0)
TARGET = CartesianPose((1.0, 0.2, 0.6), (1.0, 0.0, 0.0, 0.0))


AUTO = -1


def robot(
    seqno: int | None,
    tm: int | None = AUTO,
    *,
    rw: RobotWare = RobotWare.RW7,
    pos: tuple[float, float, float] = FED_BACK_MM,
    orient: tuple[float, float, float, float] = FED_BACK_Q,
    mtype: MessageType | None = MessageType.DATA,
    **extra: object,
) -> bytes:
    """EgmRobot bytes as a controller sends them (tm: 4 ms per seqno unless given or None)."""
    if tm == AUTO:
        tm = 1000 + 4 * seqno if seqno is not None else None
    message = RobotMessage(
        header=Header(seqno=seqno, tm=tm, mtype=mtype),
        feedback=Motion(cartesian=WirePose(pos=pos, orient=orient)),
        motor_state=MotorState.ON,
        mci_state=MciState.RUNNING,
        rapid_exec_state=RapidExecState.RUNNING,
        **extra,  # type: ignore[arg-type]
    )
    return encode_robot(message, rw)


def feedback(session: EgmSession, data: bytes, now: float = 0.0) -> Feedback:
    event = session.receive(data, now)
    assert isinstance(event, Feedback), event
    return event


@BOTH
def test_reply_seqno_is_0_then_plus_1_per_reply(rw: RobotWare) -> None:
    session = EgmSession(rw)
    sent = []
    for i in range(300):
        feedback(session, robot(10 + i, rw=rw), i * 0.004)
        reply = session.command(i * 0.004, TARGET)
        assert reply is not None
        header = decode_sensor(reply.data, rw).header
        assert header is not None
        assert header.seqno == reply.seqno
        sent.append(reply.seqno)
    assert sent == list(range(300))
    assert session.next_seqno == 300
    assert session.stats.replies == 300


@BOTH
def test_first_reply_of_a_session_holds_the_fed_back_pose(rw: RobotWare) -> None:
    session = EgmSession(rw)
    event = feedback(session, robot(5, rw=rw))
    assert event.session_start is SessionStart.FIRST_MESSAGE
    first = session.command(0.0, TARGET, CartesianVelocity((0.1, 0.0, 0.0)))
    assert first is not None
    assert first.hold is HoldReason.SESSION_START
    assert first.pose == event.pose
    assert first.speed == CartesianVelocity()  # a hold never carries a feed-forward speed
    sent = decode_sensor(first.data, rw)
    assert sent.planned is not None
    assert sent.planned.cartesian is not None
    assert sent.planned.cartesian.pos == pytest.approx(FED_BACK_MM, abs=1e-9)
    assert sent.planned.cartesian.orient == FED_BACK_Q

    feedback(session, robot(6, rw=rw))
    second = session.command(0.004, TARGET)
    assert second is not None
    assert second.hold is None
    assert second.pose == TARGET


@BOTH
def test_reply_bytes_say_correction_mm_and_scalar_first_quaternion(rw: RobotWare) -> None:
    session = EgmSession(rw)
    feedback(session, robot(0, rw=rw))
    session.command(1.0, TARGET)
    feedback(session, robot(1, rw=rw))
    pose = CartesianPose((0.5, -0.25, 1.125), (0.0, 0.0, 0.0, 2.0))  # normalised on the way
    speed = CartesianVelocity((0.1, -0.2, 0.0), (0.0, 0.0, math.pi))
    reply = session.command(12.3456, pose, speed)
    assert reply is not None
    sent = decode_sensor(reply.data, rw)
    assert sent.header == Header(seqno=1, tm=12345, mtype=MessageType.CORRECTION)
    assert sent.planned is not None
    assert sent.planned.cartesian is not None
    assert sent.planned.cartesian == WirePose(pos=(500.0, -250.0, 1125.0), orient=(0, 0, 0, 1))
    assert sent.planned.joints is None
    assert sent.planned.cartesian.euler is None
    assert sent.speed_ref is not None
    assert sent.speed_ref.cartesians is not None
    assert sent.speed_ref.cartesians == pytest.approx((100.0, -200.0, 0.0, 0.0, 0.0, 180.0))
    assert reply.tm_ms == 12345
    assert reply.in_reply_to == 1


@BOTH
def test_no_speed_ref_unless_asked_then_always(rw: RobotWare) -> None:
    session = EgmSession(rw)
    replies = []
    for i, speed in enumerate([None, None, CartesianVelocity((0.1, 0, 0)), None]):
        feedback(session, robot(i, rw=rw))
        reply = session.command(i * 0.004, TARGET, speed)
        assert reply is not None
        replies.append(decode_sensor(reply.data, rw).speed_ref)
    assert replies[0] is None
    assert replies[1] is None
    assert replies[2] is not None
    assert replies[2].cartesians == (100.0, 0, 0, 0, 0, 0)
    assert replies[3] is not None
    assert replies[3].cartesians == (0.0,) * 6


@BOTH
def test_missing_or_invalid_target_holds_the_last_command(rw: RobotWare) -> None:
    session = EgmSession(rw)
    feedback(session, robot(0, rw=rw))
    session.command(0.0)
    feedback(session, robot(1, rw=rw))
    assert session.command(0.004, TARGET) is not None
    for i, (pose, reason) in enumerate(
        [
            (None, HoldReason.NO_TARGET),
            (CartesianPose((math.nan, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)), HoldReason.INVALID_TARGET),
            (CartesianPose((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0)), HoldReason.INVALID_TARGET),
            (CartesianPose((0.0, 0.0, 0.0), (math.inf, 0.0, 0.0, 0.0)), HoldReason.INVALID_TARGET),
        ]
    ):
        feedback(session, robot(2 + i, rw=rw))
        reply = session.command(0.008, pose)
        assert reply is not None
        assert reply.hold is reason
        assert reply.pose == TARGET
    stats = session.stats
    assert stats.rejected_targets == 3
    assert stats.holds == 5  # the session start and the four above


@BOTH
def test_non_finite_speed_is_sent_as_zero_and_counted(rw: RobotWare) -> None:
    session = EgmSession(rw)
    feedback(session, robot(0, rw=rw))
    session.command(0.0)
    feedback(session, robot(1, rw=rw))
    reply = session.command(0.004, TARGET, CartesianVelocity((math.nan, 0.0, 0.0)))
    assert reply is not None
    assert reply.speed == CartesianVelocity()
    assert session.stats.rejected_speeds == 1


def test_nothing_to_send_before_feedback_or_without_a_fed_back_pose() -> None:
    session = EgmSession(RobotWare.RW7)
    assert session.command(0.0, TARGET) is None
    feedback(session, robot(0, orient=(0.0, 0.0, 0.0, 0.0)))
    assert session.last_feedback is not None
    assert session.last_feedback.pose is None
    assert session.command(0.0, TARGET) is None
    assert session.stats.unanswerable == 2
    assert session.stats.invalid_poses == 1
    feedback(session, robot(1))
    reply = session.command(0.004, TARGET)
    assert reply is not None
    assert reply.hold is HoldReason.SESSION_START  # still the session's first reply
    assert reply.seqno == 0


def test_replies_are_counted_once_per_feedback() -> None:
    session = EgmSession(RobotWare.RW7)
    feedback(session, robot(0))
    assert session.awaiting_reply
    session.command(0.0)
    assert not session.awaiting_reply
    session.command(0.001)
    assert session.stats.repeated_replies == 1
    assert session.stats.replies == 2


@BOTH
def test_duplicates_are_stale_and_not_new_feedback(rw: RobotWare) -> None:
    session = EgmSession(rw)
    first = feedback(session, robot(3, rw=rw))
    session.command(0.0)
    event = session.receive(robot(3, rw=rw), 0.001)
    assert event == Stale(0.001, 3, 3, "duplicate")
    assert session.last_feedback is first
    assert not session.awaiting_reply
    assert session.stats.duplicates == 1
    assert session.stats.accepted == 1


@BOTH
def test_reordered_datagrams_are_stale_and_gaps_are_counted(rw: RobotWare) -> None:
    session = EgmSession(rw)
    for seqno in (0, 1, 4):
        feedback(session, robot(seqno, rw=rw))
    assert session.stats.gaps == 1
    assert session.stats.missed == 2
    assert session.last_feedback is not None
    assert session.last_feedback.missed == 2
    late = session.receive(robot(2, rw=rw), 0.1)
    assert isinstance(late, Stale)
    assert late.reason == "reordered"
    assert late.last_seqno == 4
    assert session.last_feedback.seqno == 4
    assert isinstance(session.receive(robot(5, rw=rw), 0.2), Feedback)
    stats = session.stats
    assert (stats.accepted, stats.reordered, stats.sessions) == (4, 1, 1)


def test_a_late_seqno_0_is_reordered_not_a_restart() -> None:
    session = EgmSession(RobotWare.RW7)
    feedback(session, robot(0))
    feedback(session, robot(1))
    late = session.receive(robot(0), 0.0)  # its tm (1000) is older than the last (1004)
    assert isinstance(late, Stale)
    assert session.stats.sessions == 1


@pytest.mark.parametrize(
    ("seqno", "tm", "expected"),
    [
        (0, 5000, SessionStart.SEQNO_RESET),  # abb_libegm's rule
        (1, 5000, SessionStart.SEQNO_BACKWARDS),  # EGM restarted, its seqno 0 was lost
        (0, None, SessionStart.SEQNO_RESET),  # without tm: seqno 0 is a restart
        (3, 1000, SessionStart.SEQNO_BACKWARDS),  # tm went back by far more than reordering
    ],
)
def test_controller_restart_starts_a_new_session(
    seqno: int, tm: int | None, expected: SessionStart
) -> None:
    session = EgmSession(RobotWare.RW7)
    for s in range(100, 110):
        feedback(session, robot(s, 1_000_000 + 4 * s if tm is not None else None))
        session.command(0.0, TARGET)
    assert session.next_seqno == 10
    event = feedback(session, robot(seqno, tm))
    assert event.session_start is expected
    reply = session.command(1.0, TARGET)
    assert reply is not None
    assert reply.seqno == 0
    assert reply.hold is HoldReason.SESSION_START
    assert session.stats.sessions == 2


def test_far_backwards_seqno_is_a_restart_even_with_an_old_tm() -> None:
    session = EgmSession(RobotWare.RW7, reorder_window=250)
    feedback(session, robot(1000, 10_000))
    event = feedback(session, robot(750, 9_999))
    assert event.session_start is SessionStart.SEQNO_BACKWARDS
    near = EgmSession(RobotWare.RW7, reorder_window=250)
    feedback(near, robot(1000, 10_000))
    assert isinstance(near.receive(robot(751, 9_999), 0.0), Stale)


def test_seqno_wraps_forward_not_backward() -> None:
    session = EgmSession(RobotWare.RW7)
    feedback(session, robot(2**32 - 1, 0))
    event = feedback(session, robot(0, 4))
    assert event.session_start is None
    assert event.missed == 0
    assert session.stats.sessions == 1


@BOTH
def test_rejected_datagrams_are_counted_and_never_raise(rw: RobotWare) -> None:
    session = EgmSession(rw)
    cases = [
        (b"\xff\xff", "do not parse"),
        (robot(None, rw=rw), "without header.seqno"),
        (encode_robot(RobotMessage(), rw), "without header.seqno"),
        (robot(1, rw=rw, mtype=MessageType.CORRECTION), "CORRECTION, expected DATA"),
    ]
    for data, reason in cases:
        event = session.receive(data, 1.0)
        assert isinstance(event, Malformed)
        assert reason in event.reason
        assert event.size == len(data)
    stats = session.stats
    assert (stats.malformed, stats.missing_header, stats.wrong_mtype) == (1, 2, 1)
    assert stats.rejected == 4
    assert stats.accepted == 0
    assert session.command(1.0, TARGET) is None
    # No mtype at all is accepted (some fakes leave it out).
    assert isinstance(session.receive(robot(1, rw=rw, mtype=None), 1.0), Feedback)


def test_an_internal_error_is_counted_not_raised(monkeypatch: pytest.MonkeyPatch) -> None:
    def broken(*_: object) -> None:
        raise ZeroDivisionError("bug")

    monkeypatch.setattr(session_module, "decode_robot", broken)
    session = EgmSession(RobotWare.RW7)
    event = session.receive(robot(0), 0.0)
    assert isinstance(event, Malformed)
    assert "ZeroDivisionError" in event.reason
    assert session.stats.internal_errors == 1


@BOTH
def test_states_times_force_and_pose_in_si(rw: RobotWare) -> None:
    rw7 = rw is RobotWare.RW7
    data = encode_robot(
        RobotMessage(
            header=Header(seqno=7, tm=99, mtype=MessageType.DATA),
            feedback=Motion(
                joints=(1.0, 2.0, 3.0, 4.0, 5.0, 6.0),
                cartesian=WirePose(pos=(1000.0, -500.0, 250.0), orient=(0.0, 0.0, 2.0, 0.0)),
                time=Clock(1_700_000_000, 250_000),
                timestamp=Timestamp(1_700_000_000, 500_000_000) if rw7 else None,
            ),
            planned=Motion(
                cartesian=WirePose(pos=(1001.0, -500.0, 250.0), orient=(1.0, 0.0, 0.0, 0.0)),
                time=Clock(1_700_000_000, 350_000),
            ),
            motor_state=MotorState.OFF,
            mci_state=MciState.STOPPED,
            mci_convergence_met=True,
            rapid_exec_state=RapidExecState.STOPPED,
            measured_force=MeasuredForce((1.0, 2.0, 3.0, 0.1, 0.2, 0.3), True if rw7 else None),
            utilization_rate=55.5,
        ),
        rw,
    )
    event = feedback(EgmSession(rw), data, 3.5)
    assert event.received_at == 3.5
    assert event.seqno == 7
    assert event.tm_ms == 99
    assert event.pose == CartesianPose((1.0, -0.5, 0.25), (0.0, 0.0, 1.0, 0.0))
    assert event.planned_pose == CartesianPose((1.001, -0.5, 0.25), (1.0, 0.0, 0.0, 0.0))
    assert event.joints_deg == (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
    assert event.feedback_time == pytest.approx(1_700_000_000.25, abs=1e-6)
    assert event.planned_time == pytest.approx(1_700_000_000.35, abs=1e-6)
    assert event.feedback_timestamp == (1_700_000_000.5 if rw7 else None)
    assert event.motor_state is MotorState.OFF
    assert event.mci_state is MciState.STOPPED
    assert event.rapid_state is RapidExecState.STOPPED
    assert event.convergence_met is True
    assert event.utilization_rate == 55.5
    assert event.measured_force == (1.0, 2.0, 3.0, 0.1, 0.2, 0.3)
    assert event.force_control_active is (True if rw7 else None)
    assert event.schema_warning is None
    assert not event.motion_allowed


def test_motion_allowed_follows_abb_libegm() -> None:
    event = feedback(EgmSession(RobotWare.RW7), robot(0))
    assert event.motion_allowed
    for extra in (
        {"motor_state": MotorState.OFF},
        {"mci_state": MciState.ERROR},
        {"rapid_exec_state": RapidExecState.STOPPED},
    ):
        data = encode_robot(
            RobotMessage(
                **{
                    "header": Header(seqno=0),
                    "motor_state": MotorState.ON,
                    "mci_state": MciState.RUNNING,
                    "rapid_exec_state": RapidExecState.RUNNING,
                    **extra,
                }  # type: ignore[arg-type]
            ),
            RobotWare.RW7,
        )
        assert not feedback(EgmSession(RobotWare.RW7), data).motion_allowed
    bare = encode_robot(RobotMessage(header=Header(seqno=0)), RobotWare.RW7)
    assert not feedback(EgmSession(RobotWare.RW7), bare).motion_allowed


def test_wrong_robotware_is_warned_about_and_counted() -> None:
    data = robot(0, measured_force=MeasuredForce((1.0,) * 6, fc_active=False))
    session = EgmSession(RobotWare.RW6)
    event = feedback(session, data)
    assert event.measured_force == ()  # lost, as egm.md says: hence the warning
    assert event.schema_warning is not None
    assert "RobotWare 7" in event.schema_warning
    assert session.stats.schema_mismatches == 1


def test_rw6_utilization_rate_reaches_the_event() -> None:
    data = robot(0, rw=RobotWare.RW6, utilization_rate=12.0)
    assert data.endswith(b"\x51" + struct.pack("<d", 12.0))
    event = feedback(EgmSession(RobotWare.RW6), data)
    assert event.utilization_rate == 12.0
    assert event.schema_warning is None


def test_tm_is_whole_ms_modulo_2_32() -> None:
    assert tm_ms(0.0) == 0
    assert tm_ms(1.2349) == 1234
    assert tm_ms(2**32 / 1000 + 0.005) == 5
    assert tm_ms(-0.0015) == 2**32 - 2
    for bad in (math.nan, math.inf):
        with pytest.raises(ValueError, match="finite"):
            tm_ms(bad)


def test_stats_twin_has_the_same_fields() -> None:
    counters = [f.name for f in fields(session_module._Counters)]
    assert counters == [f.name for f in fields(SessionStats)]


def test_constructor_checks_its_windows() -> None:
    with pytest.raises(ValueError, match="reorder_window"):
        EgmSession(RobotWare.RW7, reorder_window=0)
    with pytest.raises(ValueError, match="reorder_window_ms"):
        EgmSession(RobotWare.RW7, reorder_window_ms=-1)


# Any stream of seqnos: feedback is strictly newer within a session, replies count 0, 1, ...
STEPS = st.lists(
    st.one_of(
        st.tuples(st.just("next"), st.integers(1, 5)),
        st.tuples(st.just("dup"), st.just(0)),
        st.tuples(st.just("late"), st.integers(1, 10)),
        st.tuples(st.just("restart"), st.just(0)),
    ),
    min_size=1,
    max_size=80,
)


@settings(max_examples=200, deadline=None)
@given(steps=STEPS)
def test_any_seqno_stream_keeps_the_invariants(steps: list[tuple[str, int]]) -> None:
    session = EgmSession(RobotWare.RW7)
    newest, tm, sent = 0, 1000, 0
    expected_reply = 0
    accepted_in_session: list[int] = []
    for kind, k in steps:
        tm += 4
        if kind == "next":
            seqno = newest + k
        elif kind == "dup":
            seqno = newest
        elif kind == "late":
            seqno = max(0, newest - k)
        else:
            seqno = 0
        event = session.receive(robot(seqno, tm - (8 if kind == "late" else 0)), tm / 1000)
        sent += 1
        if isinstance(event, Feedback):
            if event.session_start is not None:
                accepted_in_session, expected_reply = [], 0
            else:
                assert seqno > accepted_in_session[-1]
            accepted_in_session.append(seqno)
            newest = seqno
            reply = session.command(tm / 1000, TARGET)
            assert reply is not None
            assert reply.seqno == expected_reply
            assert (reply.hold is HoldReason.SESSION_START) == (expected_reply == 0)
            expected_reply += 1
        else:
            assert isinstance(event, Stale)
    stats = session.stats
    assert stats.datagrams == sent == stats.accepted + stats.stale


def test_without_tm_a_small_step_back_is_reordered() -> None:
    session = EgmSession(RobotWare.RW7)
    feedback(session, robot(10, None))
    assert isinstance(session.receive(robot(8, None), 0.0), Stale)
    assert session.stats.sessions == 1
