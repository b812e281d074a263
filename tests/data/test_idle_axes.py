"""Idle removal sees motion along every axis and in rotation, not only along x (issue 9,
finding 13: every other idle test moves along x, while the insertion moves along z)."""

from __future__ import annotations

import numpy as np
import pytest

from latsim.data import (
    POSE7_COLUMNS,
    WRENCH_COLUMNS,
    Episode,
    FrameStream,
    IdleThresholds,
    VectorStream,
    idle_rows,
    process_episode,
)

IDENTITY_9D = [0.0, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0]
DT_POSE = 0.012
MOVE_T0, MOVE_T1 = 1.2, 3.0  # still, moving, still (pose sample times)
SPEED = 0.05  # m/s, or rad/s for the rotation


@pytest.mark.parametrize("coordinate", range(9))
def test_a_step_in_any_single_coordinate_is_motion(coordinate: int) -> None:
    # position threshold 1e-4 m, rotation threshold 1e-3 per step: 5e-3 exceeds both
    poses = np.tile(IDENTITY_9D, (4, 1))
    poses[2:, coordinate] += 5e-3
    assert idle_rows(poses).tolist() == [False, True, False, True]


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_a_slow_step_along_any_axis_is_idle_and_the_threshold_is_its_length(axis: int) -> None:
    poses = np.tile(IDENTITY_9D, (3, 1))
    poses[1, axis] += 0.9e-4  # below 1e-4 m
    poses[2, axis] += 0.9e-4 + 1.1e-4  # above
    assert idle_rows(poses).tolist() == [False, True, False]
    diagonal = np.tile(IDENTITY_9D, (2, 1))
    diagonal[1, :3] += 0.7e-4  # 0.7e-4 per axis, 1.2e-4 in length: motion
    assert idle_rows(diagonal).tolist() == [False, False]
    assert idle_rows(diagonal, IdleThresholds(position=1.3e-4)).tolist() == [False, True]


def _profile(t: np.ndarray) -> np.ndarray:
    return SPEED * (np.clip(t, MOVE_T0, MOVE_T1) - MOVE_T0)


def _episode(motion: str) -> Episode:
    """Still to 1.2 s, moving to 3.0 s, still to ~4 s; translation along *motion* (x, y, z)
    or rotation about z (``"rz"``)."""
    n = 330
    tp = DT_POSE * np.arange(n)
    s = _profile(tp)
    pose = np.zeros((n, 7))
    pose[:, :3] = [0.0, 0.0, 0.5]
    pose[:, 3] = 1.0
    if motion == "rz":
        pose[:, 3], pose[:, 6] = np.cos(s / 2), np.sin(s / 2)
    else:
        pose[:, "xyz".index(motion)] += s
    tw = 0.004 + np.arange(230) / 60
    wrench = np.outer(tw, [1.0, -2.0, 3.0, 0.1, 0.2, 0.3])
    tf = 0.03 + np.arange(230) / 60
    image = np.zeros((48, 64, 3), dtype=np.uint8)
    frames = FrameStream.from_images(tf, tf + 0.082, [image] * 230)
    return Episode(
        vectors={
            "pose": VectorStream(tp, tp + 0.005, pose, POSE7_COLUMNS),
            "wrench": VectorStream(tw, tw + 0.002, wrench, WRENCH_COLUMNS),
        },
        frames={"frames": frames},
    )


@pytest.mark.parametrize("motion", ["x", "y", "z", "rz"])
def test_processing_keeps_the_moving_rows_and_drops_the_still_ones(motion: str) -> None:
    demos = process_episode(_episode(motion))
    grid = 0.03 + 0.1 * np.arange(demos.grid_rows[0])  # starts at the first frame
    kept = np.isin(np.round(grid, 9), np.round(demos.times, 9))
    assert kept[0]
    # a step whose whole interval lies in the motion moves 5 mm (or 0.05 rad): kept
    inside = (grid - 0.1 >= MOVE_T0) & (grid <= MOVE_T1)
    assert inside.sum() >= 15
    assert kept[inside].all()
    # a step whose whole interval is still moves nothing: dropped
    still = (grid <= MOVE_T0) | (grid - 0.1 >= MOVE_T1)
    still[0] = False
    assert not kept[still].any()


def test_every_translation_axis_removes_the_same_rows() -> None:
    times = {axis: process_episode(_episode(axis)).times for axis in "xyz"}
    np.testing.assert_array_equal(times["y"], times["x"])
    np.testing.assert_array_equal(times["z"], times["x"])
