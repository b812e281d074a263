"""latsim_egm.safety: the workspace clip and the step limit on floats equal the tuple version."""

from __future__ import annotations

import math
import struct

from hypothesis import given, settings
from hypothesis import strategies as st

from latsim_egm.codec import (
    Header,
    MciState,
    MessageType,
    Motion,
    MotorState,
    RapidExecState,
    RobotMessage,
    RobotWare,
    WirePose,
    encode_robot,
)
from latsim_egm.safety import SafetyFilter, SafetyLimits
from latsim_egm.session import CartesianPose, EgmSession, Feedback

Vec3 = tuple[float, float, float]


def _old_clip_and_step(
    limits: SafetyLimits, last: Vec3 | None, last_t: float | None, now: float, position: Vec3
) -> tuple[Vec3, list[str]]:
    """The clip and step of SafetyFilter.check before it worked on floats (the reference)."""
    reasons: list[str] = []
    lo, hi = limits.workspace_lower_m, limits.workspace_upper_m
    clipped = tuple(min(max(v, a), b) for v, a, b in zip(position, lo, hi, strict=True))
    if clipped != position:
        reasons.append("workspace")
    position = (clipped[0], clipped[1], clipped[2])
    if last is not None and last_t is not None:
        dt = max(now - last_t, limits.min_dt_s)
        allowed = min(limits.max_step_m, limits.max_speed_m_per_s * dt)
        step = math.dist(position, last)
        if step > allowed:
            scale = allowed / step
            position = (
                last[0] + (position[0] - last[0]) * scale,
                last[1] + (position[1] - last[1]) * scale,
                last[2] + (position[2] - last[2]) * scale,
            )
            reasons.append("step-limit")
    return position, reasons


def _feedback(session: EgmSession, seqno: int) -> Feedback:
    data = encode_robot(
        RobotMessage(
            header=Header(seqno=seqno, tm=4 * seqno, mtype=MessageType.DATA),
            feedback=Motion(cartesian=WirePose((0.0, 0.0, 100.0), (1.0, 0.0, 0.0, 0.0))),
            motor_state=MotorState.ON,
            mci_state=MciState.RUNNING,
            rapid_exec_state=RapidExecState.RUNNING,
        ),
        RobotWare.RW7,
    )
    event = session.receive(data, 0.0)
    assert isinstance(event, Feedback)
    return event


def _bits(values: Vec3) -> bytes:
    return struct.pack("<3d", *values)


COORD = st.floats(-1.0, 1.0) | st.sampled_from([-0.40, -0.20, -0.03, 0.20, 0.50, -0.0, 0.0])


@settings(max_examples=300, deadline=None)
@given(
    steps=st.lists(
        st.tuples(st.tuples(COORD, COORD, COORD), st.floats(0.0, 0.05)), min_size=1, max_size=6
    )
)
def test_clip_and_step_equal_the_tuple_version(steps: list[tuple[Vec3, float]]) -> None:
    limits = SafetyLimits()
    safety = SafetyFilter(limits)
    session = EgmSession(RobotWare.RW7)
    first = _feedback(session, 0)
    start = safety.check(0.0, first, None)  # resync: holds the fed-back pose
    assert start.reason == "resync"
    steady = _feedback(session, 1)
    assert steady.session_start is None
    last: Vec3 | None = (0.0, 0.0, 0.1)
    last_t: float | None = 0.0
    now = 0.0
    counts: dict[str, int] = {"resync": 1}
    for position, dt in steps:
        now += dt
        decision = safety.check(now, steady, CartesianPose(position, (1.0, 0.0, 0.0, 0.0)))
        expected, reasons = _old_clip_and_step(limits, last, last_t, now, position)
        assert decision.pose is not None
        assert _bits(decision.pose.position) == _bits(expected)
        assert decision.reason == "+".join(reasons)
        assert decision.hold is False
        for reason in reasons:
            counts[reason] = counts.get(reason, 0) + 1
        assert safety.counts == counts
        last, last_t = expected, now
