"""Observation: what a policy is evaluated on at one discrete timestep.

An observation is the concatenated, encoded measurement vector ``o_t`` (615D in the paper:
9D pose | 6D wrench | 600D HOG), the capture time ``t_obs`` it stands for, and the pose
``x_obs`` that the policy's relative actions are anchored to (paper, "Policy interface").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from latsim.chunk import FloatArray
from latsim.errors import DataError


def _frozen_vector(name: str, value: Any) -> FloatArray:
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DataError(f"Observation.{name} must be numeric, got {value!r}") from exc
    if array.ndim != 1 or array.size == 0:
        raise DataError(f"Observation.{name} must have shape (n,) with n >= 1, got {array.shape}")
    finite = np.isfinite(array)
    if not finite.all():
        bad = int(np.argmin(finite))
        raise DataError(
            f"Observation.{name} must be finite, found {float(array[bad])!r} at index {bad}"
        )
    array.setflags(write=False)
    return array


@dataclass(frozen=True, slots=True, eq=False)
class Observation:
    """One policy input ``o_t`` with its timestamp and its anchor pose.

    :param t_obs: capture time (s) the observation stands for; the chunk a policy returns
        for it carries this time.
    :param vector: the encoded observation vector, shape ``(n,)``, finite.
    :param anchor: the pose ``x_obs`` the returned actions are relative to, shape ``(d,)``,
        finite (the 9D pose: position + 6D rotation).

    The arrays are copied and made read-only. Observations compare by identity (``==`` on
    arrays has no single truth value); compare ``vector`` and ``anchor`` explicitly.
    """

    t_obs: float
    vector: FloatArray
    anchor: FloatArray

    def __post_init__(self) -> None:
        try:
            t_obs = float(self.t_obs)
        except (TypeError, ValueError) as exc:
            raise DataError(f"Observation.t_obs must be a time in s, got {self.t_obs!r}") from exc
        if not math.isfinite(t_obs):
            raise DataError(f"Observation.t_obs must be a finite time in s, got {t_obs!r}")
        object.__setattr__(self, "t_obs", t_obs)
        object.__setattr__(self, "vector", _frozen_vector("vector", self.vector))
        object.__setattr__(self, "anchor", _frozen_vector("anchor", self.anchor))

    @classmethod
    def trusted(cls, t_obs: float, vector: FloatArray, anchor: FloatArray) -> Observation:
        """Build without checking or copying, for a caller that has checked what the
        constructor checks: *t_obs* a finite float, *vector* and *anchor* fresh, finite,
        read-only float64 arrays of shape ``(n,)`` that nothing writes (the run loop's
        observation assembler, once per inference)."""
        observation = object.__new__(cls)
        object.__setattr__(observation, "t_obs", t_obs)
        object.__setattr__(observation, "vector", vector)
        object.__setattr__(observation, "anchor", anchor)
        return observation
