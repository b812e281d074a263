"""The executors' fast :class:`Command` builder (issue 14) builds what the constructor does."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from latsim.execution.command import Command, CommandReason, make_command

targets = st.none() | st.lists(st.floats(allow_nan=False), min_size=1, max_size=9).map(np.array)
times = st.floats(allow_nan=False)


@given(
    targets,
    st.booleans(),
    st.sampled_from(list(CommandReason)),
    times,
    st.none() | times,
    st.booleans(),
)
def test_make_command_equals_the_constructor(
    target: np.ndarray | None,
    hold: bool,
    reason: CommandReason,
    issued_at: float,
    sampled_at: float | None,
    clipped: bool,
) -> None:
    fast = make_command(target, hold, reason, issued_at, sampled_at, clipped)
    slow = Command(target, hold, reason, issued_at, sampled_at, clipped)
    assert type(fast) is Command
    for name in ("target", "hold", "reason", "issued_at", "sampled_at", "clipped"):
        assert getattr(fast, name) is getattr(slow, name)
    assert repr(fast) == repr(slow)
    with pytest.raises(dataclasses.FrozenInstanceError):
        fast.hold = not hold  # type: ignore[misc]


def test_make_command_defaults_are_the_constructors() -> None:
    fast = make_command(None, True, CommandReason.NO_CHUNK, 1.5)
    assert fast == Command(None, True, CommandReason.NO_CHUNK, 1.5)
