"""Shared by the k-NN kernel tests: a compiled policy beside its numpy twin (the oracle),
byte comparison, and a spy on what the compiled query answered."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import pytest

from latsim.policy import KNNPolicy
from latsim.policy import knn as knn_module
from latsim.sensing import ObservationLayout


def same_bytes(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def pair(
    observations: np.ndarray, actions: np.ndarray, layout: ObservationLayout, k: int
) -> tuple[KNNPolicy, KNNPolicy]:
    """Two fits of the same data: the first queries compiled, the second (the oracle) by
    the numpy path."""
    fast = KNNPolicy.fit(observations, actions, layout, k=k)
    oracle = KNNPolicy.fit(observations, actions, layout, k=k)
    oracle._compiled_search = False
    return fast, oracle


@contextmanager
def kernel_statuses() -> Iterator[list[int]]:
    """The status of every compiled query made inside (``_knn_kernel.DONE``, ``TIE``, ...)."""
    kernel = knn_module._kernel()
    original = kernel.predict_repeated_block
    statuses: list[int] = []

    def spy(*args: object) -> int:
        status = int(original(*args))
        statuses.append(status)
        return status

    patch = pytest.MonkeyPatch()
    patch.setattr(kernel, "predict_repeated_block", spy)
    try:
        yield statuses
    finally:
        patch.undo()
