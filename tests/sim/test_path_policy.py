"""PathPolicy: relative actions along a reference path at a nominal speed."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from latsim.errors import ConfigError, DataError
from latsim.plant.contact import TaskGeometry
from latsim.policy.observation import Observation
from latsim.policy.protocol import Policy
from latsim.sim.path_policy import PathPolicy, insertion_path

GEOMETRY = TaskGeometry()
ROT6D = np.array([1.0, 0.0, 0.0, 0.0, 1.0, 0.0])  # identity rotation, first two columns
# An L: 30 mm down, then 100 mm along +x (arc length 0.13 m).
L_PATH = np.array([[0.0, 0.0, 0.03], [0.0, 0.0, 0.0], [0.1, 0.0, 0.0]])


def obs(
    position: tuple[float, float, float], t: float = 2.0, rot: np.ndarray = ROT6D
) -> Observation:
    anchor = np.concatenate([position, rot])
    return Observation(t, np.concatenate([anchor, np.zeros(6)]), anchor)


def test_is_a_policy_with_the_paper_horizons() -> None:
    policy = PathPolicy(L_PATH, 0.01)
    assert isinstance(policy, Policy)
    assert (policy.obs_horizon, policy.pred_horizon, policy.dt) == (1, 16, 0.1)
    assert policy.length_m == pytest.approx(0.13)


def test_copies_t_obs_and_anchor_and_holds_the_rotation() -> None:
    rot = np.array([0.0, 1.0, 0.0, -1.0, 0.0, 0.0])  # 90 deg about z
    o = obs((0.0, 0.0, 0.02), t=3.25, rot=rot)
    chunk = PathPolicy(L_PATH, 0.01).predict([o])
    assert chunk.t_obs == 3.25
    assert chunk.dt == 0.1
    np.testing.assert_array_equal(chunk.anchor, o.anchor)
    assert chunk.actions.shape == (16, 9)
    np.testing.assert_array_equal(chunk.actions[:, 3:], 0.0)


def test_actions_are_relative_to_the_anchor_and_step_at_the_speed() -> None:
    # Observed 10 mm down the first leg: targets every 1 mm further, at 10 mm/s x 0.1 s.
    chunk = PathPolicy(L_PATH, 0.01).predict([obs((0.0, 0.0, 0.02))])
    expected = np.array([[0.0, 0.0, 0.02 - 0.001 * i] for i in range(1, 17)])
    np.testing.assert_allclose(chunk.targets[:, :3], expected, atol=1e-15)
    np.testing.assert_allclose(chunk.actions[:, :3], expected - [0.0, 0.0, 0.02], atol=1e-15)


def test_chunk_turns_the_corner_at_constant_arc_speed() -> None:
    # 5 mm above the corner, 20 mm/s: arc steps of 2 mm; the 3rd target is 1 mm past it.
    chunk = PathPolicy(L_PATH, 0.02).predict([obs((0.0, 0.0, 0.005))])
    np.testing.assert_allclose(chunk.targets[0, :3], [0.0, 0.0, 0.003], atol=1e-15)
    np.testing.assert_allclose(chunk.targets[2, :3], [0.001, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(chunk.targets[15, :3], [0.027, 0.0, 0.0], atol=1e-15)


def test_chunk_ends_at_the_final_point_and_stays_there() -> None:
    policy = PathPolicy(L_PATH, 0.01)
    policy.predict([obs((0.0, 0.0, 0.0))])
    chunk = policy.predict([obs((0.095, 0.0, 0.0))])
    np.testing.assert_allclose(chunk.targets[:4, 0], [0.096, 0.097, 0.098, 0.099], atol=1e-15)
    np.testing.assert_array_equal(chunk.targets[5:, :3], np.tile(L_PATH[-1], (11, 1)))


def test_off_path_pose_is_led_back_onto_the_path() -> None:
    policy = PathPolicy(L_PATH, 0.01)
    policy.predict([obs((0.0, 0.0, 0.0))])
    off = (0.05, 0.004, 0.003)  # 5 mm off the +x leg at x = 50 mm
    chunk = policy.predict([obs(off)])
    assert policy.progress_m == pytest.approx(0.03 + 0.05)
    np.testing.assert_allclose(chunk.targets[:, 1:3], 0.0, atol=1e-15)  # on the path
    np.testing.assert_allclose(chunk.actions[:, 1], -0.004)  # back towards it
    np.testing.assert_allclose(chunk.actions[:, 2], -0.003)
    np.testing.assert_allclose(chunk.targets[:, 0], 0.05 + 0.001 * np.arange(1, 17), atol=1e-15)


def test_progress_never_goes_back_more_than_the_tolerance() -> None:
    policy = PathPolicy(L_PATH, 0.01, backtrack_tolerance_m=0.001)
    policy.predict([obs((0.04, 0.0, 0.0))])  # window from 0: found at arc 0.07
    assert policy.progress_m == pytest.approx(0.07)
    chunk = policy.predict([obs((0.0, 0.0, 0.02))])  # back up the first leg
    assert policy.progress_m == pytest.approx(0.069)
    assert policy.furthest_progress_m == pytest.approx(0.07)
    np.testing.assert_allclose(chunk.targets[0, :3], [0.04, 0.0, 0.0], atol=1e-15)
    policy.reset()
    policy.predict([obs((0.0, 0.0, 0.02))])
    assert policy.progress_m == pytest.approx(0.01)


def test_progress_is_limited_to_a_window_ahead() -> None:
    policy = PathPolicy(L_PATH, 0.01, window_m=0.02)
    policy.predict([obs((0.09, 0.0, 0.0))])  # far ahead: progress moves up by the window
    assert policy.progress_m == pytest.approx(0.02)
    policy.predict([obs((0.09, 0.0, 0.0))])
    assert policy.progress_m == pytest.approx(0.04)


def test_corner_prefers_the_furthest_of_equally_close_points() -> None:
    # Equidistant from both legs (1 mm inside the corner): the +x leg wins.
    policy = PathPolicy(L_PATH, 0.01)
    policy.predict([obs((0.001, 0.0, 0.001))])
    assert policy.progress_m == pytest.approx(0.031)


def test_insertion_path_follows_the_task_geometry() -> None:
    path = insertion_path(GEOMETRY)
    np.testing.assert_allclose(
        path, [[-0.08, 0.0, 0.03], [-0.08, 0.0, -0.0025], [0.002, 0.0, -0.0025]]
    )
    with_start = insertion_path(GEOMETRY, start=(-0.15, 0.0, 0.2), landing_x_m=-0.07)
    np.testing.assert_allclose(with_start[0], [-0.15, 0.0, 0.2])
    assert with_start.shape == (4, 3)
    assert insertion_path(GEOMETRY, start=path[0]).shape == (3, 3)
    policy = PathPolicy.insertion(GEOMETRY)
    assert policy.speed_m_per_s == 0.01
    np.testing.assert_allclose(policy.waypoints, path)


@given(
    s=st.floats(0.0, 0.13),
    dy=st.floats(-0.003, 0.003),
    speed=st.floats(0.001, 0.05),
)
def test_targets_lie_on_the_path_and_advance_by_speed_dt(s: float, dy: float, speed: float) -> None:
    policy = PathPolicy(L_PATH, speed, window_m=0.2)
    point = policy.point_at(s)
    chunk = policy.predict([obs((point[0], point[1] + dy, point[2]))])
    found = policy.progress_m
    # Next to the corner the tie rule may pick the corner itself (the furthest of
    # equally close points, distances within 1e-9 m).
    near_corner = abs(s - 0.03) < 1e-5 and found == pytest.approx(0.03, abs=1e-9)
    assert found == pytest.approx(s, abs=1e-9) or near_corner
    expected = policy.points_at(found + speed * 0.1 * np.arange(1, 17))
    np.testing.assert_allclose(chunk.targets[:, :3], expected, atol=1e-12)
    on_path = (np.abs(chunk.targets[:, 0]) < 1e-12) | (np.abs(chunk.targets[:, 2]) < 1e-12)
    assert on_path.all()
    arc = np.minimum(found + speed * 0.1 * np.arange(1, 17), 0.13)
    assert np.all(np.diff(arc) >= 0.0)


@pytest.mark.parametrize(
    ("args", "kwargs", "match"),
    [
        ((L_PATH[:1], 0.01), {}, "n >= 2"),
        ((L_PATH[:, :2], 0.01), {}, "n >= 2"),
        ((np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]), 0.01), {}, "coincide"),
        ((np.array([[0.0, 0.0, 0.0], [np.nan, 0.0, 0.0]]), 0.01), {}, "finite"),
        ((L_PATH, 0.0), {}, "speed_m_per_s"),
        ((L_PATH, 0.01), {"dt": -0.1}, "dt"),
        ((L_PATH, 0.01), {"pred_horizon": 0}, "pred_horizon"),
        ((L_PATH, 0.01), {"window_m": math.inf}, "window_m"),
        ((L_PATH, 0.01), {"backtrack_tolerance_m": -1.0}, "backtrack"),
    ],
)
def test_bad_paths_and_parameters_are_rejected(
    args: tuple[object, ...], kwargs: dict[str, object], match: str
) -> None:
    with pytest.raises(ConfigError, match=match):
        PathPolicy(*args, **kwargs)  # type: ignore[arg-type]


def test_bad_insertion_paths_and_histories_are_rejected() -> None:
    with pytest.raises(ConfigError, match="landing_x_m"):
        insertion_path(GEOMETRY, landing_x_m=-0.17)
    with pytest.raises(ConfigError, match="approach_height_m"):
        insertion_path(GEOMETRY, approach_height_m=0.0)
    with pytest.raises(ConfigError, match="press_depth_m"):
        insertion_path(GEOMETRY, press_depth_m=-0.001)
    policy = PathPolicy(L_PATH, 0.01)
    with pytest.raises(DataError, match="To = 1"):
        policy.predict([obs((0.0, 0.0, 0.0)), obs((0.0, 0.0, 0.0))])
    with pytest.raises(DataError, match="first 3"):
        policy.predict([Observation(0.0, np.zeros(2), np.zeros(2))])
