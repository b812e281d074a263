"""``alae``'s ``command`` and ``on_feedback`` (issue 14) against their general forms, bit
for bit: ``command`` is ``ExecutorBase.command`` with ``_next`` and the estimator's feeding
inlined, and must give the commands, deltas and fits of ``ExecutorBase.command`` (through
``_next``) followed by ``add_command_array`` of the command's target; ``on_feedback`` hands
the pose over as an array (``add_feedback_array``) and must leave the state, fits and
errors of the base's time check followed by the estimator's checked ``add_feedback``.
Workspace clipping, the float and the array-only projection, non-finite targets, stale
buffers and wrong poses included."""

from __future__ import annotations

import math

import numpy as np
import pytest
from estimator_oracle import PARAMS, fit_bits
from hypothesis import given, settings
from hypothesis import strategies as st

from latsim.chunk import ActionChunk, FloatArray
from latsim.errors import DataError, LatsimError, TimeWentBackwards
from latsim.execution import AdaptiveLatencyAwareExecutor
from latsim.execution.base import ExecutorBase
from latsim.execution.command import Command, Workspace
from latsim.geometry import project_pose9


def composed_command(executor: AdaptiveLatencyAwareExecutor, now: float) -> Command:
    """The former ``alae.command``: the base's command, then its target to the estimator."""
    command = ExecutorBase.command(executor, now)
    if command.target is not None:
        executor.estimator.add_command_array(now, command.target)
    return command


def composed_feedback(
    executor: AdaptiveLatencyAwareExecutor, t_capture: float, pose: FloatArray, now: float
) -> None:
    """The general form of ``alae.on_feedback``: the base's time check, then the estimator's
    checked ``add_feedback`` of the pose's first three numbers."""
    executor._advance(now, "on_feedback")
    executor.estimator.add_feedback(t_capture, pose[:3])


def _command_bits(command: Command) -> tuple[object, ...]:
    target = None if command.target is None else command.target.tobytes()
    sampled = None if command.sampled_at is None else command.sampled_at.hex()
    return (target, command.hold, command.reason, command.issued_at.hex(), command.clipped, sampled)


def _outcome(call: object, *args: object) -> tuple[str, object]:
    try:
        return "ok", call(*args)  # type: ignore[operator]
    except (LatsimError, ValueError) as error:
        return type(error).__name__, str(error)


def project_arrays(target: FloatArray) -> FloatArray:
    """A projection on arrays only (no float form): the executor's array path. Makes a
    large first coordinate non-finite, to reach the non-finite hold after it."""
    out = np.array(target, dtype=np.float64)
    if out[0] > 0.3:
        out[0] = math.inf
    return out


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")  # the 1e308 chunks
@settings(max_examples=60, deadline=None)
@given(
    st.integers(0, 2**16),
    st.sampled_from(["none", "pose9", "arrays"]),
    st.booleans(),
    st.sampled_from([3, 9]),
    st.sampled_from([0.0, 0.1, 0.25]),
)
def test_command_and_feedback_are_their_general_forms_bit_for_bit(
    seed: int, projection: str, workspace: bool, dim: int, prior: float
) -> None:
    if projection == "pose9" and dim != 9:
        dim = 9
    project = {"none": None, "pose9": project_pose9, "arrays": project_arrays}[projection]
    box = Workspace(np.full(3, -0.2), np.full(3, 0.2)) if workspace else None
    fast = AdaptiveLatencyAwareExecutor(prior, box, project, estimator_params=PARAMS)
    slow = AdaptiveLatencyAwareExecutor(prior, box, project, estimator_params=PARAMS)
    rng = np.random.default_rng(seed)
    now, y = 0.0, np.zeros(3)
    next_chunk = 0.0
    for k in range(int(rng.integers(150, 400))):
        now += float(rng.choice([0.0, 0.004, 0.012, 0.012, 0.05]))
        if k and rng.random() < 0.9:  # feedback: a lagged copy of the last target
            previous = slow.previous_target
            if previous is not None:
                y = y + (previous[:3] - y) * 0.3
            kind = rng.random()
            pose: object
            if kind < 0.7:
                pose = np.concatenate([y, np.zeros(dim - 3)])
            elif kind < 0.8:
                pose = y.copy()
            elif kind < 0.85:
                pose = y[:2].copy()  # too short: add_feedback's error
            elif kind < 0.88:
                pose = y.astype(np.float32)
            elif kind < 0.9:
                pose = np.array([0.0, math.nan, 0.0], dtype=np.float32)
            elif kind < 0.95:
                pose = tuple(y.tolist())
            else:
                pose = np.array([math.nan, 0.0, 0.0])
            t_capture = now - float(rng.choice([0.004, 0.008, 0.0, 0.5]))
            a = _outcome(fast.on_feedback, t_capture, pose, now)
            b = _outcome(composed_feedback, slow, t_capture, pose, now)
            # the same error, up to how it prints the position (a tuple or an array)
            assert (a[0], str(a[1]).partition(", got")[0]) == (
                b[0],
                str(b[1]).partition(", got")[0],
            )
        if now >= next_chunk and rng.random() < 0.5:
            actions = np.cumsum(rng.normal(size=(16, dim)) * 0.02, axis=0)
            if rng.random() < 0.1:  # interpolating between these overflows: non-finite
                actions[:, 1] = 1.5e308 * (-1.0) ** np.arange(16)
            anchor = np.concatenate([rng.normal(size=3) * 0.1, [1, 0, 0, 0, 1, 0]])[:dim]
            chunk = ActionChunk(max(now - float(rng.uniform(0.0, 0.3)), 0.0), 0.1, anchor, actions)
            fast.on_chunk(chunk, now)
            slow.on_chunk(chunk, now)
            next_chunk = now + float(rng.choice([0.1, 0.3, 2.0]))
        a_kind, a = _outcome(fast.command, now)
        b_kind, b = _outcome(composed_command, slow, now)
        assert a_kind == b_kind
        if a_kind != "ok":
            assert a == b
            continue
        assert _command_bits(a) == _command_bits(b)  # type: ignore[arg-type]
        assert fast.delta.hex() == slow.delta.hex()
        assert fast.estimator.estimate_s.hex() == slow.estimator.estimate_s.hex()
    assert [fit_bits(f) for f in fast.estimator.fits] == [fit_bits(f) for f in slow.estimator.fits]


def test_the_inlined_paths_raise_the_base_errors() -> None:
    executor = AdaptiveLatencyAwareExecutor(0.1)
    executor.command(1.0)
    with pytest.raises(TimeWentBackwards, match="command"):
        executor.command(0.5)
    with pytest.raises(TimeWentBackwards, match="on_feedback"):
        executor.on_feedback(0.4, np.zeros(3), 0.5)
    with pytest.raises(DataError, match="add_feedback: position must be finite"):
        executor.on_feedback(0.4, np.array([0.0, math.inf, 0.0]), 1.0)
