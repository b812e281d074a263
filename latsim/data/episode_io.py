"""Writing and reading episodes, atomically.

One directory per episode under ``<dataset>/episodes/``::

    episode_000003/
      episode.json        format version, seed, success, duration, per-stream file/rows/...
      pose.parquet        t_capture, t_receive, x, y, z, qw, qx, qy, qz   (float64)
      wrench.parquet      t_capture, t_receive, fx, fy, fz, tx, ty, tz    (float64)
      frames.parquet      t_capture, t_receive[, image (PNG/JPEG bytes from cv2.imencode)]
      frames.npy          codec "raw": the frames' uint8 pixels, (n, H, W[, 3]), one NPY array

Frames are stored ``"raw"`` by default (issue 14): one NPY array, written with one copy and
read as a memory map, so neither side decodes anything; PNG-compressed frames cost about
6 ms each to write and 2-3 ms to read, which made the demos and the fit slow. Episodes
written with PNG or JPEG frames (``image`` column, codec in ``episode.json``) still load.

An episode is first written completely into ``episodes/.tmp-<...>`` (same file system,
see :func:`latsim.atomic.staging_directory`), ``episode.json`` last, and every file and the
directory fsynced; then the directory is renamed to its final name. A crash at any point
leaves at most a ``.tmp-`` directory, which every reader ignores, so no half episode ever
looks whole. Renaming never replaces an existing episode.
"""

from __future__ import annotations

import errno
import math
import os
import re
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
import numpy.typing as npt
import pandas as pd

from latsim.atomic import fsync_directory, fsync_tree, json_text, staging_directory
from latsim.data.dataset import (
    DATASET_FILE,
    EPISODE_FILE,
    EPISODES_DIR,
    FORMAT_VERSION,
    DatasetInfo,
    StreamSpec,
    list_episodes,
    read_dataset_info,
    read_json_object,
    refresh_dataset_summary,
    require_key,
)
from latsim.data.episode import Episode
from latsim.data.streams import (
    FRAME_CODECS,
    TIME_COLUMNS,
    FrameCodec,
    FrameStream,
    VectorStream,
    encode_frame,
)
from latsim.errors import ConfigError, DataError, TimeWentBackwards
from latsim.sensing.measurement import Measurement

EPISODE_NAME_FORMAT = "episode_{index:06d}"
"""Name of an episode directory when the writer picks it."""
IMAGE_COLUMN = "image"
PIXELS_SUFFIX = ".npy"
"""Suffix of a ``"raw"`` frame stream's pixel file (``frames`` -> ``frames.npy``)."""
_AUTO_NAME = re.compile(r"^episode_(\d+)$")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
_MAX_NAME_ATTEMPTS = 10_000


# ---------------------------------------------------------------------------- writing


def write_episode(
    dataset_dir: Path | str,
    episode: Episode,
    name: str | None = None,
    *,
    durable: bool = True,
    refresh_summary: bool = True,
) -> Path:
    """Write *episode* into the dataset atomically and return its directory.

    :param name: directory name; ``None`` picks the next free ``episode_NNNNNN``.
    :param durable: fsync files and directories (survives power loss, costs a little time).
    :param refresh_summary: refresh ``dataset.json``'s counts
        (:func:`~latsim.data.dataset.refresh_dataset_summary`, which reads every episode's
        ``episode.json``); a writer of many episodes may do it once, after the last.
    :raises DataError: the dataset is missing, the episode's streams differ from the
        dataset's, or an episode called *name* exists.
    """
    dataset = Path(dataset_dir)
    info = read_dataset_info(dataset)
    _check_streams(info, episode)
    if name is not None and not _NAME.match(name):
        raise ConfigError(f"episode name must match {_NAME.pattern}, got {name!r}")
    episodes = dataset / EPISODES_DIR
    episodes.mkdir(exist_ok=True)
    with staging_directory(episodes, "episode") as tmp:
        _write_contents(tmp, episode)
        if durable:
            fsync_tree(tmp)
        final = _commit(tmp, episodes, name)
    if durable:
        fsync_directory(episodes)
    if refresh_summary:
        refresh_dataset_summary(dataset)
    return final


def _check_streams(info: DatasetInfo, episode: Episode) -> None:
    declared = {s.name: s for s in info.streams}
    if set(episode.stream_names) != set(declared):
        raise DataError(
            f"{info.path / DATASET_FILE}: episodes of dataset {info.name!r} must record the "
            f"streams {sorted(declared)}, this one records {sorted(episode.stream_names)}"
        )
    for stream_name, stream in episode.vectors.items():
        spec = declared[stream_name]
        if spec.kind != "vector" or spec.columns != stream.columns:
            raise DataError(
                f"stream {stream_name!r}: dataset {info.name!r} declares {spec.to_json()}, the "
                f"episode has a vector stream with columns {list(stream.columns)}"
            )
    for stream_name in episode.frames:
        if declared[stream_name].kind != "frames":
            raise DataError(
                f"stream {stream_name!r}: dataset {info.name!r} declares "
                f"{declared[stream_name].to_json()}, the episode has a frame stream"
            )


def _write_contents(directory: Path, episode: Episode) -> None:
    entries: dict[str, Any] = {}
    for stream_name, vector in episode.vectors.items():
        file = directory / f"{stream_name}.parquet"
        table = {"t_capture": vector.t_capture, "t_receive": vector.t_receive}
        table.update({c: vector.values[:, j] for j, c in enumerate(vector.columns)})
        _write_parquet(file, pd.DataFrame(table))
        entries[stream_name] = {
            "kind": "vector",
            "file": file.name,
            "rows": len(vector),
            "columns": list(vector.columns),
        }
    for stream_name, frames in episode.frames.items():
        file = directory / f"{stream_name}.parquet"
        times: dict[str, Any] = {"t_capture": frames.t_capture, "t_receive": frames.t_receive}
        entry: dict[str, Any] = {
            "kind": "frames",
            "file": file.name,
            "rows": len(frames),
            "codec": frames.codec,
        }
        pixels = frames.pixel_array() if frames.codec == "raw" else None
        if pixels is not None:
            # one array (frames of one shape): written with one copy, read as a memory map
            pixels_file = directory / f"{stream_name}{PIXELS_SUFFIX}"
            np.save(pixels_file, np.ascontiguousarray(pixels), allow_pickle=False)
            entry["pixels"] = pixels_file.name
        else:
            # frame by frame: compressed, or raw frames of several shapes as NPY bytes
            encoded = frames.encoded
            if frames.pixels is not None:  # a raw stream of no frames
                encoded = ()
            times[IMAGE_COLUMN] = pd.Series(list(encoded), dtype=object)
        _write_parquet(file, pd.DataFrame(times))
        entries[stream_name] = entry
    start, end = episode.time_span
    meta: dict[str, Any] = {
        "format_version": FORMAT_VERSION,
        "seed": episode.seed,
        "success": episode.success,
        "t_start": None if math.isnan(start) else start,
        "t_end": None if math.isnan(end) else end,
        "duration_s": None if math.isnan(start) else end - start,
        "streams": entries,
        "extra": dict(episode.extra),
    }
    (directory / EPISODE_FILE).write_text(json_text(meta), encoding="utf-8")


def _write_parquet(file: Path, frame: pd.DataFrame) -> None:
    frame.to_parquet(file, index=False, engine="pyarrow")


def _commit(tmp: Path, episodes: Path, name: str | None) -> Path:
    if name is not None:
        target = episodes / name
        if target.exists():
            raise DataError(
                f"{target}: an episode of that name exists; episodes are never replaced"
            )
        _rename_or_fail(tmp, target)
        return target
    index = _next_index(episodes)
    for _ in range(_MAX_NAME_ATTEMPTS):
        target = episodes / EPISODE_NAME_FORMAT.format(index=index)
        if not target.exists():
            try:
                _rename_or_fail(tmp, target)
            except FileExistsError:
                pass  # another writer took this index between the check and the rename
            else:
                return target
        index += 1
    raise DataError(f"{episodes}: found no free episode name after {_MAX_NAME_ATTEMPTS} tries")


def _rename_or_fail(tmp: Path, target: Path) -> None:
    try:
        os.rename(tmp, target)
    except OSError as exc:
        if exc.errno in (errno.EEXIST, errno.ENOTEMPTY) or isinstance(exc, FileExistsError):
            raise FileExistsError(str(target)) from exc
        raise


def _next_index(episodes: Path) -> int:
    indices = [
        int(m.group(1)) for p in episodes.iterdir() if (m := _AUTO_NAME.match(p.name)) is not None
    ]
    return max(indices, default=-1) + 1


# ---------------------------------------------------------------------------- reading


def read_episode(episode_dir: Path | str) -> Episode:
    """Read one episode directory.

    :raises DataError: naming the file that is missing or malformed (``episode.json``, a
        Parquet table, a column, a row count, or times that do not increase).
    """
    directory = Path(episode_dir)
    meta_file = directory / EPISODE_FILE
    meta = read_json_object(meta_file)
    version = require_key(meta_file, meta, "format_version", int)
    if version != FORMAT_VERSION:
        raise DataError(f"{meta_file}: expected format_version {FORMAT_VERSION}, got {version}")
    streams = require_key(meta_file, meta, "streams", dict)
    vectors: dict[str, VectorStream] = {}
    frames: dict[str, FrameStream] = {}
    for stream_name, entry in streams.items():
        if not isinstance(entry, dict):
            raise DataError(f"{meta_file}: streams.{stream_name} must be an object")
        kind = require_key(meta_file, entry, "kind", str)
        file_name = require_key(meta_file, entry, "file", str)
        rows = require_key(meta_file, entry, "rows", int)
        if file_name != f"{stream_name}.parquet":
            raise DataError(
                f"{meta_file}: streams.{stream_name}.file must be {stream_name}.parquet, "
                f"got {file_name!r}"
            )
        file = directory / file_name
        if kind == "vector":
            columns = tuple(require_key(meta_file, entry, "columns", list))
            vectors[stream_name] = _read_vector(file, columns, rows)
        elif kind == "frames":
            codec = require_key(meta_file, entry, "codec", str)
            if codec not in FRAME_CODECS:
                raise DataError(
                    f"{meta_file}: streams.{stream_name}.codec must be one of {FRAME_CODECS}, "
                    f"got {codec!r}"
                )
            if codec == "raw" and "pixels" in entry:
                pixels_name = require_key(meta_file, entry, "pixels", str)
                if pixels_name != f"{stream_name}{PIXELS_SUFFIX}":
                    raise DataError(
                        f"{meta_file}: streams.{stream_name}.pixels must be "
                        f"{stream_name}{PIXELS_SUFFIX}, got {pixels_name!r}"
                    )
                frames[stream_name] = _read_raw_frames(file, directory / pixels_name, rows)
            else:
                frames[stream_name] = _read_frames(file, codec, rows)
        else:
            raise DataError(
                f"{meta_file}: streams.{stream_name}.kind must be 'vector' or 'frames', "
                f"got {kind!r}"
            )
    seed = meta.get("seed")
    success = meta.get("success")
    extra = meta.get("extra", {})
    if seed is not None and (not isinstance(seed, int) or isinstance(seed, bool)):
        raise DataError(f"{meta_file}: key 'seed' must be an int or null, got {seed!r}")
    if success is not None and not isinstance(success, bool):
        raise DataError(f"{meta_file}: key 'success' must be a bool or null, got {success!r}")
    if not isinstance(extra, dict):
        raise DataError(f"{meta_file}: key 'extra' must be an object, got {extra!r}")
    try:
        return Episode(vectors=vectors, frames=frames, seed=seed, success=success, extra=extra)
    except (DataError, ConfigError) as exc:
        raise DataError(f"{meta_file}: {exc}") from exc


def _read_table(file: Path, columns: tuple[str, ...], rows: int) -> pd.DataFrame:
    try:
        table = pd.read_parquet(file, engine="pyarrow")
    except FileNotFoundError:
        raise DataError(f"{file}: missing (listed in {EPISODE_FILE})") from None
    except Exception as exc:  # pyarrow raises several unrelated types for a corrupt file
        raise DataError(f"{file}: expected a Parquet table, could not read it: {exc}") from exc
    missing = [c for c in (*TIME_COLUMNS, *columns) if c not in table.columns]
    if missing:
        raise DataError(
            f"{file}: expected columns {[*TIME_COLUMNS, *columns]}, missing {missing} "
            f"(found {list(table.columns)})"
        )
    if len(table) != rows:
        raise DataError(f"{file}: expected {rows} rows as {EPISODE_FILE} says, found {len(table)}")
    return table


def _float_column(file: Path, table: pd.DataFrame, column: str) -> npt.NDArray[np.float64]:
    try:
        return np.asarray(table[column].to_numpy(dtype=np.float64), dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DataError(f"{file}: column {column!r} must be numeric: {exc}") from exc


def _read_vector(file: Path, columns: tuple[str, ...], rows: int) -> VectorStream:
    table = _read_table(file, columns, rows)
    values = np.empty((rows, len(columns)), dtype=np.float64)
    for j, column in enumerate(columns):
        values[:, j] = _float_column(file, table, column)
    try:
        return VectorStream(
            t_capture=_float_column(file, table, "t_capture"),
            t_receive=_float_column(file, table, "t_receive"),
            values=values,
            columns=columns,
        )
    except DataError as exc:
        raise DataError(f"{file}: {exc}") from exc


def _read_frames(file: Path, codec: FrameCodec, rows: int) -> FrameStream:
    table = _read_table(file, (IMAGE_COLUMN,), rows)
    encoded = tuple(table[IMAGE_COLUMN].tolist())
    bad = [i for i, e in enumerate(encoded) if not isinstance(e, bytes)]
    if bad:
        raise DataError(
            f"{file}: column {IMAGE_COLUMN!r} must hold image bytes, row {bad[0]} holds "
            f"{type(encoded[bad[0]]).__name__}"
        )
    try:
        return FrameStream(
            t_capture=_float_column(file, table, "t_capture"),
            t_receive=_float_column(file, table, "t_receive"),
            encoded=encoded,
            codec=codec,
            source=str(file),
        )
    except DataError as exc:
        raise DataError(f"{file}: {exc}") from exc


def _read_raw_frames(file: Path, pixels_file: Path, rows: int) -> FrameStream:
    table = _read_table(file, (), rows)
    try:
        pixels = np.load(pixels_file, mmap_mode="r", allow_pickle=False)
    except FileNotFoundError:
        raise DataError(f"{pixels_file}: missing (listed in {EPISODE_FILE})") from None
    except (ValueError, OSError) as exc:
        raise DataError(f"{pixels_file}: expected an NPY array of frames: {exc}") from exc
    try:
        return FrameStream(
            t_capture=_float_column(file, table, "t_capture"),
            t_receive=_float_column(file, table, "t_receive"),
            encoded=(),
            codec="raw",
            source=str(pixels_file),
            pixels=pixels,
        )
    except DataError as exc:
        raise DataError(f"{pixels_file}: {exc}") from exc


def read_dataset(dataset_dir: Path | str) -> list[tuple[Path, Episode]]:
    """Every complete episode of a dataset with its directory, sorted by name."""
    return [(path, read_episode(path)) for path in list_episodes(dataset_dir)]


# ---------------------------------------------------------------------------- recording


class EpisodeWriter:
    """Record an episode sample by sample, then commit it atomically.

    Samples are kept in memory (frames compressed on arrival) and nothing touches the disk
    before :meth:`commit`, so an interrupted recording leaves nothing behind. Used as a
    context manager, an exception inside the block discards the recording; leaving the
    block without :meth:`commit` writes nothing either.

    :param dataset_dir: an existing dataset (see :func:`~latsim.data.dataset.create_dataset`).
    """

    def __init__(self, dataset_dir: Path | str) -> None:
        self.dataset_dir = Path(dataset_dir)
        self.info = read_dataset_info(self.dataset_dir)
        self._specs: dict[str, StreamSpec] = {s.name: s for s in self.info.streams}
        self._times: dict[str, list[tuple[float, float]]] = {s: [] for s in self._specs}
        self._values: dict[str, list[npt.NDArray[np.float64]]] = {}
        self._frames: dict[str, list[bytes]] = {}
        for spec in self.info.streams:
            if spec.kind == "vector":
                self._values[spec.name] = []
            else:
                self._frames[spec.name] = []
        self._closed = False

    def __enter__(self) -> EpisodeWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.discard()

    def add(self, measurement: Measurement) -> None:
        """Record *measurement* in the stream it names."""
        spec = self._spec(measurement.stream)
        if spec.kind == "vector":
            self.add_vector(
                measurement.stream, measurement.t_capture, measurement.t_receive, measurement.value
            )
        else:
            self.add_frame(
                measurement.stream, measurement.t_capture, measurement.t_receive, measurement.value
            )

    def add_vector(
        self, stream: str, t_capture: float, t_receive: float, value: npt.ArrayLike
    ) -> None:
        """Record one vector sample.

        :raises TimeWentBackwards: *t_capture* is not after the stream's previous sample.
        :raises DataError: unknown stream, wrong length or non-finite value.
        """
        spec = self._spec(stream)
        if spec.kind != "vector":
            raise DataError(f"stream {stream!r} records frames, not vectors")
        v = np.array(value, dtype=np.float64).reshape(-1)
        if v.shape != (len(spec.columns),) or not np.all(np.isfinite(v)):
            raise DataError(
                f"stream {stream!r}: expected {len(spec.columns)} finite values "
                f"{list(spec.columns)}, got {v.tolist()}"
            )
        self._stamp(stream, t_capture, t_receive)
        self._values[stream].append(v)

    def add_frame(
        self, stream: str, t_capture: float, t_receive: float, image: npt.NDArray[Any]
    ) -> None:
        """Record one frame (``uint8`` grayscale or BGR), compressed with the dataset's codec.

        :raises TimeWentBackwards: *t_capture* is not after the stream's previous frame.
        """
        spec = self._spec(stream)
        if spec.kind != "frames" or spec.codec is None:
            raise DataError(f"stream {stream!r} records vectors, not frames")
        encoded = encode_frame(np.asarray(image), spec.codec)
        self._stamp(stream, t_capture, t_receive)
        self._frames[stream].append(encoded)

    def episode(
        self,
        *,
        seed: int | None = None,
        success: bool | None = None,
        extra: Mapping[str, Any] | None = None,
    ) -> Episode:
        """The recording so far as an :class:`Episode` value."""
        vectors = {}
        for stream, values in self._values.items():
            t = np.array(self._times[stream], dtype=np.float64).reshape(-1, 2)
            columns = self._specs[stream].columns
            v = np.array(values, dtype=np.float64).reshape(-1, len(columns))
            vectors[stream] = VectorStream(t[:, 0], t[:, 1], v, columns)
        frames = {}
        for stream, encoded in self._frames.items():
            t = np.array(self._times[stream], dtype=np.float64).reshape(-1, 2)
            codec = self._specs[stream].codec
            assert codec is not None
            frames[stream] = FrameStream(t[:, 0], t[:, 1], tuple(encoded), codec)
        return Episode(vectors, frames, seed=seed, success=success, extra=dict(extra or {}))

    def commit(
        self,
        *,
        seed: int | None = None,
        success: bool | None = None,
        extra: Mapping[str, Any] | None = None,
        name: str | None = None,
        durable: bool = True,
    ) -> Path:
        """Write the recording atomically (see :func:`write_episode`) and close the writer."""
        self._check_open()
        path = write_episode(
            self.dataset_dir,
            self.episode(seed=seed, success=success, extra=extra),
            name,
            durable=durable,
        )
        self.discard()
        return path

    def discard(self) -> None:
        """Drop the recording; the writer accepts nothing afterwards."""
        self._closed = True
        for values in self._values.values():
            values.clear()
        for frames in self._frames.values():
            frames.clear()
        for times in self._times.values():
            times.clear()

    def _spec(self, stream: str) -> StreamSpec:
        self._check_open()
        try:
            return self._specs[stream]
        except KeyError:
            raise DataError(
                f"dataset {self.info.name!r} records streams {sorted(self._specs)}, not {stream!r}"
            ) from None

    def _stamp(self, stream: str, t_capture: float, t_receive: float) -> None:
        t, r = float(t_capture), float(t_receive)
        if not (math.isfinite(t) and math.isfinite(r) and r >= t):
            raise DataError(
                f"stream {stream!r}: expected finite times with t_receive >= t_capture, got "
                f"t_capture={t!r}, t_receive={r!r}"
            )
        times = self._times[stream]
        if times and t <= times[-1][0]:
            raise TimeWentBackwards(
                f"stream {stream!r}: capture times must increase strictly, got {t!r} after "
                f"{times[-1][0]!r}"
            )
        times.append((t, r))

    def _check_open(self) -> None:
        if self._closed:
            raise DataError("this EpisodeWriter was committed or discarded; start a new one")
