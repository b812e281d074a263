"""Sensing: measurements, per-stream buffers, modality encoders and synchronisation.

- :class:`Measurement` and :class:`StreamBuffer`: timestamped samples ordered by capture
  time, queried by most-recent-at-or-before and linear interpolation; :class:`LazyFrame`:
  a frame whose image is made (rendered, decoded) only when it is used.
- Encoders: pose -> 9D, wrench -> 6D, image -> 600D HOG (paper, "Sensor integration");
  :func:`hog_descriptor` is the HOG itself, bit-for-bit :func:`skimage.feature.hog`.
- :class:`ObservationLayout` and :func:`assemble_observation`: ``o_t`` at evaluation time
  from the newest measurements, stamped with the pose's capture time ``t_obs``;
  :class:`ObservationAssembler` the same, bound once to a runtime's buffers.
- :func:`synchronise_to_grid`: offline 10 Hz resampling of demonstrations.
"""

from __future__ import annotations

from latsim.sensing.encoders import (
    HOG_DIM,
    POSE_DIM,
    WRENCH_DIM,
    encode_image_hog,
    encode_pose,
    encode_poses,
    encode_wrench,
    hog_input,
)
from latsim.sensing.grid_sync import DEMO_GRID_DT, GridSync, grid_times, synchronise_to_grid
from latsim.sensing.hog import hog_descriptor
from latsim.sensing.layout import PAPER_LAYOUT, Modality, ObservationLayout
from latsim.sensing.measurement import LazyFrame, Measurement, Sample
from latsim.sensing.observation import (
    DEFAULT_ENCODERS,
    AssembledObservation,
    Encoder,
    ObservationAssembler,
    assemble_observation,
)
from latsim.sensing.stream_buffer import StreamBuffer

__all__ = [
    "DEFAULT_ENCODERS",
    "DEMO_GRID_DT",
    "HOG_DIM",
    "PAPER_LAYOUT",
    "POSE_DIM",
    "WRENCH_DIM",
    "AssembledObservation",
    "Encoder",
    "GridSync",
    "LazyFrame",
    "Measurement",
    "Modality",
    "ObservationAssembler",
    "ObservationLayout",
    "Sample",
    "StreamBuffer",
    "assemble_observation",
    "encode_image_hog",
    "encode_pose",
    "encode_poses",
    "encode_wrench",
    "grid_times",
    "hog_descriptor",
    "hog_input",
    "synchronise_to_grid",
]
