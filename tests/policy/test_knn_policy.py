"""KNNPolicy prediction: neighbours in normalised, modality-scaled space and their mean chunk."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from latsim.errors import ConfigError, DataError
from latsim.policy import KNNPolicy, Observation, Policy
from latsim.sensing import ObservationLayout

TP = 16


def random_demos(
    rng: np.random.Generator, n: int = 120, layout: ObservationLayout | None = None, d: int = 9
) -> tuple[np.ndarray, np.ndarray, ObservationLayout]:
    layout = layout or ObservationLayout.of(("pose", 9), ("wrench", 6), ("image", 20))
    observations = rng.normal(size=(n, layout.dim)) * rng.uniform(0.01, 100.0, size=layout.dim)
    actions = rng.normal(size=(n, TP, d)).cumsum(axis=1)
    return observations, actions, layout


def observe(
    vector: np.ndarray, t_obs: float = 2.5, anchor: np.ndarray | None = None
) -> Observation:
    return Observation(
        t_obs=t_obs, vector=vector, anchor=np.arange(9.0) if anchor is None else anchor
    )


def test_paper_hyper_parameters_are_the_defaults() -> None:
    observations, actions, layout = random_demos(np.random.default_rng(0))
    policy = KNNPolicy.fit(observations, actions, layout)
    assert isinstance(policy, Policy)
    assert (policy.obs_horizon, policy.pred_horizon, policy.k, policy.dt) == (1, 16, 5, 0.1)
    assert (policy.observation_normalizer.q_lower, policy.observation_normalizer.q_upper) == (
        0.01,
        0.99,
    )
    assert policy.n_samples == 120
    assert (policy.observation_dim, policy.action_dim) == (35, 9)


def test_k1_at_a_training_observation_returns_its_own_chunk() -> None:
    observations, actions, layout = random_demos(np.random.default_rng(1))
    policy = KNNPolicy.fit(observations, actions, layout, k=1)
    for i in (0, 17, 119):
        chunk = policy.predict([observe(observations[i])])
        assert policy.neighbours(observations[i]).tolist() == [i]
        scale = float(np.max(np.abs(actions)))
        np.testing.assert_allclose(chunk.actions, actions[i], rtol=0.0, atol=1e-14 * scale)


def test_chunk_carries_the_observations_time_and_anchor() -> None:
    observations, actions, layout = random_demos(np.random.default_rng(2))
    policy = KNNPolicy.fit(observations, actions, layout, dt=0.25)
    anchor = np.linspace(-1.0, 1.0, 9)
    chunk = policy.predict([observe(observations[5] + 0.1, t_obs=12.34, anchor=anchor)])
    assert chunk.t_obs == 12.34
    assert chunk.dt == 0.25
    assert chunk.horizon == TP
    np.testing.assert_array_equal(chunk.anchor, anchor)
    np.testing.assert_array_equal(chunk.targets, anchor + chunk.actions)
    np.testing.assert_allclose(chunk.intended_times(), 12.34 + 0.25 * np.arange(1, TP + 1))


def hand_built_demos() -> tuple[np.ndarray, np.ndarray, ObservationLayout]:
    """101 observations whose 5 columns all hold i = 0..100; chunk i holds i*(s+1) and -i.

    Every column's 1 % / 99 % quantiles are 1 and 99, so a value x normalises to
    (x - 50) / 49. Layout: "pose" 1D (weight 1), "image" 4D (weight 1/2).
    """
    i = np.arange(101, dtype=np.float64)
    observations = np.repeat(i[:, np.newaxis], 5, axis=1)
    steps = np.arange(1, 4, dtype=np.float64)
    actions = np.stack([i[:, None] * steps, np.repeat(-i[:, None], 3, axis=1)], axis=-1)
    return observations, actions, ObservationLayout.of(("pose", 1), ("image", 4))


def test_k5_averages_the_five_nearest_in_normalised_modality_scaled_space() -> None:
    observations, actions, layout = hand_built_demos()
    policy = KNNPolicy.fit(observations, actions, layout)
    # Query pose 50.2, image 60 (all 4 dims). Squared scaled distance to row i, times 49^2:
    # (50.2 - i)^2 + 4 * ((60 - i) / 2)^2 = (50.2 - i)^2 + (60 - i)^2, so
    # i = 55: 48.04, 56: 49.64, 54: 50.44, 57: 55.24, 53: 56.84, then 58: 64.84.
    # (Without the 1/2 image weight the five nearest would be 58, 57, 59, 56, 60.)
    query = np.array([50.2, 60.0, 60.0, 60.0, 60.0])
    assert policy.neighbours(query).tolist() == [55, 56, 54, 57, 53]
    chunk = policy.predict([Observation(0.0, query, np.zeros(2))])
    np.testing.assert_allclose(
        chunk.actions, [[55.0, -55.0], [110.0, -55.0], [165.0, -55.0]], rtol=1e-14
    )


def test_prediction_is_the_de_normalised_mean_of_the_normalised_neighbour_chunks() -> None:
    observations, actions, layout = random_demos(np.random.default_rng(3))
    policy = KNNPolicy.fit(observations, actions, layout)
    query = observations[40] * 0.9 + observations[41] * 0.1
    chosen = policy.neighbours(query)
    normaliser = policy.action_normalizer
    expected = normaliser.inverse(normaliser.transform(actions[chosen]).mean(axis=0))
    actual = policy.predict([observe(query)]).actions
    np.testing.assert_array_equal(actual, expected)
    # The map is affine, so this is also the plain mean of the raw chunks.
    np.testing.assert_allclose(actual, actions[chosen].mean(axis=0), rtol=0.0, atol=1e-12)


def test_neighbours_match_an_independent_brute_force_of_the_papers_metric() -> None:
    rng = np.random.default_rng(4)
    observations, actions, layout = random_demos(rng, n=300)
    policy = KNNPolicy.fit(observations, actions, layout)
    q_l, q_u = np.quantile(observations, [0.01, 0.99], axis=0)
    weights = np.concatenate([np.full(size, np.sqrt(1.0 / size)) for size in layout.sizes])

    def embed(x: np.ndarray) -> np.ndarray:
        return (2.0 * (x - q_l) / (q_u - q_l) - 1.0) * weights

    for _ in range(20):
        query = observations[rng.integers(300)] + rng.normal(size=layout.dim) * 5.0
        distances = np.linalg.norm(embed(observations) - embed(query), axis=1)
        assert policy.neighbours(query).tolist() == np.argsort(distances)[:5].tolist()


def test_ties_go_to_the_lower_training_index_even_beyond_the_search_candidates() -> None:
    rng = np.random.default_rng(5)
    observations, actions, layout = random_demos(rng, n=80)
    # Rows 30..79 are one and the same observation: 50 exact ties, more than the 21 candidates
    # the search proposes.
    observations[30:] = observations[30]
    policy = KNNPolicy.fit(observations, actions, layout, k=5)
    assert policy.neighbours(observations[30]).tolist() == [30, 31, 32, 33, 34]
    chunk = policy.predict([observe(observations[30])])
    np.testing.assert_allclose(chunk.actions, actions[30:35].mean(axis=0), rtol=0.0, atol=1e-12)


def test_the_rule_holds_whichever_tied_rows_the_search_proposes(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    rng = np.random.default_rng(5)
    observations, actions, layout = random_demos(rng, n=80)
    observations[30:] = observations[30]
    policy = KNNPolicy.fit(observations, actions, layout, k=5)

    def highest_ties_first(query: np.ndarray) -> tuple[np.ndarray, float]:
        """A search that proposes the 21 tied rows with the highest indices."""
        assert query.shape == (layout.dim,)
        return np.arange(79, 58, -1), 0.0

    monkeypatch.setattr(policy, "_candidates", highest_ties_first)
    assert policy.neighbours(observations[30]).tolist() == [30, 31, 32, 33, 34]


@given(
    hnp.arrays(np.float64, st.tuples(st.integers(5, 60), st.just(3)), elements=st.integers(0, 3)),
    st.lists(st.integers(0, 3), min_size=3, max_size=3),
    st.integers(1, 5),
)
def test_neighbours_follow_the_documented_rule_on_tie_heavy_data(
    observations: np.ndarray, query: list[int], k: int
) -> None:
    # Few distinct values: most distances tie. The rule: smallest squared distance of the
    # embedded rows, summed row-wise, then the lower index.
    n = observations.shape[0]
    actions = np.arange(n * 2 * 2, dtype=np.float64).reshape(n, 2, 2)
    layout = ObservationLayout.of(("a", 1), ("b", 2), anchor="a")
    policy = KNNPolicy.fit(observations, actions, layout, k=k)
    embedded = np.stack([policy.embed(row) for row in observations])
    squared = np.square(embedded - policy.embed(np.array(query, dtype=np.float64))).sum(axis=1)
    expected = sorted(range(n), key=lambda i: (squared[i], i))[:k]
    assert policy.neighbours(np.array(query, dtype=np.float64)).tolist() == expected


def test_predictions_are_deterministic_across_calls_and_fits() -> None:
    observations, actions, layout = random_demos(np.random.default_rng(6))
    first = KNNPolicy.fit(observations, actions, layout)
    second = KNNPolicy.fit(observations.copy(), actions.copy(), layout)
    queries = np.random.default_rng(7).normal(size=(10, layout.dim)) * 50.0
    for query in queries:
        reference = first.predict([observe(query)]).actions
        assert np.array_equal(first.predict([observe(query)]).actions, reference)
        assert np.array_equal(second.predict([observe(query)]).actions, reference)


def test_constant_training_dimensions_are_harmless() -> None:
    observations, actions, layout = random_demos(np.random.default_rng(8))
    observations[:, 3] = 0.7  # e.g. a rotation component while orientation is held
    actions[:, :, 4] = 0.0  # and its action component
    policy = KNNPolicy.fit(observations, actions, layout)
    query = observations[9].copy()
    query[3] = 5.0  # differs from the constant: shifts every distance equally
    assert policy.neighbours(query).tolist()[0] == 9
    chunk = policy.predict([observe(query)])
    assert np.all(chunk.actions[:, 4] == 0.0)


def test_training_arrays_are_copied_and_read_only() -> None:
    observations, actions, layout = random_demos(np.random.default_rng(9))
    policy = KNNPolicy.fit(observations, actions, layout, metadata={"dataset": "demo"})
    before = policy.predict([observe(observations[0])]).actions
    observations[:] = 0.0
    actions[:] = 0.0
    assert np.array_equal(policy.predict([observe(policy.observations[0])]).actions, before)
    with pytest.raises(ValueError, match="read-only"):
        policy.actions[0, 0, 0] = 1.0
    policy.metadata["dataset"] = "changed"
    assert policy.metadata == {"dataset": "demo"}


@pytest.mark.parametrize(
    ("change", "error", "message"),
    [
        ({"observations": np.zeros((10, 35, 1))}, DataError, r"shape \(N, n\)"),
        ({"actions": np.zeros((10, 9))}, DataError, r"shape \(N, Tp, d\)"),
        ({"actions": np.zeros((9, TP, 9))}, DataError, r"10 observations but actions of shape"),
        ({"layout": ObservationLayout.of(("pose", 9))}, DataError, r"n = 35 .* describes 9"),
        ({"k": 0}, ConfigError, "k must be an integer >= 1, got 0"),
        ({"k": 11}, ConfigError, "k = 11 neighbours needs at least 11 training samples, got 10"),
        ({"k": 2.0}, ConfigError, "k must be an integer"),
        ({"dt": 0.0}, ConfigError, "dt must be a finite period > 0 s, got 0.0"),
        ({"dt": float("nan")}, ConfigError, "dt must be a finite period"),
        ({"metadata": {"when": object()}}, ConfigError, "metadata must be JSON-serialisable"),
        ({"metadata": {"x": float("inf")}}, ConfigError, "metadata must be JSON-serialisable"),
        ({"metadata": [1]}, ConfigError, "metadata must be a mapping"),
        ({"q_lower": 0.99}, ConfigError, "q_lower < q_upper"),
    ],
)
def test_fit_rejects_bad_input_clearly(
    change: dict[str, object], error: type[Exception], message: str
) -> None:
    observations, actions, layout = random_demos(np.random.default_rng(10), n=10)
    arguments: dict[str, object] = {
        "observations": observations,
        "actions": actions,
        "layout": layout,
    }
    arguments.update(change)
    with pytest.raises(error, match=message):
        KNNPolicy.fit(**arguments)  # type: ignore[arg-type]


def test_fit_names_a_non_finite_entry() -> None:
    observations, actions, layout = random_demos(np.random.default_rng(11), n=10)
    observations[4, 20] = np.nan
    with pytest.raises(
        DataError, match=r"observations must be finite, found nan at index \[4, 20\]"
    ):
        KNNPolicy.fit(observations, actions, layout)
    observations[4, 20] = 0.0
    actions[2, 3, 1] = -np.inf
    with pytest.raises(DataError, match=r"actions must be finite, found -inf at index \[2, 3, 1\]"):
        KNNPolicy.fit(observations, actions, layout)


def test_predict_rejects_histories_and_observations_that_do_not_fit() -> None:
    observations, actions, layout = random_demos(np.random.default_rng(12), n=20)
    policy = KNNPolicy.fit(observations, actions, layout)
    good = observe(observations[0])
    with pytest.raises(DataError, match=r"exactly To = 1 observation\(s\), got 2"):
        policy.predict([good, good])
    with pytest.raises(DataError, match=r"exactly To = 1 observation\(s\), got 0"):
        policy.predict([])
    with pytest.raises(
        DataError, match=r"vector must have shape \(35,\) for this policy, got \(34,\)"
    ):
        policy.predict([observe(observations[0][:-1])])
    with pytest.raises(
        DataError, match=r"anchor must have shape \(9,\) like the actions, got \(7,\)"
    ):
        policy.predict([observe(observations[0], anchor=np.zeros(7))])
    with pytest.raises(DataError, match="observation vector must be finite, found nan at index 2"):
        policy.neighbours(np.where(np.arange(35) == 2, np.nan, 0.0))


def test_fit_normalises_at_the_quantile_levels_it_is_given() -> None:
    # guards the k-NN's own use of q_lower / q_upper (the defaults would pass any other test)
    observations, actions, layout = random_demos(np.random.default_rng(3))
    policy = KNNPolicy.fit(observations, actions, layout, q_lower=0.2, q_upper=0.7)
    for normaliser, data in (
        (policy.observation_normalizer, observations),
        (policy.action_normalizer, actions.reshape(-1, actions.shape[-1])),
    ):
        assert (normaliser.q_lower, normaliser.q_upper) == (0.2, 0.7)
        np.testing.assert_allclose(normaliser.lower, np.quantile(data, 0.2, axis=0))
        np.testing.assert_allclose(normaliser.upper, np.quantile(data, 0.7, axis=0))
