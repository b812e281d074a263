"""Hand-computed examples of each executor's rules."""

from __future__ import annotations

import numpy as np
import pytest

from latsim.chunk import ActionChunk
from latsim.errors import ConfigError, InvalidChunkError, TimeWentBackwards
from latsim.execution import (
    BlockingExecutor,
    LatencyAwareExecutor,
    NaiveAsyncExecutor,
    PacedNaiveAsyncExecutor,
    Workspace,
    make_executor,
)


def ramp_chunk(t_obs: float, tp: int = 16, dt: float = 0.1, anchor: float = 0.0) -> ActionChunk:
    """1-D chunk whose action i is i millimetres (target anchor + i mm)."""
    actions = 0.001 * np.arange(1, tp + 1, dtype=float).reshape(-1, 1)
    return ActionChunk(t_obs, dt, np.array([anchor]), actions)


# -- LAE ---------------------------------------------------------------------------------


def test_lae_interpolates_between_actions_5_and_6_at_now_plus_delta() -> None:
    lae = LatencyAwareExecutor(execution_latency=0.225)
    chunk = ActionChunk(1.0, 0.1, np.array([0.0, 10.0]), np.arange(32.0).reshape(16, 2))
    assert lae.wants_inference(1.0)
    lae.on_chunk(chunk, now=1.2)
    cmd = lae.command(1.3)
    # tau = 1.525: a_5 at 1.5 (row 4 = [8, 9]), a_6 at 1.6 (row 5 = [10, 11]), weight 0.25
    expected = np.array([0.0, 10.0]) + np.array([8.0, 9.0]) + 0.25 * np.array([2.0, 2.0])
    np.testing.assert_allclose(cmd.target, expected)
    assert (cmd.hold, cmd.reason) == (False, "new")
    assert cmd.sampled_at == pytest.approx(1.525)
    assert cmd.issued_at == 1.3


def test_lae_interpolates_from_anchor_when_target_time_precedes_first_action() -> None:
    lae = LatencyAwareExecutor(execution_latency=0.02)
    lae.on_chunk(ramp_chunk(t_obs=1.0, anchor=0.5), now=1.0)
    cmd = lae.command(1.03)  # tau = 1.05, halfway from anchor (1.0) to a_1 (1.1)
    np.testing.assert_allclose(cmd.target, [0.5005])


def test_lae_holds_when_every_point_is_stale_and_drops_stale_points() -> None:
    lae = LatencyAwareExecutor(execution_latency=0.225)
    lae.on_chunk(ramp_chunk(t_obs=0.0, tp=4), now=0.0)
    first = lae.command(0.0)
    assert first.reason == "new"
    assert lae.live_points == 2  # a_1, a_2 at 0.1, 0.2 are behind tau = 0.225
    last = lae.command(0.175)  # tau = 0.4 = a_4 exactly: still valid ("at or after")
    np.testing.assert_allclose(last.target, [0.004])
    held = lae.command(0.176)
    assert (held.hold, held.reason) == (True, "stale-buffer")
    assert held.target is last.target
    assert lae.live_points == 0


def test_lae_new_chunk_replaces_buffer_without_touching_issued_commands() -> None:
    lae = LatencyAwareExecutor(execution_latency=0.1)
    lae.on_chunk(ramp_chunk(t_obs=0.0), now=0.05)
    before = lae.command(0.1)
    snapshot = before.target.copy() if before.target is not None else None
    lae.on_chunk(ramp_chunk(t_obs=0.1, anchor=1.0), now=0.2)
    after = lae.command(0.2)  # tau = 0.3: a_2 of the new chunk = 1.002
    np.testing.assert_allclose(after.target, [1.002])
    np.testing.assert_array_equal(before.target, snapshot)


def test_lae_before_first_chunk_has_no_target() -> None:
    lae = LatencyAwareExecutor(0.225)
    cmd = lae.command(0.0)
    assert (cmd.target, cmd.hold, cmd.reason) == (None, True, "no-chunk")


def test_lae_rejects_bad_latency() -> None:
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ConfigError, match="execution_latency must be a finite time >= 0"):
            LatencyAwareExecutor(bad)


# -- BE ----------------------------------------------------------------------------------


def test_be_executes_n_exec_actions_from_arrival_then_waits_then_holds() -> None:
    be = BlockingExecutor(n_exec=3)
    assert be.wants_inference(0.0)
    assert not be.wants_inference(0.0)  # in flight
    cmd = be.command(0.1)
    assert (cmd.target, cmd.reason) == (None, "inference-in-flight")
    be.on_chunk(ramp_chunk(t_obs=0.0), now=0.3)
    # points a_1..a_3 stamped 0.3, 0.4, 0.5; sampled at now
    np.testing.assert_allclose(be.command(0.3).target, [0.001])
    np.testing.assert_allclose(be.command(0.35).target, [0.0015])
    np.testing.assert_allclose(be.command(0.5).target, [0.003])
    end = be.command(0.55)
    assert (end.hold, end.reason) == (True, "buffer-end")
    np.testing.assert_allclose(end.target, [0.003])
    assert not be.wants_inference(0.599)
    assert be.next_request_time == pytest.approx(0.6)
    assert be.wants_inference(0.6)
    held = be.command(0.7)
    assert (held.hold, held.reason) == (True, "inference-in-flight")
    np.testing.assert_allclose(held.target, [0.003])


def test_be_first_command_past_end_is_the_last_action_when_it_was_never_sampled() -> None:
    be = BlockingExecutor(n_exec=2)
    be.wants_inference(0.0)
    be.on_chunk(ramp_chunk(t_obs=0.0), now=0.2)
    cmd = be.command(0.45)  # skipped past a_2 at 0.3: a_2 is still sent once, as new
    assert (cmd.hold, cmd.reason) == (False, "new")
    np.testing.assert_allclose(cmd.target, [0.002])
    assert be.command(0.46).reason == "buffer-end"


def test_be_executes_all_actions_of_a_short_chunk() -> None:
    be = BlockingExecutor(n_exec=8)
    be.wants_inference(0.0)
    be.on_chunk(ramp_chunk(t_obs=0.0, tp=3), now=0.1)
    assert be.next_request_time == pytest.approx(0.4)


def test_be_rejects_bad_n_exec() -> None:
    for bad in (0, -1, 2.5, True):
        with pytest.raises(ConfigError, match="n_exec must be an integer >= 1"):
            BlockingExecutor(n_exec=bad)  # type: ignore[arg-type]


# -- NAE ---------------------------------------------------------------------------------


def test_nae_streams_one_action_per_call_then_holds() -> None:
    nae = NaiveAsyncExecutor()
    assert nae.wants_inference(0.0)
    nae.on_chunk(ramp_chunk(t_obs=0.0, tp=3), now=0.5)
    assert nae.wants_inference(0.5)  # back to back
    targets = [nae.command(0.5 + 0.012 * k) for k in range(5)]
    np.testing.assert_allclose(
        [c.target[0] for c in targets if c.target is not None], [0.001, 0.002, 0.003, 0.003, 0.003]
    )
    assert [c.reason for c in targets] == ["new", "new", "new", "buffer-end", "buffer-end"]
    assert [c.sampled_at for c in targets[:3]] == [None, None, None]
    nae.on_chunk(ramp_chunk(t_obs=0.5, anchor=1.0), now=0.6)
    np.testing.assert_allclose(nae.command(0.6).target, [1.001])
    assert nae.actions_left == 15


# -- paced NAE ---------------------------------------------------------------------------


def test_paced_nae_stamps_from_arrival_and_drags_back_to_stale_anchor() -> None:
    paced = PacedNaiveAsyncExecutor()
    paced.wants_inference(0.0)
    paced.on_chunk(ramp_chunk(t_obs=0.0), now=0.3)
    np.testing.assert_allclose(paced.command(0.5).target, [0.003])
    assert paced.wants_inference(0.5)
    # the new chunk was observed at 0.2 when the robot was near 0.0005; it restarts there
    paced.on_chunk(ramp_chunk(t_obs=0.2, anchor=0.0005), now=0.55)
    np.testing.assert_allclose(paced.command(0.55).target, [0.0015])


# -- shared rules ------------------------------------------------------------------------


@pytest.mark.parametrize("strategy", ["be", "nae", "lae", "nae-paced"])
def test_time_going_backwards_is_an_error(strategy: str) -> None:
    executor = make_executor(strategy, **({"execution_latency": 0.2} if strategy == "lae" else {}))
    executor.command(1.0)
    for call in (
        lambda: executor.command(0.5),
        lambda: executor.wants_inference(0.5),
        lambda: executor.on_chunk(ramp_chunk(0.0), 0.5),
        lambda: executor.command(float("nan")),
    ):
        with pytest.raises(TimeWentBackwards, match=r"earlier than 1\.0 s"):
            call()
    executor.command(1.0)  # the same time again is fine


@pytest.mark.parametrize("strategy", ["be", "nae", "lae", "nae-paced"])
def test_rejected_chunks_leave_the_executor_holding(strategy: str) -> None:
    executor = make_executor(strategy, **({"execution_latency": 0.0} if strategy == "lae" else {}))
    assert executor.wants_inference(0.0)
    executor.on_chunk(ramp_chunk(0.0), 0.1)
    good = executor.command(0.1)
    assert executor.wants_inference(1.0)
    with pytest.raises(InvalidChunkError, match="cannot come from the future"):
        executor.on_chunk(ramp_chunk(t_obs=2.0), now=1.0)
    assert not executor.inference_in_flight
    with pytest.raises(InvalidChunkError, match="dimension 2, expected 1"):
        executor.on_chunk(ActionChunk(0.9, 0.1, np.zeros(2), np.ones((4, 2))), now=1.0)
    with pytest.raises(InvalidChunkError, match="expected an ActionChunk"):
        executor.on_chunk("not a chunk", now=1.0)  # type: ignore[arg-type]
    assert executor.chunks_accepted == 1
    assert good.target is not None


def test_nan_in_a_chunk_is_rejected_before_it_reaches_an_executor() -> None:
    with pytest.raises(InvalidChunkError, match="actions must be finite, found nan"):
        ActionChunk(0.0, 0.1, np.zeros(3), np.full((16, 3), np.nan))


def test_non_finite_projection_holds_the_previous_command() -> None:
    calls = {"n": 0}

    def flaky(target: np.ndarray) -> np.ndarray:
        calls["n"] += 1
        return target if calls["n"] == 1 else np.full_like(target, np.nan)

    lae = LatencyAwareExecutor(0.0, project=flaky)
    lae.on_chunk(ramp_chunk(0.0), 0.0)
    first = lae.command(0.05)
    second = lae.command(0.06)
    assert (second.hold, second.reason) == (True, "non-finite-target")
    assert second.target is first.target


def test_workspace_clips_the_position_part_only() -> None:
    box = Workspace(lower=np.array([-0.002]), upper=np.array([0.0025]))
    nae = NaiveAsyncExecutor(workspace=box)
    nae.on_chunk(ActionChunk(0.0, 0.1, np.array([0.0, 5.0]), np.array([[0.003, 1.0]])), 0.0)
    cmd = nae.command(0.0)
    np.testing.assert_allclose(cmd.target, [0.0025, 6.0])
    assert cmd.clipped


def test_workspace_validates_bounds() -> None:
    with pytest.raises(ConfigError, match="upper >= lower"):
        Workspace(np.array([1.0]), np.array([0.0]))
    with pytest.raises(ConfigError, match="equal length"):
        Workspace(np.array([1.0]), np.array([0.0, 2.0]))


def test_make_executor_names_allowed_strategies() -> None:
    with pytest.raises(ConfigError, match="allowed: be, nae, lae, nae-paced"):
        make_executor("fast")
    with pytest.raises(ConfigError, match="strategy 'lae'"):
        make_executor("lae")
    assert make_executor("be", n_exec=4).strategy == "be"
