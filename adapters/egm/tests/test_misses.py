"""Miss classification (sans-IO) and the virtual controller's non-bursting timer."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st
from latsim.clock import ManualClock

from latsim_egm.misses import ANSWERED, CONTROLLER, RUNNER, MissClassifier
from latsim_egm.virtual_controller import next_slot

P = 0.004


def causes(c: MissClassifier) -> list[str]:
    return [o.cause for o in c.outcomes]


def test_on_time_reply_is_answered() -> None:
    c = MissClassifier(P)
    c.read(0.0)
    c.sent(0.0)
    c.arrived(0.0003)
    c.read(P)
    assert causes(c) == [ANSWERED]


def test_no_reply_within_a_period_is_the_runners_miss() -> None:
    c = MissClassifier(P)
    c.read(0.0)
    c.sent(0.0)
    c.read(P)  # nothing yet, the deadline (sent + P) not past: still open
    assert causes(c) == []
    c.sent(P)
    c.arrived(P + 0.0002)  # answers sample 1 (sample 0 superseded)
    c.read(2 * P)
    assert causes(c) == [RUNNER, ANSWERED]
    assert (c.counts.runner, c.counts.controller, c.counts.answered) == (1, 0, 1)


def test_late_send_then_on_time_read_is_the_controllers_miss() -> None:
    # the controller woke 3.8 ms late for sample 0, read sample 1 on time: the runner's
    # reply 0.3 ms after the send is in time but was not there yet
    c = MissClassifier(P)
    c.read(0.0038)
    c.sent(0.0038)
    c.read(P)
    c.sent(P)
    c.arrived(0.0041)
    c.read(2 * P)
    assert causes(c) == [CONTROLLER, ANSWERED]


def test_reply_late_against_the_deadline_is_the_runners_even_if_found() -> None:
    # the controller overslept to 1.5 periods and found the reply, but it came after the
    # runner's deadline: a hardware-clocked controller would have missed it
    c = MissClassifier(P)
    c.read(0.0)
    c.sent(0.0)
    c.arrived(0.0045)
    c.read(0.006)
    assert causes(c) == [RUNNER]


def test_flush_classifies_what_is_left_and_not_the_unread_last_sample() -> None:
    c = MissClassifier(P)
    c.read(0.0)
    c.sent(0.0)
    c.read(0.001)  # early read, no reply yet, deadline ahead
    c.sent(0.001)  # the last sample: no next read
    c.flush()
    assert causes(c) == [RUNNER]


def test_bad_period_is_refused() -> None:
    with pytest.raises(ValueError, match="period_s"):
        MissClassifier(0.0)


@given(
    st.lists(
        st.tuples(
            st.floats(0.0, P),  # send lateness
            st.one_of(st.none(), st.floats(1e-6, 2 * P)),  # reply delay after the send
        ),
        min_size=1,
        max_size=40,
    )
)
def test_every_sample_with_a_next_read_is_classified_once(
    samples: list[tuple[float, float | None]],
) -> None:
    clock = ManualClock()
    c = MissClassifier(P)
    c.read(clock.now())
    for k, (late, delay) in enumerate(samples):
        due = k * 3 * P
        clock.advance(max(0.0, due + late - clock.now()))
        c.sent(clock.now())
        if delay is not None:
            c.arrived(clock.now() + delay)
        clock.advance(max(0.0, (k + 1) * 3 * P - clock.now()))
        c.read(clock.now())
    c.flush()
    assert [o.index for o in c.outcomes] == list(range(len(samples)))
    for o, (_, delay) in zip(c.outcomes, samples, strict=True):
        # samples 3 periods apart: each reply is its own sample's
        expected = RUNNER if delay is None or delay > P else ANSWERED
        assert o.cause == expected


@pytest.mark.parametrize(
    ("lateness", "behind"), [(0.0, 0), (0.0039, 0), (0.004, 1), (0.0099, 2), (-1e-4, 0)]
)
def test_next_slot_skips_whole_periods_only(lateness: float, behind: int) -> None:
    assert next_slot(lateness, P) == behind
