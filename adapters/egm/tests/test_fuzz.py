"""100k random, truncated and bit-flipped datagrams never raise out of the session."""

from __future__ import annotations

import time

import numpy as np
import pytest

from latsim_egm.codec import (
    Clock,
    Header,
    MalformedDatagram,
    MciState,
    MeasuredForce,
    MessageType,
    Motion,
    MotorState,
    RapidExecState,
    RobotMessage,
    RobotWare,
    SensorMessage,
    SpeedRef,
    WirePose,
    decode_sensor,
    encode_robot,
    encode_sensor,
)
from latsim_egm.session import CartesianPose, EgmSession, Feedback, Malformed, Stale

SEED = 20_261_217
N = 100_000


def _valid_body(rng: np.random.Generator, rw: RobotWare) -> bytes:
    """A realistic EgmRobot without its header (prepended per datagram, with a fresh seqno)."""

    def vec(n: int, scale: float) -> tuple[float, ...]:
        return tuple(float(v) for v in rng.normal(0.0, scale, n))

    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    motion = Motion(
        joints=vec(6, 90.0),
        cartesian=WirePose(pos=vec(3, 800.0), orient=tuple(float(v) for v in q), euler=vec(3, 90)),
        time=Clock(int(rng.integers(0, 2**33)), int(rng.integers(0, 10**6))),
    )
    return encode_robot(
        RobotMessage(
            feedback=motion,
            planned=motion,
            motor_state=MotorState(int(rng.integers(0, 3))),
            mci_state=MciState(int(rng.integers(0, 4))),
            mci_convergence_met=bool(rng.integers(0, 2)),
            rapid_exec_state=RapidExecState(int(rng.integers(0, 3))),
            measured_force=MeasuredForce(
                vec(6, 20.0), fc_active=bool(rng.integers(0, 2)) if rw is RobotWare.RW7 else None
            ),
            utilization_rate=float(rng.uniform(0, 100)),
        ),
        rw,
    )


def _datagrams(rng: np.random.Generator, rw: RobotWare, count: int) -> list[bytes]:
    bodies = [_valid_body(rng, rw) for _ in range(64)]
    out: list[bytes] = []
    for i in range(count):
        kind = i % 3
        if kind == 0:
            out.append(rng.bytes(int(rng.integers(0, 1200))))
            continue
        # Mostly in order; one in five repeats or goes back a few (duplicates, reordering).
        seqno = i if rng.random() < 0.8 else max(0, i - int(rng.integers(1, 6)))
        header = Header(seqno=seqno, tm=4 * seqno, mtype=MessageType.DATA)
        base = encode_robot(RobotMessage(header=header), rw) + bodies[int(rng.integers(64))]
        if kind == 1:
            out.append(base[: int(rng.integers(0, len(base)))])
        else:
            flipped = bytearray(base)
            for bit in rng.integers(0, len(base) * 8, int(rng.integers(1, 9))):
                flipped[bit // 8] ^= 1 << (bit % 8)
            out.append(bytes(flipped))
    return out


@pytest.mark.parametrize("rw", list(RobotWare), ids=["rw6", "rw7"])
def test_garbage_datagrams_never_raise_and_are_counted(rw: RobotWare) -> None:
    rng = np.random.default_rng([SEED, int(rw)])
    datagrams = _datagrams(rng, rw, N // 2)
    session = EgmSession(rw)
    target = CartesianPose((0.5, 0.0, 0.5), (1.0, 0.0, 0.0, 0.0))
    kinds = {Feedback: 0, Stale: 0, Malformed: 0}
    started = time.perf_counter()
    for i, data in enumerate(datagrams):
        now = i * 0.004
        event = session.receive(data, now)
        kinds[type(event)] += 1
        if isinstance(event, Feedback):
            session.command(now, target)
    elapsed = time.perf_counter() - started
    stats = session.stats
    assert stats.internal_errors == 0
    assert stats.datagrams == len(datagrams) == sum(kinds.values())
    assert stats.accepted == kinds[Feedback]
    assert stats.stale == kinds[Stale]
    assert stats.rejected == kinds[Malformed]
    # The mix exercises every path: garbage is rejected, bit flips in doubles still parse.
    assert stats.malformed > N // 10
    assert stats.accepted > N // 50
    assert stats.duplicates > 0
    assert stats.reordered > 0
    assert stats.gaps > 0
    assert stats.replies + stats.unanswerable == kinds[Feedback]
    print(f"{rw.name}: {len(datagrams)} datagrams in {elapsed:.2f} s, {stats}")


def test_garbage_sensor_datagrams_raise_malformed_only() -> None:
    rng = np.random.default_rng(SEED)
    base = encode_sensor(
        SensorMessage(
            header=Header(seqno=1, tm=2, mtype=MessageType.CORRECTION),
            planned=Motion(cartesian=WirePose(pos=(1.0, 2.0, 3.0), orient=(1.0, 0.0, 0.0, 0.0))),
            speed_ref=SpeedRef(cartesians=(0.0,) * 6),
        ),
        RobotWare.RW7,
    )
    outcomes = {"ok": 0, "malformed": 0}
    for i in range(20_000):
        if i % 2:
            data = rng.bytes(int(rng.integers(0, 300)))
        else:
            flipped = bytearray(base)
            for bit in rng.integers(0, len(base) * 8, int(rng.integers(1, 5))):
                flipped[bit // 8] ^= 1 << (bit % 8)
            data = bytes(flipped[: int(rng.integers(len(base) // 2, len(base) + 1))])
        for rw in RobotWare:
            try:
                decode_sensor(data, rw)
                outcomes["ok"] += 1
            except MalformedDatagram:
                outcomes["malformed"] += 1
    assert outcomes["ok"] > 0
    assert outcomes["malformed"] > 0
