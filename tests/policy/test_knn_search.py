"""KNNPolicy's neighbour search against two independent references.

1. scikit-learn's brute-force ``NearestNeighbors`` proposing the ``k + 16`` candidates, with
   the documented rule on top (re-rank by squared distance then index; rank every row if the
   candidate list could hide a tie): what KNNPolicy computed before its own search.
2. A plain full ranking of every row by (squared distance, index).

The data are built to be hard for a candidate search: few distinct values (exact ties),
duplicated rows, queries on a training row, halfway between two rows, or far outside the data
(where every distance is nearly the same).
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from sklearn.neighbors import NearestNeighbors

from latsim.policy import KNNPolicy
from latsim.sensing import ObservationLayout

EXTRA_CANDIDATES = 16
"""The module docstring's ``k + 16`` candidates."""


def rule_squared(embedded: np.ndarray, query: np.ndarray) -> np.ndarray:
    """The documented squared distance: ``sum_j (e_j - q_j)**2`` summed row-wise by numpy."""
    result: np.ndarray = np.square(embedded - query).sum(axis=1)
    return result


def scikit_learn_neighbours(embedded: np.ndarray, query: np.ndarray, k: int) -> list[int]:
    """Candidates from scikit-learn's brute force, then the rule and its tie fallback."""
    n_rows, n_dims = embedded.shape
    count = min(n_rows, k + EXTRA_CANDIDATES)
    index = NearestNeighbors(n_neighbors=count, algorithm="brute").fit(embedded)
    candidates = index.kneighbors(query[np.newaxis, :], return_distance=False)[0]
    squared = rule_squared(embedded[candidates], query)
    order = np.lexsort((candidates, squared))
    # scikit-learn's expanded-form distances are off by at most ~n eps (|e|^2 + |q|^2).
    largest = float(np.max(np.square(embedded).sum(axis=1)))
    tolerance = 4.0 * n_dims * np.finfo(np.float64).eps * (largest + float(query @ query))
    if count < n_rows and squared[order[-1]] <= squared[order[k - 1]] + tolerance:
        candidates = np.arange(n_rows)
        squared = rule_squared(embedded, query)
        order = np.lexsort((candidates, squared))
    return [int(i) for i in candidates[order[:k]]]


def ranked_neighbours(embedded: np.ndarray, query: np.ndarray, k: int) -> list[int]:
    """Every row sorted by (squared distance, index); the first ``k``."""
    squared = rule_squared(embedded, query)
    return sorted(range(len(embedded)), key=lambda i: (float(squared[i]), i))[:k]


@st.composite
def search_problems(draw: st.DrawFn) -> tuple[KNNPolicy, np.ndarray, np.ndarray]:
    """A fitted policy, the embedding of its training rows, and a raw query vector."""
    sizes = draw(st.lists(st.integers(1, 4), min_size=1, max_size=3))
    layout = ObservationLayout.of(*((f"m{i}", size) for i, size in enumerate(sizes)), anchor="m0")
    n_dims = layout.dim
    n_distinct = draw(st.integers(1, 40))
    values = draw(st.sampled_from(["few integers", "any floats", "normal floats"]))
    if values == "few integers":
        elements = st.integers(-2, 2).map(float)
    else:
        elements = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
    if values == "normal floats":
        rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
        distinct = rng.normal(size=(n_distinct, n_dims)) * 10.0 ** rng.uniform(-3, 3, n_dims)
    else:
        distinct = draw(hnp.arrays(np.float64, (n_distinct, n_dims), elements=elements))
    n_rows = draw(st.integers(1, 24) | st.integers(25, 120))
    picks = draw(hnp.arrays(np.intp, n_rows, elements=st.integers(0, len(distinct) - 1)))
    observations = distinct[picks]
    k = draw(st.integers(1, min(n_rows, 8)))
    actions = np.arange(n_rows * 2 * 3, dtype=np.float64).reshape(n_rows, 2, 3)
    policy = KNNPolicy.fit(observations, actions, layout, k=k)
    embedded = np.stack([policy.embed(row) for row in observations])
    kind = draw(st.sampled_from(["training row", "halfway", "random", "far", "far on one axis"]))
    first = observations[draw(st.integers(0, n_rows - 1))]
    if kind == "training row":
        query = first.copy()
    elif kind == "halfway":
        query = 0.5 * (first + observations[draw(st.integers(0, n_rows - 1))])
    elif kind == "far on one axis":
        # Rows that share this coordinate differ only in terms far below the rounding of the
        # expanded form, whose error scales with |q|^2.
        query = first.copy()
        query[draw(st.integers(0, n_dims - 1))] += draw(st.sampled_from([-1.0, 1.0])) * 10.0 ** (
            draw(st.integers(2, 9))
        )
    else:
        query = draw(hnp.arrays(np.float64, n_dims, elements=elements))
        if kind == "far":
            query = query * 10.0 ** draw(st.integers(2, 8))
    return policy, embedded, query


@given(search_problems())
def test_neighbours_equal_scikit_learn_and_a_full_ranking_by_distance_then_index(
    problem: tuple[KNNPolicy, np.ndarray, np.ndarray],
) -> None:
    policy, embedded, query = problem
    found = policy.neighbours(query).tolist()
    embedded_query = policy.embed(query)
    assert found == scikit_learn_neighbours(embedded, embedded_query, policy.k)
    assert found == ranked_neighbours(embedded, embedded_query, policy.k)


@given(
    st.integers(0, 2**32 - 1),
    st.integers(40, 200),
    st.sampled_from([0.0, 1e-9, 1e-3, 1.0, 1e6]),
)
def test_high_dimensional_neighbours_equal_both_references(
    seed: int, n_rows: int, offset: float
) -> None:
    # Paper-like shape (many dimensions, most in one block), duplicated rows, queries near a
    # row: the search and the re-ranking see distances that differ in the last bits.
    rng = np.random.default_rng(seed)
    layout = ObservationLayout.of(("pose", 9), ("wrench", 6), ("image", 45))
    distinct = rng.normal(size=(n_rows // 2 + 1, layout.dim)) * rng.uniform(0.1, 10.0, layout.dim)
    observations = distinct[rng.integers(0, len(distinct), size=n_rows)]
    actions = rng.normal(size=(n_rows, 4, 9))
    policy = KNNPolicy.fit(observations, actions, layout)
    embedded = np.stack([policy.embed(row) for row in observations])
    query = observations[rng.integers(n_rows)] + offset * rng.normal(size=layout.dim)
    embedded_query = policy.embed(query)
    found = policy.neighbours(query).tolist()
    assert found == scikit_learn_neighbours(embedded, embedded_query, policy.k)
    assert found == ranked_neighbours(embedded, embedded_query, policy.k)


@given(
    st.integers(3, 16).map(lambda eighth: 8 * eighth),
    st.floats(1e-3, 1e3),
    st.integers(1, 8),
    st.integers(0, 2**32 - 1),
)
def test_rows_all_at_one_distance_from_the_query_are_ranked_by_the_rule(
    n_rows: int, radius: float, k: int, seed: int
) -> None:
    # Rows on a circle around the query, symmetric so that both dimensions normalise alike:
    # their distances differ in the last bits only, in which the expanded form and the rule
    # round differently, so the search's candidates are an arbitrary subset of the ties.
    angles = 2.0 * np.pi * np.arange(n_rows) / n_rows
    circle = radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    observations = circle[np.random.default_rng(seed).permutation(n_rows)]
    layout = ObservationLayout.of(("pose", 1), ("other", 1))
    policy = KNNPolicy.fit(observations, np.zeros((n_rows, 2, 2)), layout, k=k)
    embedded = np.stack([policy.embed(row) for row in observations])
    centre = np.zeros(2)
    found = policy.neighbours(centre).tolist()
    assert found == scikit_learn_neighbours(embedded, policy.embed(centre), k)
    assert found == ranked_neighbours(embedded, policy.embed(centre), k)


_CONCURRENT_QUERIES = """
import threading
import numpy as np
from threadpoolctl import threadpool_info
from latsim.policy import KNNPolicy, compile_kernels
from latsim.sensing import ObservationLayout

# numba (the repeated-block kernel's, loaded when two queries repeat a block) brings scipy's
# BLAS: loaded before counting, so the libraries compared are the same ones
compile_kernels()

def blas_threads():
    return sorted(int(i["num_threads"]) for i in threadpool_info() if i["user_api"] == "blas")

rng = np.random.default_rng(0)
layout = ObservationLayout.of(("pose", 9), ("wrench", 6), ("image", 45))
policy = KNNPolicy.fit(rng.normal(size=(500, 60)), rng.normal(size=(500, 4, 9)), layout)
queries = rng.normal(size=(100, 60))

def work():
    for _ in range(80):
        for query in queries:
            policy.neighbours(query)

before = blas_threads()
threads = [threading.Thread(target=work) for _ in range(2)]
for thread in threads:
    thread.start()
for thread in threads:
    thread.join()
print(before, "|", blas_threads())
"""


def test_concurrent_queries_leave_the_blas_thread_count_as_it_was() -> None:
    # The one-thread limit around the product is process-wide; queries from several threads
    # must not save each other's limit as the value to restore (without the policy's lock
    # this ends with BLAS at one thread). A fresh interpreter: which BLAS libraries are
    # loaded (scikit-learn, imported above, brings its own) changes the odds of the race.
    done = subprocess.run(
        [sys.executable, "-c", _CONCURRENT_QUERIES],
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    )
    before, after = (json.loads(part) for part in done.stdout.split("|"))
    if max(before) < 2:
        pytest.skip("BLAS runs on one thread here: there is no limit to restore")
    assert after == before


@given(
    st.integers(0, 2**32 - 1),
    st.integers(30, 150),
    st.lists(st.sampled_from(["same block", "new block", "training row"]), min_size=2, max_size=6),
)
def test_queries_that_repeat_the_largest_block_follow_the_rule(
    seed: int, n_rows: int, steps: list[str]
) -> None:
    # A camera-less rollout: the image block of every query is the same constant, so the
    # search runs over the other blocks with the image terms summed once per row. Blocks
    # that change, return, or equal a training row's exercise the cache's resets.
    rng = np.random.default_rng(seed)
    layout = ObservationLayout.of(("pose", 3), ("wrench", 2), ("image", 30))
    distinct = rng.normal(size=(n_rows // 2 + 1, layout.dim)) * rng.uniform(0.1, 10.0, layout.dim)
    observations = distinct[rng.integers(0, len(distinct), size=n_rows)]
    policy = KNNPolicy.fit(observations, rng.normal(size=(n_rows, 2, 3)), layout)
    embedded = np.stack([policy.embed(row) for row in observations])
    block = layout.slice("image")
    image = np.zeros(30)
    for step in steps:
        query = observations[rng.integers(n_rows)] + 1e-3 * rng.normal(size=layout.dim)
        if step == "new block":
            image = rng.normal(size=30)
        elif step == "training row":
            query = observations[rng.integers(n_rows)].copy()
            image = query[block].copy()
        for _ in range(2):  # the second query with this block takes the repeated-block search
            query[block] = image
            found = policy.neighbours(query).tolist()
            assert found == ranked_neighbours(embedded, policy.embed(query), policy.k)


def test_the_repeated_block_search_reads_only_the_other_blocks(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # Once the block repeats, the search must not read the full-width rows (the point of
    # it: 15 of 615 columns per query without camera). With the full-width search's inputs
    # poisoned, a search that still used them would propose arbitrary candidates and fall
    # back to ranking every row.
    rng = np.random.default_rng(3)
    layout = ObservationLayout.of(("pose", 9), ("wrench", 6), ("image", 60))
    observations = rng.normal(size=(200, layout.dim))
    policy = KNNPolicy.fit(observations, rng.normal(size=(200, 2, 9)), layout)
    query = observations[7] + 0.01 * rng.normal(size=layout.dim)
    query[15:] = 0.0
    expected = policy.neighbours(query).tolist()
    policy.neighbours(query)  # the block repeats: its terms are summed here, once
    monkeypatch.setattr(policy, "_sq_norms", np.full_like(policy._sq_norms, np.nan))
    monkeypatch.setattr(policy, "_embedded32", None, raising=False)
    full_rankings: list[None] = []
    rule = policy._squared_distances

    def spy(rows: np.ndarray | None, embedded_query: np.ndarray) -> np.ndarray:
        if rows is None:
            full_rankings.append(None)
        return rule(rows, embedded_query)

    monkeypatch.setattr(policy, "_squared_distances", spy)
    for _ in range(3):
        assert policy.neighbours(query).tolist() == expected
    assert full_rankings == []


@pytest.mark.parametrize("scale", [1e35, 1e200])
def test_queries_beyond_float32_range_follow_the_rule(scale: float) -> None:
    # Products that would overflow float32 go to the float64 search.
    rng = np.random.default_rng(4)
    layout = ObservationLayout.of(("pose", 3), ("image", 40))
    observations = rng.normal(size=(120, layout.dim))
    policy = KNNPolicy.fit(observations, rng.normal(size=(120, 2, 3)), layout)
    embedded = np.stack([policy.embed(row) for row in observations])
    query = observations[5].copy()
    query[1] += scale
    assert policy.neighbours(query).tolist() == ranked_neighbours(
        embedded, policy.embed(query), policy.k
    )


def test_rows_beyond_float32_range_use_the_float64_search() -> None:
    rng = np.random.default_rng(6)
    layout = ObservationLayout.of(("pose", 3), ("image", 40))
    observations = rng.normal(size=(120, layout.dim))
    observations[3, 2] = 1e300  # an outlier far beyond the quantiles: embedded ~1e300
    policy = KNNPolicy.fit(observations, rng.normal(size=(120, 2, 3)), layout)
    assert policy._embedded32 is None
    embedded = np.stack([policy.embed(row) for row in observations])
    for row in (3, 10, 50):
        query = observations[row] + 1e-6
        assert policy.neighbours(query).tolist() == ranked_neighbours(
            embedded, policy.embed(query), policy.k
        )
