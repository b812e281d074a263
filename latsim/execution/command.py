"""Values an executor hands to a controller driver: :class:`Command`, :class:`CommandReason`
and :class:`Workspace`."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum, unique

import numpy as np

from latsim.chunk import FloatArray
from latsim.errors import ConfigError


@unique
class CommandReason(StrEnum):
    """Why a command is what it is; the value is the tag written to the trace's ``reason``.

    A ``str`` enum: a member equals, hashes and serialises as its value, so traces keep
    plain strings.
    """

    NEW = "new"
    """A new target sampled from the buffer."""
    NO_CHUNK = "no-chunk"
    """Hold: no chunk has been accepted yet."""
    INFERENCE_IN_FLIGHT = "inference-in-flight"
    """Hold: BE waits for the inference it asked for."""
    BUFFER_END = "buffer-end"
    """Hold: the newest chunk's points are used up."""
    STALE_BUFFER = "stale-buffer"
    """Hold: LAE has no point at or after ``now + delta``."""
    NON_FINITE_TARGET = "non-finite-target"
    """Hold: the projected target was not finite."""


@dataclass(frozen=True, slots=True)
class Command:
    """One command cycle's output.

    :param target: absolute target pose, shape ``(d,)``; ``None`` only before the executor
        has had a usable chunk. The array is read-only.
    :param hold: true when the executor had nothing new and repeats the previous target.
    :param reason: why: :attr:`CommandReason.NEW` for a new target, else why it holds.
    :param issued_at: the ``now`` this command was computed for (s).
    :param sampled_at: the time at which the action buffer was sampled (s): ``now`` for
        BE and paced NAE, ``now + delta`` for LAE, ``None`` for NAE and for holds.
    :param clipped: true when the target was clipped into the workspace.
    """

    target: FloatArray | None
    hold: bool
    reason: CommandReason
    issued_at: float
    sampled_at: float | None = None
    clipped: bool = False


_SET_FIELDS = tuple(
    Command.__dict__[name].__set__
    for name in ("target", "hold", "reason", "issued_at", "sampled_at", "clipped")
)
_new = object.__new__


def make_command(
    target: FloatArray | None,
    hold: bool,
    reason: CommandReason,
    issued_at: float,
    sampled_at: float | None = None,
    clipped: bool = False,
) -> Command:
    """``Command(target, hold, ...)`` built in about half the time (for the executors, once
    per command cycle): the slots are set directly instead of through the frozen
    dataclass's ``object.__setattr__`` calls. The result is an ordinary, frozen
    :class:`Command`, equal to the one the constructor builds (no validation runs in
    either)."""
    command: Command = _new(Command)
    set_target, set_hold, set_reason, set_issued, set_sampled, set_clipped = _SET_FIELDS
    set_target(command, target)
    set_hold(command, hold)
    set_reason(command, reason)
    set_issued(command, issued_at)
    set_sampled(command, sampled_at)
    set_clipped(command, clipped)
    return command


@dataclass(frozen=True, slots=True)
class Workspace:
    """An axis-aligned box on the first ``len(lower)`` coordinates of a target (the position).

    :param lower: lower bounds, shape ``(k,)``.
    :param upper: upper bounds, shape ``(k,)``, each >= its lower bound.
    """

    lower: FloatArray
    upper: FloatArray
    _bounds: tuple[tuple[float, float], ...] = field(init=False, repr=False, compare=False)
    _box3: tuple[float, ...] | None = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        lower = np.array(self.lower, dtype=np.float64).reshape(-1)
        upper = np.array(self.upper, dtype=np.float64).reshape(-1)
        if lower.shape != upper.shape or lower.size == 0:
            raise ConfigError(
                f"Workspace bounds must be two non-empty vectors of equal length, "
                f"got lower {lower.shape} and upper {upper.shape}"
            )
        if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
            raise ConfigError(f"Workspace bounds must be finite, got {lower} and {upper}")
        if np.any(upper < lower):
            raise ConfigError(
                f"Workspace needs upper >= lower on every axis, got {lower} and {upper}"
            )
        lower.setflags(write=False)
        upper.setflags(write=False)
        object.__setattr__(self, "lower", lower)
        object.__setattr__(self, "upper", upper)
        bounds = tuple(zip(lower.tolist(), upper.tolist(), strict=True))
        object.__setattr__(self, "_bounds", bounds)
        box = tuple(v for pair in bounds for v in pair) if len(bounds) == 3 else None
        object.__setattr__(self, "_box3", box)

    @property
    def dim(self) -> int:
        """Number of leading target coordinates the box bounds."""
        return int(self.lower.shape[0])

    def contains(self, target: FloatArray | list[float]) -> bool:
        """Whether the leading coordinates of *target* lie inside the box (bounds included)."""
        values = target.tolist() if isinstance(target, np.ndarray) else target
        # plain floats: this runs on every command cycle and numpy is 10x slower on 3 values
        return all(lo <= v <= hi for (lo, hi), v in zip(self._bounds, values, strict=False))

    def clip_floats(self, values: list[float]) -> list[float] | None:
        """``None`` when :meth:`contains` holds for *values* (Python floats), else a new list
        with the leading coordinates clipped into the box, bit for bit as :meth:`clip`
        (numpy's clip is ``max(v, lo)`` then ``min(., hi)`` with ``>`` and ``<``, which
        also decides between ``0.0`` and ``-0.0``)."""
        bounds = self._bounds
        box = self._box3
        if box is not None:  # a position box, unrolled: this runs every command cycle
            lx, hx, ly, hy, lz, hz = box
            if lx <= values[0] <= hx and ly <= values[1] <= hy and lz <= values[2] <= hz:
                return None
        else:
            for (lo, hi), v in zip(bounds, values, strict=False):
                if not lo <= v <= hi:
                    break
            else:
                return None
        clipped = list(values)
        for i, (lo, hi) in enumerate(bounds):
            v = clipped[i]
            v = v if v > lo else lo
            clipped[i] = v if v < hi else hi
        return clipped

    def clip(self, target: FloatArray) -> FloatArray:
        """A copy of *target* with its leading coordinates clipped into the box."""
        clipped = target.copy()
        clipped[: self.dim] = np.clip(target[: self.dim], self.lower, self.upper)
        return clipped
