"""The cell's protective stop: the anti-collision unit's switch and the F/T overload.

DESIGN "The simulated cell": a run ends at a protective stop when the anti-collision unit's
switch trips at the end of its stroke or the F/T sensor is overloaded; the robot stops and
the run is a failure with reason ``protective-stop``.

Both conditions are checked once per 4 ms controller cycle, on the state the plant has just
reached (the robot controller samples its safety inputs on its own cycle):

- **Anti-collision unit** (Schunk OPR: its switch signals a deflected unit, manual
  OPR 061-221 §4.1; the model's unit yields at its preload and runs into a stroke stop,
  :mod:`latsim.plant.contact`): it trips when the unit's deflection (stud minus flange)
  reaches ``preload / stiff branch + opr_trip_fraction * stroke``, axially in compression
  (+z) or laterally on x or y. With the default fraction 1 that is the stroke stop itself:
  the unit has nothing left to give and the next millimetre loads the metal stop.
- **F/T overload**: it trips when the load the sensor carries (contact, payload weight and
  inertia, before its bias and noise of about 1 N) reaches ``ft_overload_fraction`` times
  the sensor's ``range_limit`` on any of its six axes. With the default fraction 1 that is
  saturation: beyond it the measurement is clipped and no longer tells the force. The load
  is linear between controller cycles, so a check at the cycles finds every overload of
  the noise-free load.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from latsim.errors import ConfigError

OPR_AXES = ("x", "y", "z")
FT_AXES = ("fx", "fy", "fz", "tx", "ty", "tz")


@dataclass(frozen=True, slots=True)
class ProtectiveStopParams:
    """When the cell stops the robot (see the module docstring).

    :param enabled: whether the cell has a protective stop at all. ``False`` only for
        studies of an unprotected cell: a crash then runs on and may count as seated.
    :param opr_trip_fraction: the unit's switch trips at its preload deflection plus this
        fraction of its stroke, in (0, 1]; 1 = at the stroke stop (DESIGN: "the
        anti-collision unit's switch at the end of its stroke"; the OPR's switch position
        is adjustable, the value is assumed).
    :param ft_overload_fraction: the F/T overload trips at this fraction of the sensor's
        ``range_limit`` on any axis, in (0, 1]; 1 = saturation (DESIGN: "F/T overload";
        ATI's Net F/T flags saturation per sample, assumed to be wired to a stop).
    """

    enabled: bool = True
    opr_trip_fraction: float = 1.0
    ft_overload_fraction: float = 1.0

    def __post_init__(self) -> None:
        for name in ("opr_trip_fraction", "ft_overload_fraction"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and 0.0 < value <= 1.0):
                raise ConfigError(
                    f"ProtectiveStopParams.{name} must be in (0, 1] (a fraction of the stroke "
                    f"or of the F/T range), got {value!r}"
                )


@dataclass(frozen=True, slots=True)
class ProtectiveStop:
    """A protective stop that happened.

    :param t_s: the controller cycle it tripped at (s); the robot stands still from then.
    :param cause: ``opr-x``, ``opr-y``, ``opr-z`` (the unit's switch, by axis) or
        ``ft-fx`` ... ``ft-tz`` (F/T overload, by axis).
    :param value: the deflection (m) or load (N, N m) that tripped it.
    :param limit: the trip threshold it reached (same unit).
    """

    t_s: float
    cause: str
    value: float
    limit: float

    def as_dict(self) -> dict[str, float | str]:
        """For the trace metadata."""
        return {"t_s": self.t_s, "cause": self.cause, "value": self.value, "limit": self.limit}


class ProtectiveStopMonitor:
    """Checks one controller cycle's state against the trip thresholds.

    :param params: the trip rule.
    :param axial_yield_m: the unit's axial deflection at its preload (m).
    :param axial_stroke_m: its axial stroke beyond that (m).
    :param lateral_yield_m: lateral deflection at the preload (m).
    :param lateral_stroke_m: lateral stroke (m).
    :param ft_range: the F/T's ``range_limit`` (N, N m).
    """

    __slots__ = ("_axial", "_ft_limit", "_lateral", "enabled")

    def __init__(
        self,
        params: ProtectiveStopParams,
        *,
        axial_yield_m: float,
        axial_stroke_m: float,
        lateral_yield_m: float,
        lateral_stroke_m: float,
        ft_range: tuple[float, ...],
    ) -> None:
        self.enabled = params.enabled
        self._axial = axial_yield_m + params.opr_trip_fraction * axial_stroke_m
        self._lateral = lateral_yield_m + params.opr_trip_fraction * lateral_stroke_m
        self._ft_limit = tuple(params.ft_overload_fraction * r for r in ft_range)

    @property
    def limits(self) -> tuple[float, float, tuple[float, ...]]:
        """``(axial, lateral, F/T limits)``: the trip thresholds :meth:`check` compares with,
        for a caller that runs its comparisons compiled (the plant's per-cycle call)."""
        return self._axial, self._lateral, self._ft_limit

    @property
    def thresholds(self) -> dict[str, float]:
        """Every trip threshold by cause (m for the unit, N and N m for the F/T)."""
        out = {"opr-x": self._lateral, "opr-y": self._lateral, "opr-z": self._axial}
        out.update(
            {f"ft-{axis}": limit for axis, limit in zip(FT_AXES, self._ft_limit, strict=True)}
        )
        return out

    def check(
        self, t_s: float, deflection: tuple[float, float, float], load: list[float]
    ) -> ProtectiveStop | None:
        """The stop this state trips, or None. *deflection* is stud minus flange (m, +z
        axial compression); *load* the F/T's noise-free load ``(Fx..Tz)``."""
        if not self.enabled:
            return None
        dx, dy, dz = deflection
        lateral, axial = self._lateral, self._axial
        if dz >= axial:
            return ProtectiveStop(t_s, "opr-z", dz, axial)
        if abs(dx) >= lateral:
            return ProtectiveStop(t_s, "opr-x", dx, lateral)
        if abs(dy) >= lateral:
            return ProtectiveStop(t_s, "opr-y", dy, lateral)
        for axis, value, limit in zip(FT_AXES, load, self._ft_limit, strict=True):
            if abs(value) >= limit:
                return ProtectiveStop(t_s, f"ft-{axis}", value, limit)
        return None


__all__ = [
    "FT_AXES",
    "OPR_AXES",
    "ProtectiveStop",
    "ProtectiveStopMonitor",
    "ProtectiveStopParams",
]
