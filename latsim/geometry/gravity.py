"""Gravity compensation of a wrist force/torque reading (paper, "Force/torque").

With payload mass ``M`` (end effector plus grasped object), centre of mass ``c`` given in
the sensor frame ``{f}`` and sensor pose ``wT_f``:

- ``f_g = [0, 0, -M g]`` in the world frame ``{w}`` (z up);
- ``m_g = (wT_f c) x f_g``: the moment of ``f_g`` about the world origin, so that
  ``wF_g = [f_g; m_g]`` is the gravity wrench expressed in ``{w}``;
- ``fF_g``: ``wF_g`` re-expressed in ``{f}`` with the paper's adjoint formula, in the
  direction :mod:`latsim.geometry.wrench` explains (world -> sensor uses ``wT_f^-1``).
  It equals ``[R^T f_g; c x R^T f_g]``;
- ``fF_ext = fF_F/T - fF_g``.

Sign convention: the reading of a payload hanging still from the sensor equals the gravity
wrench acting on that payload (the load the tool applies to the sensor), which is the
convention under which the paper's subtraction leaves only the contact wrench. Wrenches
are ordered ``[f; m]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from latsim.chunk import FloatArray
from latsim.errors import ConfigError
from latsim.geometry._arrays import as_float_array
from latsim.geometry.se3 import se3_inverse, transform_point
from latsim.geometry.wrench import transform_wrench

DEFAULT_GRAVITY = 9.81
"""Gravitational acceleration in m/s^2 used unless the caller passes another."""


def _check_scalars(mass_kg: float, g: float) -> tuple[float, float]:
    mass, gravity = float(mass_kg), float(g)
    if not (math.isfinite(mass) and mass >= 0.0):
        raise ConfigError(f"payload mass must be a finite number of kg >= 0, got {mass_kg!r}")
    if not (math.isfinite(gravity) and gravity > 0.0):
        raise ConfigError(f"gravity g must be a finite acceleration > 0 m/s^2, got {g!r}")
    return mass, gravity


def gravity_wrench_in_world(
    mass_kg: float, com_sensor: npt.ArrayLike, T_wf: npt.ArrayLike, g: float = DEFAULT_GRAVITY
) -> FloatArray:
    """Return ``wF_g = [f_g; m_g]``, the payload's gravity wrench expressed in ``{w}``.

    :param mass_kg: payload mass ``M`` in kg.
    :param com_sensor: centre of mass ``c`` in the sensor frame, metres, shape ``(3,)``.
    :param T_wf: sensor pose in the world, shape ``(4, 4)``.
    :param g: gravitational acceleration in m/s^2.
    :returns: shape ``(6,)``; the moment is about the world origin.
    """
    mass, gravity = _check_scalars(mass_kg, g)
    c = as_float_array("centre of mass", com_sensor, (3,))
    cx, cy, _ = transform_point(T_wf, c).tolist()
    fz = -mass * gravity
    # (cx, cy, cz) x (0, 0, fz), written out: np.cross costs more than the rest together.
    return np.array((0.0, 0.0, fz, cy * fz, -cx * fz, 0.0), dtype=np.float64)


def gravity_wrench_in_sensor(
    mass_kg: float, com_sensor: npt.ArrayLike, T_wf: npt.ArrayLike, g: float = DEFAULT_GRAVITY
) -> FloatArray:
    """Return ``fF_g``, the payload's gravity wrench expressed in the sensor frame ``{f}``.

    Parameters as :func:`gravity_wrench_in_world`; returns shape ``(6,)``, ``[f; m]``.
    """
    world = gravity_wrench_in_world(mass_kg, com_sensor, T_wf, g)
    return transform_wrench(world, se3_inverse(T_wf))


def compensate_gravity(
    measured: npt.ArrayLike,
    mass_kg: float,
    com_sensor: npt.ArrayLike,
    T_wf: npt.ArrayLike,
    g: float = DEFAULT_GRAVITY,
) -> FloatArray:
    """Return ``fF_ext = fF_F/T - fF_g``, the reading with the payload's weight removed.

    :param measured: sensor reading ``[f; m]`` in ``{f}``, shape ``(6,)``.
    :returns: shape ``(6,)``, ``[f; m]`` in ``{f}``.
    """
    reading = as_float_array("measured wrench", measured, (6,))
    return reading - gravity_wrench_in_sensor(mass_kg, com_sensor, T_wf, g)


def compensate_gravity_batch(
    measured: npt.ArrayLike,
    mass_kg: float,
    com_sensor: npt.ArrayLike,
    T_wf: npt.ArrayLike,
    g: float = DEFAULT_GRAVITY,
) -> FloatArray:
    """Batch form of :func:`compensate_gravity` for ``N`` readings at ``N`` sensor poses.

    Uses the closed form ``fF_g = [R^T f_g; c x R^T f_g]`` of the adjoint computation.

    :param measured: shape ``(N, 6)``.
    :param T_wf: shape ``(N, 4, 4)``.
    :returns: shape ``(N, 6)``.
    """
    readings = as_float_array("measured wrenches", measured, (None, 6))
    poses = as_float_array("sensor poses", T_wf, (len(readings), 4, 4))
    return readings - gravity_wrench_in_sensor_batch(mass_kg, com_sensor, poses, g)


def gravity_wrench_in_sensor_batch(
    mass_kg: float, com_sensor: npt.ArrayLike, T_wf: npt.ArrayLike, g: float = DEFAULT_GRAVITY
) -> FloatArray:
    """``fF_g`` at ``N`` sensor poses by the closed form ``[R^T f_g; c x R^T f_g]``; it
    depends on the orientations only.

    :param T_wf: shape ``(N, 4, 4)``.
    :returns: shape ``(N, 6)``, ``[f; m]`` in ``{f}``.
    """
    mass, gravity = _check_scalars(mass_kg, g)
    c = as_float_array("centre of mass", com_sensor, (3,))
    poses = as_float_array("sensor poses", T_wf, (None, 4, 4))
    f_g = np.array((0.0, 0.0, -mass * gravity))
    f_sensor = np.asarray(np.einsum("nki,k->ni", poses[:, :3, :3], f_g), dtype=np.float64)
    m_sensor = np.cross(c, f_sensor)
    return np.concatenate((f_sensor, m_sensor), axis=1)


@dataclass(frozen=True, slots=True)
class PayloadModel:
    """Mass and centre of mass of what hangs below the F/T sensor.

    :param mass_kg: combined mass of end effector and grasped object, kg, >= 0.
    :param com_m: centre of mass in the sensor frame, metres, shape ``(3,)``.
    """

    mass_kg: float
    com_m: FloatArray

    def __post_init__(self) -> None:
        mass, _ = _check_scalars(self.mass_kg, DEFAULT_GRAVITY)
        com = np.array(as_float_array("PayloadModel.com_m", self.com_m, (3,), ConfigError))
        com.setflags(write=False)
        object.__setattr__(self, "mass_kg", mass)
        object.__setattr__(self, "com_m", com)

    def gravity_wrench_in_sensor(
        self, T_wf: npt.ArrayLike, g: float = DEFAULT_GRAVITY
    ) -> FloatArray:
        """:func:`gravity_wrench_in_sensor` for this payload at sensor pose *T_wf*."""
        return gravity_wrench_in_sensor(self.mass_kg, self.com_m, T_wf, g)

    def compensate(
        self, measured: npt.ArrayLike, T_wf: npt.ArrayLike, g: float = DEFAULT_GRAVITY
    ) -> FloatArray:
        """:func:`compensate_gravity` of *measured* for this payload at sensor pose *T_wf*."""
        return compensate_gravity(measured, self.mass_kg, self.com_m, T_wf, g)
