"""Demo processing end to end: episodes on disk -> (N, 615) observations, (N, 16, 9) actions."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import latsim.data.demos as demos_module
from latsim.data import (
    POSE7_COLUMNS,
    WRENCH_COLUMNS,
    DemoProcessing,
    Episode,
    FrameStream,
    VectorStream,
    create_dataset,
    process_dataset,
    process_episode,
    write_episode,
)
from latsim.errors import DataError
from latsim.sensing import encode_image_hog

DT_POSE = 0.012
SPEED = 0.05  # m/s along x
MOVE_START, MOVE_END = 100, 250  # pose sample indices: still, moving, still


def x_of(t: np.ndarray) -> np.ndarray:
    """Piecewise linear x(t) whose breakpoints are pose sample times (so interpolation is exact)."""
    t0, t1 = MOVE_START * DT_POSE, MOVE_END * DT_POSE
    return SPEED * (np.clip(t, t0, t1) - t0)


def frame_image(k: int) -> np.ndarray:
    image = np.zeros((48, 64, 3), dtype=np.uint8)
    image[:, 4 + (k % 50) :] = 200  # a vertical edge that moves, so HOG differs per frame
    return image


def make_episode(offset: float, success: bool = True) -> Episode:
    n = 330
    tp = offset + DT_POSE * np.arange(n)
    pose = np.zeros((n, 7))
    pose[:, 0] = x_of(tp - offset)
    pose[:, 2] = 0.8
    pose[:, 3] = 1.0
    tw = offset + 0.004 + np.arange(230) / 60
    wrench = np.outer(tw, [1.0, -2.0, 3.0, 0.1, 0.2, 0.3])
    tf = offset + 0.03 + np.arange(230) / 60
    frames = FrameStream.from_images(tf, tf + 0.082, [frame_image(k) for k in range(230)])
    return Episode(
        vectors={
            "pose": VectorStream(tp, tp + 0.005, pose, POSE7_COLUMNS),
            "wrench": VectorStream(tw, tw + 0.002, wrench, WRENCH_COLUMNS),
        },
        frames={"frames": frames},
        success=success,
    )


def expected_rows(episode: Episode, offset: float) -> dict[str, np.ndarray]:
    """The processing result computed straight from the definitions, row by row."""
    tf = episode.frames["frames"].t_capture
    start = max(offset, offset + 0.004, float(tf[0]))
    end = min(
        float(episode.vectors["pose"].t_capture[-1]), float(episode.vectors["wrench"].t_capture[-1])
    )
    grid = start + 0.1 * np.arange(int(np.floor((end - start) / 0.1 + 1e-9)) + 1)
    x = x_of(grid - offset)
    keep = [0] + [k for k in range(1, len(grid)) if abs(x[k] - x[k - 1]) >= 1e-4]
    poses = np.array([[x[k], 0, 0.8, 1, 0, 0, 0, 1, 0] for k in keep])
    actions = np.array(
        [
            [poses[min(j + i, len(keep) - 1)] - poses[j] for i in range(1, 17)]
            for j in range(len(keep))
        ]
    )
    wrench = np.outer(grid[keep], [1.0, -2.0, 3.0, 0.1, 0.2, 0.3])
    frame_index = [int(np.flatnonzero(tf <= grid[k]).max()) for k in keep]
    images = np.array([encode_image_hog(frame_image(i)) for i in frame_index])
    return {
        "times": grid[keep],
        "poses": poses,
        "wrench": wrench,
        "images": images,
        "actions": actions,
        "grid": grid,
    }


def test_process_episode_matches_the_definitions() -> None:
    episode = make_episode(offset=2.0)
    demos = process_episode(episode, name="ep")
    want = expected_rows(episode, 2.0)
    assert demos.observations.shape == (len(want["times"]), 615)
    assert demos.actions.shape == (len(want["times"]), 16, 9)
    assert demos.grid_rows == (len(want["grid"]),)
    # still at the start (1.2 s) and the end: only the arrival row of each still run stays
    assert len(want["grid"]) - len(want["times"]) > 15
    np.testing.assert_allclose(demos.times, want["times"], atol=1e-12)
    np.testing.assert_allclose(demos.observations[:, :9], want["poses"], atol=1e-12)
    np.testing.assert_allclose(demos.observations[:, 9:15], want["wrench"], atol=1e-9)
    np.testing.assert_array_equal(demos.observations[:, 15:], want["images"])
    np.testing.assert_allclose(demos.actions, want["actions"], atol=1e-12)
    np.testing.assert_array_equal(demos.anchors, demos.observations[:, :9])
    assert demos.episode_index.tolist() == [0] * len(demos)


def test_process_dataset_concatenates_episodes(tmp_path: Path) -> None:
    create_dataset(tmp_path, "demos")
    write_episode(tmp_path, make_episode(0.0), durable=False)
    write_episode(tmp_path, make_episode(5.0, success=False), durable=False)
    write_episode(tmp_path, make_episode(9.0), durable=False)
    demos = process_dataset(tmp_path)
    one = process_episode(make_episode(0.0))
    assert demos.episode_names == ("episode_000000", "episode_000001", "episode_000002")
    assert len(demos) == 3 * len(one)
    assert demos.episode_index.tolist() == sorted([0, 1, 2] * len(one))
    np.testing.assert_array_equal(demos.observations[: len(one)], one.observations)
    only_ok = process_dataset(tmp_path, DemoProcessing(successful_only=True))
    assert only_ok.episode_names == ("episode_000000", "episode_000002")
    assert set(only_ok.episode_index.tolist()) == {0, 1}
    with pytest.raises(ValueError, match="read-only"):
        demos.actions[0, 0, 0] = 1.0


def test_idle_removal_can_be_switched_off() -> None:
    episode = make_episode(0.0)
    every_row = process_episode(episode, DemoProcessing(idle=None))
    assert len(every_row) == every_row.grid_rows[0]
    assert len(process_episode(episode)) < len(every_row)


def test_missing_stream_is_reported() -> None:
    episode = make_episode(0.0)
    no_wrench = Episode(vectors={"pose": episode.vectors["pose"]}, frames=episode.frames)
    with pytest.raises(DataError, match="'wrench'"):
        process_episode(no_wrench)


def test_process_dataset_takes_episodes_processed_already(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    create_dataset(tmp_path, "demos")
    for offset in (0.0, 5.0):
        write_episode(tmp_path, make_episode(offset), durable=False)
    from_disk = process_dataset(tmp_path)
    given = {"episode_000001": process_episode(make_episode(5.0), name="episode_000001")}
    read: list[str] = []
    real = demos_module.read_episode
    monkeypatch.setattr(
        demos_module, "read_episode", lambda path: read.append(Path(path).name) or real(path)
    )
    demos = process_dataset(tmp_path, processed=given)
    assert read == ["episode_000000"]
    assert demos.episode_names == from_disk.episode_names
    assert demos.observations.tobytes() == from_disk.observations.tobytes()
    assert demos.actions.tobytes() == from_disk.actions.tobytes()
    wrong = {"episode_000001": process_episode(make_episode(5.0), name="other")}
    with pytest.raises(DataError, match=r"episode_000001.*other"):
        process_dataset(tmp_path, processed=wrong)
