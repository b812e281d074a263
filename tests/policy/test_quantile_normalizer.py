"""QuantileNormalizer: the paper's map of the 1 %/99 % quantiles to -1/+1 and its inverse."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from latsim.errors import ConfigError, DataError
from latsim.policy import QuantileNormalizer

EPS = float(np.finfo(np.float64).eps)
finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)


@st.composite
def training_data(draw: st.DrawFn) -> np.ndarray:
    """(N, d) finite data; some columns constant, some 98 % constant with rare outliers."""
    # From N ~ 100 on, 98 % equal values empty the quantile band even with outliers present.
    n = draw(st.integers(min_value=1, max_value=60) | st.integers(min_value=100, max_value=250))
    d = draw(st.integers(min_value=1, max_value=5))
    data = draw(hnp.arrays(np.float64, (n, d), elements=finite))
    for col in range(d):
        kind = draw(st.sampled_from(["free", "constant", "rare outliers"]))
        if kind == "constant":
            data[:, col] = draw(finite)
        elif kind == "rare outliers":
            data[:, col] = draw(finite)
            data[: max(1, n // 120), col] = draw(finite)
    return data


def roundtrip_tolerance(*arrays: np.ndarray) -> float:
    # inverse(transform(x)) rounds a few times on numbers no larger than ~3 max|x|.
    return 32.0 * EPS * max(1.0, *(float(np.max(np.abs(a))) for a in arrays))


@given(training_data())
def test_inverse_recovers_training_data(data: np.ndarray) -> None:
    normalizer = QuantileNormalizer.fit(data)
    back = normalizer.inverse(normalizer.transform(data))
    np.testing.assert_allclose(back, data, rtol=0.0, atol=roundtrip_tolerance(data))


@given(training_data(), hnp.arrays(np.float64, 7, elements=finite))
def test_inverse_recovers_values_outside_the_training_range(
    data: np.ndarray, raw: np.ndarray
) -> None:
    normalizer = QuantileNormalizer.fit(data)
    queries = 10.0 * np.resize(raw, (7, data.shape[1]))
    back = normalizer.inverse(normalizer.transform(queries))
    np.testing.assert_allclose(back, queries, rtol=0.0, atol=roundtrip_tolerance(data, queries))


@given(st.integers(min_value=1, max_value=50), finite)
def test_constant_dimension_maps_to_zero_and_inverse_returns_it(n: int, value: float) -> None:
    data = np.column_stack([np.full(n, value), np.arange(n, dtype=np.float64)])
    normalizer = QuantileNormalizer.fit(data)
    assert normalizer.constant.tolist() == [True, n == 1]
    assert normalizer.lower[0] == value
    assert normalizer.upper[0] == value
    assert np.all(normalizer.transform(data)[:, 0] == 0.0)
    assert normalizer.inverse(np.zeros(2))[0] == value


spread_data = st.tuples(st.integers(2, 80), st.integers(1, 4)).flatmap(
    lambda shape: hnp.arrays(np.float64, shape, elements=finite, unique=True)
)


@given(spread_data)
def test_fitted_quantiles_map_to_minus_one_and_plus_one(data: np.ndarray) -> None:
    q_l, q_u = np.quantile(data, [0.01, 0.99], axis=0)
    assume(bool(np.all(q_u - q_l > 1e-6 * np.maximum(1.0, np.abs(q_u)))))
    normalizer = QuantileNormalizer.fit(data)
    np.testing.assert_allclose(normalizer.transform(q_l), -1.0, rtol=0.0, atol=1e-9)
    np.testing.assert_allclose(normalizer.transform(q_u), 1.0, rtol=0.0, atol=1e-9)


def test_hand_computed_values_are_not_clipped() -> None:
    # 0..100: the 1 % quantile is 1 and the 99 % quantile is 99 (linear interpolation).
    column = np.arange(101, dtype=np.float64)
    normalizer = QuantileNormalizer.fit(np.column_stack([column, 10.0 * column]))
    assert normalizer.lower.tolist() == [1.0, 10.0]
    assert normalizer.upper.tolist() == [99.0, 990.0]
    got = normalizer.transform(np.array([[1.0, 10.0], [99.0, 990.0], [50.0, 500.0], [0.0, 1000.0]]))
    expected = [[-1.0, -1.0], [1.0, 1.0], [0.0, 0.0], [-1.0 - 2.0 / 98.0, 1.0 + 20.0 / 980.0]]
    np.testing.assert_allclose(got, expected, rtol=0.0, atol=1e-15)


def test_action_chunks_pool_the_quantiles_of_each_action_dimension_over_steps() -> None:
    # One chunk of Tp = 101 steps: dimension 0 holds 0..100 across the steps.
    steps = np.arange(101, dtype=np.float64)
    chunks = np.stack([steps, -2.0 * steps], axis=-1)[np.newaxis]  # (1, 101, 2)
    normalizer = QuantileNormalizer.fit(chunks)
    assert normalizer.dim == 2
    assert normalizer.lower.tolist() == [1.0, -198.0]
    assert normalizer.upper.tolist() == [99.0, -2.0]
    assert normalizer.transform(chunks).shape == (1, 101, 2)
    np.testing.assert_allclose(normalizer.transform(chunks)[0, 50], [0.0, 0.0], atol=1e-15)


def test_empty_quantile_band_falls_back_to_the_full_range() -> None:
    # 200 values, all 0 but -3 and 5: both quantiles are 0, so min/max take their place.
    column = np.zeros(200)
    column[17], column[123] = -3.0, 5.0
    normalizer = QuantileNormalizer.fit(column[:, np.newaxis])
    assert (normalizer.lower[0], normalizer.upper[0]) == (-3.0, 5.0)
    np.testing.assert_allclose(
        normalizer.transform(np.array([[-3.0], [5.0], [1.0]])).ravel(), [-1.0, 1.0, 0.0], atol=1e-15
    )


def test_dict_round_trip_through_json_gives_the_same_map() -> None:
    rng = np.random.default_rng(7)
    data = rng.normal(size=(50, 4)) * [1.0, 1e-3, 1e3, 0.0]
    normalizer = QuantileNormalizer.fit(data, 0.05, 0.9)
    again = QuantileNormalizer.from_dict(json.loads(json.dumps(normalizer.to_dict())))
    assert (again.q_lower, again.q_upper) == (0.05, 0.9)
    assert np.array_equal(again.lower, normalizer.lower)
    assert np.array_equal(again.upper, normalizer.upper)
    assert np.array_equal(again.transform(data), normalizer.transform(data))
    assert np.array_equal(again.inverse(data), normalizer.inverse(data))


def test_parameters_are_read_only() -> None:
    normalizer = QuantileNormalizer.fit(np.arange(10.0).reshape(5, 2))
    with pytest.raises(ValueError, match="read-only"):
        normalizer.lower[0] = 3.0


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (np.arange(5.0), r"shape \(N, d\) or \(N, Tp, d\)"),
        (np.zeros((0, 3)), r"got \(0, 3\)"),
        (np.array([[1.0, 2.0], [np.nan, 3.0]]), "finite, found nan in dimension 0"),
        (np.array([[1.0, np.inf]]), "finite, found inf in dimension 1"),
        ([["a", "b"]], "numeric array"),
    ],
)
def test_fit_rejects_bad_data(data: object, message: str) -> None:
    with pytest.raises(DataError, match=message):
        QuantileNormalizer.fit(data)


@pytest.mark.parametrize(("q_lower", "q_upper"), [(0.5, 0.5), (0.9, 0.1), (-0.1, 0.9), (0.1, 1.1)])
def test_fit_rejects_bad_quantile_levels(q_lower: float, q_upper: float) -> None:
    with pytest.raises(ConfigError, match="0 <= q_lower < q_upper <= 1"):
        QuantileNormalizer.fit(np.arange(10.0).reshape(5, 2), q_lower, q_upper)


def test_transform_and_inverse_reject_the_wrong_dimension() -> None:
    normalizer = QuantileNormalizer.fit(np.arange(10.0).reshape(5, 2))
    with pytest.raises(DataError, match=r"shape \(\.\.\., 2\).*got \(3,\)"):
        normalizer.transform(np.zeros(3))
    with pytest.raises(DataError, match=r"shape \(\.\.\., 2\).*got \(\)"):
        normalizer.inverse(1.0)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"kind": "minmax"}, "kind must be 'quantile', found 'minmax'"),
        ({"lower": None}, r"where\.lower must be a list of numbers"),
        ({"upper": [1.0]}, r"lower \(2,\) and upper \(1,\)"),
        ({"lower": [0.0, 5.0], "upper": [1.0, 4.0]}, "lower 5.0 > upper 4.0 in dimension 1"),
        ({"q_lower": True}, r"where\.q_lower must be a finite number"),
        ({"q_upper": 0.001}, "0 <= q_lower < q_upper <= 1"),
    ],
)
def test_from_dict_names_what_is_wrong(change: dict[str, object], message: str) -> None:
    document = {
        "kind": "quantile",
        "q_lower": 0.01,
        "q_upper": 0.99,
        "lower": [0.0, 0.0],
        "upper": [1.0, 2.0],
    }
    document.update(change)
    with pytest.raises(DataError, match=message):
        QuantileNormalizer.from_dict(document, where="where")


def test_from_dict_names_a_missing_key() -> None:
    with pytest.raises(
        DataError, match=r"where is missing key 'upper' \(keys present: kind, lower"
    ):
        QuantileNormalizer.from_dict(
            {"kind": "quantile", "lower": [0.0], "q_lower": 0.01, "q_upper": 0.99}, where="where"
        )


levels = st.tuples(
    st.floats(min_value=0.0, max_value=1.0), st.floats(min_value=0.0, max_value=1.0)
).filter(lambda q: q[0] < q[1])


@given(spread_data, levels)
def test_fit_uses_the_quantile_levels_it_is_given_and_records_them(
    data: np.ndarray, q: tuple[float, float]
) -> None:
    q_l, q_u = np.quantile(data, list(q), axis=0)
    assume(bool(np.all(q_u - q_l > 1e-6 * np.maximum(1.0, np.abs(q_u)))))
    normalizer = QuantileNormalizer.fit(data, *q)
    np.testing.assert_array_equal(normalizer.lower, q_l)
    np.testing.assert_array_equal(normalizer.upper, q_u)
    record = normalizer.to_dict()
    assert (record["q_lower"], record["q_upper"]) == q
    assert record["lower"] == q_l.tolist()


def test_hand_computed_non_default_levels() -> None:
    # 0..100 at 10 % and 75 %: 10 and 75 (the paper's 1 %/99 % would give 1 and 99)
    column = np.arange(101, dtype=np.float64)
    normalizer = QuantileNormalizer.fit(column[:, np.newaxis], 0.1, 0.75)
    assert (normalizer.lower.tolist(), normalizer.upper.tolist()) == ([10.0], [75.0])
    chunks = np.stack([column, -column], axis=-1)[np.newaxis]  # (1, 101, 2)
    pooled = QuantileNormalizer.fit(chunks, q_lower=0.0, q_upper=0.5)
    assert (pooled.lower.tolist(), pooled.upper.tolist()) == ([0.0, -100.0], [50.0, -50.0])
