"""The compiled repeated-block query (latsim.policy._knn_kernel) against the numpy path.

Two copies of one policy see the same queries in the same order (the repeated-block cache
evolves alike): one runs compiled, the other (``_compiled_search = False``) the numpy path,
the oracle. Their neighbours and chunks must match byte for byte. The data are built to be
hard: few distinct values and duplicated rows (exact ties), queries on a training row,
blocks that repeat, change and come back, constant dimensions (whose embedding is a plain
shift, so huge or tiny raw values stay huge or tiny), and queries far out.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from knn_oracle import kernel_statuses, pair, same_bytes

from latsim.chunk import ActionChunk
from latsim.errors import DataError
from latsim.policy import KNNPolicy, Observation, compile_kernels
from latsim.policy import knn as knn_module
from latsim.sensing import ObservationLayout


def outcome(call: Callable[[], object]) -> tuple[str, object]:
    """What a call gave: its arrays' bytes, or its error's message."""
    try:
        result = call()
    except DataError as exc:
        return "error", str(exc)
    if isinstance(result, ActionChunk):
        return "chunk", [
            (name, getattr(result, name).shape, getattr(result, name).tobytes())
            for name in ("actions", "targets", "anchor")
        ] + [result.t_obs, result.dt]
    assert isinstance(result, np.ndarray)
    return "array", (result.dtype.str, result.shape, result.tobytes())


def assert_same_answers(fast: KNNPolicy, oracle: KNNPolicy, vector: np.ndarray, t: float) -> None:
    anchor = np.linspace(-1.0, 1.0, fast.action_dim)
    anchor.setflags(write=False)
    if t < 0.5:  # neighbours alone, then predict (both paths move the cache alike)
        assert outcome(lambda: fast.neighbours(vector)) == outcome(
            lambda: oracle.neighbours(vector)
        )
    assert outcome(lambda: fast.predict([Observation(t, vector, anchor)])) == outcome(
        lambda: oracle.predict([Observation(t, vector, anchor)])
    )


@st.composite
def problems(
    draw: st.DrawFn,
) -> tuple[np.ndarray, np.ndarray, ObservationLayout, int, int, int]:
    seed = draw(st.integers(0, 2**32 - 1))
    # two modalities at least, and more rows than the k + 16 candidates: the kernel's case
    sizes = draw(st.lists(st.integers(1, 40), min_size=2, max_size=4))
    layout = ObservationLayout.of(*((f"m{i}", size) for i, size in enumerate(sizes)), anchor="m0")
    k = draw(st.integers(1, 8))
    n_rows = draw(st.integers(k + 17, 40) | st.integers(41, 150))
    rng = np.random.default_rng(seed)
    n_distinct = draw(st.integers(1, max(1, n_rows)))
    values = draw(st.sampled_from(["few integers", "normal", "wide magnitudes"]))
    if values == "few integers":
        distinct = rng.integers(-2, 3, size=(n_distinct, layout.dim)).astype(np.float64)
    elif values == "normal":
        distinct = rng.normal(size=(n_distinct, layout.dim))
    else:
        distinct = rng.normal(size=(n_distinct, layout.dim)) * 10.0 ** rng.uniform(
            -150, 150, layout.dim
        )
    observations = distinct[rng.integers(0, n_distinct, size=n_rows)]
    if draw(st.booleans()):  # constant dimensions: embedded as a plain shift
        columns = rng.integers(0, layout.dim, size=max(1, layout.dim // 4))
        observations[:, columns] = draw(st.sampled_from([0.0, -0.0, 3.0, 1e200, 1e-300]))
    steps = draw(st.integers(2, 12))
    return observations, rng.normal(size=(n_rows, 3, 2)), layout, k, seed, steps


@settings(max_examples=150, deadline=None)
@given(problems(), st.data())
def test_compiled_queries_answer_as_the_numpy_path(
    problem: tuple[np.ndarray, np.ndarray, ObservationLayout, int, int, int],
    data: st.DataObject,
) -> None:
    observations, actions, layout, k, seed, steps = problem
    rng = np.random.default_rng(seed)
    if data.draw(st.booleans()):  # chunks with signed zeros and subnormals in them
        actions[rng.random(actions.shape) < 0.3] = -0.0
        actions[rng.random(actions.shape) < 0.1] = 5e-324
    fast, oracle = pair(observations, actions, layout, k)
    block = fast._block if fast._block is not None else slice(0, 0)
    n_rows = len(observations)
    image = observations[rng.integers(n_rows)][block].copy()
    statuses_seen: list[int] = []
    for step in range(steps):
        # the first step keeps a training row's (finite) block: the kernel answers it
        kind = (
            "same"
            if step == 0
            else data.draw(
                st.sampled_from(
                    ["same", "new block", "training row", "far", "tiny", "huge", "zero", "-0.0"]
                )
            )
        )
        row = observations[rng.integers(n_rows)]
        query = row + 1e-3 * rng.normal(size=layout.dim) * np.abs(row)
        if kind == "new block":
            image = rng.normal(size=image.shape)
        elif kind == "training row":
            query = row.copy()
            image = query[block].copy()
        elif kind == "far":
            query[rng.integers(layout.dim)] += 10.0 ** rng.integers(2, 9)
        elif kind == "huge":
            query = query * 1e150
        elif kind == "tiny":
            query = query * 1e-300
        elif kind == "zero":
            query = np.zeros(layout.dim)
            image = query[block].copy()
        elif kind == "-0.0":  # other bits, the same values: the block still repeats
            image = np.where(image == 0.0, -image, image)
        # a new block value: the first query records it, the second sums its base, the
        # third is the kernel's at the latest
        with kernel_statuses() as statuses:
            for repeat in range(3):
                query[block] = image
                assert_same_answers(fast, oracle, query, 0.1 * step + 0.6 * repeat)
        statuses_seen += statuses
    assert statuses_seen  # the compiled query really ran


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(40, 300), st.sampled_from([0.0, 1e-9, 1e-3, 1.0]))
def test_paper_shaped_queries_without_camera_answer_as_the_numpy_path(
    seed: int, n_rows: int, offset: float
) -> None:
    # The paper's layout in small: a wide block held at zero (no camera), duplicated rows,
    # queries at or near a training row.
    rng = np.random.default_rng(seed)
    layout = ObservationLayout.of(("pose", 9), ("wrench", 6), ("image", 120))
    distinct = rng.normal(size=(n_rows // 3 + 1, layout.dim)) * rng.uniform(0.1, 10.0, layout.dim)
    observations = distinct[rng.integers(0, len(distinct), size=n_rows)]
    observations[:, 15:] = np.abs(observations[:, 15:])
    fast, oracle = pair(observations, rng.normal(size=(n_rows, 16, 9)), layout, 5)
    for step in range(8):
        query = observations[rng.integers(n_rows)] + offset * rng.normal(size=layout.dim)
        query[15:] = 0.0
        assert_same_answers(fast, oracle, query, 0.1 * step)


def test_rows_at_one_distance_rank_every_row_as_the_numpy_path() -> None:
    # Rows on a circle around the query: the candidates could hide a tie, so the compiled
    # query hands over to the full ranking, which must give the numpy path's answer.
    n_rows = 64
    angles = 2.0 * np.pi * np.arange(n_rows) / n_rows
    circle = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    observations = np.hstack([circle, np.zeros((n_rows, 3))])
    layout = ObservationLayout.of(("pose", 2), ("image", 3))
    fast, oracle = pair(
        observations, np.random.default_rng(1).normal(size=(n_rows, 2, 2)), layout, 3
    )
    kernel = knn_module._kernel()
    with kernel_statuses() as statuses:
        for step in range(3):
            assert_same_answers(fast, oracle, np.zeros(5), 0.6 + step)
    assert kernel.TIE in statuses


def test_a_repeated_block_query_runs_compiled_without_blas_or_the_numpy_search(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    compile_kernels()
    rng = np.random.default_rng(3)
    layout = ObservationLayout.of(("pose", 9), ("wrench", 6), ("image", 60))
    observations = rng.normal(size=(200, layout.dim))
    fast, oracle = pair(observations, rng.normal(size=(200, 4, 9)), layout, 5)
    query = observations[7] + 0.01 * rng.normal(size=layout.dim)
    query[15:] = 0.0
    for policy in (fast, oracle):
        policy.neighbours(query)
        policy.neighbours(query)  # the block's base is summed here
    expected = oracle.predict([Observation(1.0, query, np.zeros(9))])

    def forbidden(*args: object) -> None:
        raise AssertionError("the compiled query must not take the numpy path")

    monkeypatch.setattr(fast, "_numpy_neighbours", forbidden)
    monkeypatch.setattr(fast, "_mean_chunk", forbidden)
    monkeypatch.setattr(fast, "_blas_libraries", None)
    for _ in range(3):
        got = fast.predict([Observation(1.0, query, np.zeros(9))])
        assert isinstance(got, ActionChunk)
        assert same_bytes(got.actions, expected.actions)


def test_a_non_finite_or_misshapen_vector_still_raises_the_numpy_path_s_error() -> None:
    rng = np.random.default_rng(5)
    layout = ObservationLayout.of(("pose", 3), ("image", 30))
    observations = rng.normal(size=(60, layout.dim))
    fast, oracle = pair(observations, rng.normal(size=(60, 2, 3)), layout, 5)
    query = observations[0].copy()
    query[3:] = 0.0
    for policy in (fast, oracle):
        policy.neighbours(query)
        policy.neighbours(query)
    bad = query.copy()
    bad[1] = np.nan
    for vector in (bad, query[:-1]):
        got = outcome(lambda v=vector: fast.neighbours(v))  # type: ignore[misc]
        assert got[0] == "error"
        assert got == outcome(lambda v=vector: oracle.neighbours(v))  # type: ignore[misc]
    # a strided view is made contiguous for the kernel
    wide = np.repeat(query, 2)[::2]
    with kernel_statuses() as statuses:
        assert same_bytes(fast.neighbours(wide), oracle.neighbours(query))
    assert statuses == [knn_module._kernel().DONE]


def gamma(m: int) -> float:
    mu = m * np.finfo(np.float64).eps / 2.0
    return float(mu / (1.0 - mu))


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([(3, 40), (9, 120), (15, 615)]))
def test_the_kernel_ranks_rows_whose_distances_differ_only_by_rounding_as_numpy(
    seed: int, shape: tuple[int, int]
) -> None:
    # Rows near the query whose squared differences are one multiset in other orders (in the
    # first leaf of numpy's pairwise tree, and half of them in a leaf inside the block too):
    # their exact distances are equal, numpy's rounded sums differ in the last bits, and
    # only numpy's own summation order ranks them as numpy does. Far rows make the
    # candidates' boundary clear, so the kernel decides (no tie fallback). The embedding is
    # the identity.
    n_rest, n = shape
    rng = np.random.default_rng(seed)
    kernel = knn_module._kernel()
    block_start, block_stop = n_rest, n
    plan, cached, leaves = kernel.block_plan(n, block_start, block_stop)
    first_leaf = int(plan[0, 1])
    pattern = rng.normal(size=first_leaf) * 10.0 ** rng.uniform(-6, 6, size=first_leaf)
    query = np.zeros(n)
    query[block_start:] = rng.normal(size=n - block_start)
    near = 12
    rows = np.empty((near + 40, n))
    # and a leaf inside the block (summed once per block value), where there is one
    inside = [int(op) for op in np.flatnonzero(cached >= 0)]
    start, length = (int(plan[inside[0], 0]), int(plan[inside[0], 1])) if inside else (0, 0)
    pattern_inside = rng.normal(size=length) * 10.0 ** rng.uniform(-6, 6, size=length)
    for i in range(near):
        rows[i] = query
        rows[i, :first_leaf] += rng.permutation(pattern) * rng.choice([-1.0, 1.0], first_leaf)
        if i % 2:
            rows[i, start : start + length] += rng.permutation(pattern_inside)
    rows[near:] = query + 1e9 * (1.0 + rng.random((40, n)))
    rows = rows[rng.permutation(len(rows))]
    rows.setflags(write=False)
    k = int(rng.integers(1, 8))
    m = k + 16
    rest = rows[:, :n_rest]
    block = rows[:, block_start:] - query[block_start:]
    base = np.einsum("ij,ij->i", rest, rest) + np.square(block).sum(axis=1)
    embedding = np.stack([np.zeros(n), np.ones(n), np.zeros(n), np.ones(n)])
    seen = query[block_start:].copy()
    ints = np.array([block_start, block_stop, k, m], np.int64)
    raw = np.empty(n - block_start)
    leaf_sums = np.empty((len(rows), leaves))
    status = kernel.prepare_block(query, embedding, seen, rows, ints, plan, cached, raw, leaf_sums)
    assert status == kernel.DONE
    max_norm = float(np.sqrt(np.max(np.einsum("ij,ij->i", rows, rows))))
    floats = np.array(
        [
            float(seen @ seen),
            max_norm,
            4.0 * (gamma(n + 3) + gamma(n + 2)),
            8.0 * n * float(np.finfo(np.float64).smallest_subnormal),
        ]
    )
    actions = rng.normal(size=(len(rows), 2, 3))
    actions.setflags(write=False)
    inverse = np.stack([np.zeros(3), np.ones(3), np.zeros(3)])
    chosen = np.empty(k, np.int64)
    out = np.empty((2, 3))
    status = kernel.predict_repeated_block(
        query, embedding, raw, base, np.ascontiguousarray(rest.T), rows, plan, cached,
        leaf_sums, actions, inverse, ints, floats, chosen, out,
    )  # fmt: skip
    assert status == kernel.DONE
    squared = np.square(rows - query).sum(axis=1)
    index = np.arange(len(rows))
    expected = index[np.lexsort((index, squared))][:k]
    assert chosen.tolist() == expected.tolist()
    mean = np.add.reduce(np.take(actions, expected, axis=0), axis=0) / k
    assert same_bytes(out, mean)
