"""Demonstrations -> training arrays: synchronise, drop idle rows, compute actions.

For each episode:

1. encode every raw pose sample to 9D (:func:`~latsim.sensing.encoders.encode_poses`), so
   that interpolation and differencing happen in the policy's pose space;
2. synchronise to the 10 Hz grid (:func:`~latsim.sensing.grid_sync.synchronise_to_grid`):
   pose and wrench by linear interpolation, frames by the newest frame at or before each
   grid time;
3. remove idle rows (:mod:`latsim.data.idle`);
4. compute ``Tp = 16`` relative actions on the remaining rows (:mod:`latsim.data.actions`);
5. encode the chosen frames (HOG, each distinct frame once) and concatenate ``o_t`` in the
   layout's order.

The result maps one-to-one onto a LeRobot-style table (one row per 10 Hz step with
``observation.state``, ``action`` and ``episode_index``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
import numpy.typing as npt

from latsim.chunk import FloatArray
from latsim.data.actions import ACTION_HORIZON, relative_actions
from latsim.data.dataset import list_episodes
from latsim.data.episode import Episode
from latsim.data.episode_io import read_episode
from latsim.data.idle import IdleThresholds, idle_rows
from latsim.errors import ConfigError, DataError
from latsim.sensing.encoders import POSE_DIM, encode_image_hog, encode_poses
from latsim.sensing.grid_sync import DEMO_GRID_DT, synchronise_to_grid
from latsim.sensing.layout import PAPER_LAYOUT, ObservationLayout
from latsim.sensing.stream_buffer import IntArray, StreamBuffer

PAPER_SOURCES: Mapping[str, str] = MappingProxyType(
    {"pose": "pose", "wrench": "wrench", "image": "frames"}
)
"""Which recorded stream feeds each modality of :data:`PAPER_LAYOUT`."""


@dataclass(frozen=True, slots=True)
class DemoProcessing:
    """How demonstrations become training arrays.

    :param dt: grid period (s); 0.1 for the paper's 10 Hz.
    :param horizon: action horizon ``Tp``.
    :param idle: idle thresholds, or ``None`` to keep every row.
    :param layout: observation modalities and order; its anchor modality is the pose.
    :param sources: recorded stream name per modality name. Vector streams are
        interpolated (the anchor's raw 7D/9D poses are encoded to 9D first; other vector
        streams must already have the modality's dimension); frame streams are sampled by
        most recent frame and encoded with *image_encoder*.
    :param image_encoder: frame -> vector (default: the paper's 600D HOG).
    :param successful_only: skip episodes recorded with ``success=False``.
    """

    dt: float = DEMO_GRID_DT
    horizon: int = ACTION_HORIZON
    idle: IdleThresholds | None = field(default_factory=IdleThresholds)
    layout: ObservationLayout = PAPER_LAYOUT
    sources: Mapping[str, str] = field(default_factory=lambda: PAPER_SOURCES)
    image_encoder: Callable[[npt.NDArray[Any]], FloatArray] = encode_image_hog
    successful_only: bool = False

    def __post_init__(self) -> None:
        missing = [n for n in self.layout.names if n not in self.sources]
        if missing:
            raise ConfigError(
                f"DemoProcessing.sources must name a stream for every modality; missing "
                f"{missing} (layout {list(self.layout.names)})"
            )
        if self.layout.modality_dim(self.layout.anchor) != POSE_DIM:
            raise ConfigError(
                f"the anchor modality {self.layout.anchor!r} must be the {POSE_DIM}D pose"
            )
        if int(self.horizon) < 1:
            raise ConfigError(f"DemoProcessing.horizon must be >= 1, got {self.horizon!r}")
        object.__setattr__(self, "sources", MappingProxyType(dict(self.sources)))


@dataclass(frozen=True, slots=True)
class ProcessedDemos:
    """Training arrays from demonstrations; arrays are read-only.

    :param observations: ``o_t`` per row, shape ``(N, layout.dim)`` (615 for the paper).
    :param actions: ``a_{t+1..t+Tp}`` relative to the row's pose, shape ``(N, Tp, 9)``.
    :param episode_index: index into *episode_names* per row, shape ``(N,)``.
    :param times: grid time ``t`` (s) of each row, shape ``(N,)``.
    :param layout: the observation layout.
    :param dt: grid period (s).
    :param episode_names: the processed episodes (directory names), in index order.
    :param grid_rows: rows per episode before idle removal.
    """

    observations: FloatArray
    actions: FloatArray
    episode_index: IntArray
    times: FloatArray
    layout: ObservationLayout
    dt: float
    episode_names: tuple[str, ...]
    grid_rows: tuple[int, ...]

    def __post_init__(self) -> None:
        n = self.observations.shape[0]
        if (
            self.observations.shape != (n, self.layout.dim)
            or self.actions.ndim != 3
            or self.actions.shape[0] != n
            or self.actions.shape[2] != POSE_DIM
            or self.episode_index.shape != (n,)
            or self.times.shape != (n,)
            or len(self.grid_rows) != len(self.episode_names)
        ):
            raise DataError(
                f"ProcessedDemos arrays disagree: observations {self.observations.shape}, "
                f"actions {self.actions.shape}, episode_index {self.episode_index.shape}, "
                f"times {self.times.shape}, layout dim {self.layout.dim}"
            )
        for array in (self.observations, self.actions, self.episode_index, self.times):
            array.setflags(write=False)

    def __len__(self) -> int:
        return int(self.observations.shape[0])

    @property
    def horizon(self) -> int:
        """Action horizon ``Tp``."""
        return int(self.actions.shape[1])

    @property
    def anchors(self) -> FloatArray:
        """The pose ``x_t`` of each row (the anchor its actions are relative to)."""
        return self.observations[:, self.layout.slice(self.layout.anchor)]


def process_episode(
    episode: Episode, config: DemoProcessing = DemoProcessing(), name: str = "episode"
) -> ProcessedDemos:
    """Process one episode (steps in the module docstring) into training rows.

    :raises DataError: a stream the layout needs is missing or the streams do not overlap.
    """
    layout = config.layout
    interpolated: dict[str, StreamBuffer] = {}
    recent: dict[str, npt.NDArray[np.float64]] = {}
    for modality in layout.modalities:
        stream = config.sources[modality.name]
        if stream in episode.vectors:
            vector = episode.vectors[stream]
            if modality.name == layout.anchor:
                values = encode_poses(vector.values)
            else:
                values = vector.values
                if vector.dim != modality.dim:
                    raise DataError(
                        f"{name}: stream {stream!r} has {vector.dim} columns, modality "
                        f"{modality.name!r} needs {modality.dim}"
                    )
            interpolated[modality.name] = StreamBuffer.from_arrays(
                stream, vector.t_capture, values, vector.t_receive
            )
        elif stream in episode.frames and modality.name != layout.anchor:
            recent[modality.name] = episode.frames[stream].t_capture
        else:
            raise DataError(
                f"{name}: modality {modality.name!r} needs stream {stream!r}; the episode has "
                f"vector streams {sorted(episode.vectors)} and frame streams "
                f"{sorted(episode.frames)}"
            )
    sync = synchronise_to_grid(interpolated, recent, config.dt)
    poses = sync.interpolated[layout.anchor]
    keep = np.ones(len(sync), dtype=np.bool_)
    if config.idle is not None:
        keep = ~idle_rows(poses, config.idle)
    parts: dict[str, FloatArray] = {}
    for modality in layout.modalities:
        if modality.name in sync.interpolated:
            parts[modality.name] = sync.interpolated[modality.name][keep]
        else:
            frames = episode.frames[config.sources[modality.name]]
            index = sync.most_recent_index[modality.name][keep]
            parts[modality.name] = _encode_frames(frames.image, index, config, modality.dim)
    observations = np.concatenate([parts[m.name] for m in layout.modalities], axis=1)
    observations = observations.reshape(-1, layout.dim)
    actions = relative_actions(poses[keep], config.horizon)
    return ProcessedDemos(
        observations=observations,
        actions=actions,
        episode_index=np.zeros(observations.shape[0], dtype=np.int64),
        times=np.array(sync.times[keep]),
        layout=layout,
        dt=float(config.dt),
        episode_names=(name,),
        grid_rows=(len(sync),),
    )


def _encode_frames(
    decode: Callable[[int], npt.NDArray[np.uint8]],
    index: IntArray,
    config: DemoProcessing,
    dim: int,
) -> FloatArray:
    unique, inverse = np.unique(index, return_inverse=True)
    features = np.empty((unique.shape[0], dim), dtype=np.float64)
    for row, frame_index in enumerate(unique.tolist()):
        feature = np.asarray(config.image_encoder(decode(frame_index)), dtype=np.float64)
        if feature.shape != (dim,):
            raise DataError(f"image encoder returned shape {feature.shape}, expected ({dim},)")
        features[row] = feature
    encoded: FloatArray = features[inverse.reshape(-1)]
    return encoded


def concatenate_demos(parts: list[ProcessedDemos]) -> ProcessedDemos:
    """Join processed episodes (same layout and dt); episode indices are renumbered.

    :raises DataError: *parts* is empty or mixes layouts, grid periods or horizons.
    """
    if not parts:
        raise DataError("no processed episodes to concatenate")
    first = parts[0]
    for part in parts[1:]:
        if (part.layout, part.dt, part.horizon) != (first.layout, first.dt, first.horizon):
            raise DataError("processed episodes to concatenate must share layout, dt and Tp")
    offsets = np.cumsum([0, *(len(p.episode_names) for p in parts)])
    return ProcessedDemos(
        observations=np.concatenate([p.observations for p in parts]),
        actions=np.concatenate([p.actions for p in parts]),
        episode_index=np.concatenate(
            [p.episode_index + int(o) for p, o in zip(parts, offsets[:-1], strict=True)]
        ),
        times=np.concatenate([p.times for p in parts]),
        layout=first.layout,
        dt=first.dt,
        episode_names=tuple(n for p in parts for n in p.episode_names),
        grid_rows=tuple(r for p in parts for r in p.grid_rows),
    )


def process_dataset(
    dataset_dir: Path | str,
    config: DemoProcessing = DemoProcessing(),
    *,
    episodes: Sequence[Path] | None = None,
    processed: Mapping[str, ProcessedDemos] | None = None,
) -> ProcessedDemos:
    """Process every complete episode of a dataset, in name order.

    :param episodes: process these episode directories instead (in the order given), e.g.
        the ones :func:`latsim.data.integrity.check_dataset` checked.
    :param processed: episodes already processed with *config* (by directory name, e.g. by
        the process that recorded them, from the episode it wrote): used as they are
        instead of reading the episode; the others are read and processed.
    :raises DataError: the dataset holds no (successful, if asked) episode, or one is
        malformed (the message names its file).
    """
    parts: list[ProcessedDemos] = []
    done = processed if processed is not None else {}
    for path in list_episodes(dataset_dir) if episodes is None else episodes:
        part = done.get(path.name)
        if part is not None:
            if part.episode_names != (path.name,):
                raise DataError(
                    f"{path}: the processed rows given for it are of episode(s) "
                    f"{list(part.episode_names)}"
                )
            parts.append(part)
            continue
        episode = read_episode(path)
        if config.successful_only and episode.success is False:
            continue
        parts.append(process_episode(episode, config, path.name))
    if not parts:
        raise DataError(
            f"{dataset_dir}: no episodes to process"
            + (" (successful_only skips failed ones)" if config.successful_only else "")
        )
    return concatenate_demos(parts)
