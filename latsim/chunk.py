"""ActionChunk: a timestamped, finite-horizon sequence of relative actions.

A policy evaluated on an observation captured at ``t_obs`` with pose ``anchor`` returns
``Tp`` actions. Action ``i`` (1-based) is intended for time ``t_obs + i * dt`` and its
absolute target is ``anchor + actions[i - 1]`` (paper, "Latency-aware execution").
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from latsim.errors import InvalidChunkError

FloatArray = npt.NDArray[np.float64]


def _frozen_copy(name: str, value: Any, ndim: int) -> FloatArray:
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidChunkError(f"ActionChunk.{name} must be numeric, got {value!r}") from exc
    if array.ndim != ndim:
        want = "(d,)" if ndim == 1 else "(Tp, d)"
        raise InvalidChunkError(f"ActionChunk.{name} must have shape {want}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        bad = np.argwhere(~np.isfinite(array))[0].tolist()
        raise InvalidChunkError(
            f"ActionChunk.{name} must be finite, found {float(array[tuple(bad)])!r} at index {bad}"
        )
    array.setflags(write=False)
    return array


@dataclass(frozen=True, slots=True)
class ActionChunk:
    """A policy output: ``Tp`` actions relative to the observed pose, with their timing.

    :param t_obs: capture time (s) of the observation the policy was evaluated on.
    :param dt: nominal policy period (s) between consecutive actions; > 0.
    :param anchor: pose ``x_obs`` of that observation, shape ``(d,)``.
    :param actions: relative actions, shape ``(Tp, d)`` with ``Tp >= 1``.

    The arrays are copied and made read-only, so a chunk can never change after it was
    validated.
    """

    t_obs: float
    dt: float
    anchor: FloatArray
    actions: FloatArray
    targets: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        t_obs, dt = float(self.t_obs), float(self.dt)
        if not np.isfinite(t_obs):
            raise InvalidChunkError(f"ActionChunk.t_obs must be a finite time in s, got {t_obs!r}")
        if not (np.isfinite(dt) and dt > 0.0):
            raise InvalidChunkError(f"ActionChunk.dt must be a finite period > 0 s, got {dt!r}")
        anchor = _frozen_copy("anchor", self.anchor, 1)
        actions = _frozen_copy("actions", self.actions, 2)
        if actions.shape[0] < 1:
            raise InvalidChunkError("ActionChunk.actions must hold at least one action, got 0")
        if actions.shape[1] != anchor.shape[0]:
            raise InvalidChunkError(
                f"ActionChunk.actions must have d = {anchor.shape[0]} columns like the anchor, "
                f"got shape {actions.shape}"
            )
        targets = anchor + actions
        targets.setflags(write=False)
        object.__setattr__(self, "t_obs", t_obs)
        object.__setattr__(self, "dt", dt)
        object.__setattr__(self, "anchor", anchor)
        object.__setattr__(self, "actions", actions)
        object.__setattr__(self, "targets", targets)

    @classmethod
    def of_checked(
        cls, t_obs: float, dt: float, anchor: FloatArray, actions: FloatArray
    ) -> ActionChunk:
        """The chunk the constructor builds, without its copies, for a caller that has
        checked its arguments (a policy's per-query path): *t_obs* a finite float, *dt* a
        finite float > 0, *anchor* a read-only float64 ``(d,)`` array (an
        :class:`~latsim.policy.Observation`'s), *actions* a new float64 ``(Tp, d)`` array
        that the chunk takes over and freezes. A writable anchor or a non-finite target
        (so a non-finite anchor or action) goes to the constructor, which copies, or raises
        its :class:`InvalidChunkError`."""
        targets = anchor + actions
        if anchor.flags.writeable or not np.isfinite(targets).all():
            return cls(t_obs, dt, anchor, actions)
        actions.setflags(write=False)
        targets.setflags(write=False)
        chunk: ActionChunk = object.__new__(cls)
        for name, value in (
            ("t_obs", t_obs),
            ("dt", dt),
            ("anchor", anchor),
            ("actions", actions),
            ("targets", targets),
        ):
            object.__setattr__(chunk, name, value)
        return chunk

    @property
    def horizon(self) -> int:
        """Number of actions ``Tp``."""
        return int(self.actions.shape[0])

    @property
    def dim(self) -> int:
        """Dimension ``d`` of the pose and action space."""
        return int(self.anchor.shape[0])

    def intended_times(self) -> FloatArray:
        """Times ``t_obs + i*dt`` for ``i = 1..Tp`` at which the policy meant each action."""
        return self.t_obs + self.dt * np.arange(1, self.horizon + 1, dtype=np.float64)
