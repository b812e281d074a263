"""NAE on the shared point buffer issues exactly the commands of NAE on its own action list.

``_ListNaiveAsync`` is the NAE of before issue 10 (copied verbatim apart from its name), kept
as the reference: for any sequence of requests, chunks, failures and command cycles, both
executors must return equal commands, bit for bit.
"""

from __future__ import annotations

from typing import final

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from latsim.chunk import ActionChunk, FloatArray
from latsim.errors import DataError, InvalidChunkError
from latsim.execution import Command, ExecutorBase, NaiveAsyncExecutor, Workspace
from latsim.execution.base import TargetProjection
from latsim.geometry import project_pose9


@final
class _ListNaiveAsync(ExecutorBase):
    """NAE before it used the shared buffer: streams ``chunk.targets`` by a cursor."""

    strategy = "nae"

    def __init__(
        self, workspace: Workspace | None = None, project: TargetProjection | None = None
    ) -> None:
        super().__init__(workspace, project)
        self._targets: FloatArray | None = None
        self._cursor = 0

    @property
    def actions_left(self) -> int:
        return 0 if self._targets is None else len(self._targets) - self._cursor

    def _ready(self, now: float) -> bool:
        return True

    def _accept(self, chunk: ActionChunk, now: float) -> None:
        self._targets = chunk.targets
        self._cursor = 0

    def _next(self, now: float) -> tuple[FloatArray | None, str, float | None]:  # type: ignore[override]
        if self._targets is None:
            return None, "no-chunk", None
        if self._cursor >= len(self._targets):
            return None, "buffer-end", None
        target = self._targets[self._cursor]
        self._cursor += 1
        return target, "new", None


DIM = 9
BOX = Workspace(np.array([-0.4, -0.2, -0.03]), np.array([0.2, 0.2, 0.5]))
coords = st.floats(min_value=-0.6, max_value=0.6, allow_nan=False)


@st.composite
def chunks(draw: st.DrawFn) -> tuple[float, float, np.ndarray, np.ndarray]:
    age = draw(st.floats(min_value=0.0, max_value=0.5))
    dt = draw(st.sampled_from([0.1, 0.05]) | st.floats(min_value=0.01, max_value=0.3))
    tp = draw(st.integers(min_value=1, max_value=20))
    anchor = np.array(draw(st.lists(coords, min_size=DIM, max_size=DIM)))
    rows = st.lists(coords, min_size=DIM, max_size=DIM)
    actions = np.array(draw(st.lists(rows, min_size=tp, max_size=tp)))
    return age, dt, anchor, actions


operations = st.lists(
    st.one_of(
        st.tuples(st.just("advance"), st.floats(min_value=0.0, max_value=0.3)),
        st.tuples(st.just("ask"), st.none()),
        st.tuples(st.just("deliver"), chunks()),
        st.tuples(st.just("future"), st.none()),
        st.tuples(st.just("fail"), st.none()),
        st.tuples(st.just("command"), st.none()),
    ),
    max_size=120,
)


def same(a: Command, b: Command) -> None:
    assert (a.hold, a.reason, a.issued_at, a.sampled_at, a.clipped) == (
        b.hold,
        b.reason,
        b.issued_at,
        b.sampled_at,
        b.clipped,
    )
    if a.target is None or b.target is None:
        assert a.target is None and b.target is None  # noqa: PT018
    else:
        assert a.target.tobytes() == b.target.tobytes()
        assert a.target.dtype == b.target.dtype
        assert a.target.flags.writeable == b.target.flags.writeable


def _command(executor: ExecutorBase, now: float) -> tuple[Command | None, str | None]:
    try:
        return executor.command(now), None
    except DataError as exc:
        return None, str(exc)


@settings(max_examples=300, deadline=None)
@given(ops=operations, pose=st.booleans())
def test_nae_on_the_point_buffer_commands_what_the_list_nae_commanded(
    ops: list[tuple[str, object]], pose: bool
) -> None:
    kwargs = {"workspace": BOX, "project": project_pose9} if pose else {}
    new, old = NaiveAsyncExecutor(**kwargs), _ListNaiveAsync(**kwargs)  # type: ignore[arg-type]
    now = 0.0
    for op, value in ops:
        if op == "advance":
            now += float(value)  # type: ignore[arg-type]
        elif op == "ask":
            assert new.wants_inference(now) == old.wants_inference(now)
        elif op == "deliver" and old.inference_in_flight:
            age, dt, anchor, actions = value  # type: ignore[misc]
            chunk = ActionChunk(max(now - age, 0.0), dt, anchor, actions)
            new.on_chunk(chunk, now)
            old.on_chunk(chunk, now)
        elif op == "future" and old.inference_in_flight:
            chunk = ActionChunk(now + 1.0, 0.1, np.zeros(DIM), np.zeros((2, DIM)))
            for executor in (new, old):
                try:
                    executor.on_chunk(chunk, now)
                except InvalidChunkError:
                    pass
                else:
                    raise AssertionError("a chunk from the future was accepted")
        elif op == "fail" and old.inference_in_flight:
            new.on_inference_failed(now)
            old.on_inference_failed(now)
        elif op == "command":
            new_command, new_error = _command(new, now)
            old_command, old_error = _command(old, now)
            assert new_error == old_error  # a degenerate rotation fails both alike
            if old_command is not None and new_command is not None:
                same(new_command, old_command)
        assert new.actions_left == old.actions_left
        assert new.inference_in_flight == old.inference_in_flight
        assert new.chunks_accepted == old.chunks_accepted
