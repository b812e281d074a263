"""Policies: the interface the executors see, and the paper's k-NN policy.

- :class:`Policy` (protocol) and :class:`Observation`: an observation history in, an
  :class:`~latsim.chunk.ActionChunk` out, relative to the newest observation's pose.
- :class:`QuantileNormalizer`: per-dimension quantile map to [-1, 1] and its exact inverse.
- :func:`modality_weights`, :func:`scale_by_modality`: the sqrt(1/d_m) weights of the
  blocks of an :class:`~latsim.sensing.ObservationLayout`.
- :class:`KNNPolicy`: deterministic k-NN (To = 1, Tp = 16, k = 5), saved as a directory;
  :func:`compile_kernels` loads its compiled query (numba) before worker processes fork.

Importing this package is cheap: nothing here imports scikit-learn (the tests use it as the
reference for the k-NN search) or numba (loaded at the first compiled query).
"""

from __future__ import annotations

from latsim.policy.knn import ARRAYS_FILE, POLICY_FILE, KNNPolicy, compile_kernels
from latsim.policy.modality import (
    layout_from_dict,
    layout_to_dict,
    modality_weights,
    scale_by_modality,
)
from latsim.policy.normalization import PAPER_QUANTILES, QuantileNormalizer
from latsim.policy.observation import Observation
from latsim.policy.protocol import Policy, latest_observation

__all__ = [
    "ARRAYS_FILE",
    "PAPER_QUANTILES",
    "POLICY_FILE",
    "KNNPolicy",
    "Observation",
    "Policy",
    "QuantileNormalizer",
    "compile_kernels",
    "latest_observation",
    "layout_from_dict",
    "layout_to_dict",
    "modality_weights",
    "scale_by_modality",
]
