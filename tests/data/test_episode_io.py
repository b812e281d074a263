"""Episode format: round trip, atomic writes, crash safety, clear errors on bad files."""

from __future__ import annotations

import json
import os
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

import latsim.atomic as atomic
import latsim.data.episode_io as episode_io
from latsim.data import (
    POSE7_COLUMNS,
    WRENCH_COLUMNS,
    Episode,
    EpisodeWriter,
    FrameStream,
    VectorStream,
    create_dataset,
    list_episodes,
    process_dataset,
    read_dataset_info,
    read_episode,
    refresh_dataset_summary,
    write_episode,
)
from latsim.errors import DataError, TimeWentBackwards


def make_episode(seed: int = 0, n_pose: int = 50) -> Episode:
    rng = np.random.default_rng(seed)
    tp = 0.012 * np.arange(n_pose)
    q = rng.normal(size=(n_pose, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    pose = np.hstack([rng.normal(size=(n_pose, 3)), q])
    tw = np.arange(30) / 60 + 0.001
    frames_t = np.arange(5) / 60 + 0.002
    images = [rng.integers(0, 256, (24, 32, 3), dtype=np.uint8) for _ in range(4)]
    images.append(rng.integers(0, 256, (24, 32), dtype=np.uint8))  # grayscale too
    return Episode(
        vectors={
            "pose": VectorStream(tp, tp + 0.004, pose, POSE7_COLUMNS),
            "wrench": VectorStream(tw, tw + 0.003, rng.normal(size=(30, 6)), WRENCH_COLUMNS),
        },
        frames={"frames": FrameStream.from_images(frames_t, frames_t + 0.082, images)},
        seed=seed,
        success=True,
        extra={"kind": "demo", "operator": {"speed": 1.2}},
    )


@pytest.fixture
def dataset(tmp_path: Path) -> Path:
    create_dataset(tmp_path / "demos", "demos", source_scenario="scenarios/paper.toml")
    return tmp_path / "demos"


def assert_same_episode(a: Episode, b: Episode) -> None:
    assert a.stream_names == b.stream_names
    for name, stream in a.vectors.items():
        other = b.vectors[name]
        assert other.columns == stream.columns
        np.testing.assert_array_equal(other.t_capture, stream.t_capture)
        np.testing.assert_array_equal(other.t_receive, stream.t_receive)
        np.testing.assert_array_equal(other.values, stream.values)
    for name, frames in a.frames.items():
        other_frames = b.frames[name]
        np.testing.assert_array_equal(other_frames.t_capture, frames.t_capture)
        np.testing.assert_array_equal(other_frames.t_receive, frames.t_receive)
        for i in range(len(frames)):
            np.testing.assert_array_equal(other_frames.image(i), frames.image(i))
    assert (a.seed, a.success, dict(a.extra)) == (b.seed, b.success, dict(b.extra))


def test_write_read_round_trip(dataset: Path) -> None:
    episode = make_episode()
    path = write_episode(dataset, episode)
    assert path == dataset / "episodes" / "episode_000000"
    back = read_episode(path)
    assert_same_episode(episode, back)
    # the images survive exactly (PNG is lossless), colour and grayscale
    assert back.frames["frames"].image(4).ndim == 2
    # plain pandas can read every table, with both timestamps
    pose = pd.read_parquet(path / "pose.parquet")
    assert list(pose.columns) == ["t_capture", "t_receive", *POSE7_COLUMNS]
    frames = pd.read_parquet(path / "frames.parquet")
    assert list(frames.columns) == ["t_capture", "t_receive", "image"]
    meta = json.loads((path / "episode.json").read_text())
    assert meta["seed"] == 0
    assert meta["success"] is True
    assert meta["duration_s"] == pytest.approx(0.012 * 49)
    assert meta["streams"]["wrench"] == {
        "kind": "vector",
        "file": "wrench.parquet",
        "rows": 30,
        "columns": list(WRENCH_COLUMNS),
    }


def test_dataset_metadata_counts_and_listing(dataset: Path) -> None:
    info = read_dataset_info(dataset)
    assert (info.name, info.source_scenario, info.episode_count) == (
        "demos",
        "scenarios/paper.toml",
        0,
    )
    assert [s.name for s in info.streams] == ["pose", "wrench", "frames"]
    write_episode(dataset, make_episode(1))
    write_episode(dataset, make_episode(2, n_pose=20))
    write_episode(dataset, make_episode(3), name="extra_demo")
    names = [p.name for p in list_episodes(dataset)]
    assert names == ["episode_000000", "episode_000001", "extra_demo"]
    info = read_dataset_info(dataset)
    assert info.episode_count == 3
    assert dict(info.sample_counts) == {"pose": 120, "wrench": 90, "frames": 15}
    raw = json.loads((dataset / "dataset.json").read_text())
    assert raw["format"] == "latsim-episodes"
    assert raw["format_version"] == 1


def test_episodes_are_never_replaced_and_streams_must_match(dataset: Path) -> None:
    write_episode(dataset, make_episode(), name="a")
    with pytest.raises(DataError, match="exists"):
        write_episode(dataset, make_episode(), name="a")
    episode = make_episode()
    wrong = Episode(vectors={"pose": episode.vectors["pose"]}, frames=episode.frames)
    with pytest.raises(DataError, match="must record the streams"):
        write_episode(dataset, wrong)
    assert [p.name for p in list_episodes(dataset)] == ["a"]
    with pytest.raises(DataError, match=r"dataset\.json"):
        write_episode(dataset.parent / "nowhere", make_episode())


def test_exception_mid_write_leaves_no_episode(
    dataset: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    real = episode_io._write_parquet
    calls = []

    def failing(file: Path, frame: pd.DataFrame) -> None:
        calls.append(file.name)
        if len(calls) == 2:
            raise OSError("disk full")
        real(file, frame)

    monkeypatch.setattr(episode_io, "_write_parquet", failing)
    with pytest.raises(OSError, match="disk full"):
        write_episode(dataset, make_episode())
    assert calls == ["pose.parquet", "wrench.parquet"]
    assert list_episodes(dataset) == []
    assert os.listdir(dataset / "episodes") == []  # the temporary directory is removed


def test_hard_crash_leaves_only_an_ignored_temp_dir(
    dataset: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # A killed process runs no cleanup: emulate it by failing the final rename and keeping
    # whatever is on disk.
    def killed(src: object, dst: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(episode_io, "_rename_or_fail", killed)
    monkeypatch.setattr(atomic, "shutil", SimpleNamespace(rmtree=lambda *a, **k: None))
    with pytest.raises(KeyboardInterrupt):
        write_episode(dataset, make_episode())
    monkeypatch.undo()
    leftovers = os.listdir(dataset / "episodes")
    assert len(leftovers) == 1
    assert leftovers[0].startswith(".tmp-")
    assert (dataset / "episodes" / leftovers[0] / "episode.json").exists()  # complete inside
    assert list_episodes(dataset) == []
    with pytest.raises(DataError, match="no episodes"):
        process_dataset(dataset)
    # the next write takes the first name, and the dataset lists exactly one episode
    assert write_episode(dataset, make_episode()).name == "episode_000000"
    assert len(list_episodes(dataset)) == 1
    assert read_dataset_info(dataset).episode_count == 1


def test_episode_writer_records_and_commits(dataset: Path) -> None:
    episode = make_episode()
    with EpisodeWriter(dataset) as writer:
        for name, stream in episode.vectors.items():
            for t, r, v in zip(stream.t_capture, stream.t_receive, stream.values, strict=True):
                writer.add_vector(name, t, r, v)
        frames = episode.frames["frames"]
        for i in range(len(frames)):
            writer.add_frame("frames", frames.t_capture[i], frames.t_receive[i], frames.image(i))
        with pytest.raises(TimeWentBackwards):
            writer.add_vector("wrench", 0.0, 0.0, np.zeros(6))
        path = writer.commit(seed=0, success=True, extra=dict(episode.extra))
    assert_same_episode(episode, read_episode(path))


def test_episode_writer_interrupted_writes_nothing(dataset: Path) -> None:
    writer = EpisodeWriter(dataset)

    def record() -> None:
        with writer:
            writer.add_vector("pose", 0.0, 0.0, [0, 0, 0, 1, 0, 0, 0])
            raise RuntimeError("operator abort")

    with pytest.raises(RuntimeError, match="operator abort"):
        record()
    assert list_episodes(dataset) == []
    assert os.listdir(dataset / "episodes") == []
    with pytest.raises(DataError, match="committed or discarded"):
        writer.add_vector("pose", 1.0, 1.0, [0, 0, 0, 1, 0, 0, 0])


@pytest.mark.parametrize(
    ("damage", "file"),
    [
        (lambda p: (p / "wrench.parquet").unlink(), "wrench.parquet"),
        (lambda p: (p / "pose.parquet").write_bytes(b"not parquet"), "pose.parquet"),
        (lambda p: (p / "episode.json").unlink(), "episode.json"),
        (lambda p: (p / "episode.json").write_text("{"), "episode.json"),
        (
            lambda p: (
                pd.read_parquet(p / "pose.parquet")
                .iloc[:10]
                .to_parquet(p / "pose.parquet", index=False)
            ),
            "pose.parquet",
        ),
        (
            lambda p: (
                pd.read_parquet(p / "wrench.parquet")
                .drop(columns=["t_receive"])
                .to_parquet(p / "wrench.parquet", index=False)
            ),
            "wrench.parquet",
        ),
        (
            lambda p: (
                pd.read_parquet(p / "pose.parquet")
                .iloc[::-1]
                .to_parquet(p / "pose.parquet", index=False)
            ),
            "pose.parquet",
        ),
    ],
    ids=["missing", "corrupt", "no-meta", "bad-json", "truncated", "no-column", "backwards"],
)
def test_malformed_files_raise_data_error_naming_the_file(
    dataset: Path, damage: object, file: str
) -> None:
    path = write_episode(dataset, make_episode())
    damage(path)  # type: ignore[operator]
    with pytest.raises(DataError, match=file.replace(".", r"\.")):
        read_episode(path)


def test_undecodable_frame_names_its_file(dataset: Path) -> None:
    path = write_episode(dataset, make_episode())
    table = pd.read_parquet(path / "frames.parquet")
    table.loc[2, "image"] = b"garbage"
    table.to_parquet(path / "frames.parquet", index=False)
    frames = read_episode(path).frames["frames"]
    with pytest.raises(DataError, match=r"frames\.parquet row 2"):
        frames.image(2)


def test_raw_frames_of_one_shape_are_one_memory_mapped_array(dataset: Path) -> None:
    """Issue 14: frames are stored raw (an NPY array beside the times), read back exactly
    without decoding; the Parquet table then holds only the times."""
    rng = np.random.default_rng(1)
    episode = make_episode()
    t = np.arange(3) / 60
    images = [rng.integers(0, 256, (24, 32, 3), dtype=np.uint8) for _ in range(3)]
    frames = FrameStream.from_images(t, t + 0.082, images)
    assert frames.codec == "raw"
    assert frames.pixels is not None
    episode = Episode(episode.vectors, {"frames": frames}, seed=0, success=True)
    path = write_episode(dataset, episode)
    meta = json.loads((path / "episode.json").read_text())
    assert meta["streams"]["frames"]["codec"] == "raw"
    assert meta["streams"]["frames"]["pixels"] == "frames.npy"
    assert list(pd.read_parquet(path / "frames.parquet").columns) == ["t_capture", "t_receive"]
    back = read_episode(path).frames["frames"]
    assert isinstance(back.pixels, np.memmap)
    for i, image in enumerate(images):
        np.testing.assert_array_equal(back.image(i), image)
        assert back.image(i).flags.writeable  # a copy, not the read-only map


@pytest.mark.parametrize("codec", ["png", "jpg"])
def test_episodes_with_compressed_frames_still_load(dataset: Path, codec: str) -> None:
    """Datasets written before issue 14 (PNG frames in the Parquet table) still load."""
    rng = np.random.default_rng(2)
    episode = make_episode()
    t = np.arange(2) / 60
    images = [rng.integers(0, 256, (24, 32, 3), dtype=np.uint8) for _ in range(2)]
    frames = FrameStream.from_images(t, t + 0.082, images, codec)  # type: ignore[arg-type]
    path = write_episode(dataset, Episode(episode.vectors, {"frames": frames}, seed=0))
    assert not (path / "frames.npy").exists()
    back = read_episode(path).frames["frames"]
    assert back.codec == codec
    assert back.pixels is None
    if codec == "png":
        np.testing.assert_array_equal(back.image(1), images[1])


def test_missing_or_damaged_pixel_file_names_it(dataset: Path) -> None:
    rng = np.random.default_rng(3)
    episode = make_episode()
    t = np.arange(2) / 60
    images = [rng.integers(0, 256, (24, 32), dtype=np.uint8) for _ in range(2)]
    frames = FrameStream.from_images(t, t + 0.082, images)
    path = write_episode(dataset, Episode(episode.vectors, {"frames": frames}, seed=0))
    np.save(path / "frames.npy", np.zeros((5, 24, 32), dtype=np.uint8))  # wrong frame count
    with pytest.raises(DataError, match=r"frames\.npy: .*n = 2 frames"):
        read_episode(path)
    (path / "frames.npy").unlink()
    with pytest.raises(DataError, match=r"frames\.npy: missing"):
        read_episode(path)


def test_a_writer_of_many_episodes_may_refresh_the_summary_once(dataset: Path) -> None:
    write_episode(dataset, make_episode(1), durable=False, refresh_summary=False)
    write_episode(dataset, make_episode(2), durable=False, refresh_summary=False)
    assert read_dataset_info(dataset).episode_count == 0  # not yet refreshed
    assert len(list_episodes(dataset)) == 2  # the listing is the truth
    assert refresh_dataset_summary(dataset).episode_count == 2
