"""Anti-collision compliance, distal mass and the timber lap-joint contact.

Chain (reference/plant-model.md §2; DESIGN "The simulated cell"): the robot flange (TCP from
the controller model, exogenous: nothing here feeds back into the robot) -> the pneumatic
anti-collision unit (Schunk OPR 081, paper "Experimental platform") -> the *distal mass*
(gripper and vertical stud below the unit, a dynamic body) -> contacts with the fixed,
notched horizontal stud.

Task frame (m): the seated stud tip is the origin; ``x`` runs along the slot towards its
end wall, ``y`` across it, ``z`` up. The notch floor is ``z = 0``, the end wall is at
``x = stud_size_x_m / 2`` (the stud's front face touches it when its tip is at ``x = 0``),
the slot is centred on ``y = 0``. The flange position is the TCP, which is the stud tip when
the anti-collision unit is undeflected; orientation is constant (paper, "Task description"),
so the model is translational (tilt of the unit is represented by the lateral translation it
causes at the stud tip).

Forces on the stud come only from penetration and friction state:

- **Anti-collision unit** per axis: nearly rigid below a pressure-set preload, a soft spring
  above it, a stroke stop; axially it yields only in compression (OPR manual §4.1), plus a
  light viscous damper.
- **Contacts**: the fixed stud is four solid boxes (notch floor, end wall/shoulder, two
  slot cheeks). A penetrating box pushes the stud along its axis of least penetration with a
  Kelvin-Voigt normal force clamped at zero (``max(0, k d + c d')``, exactly zero without
  penetration). Normal stiffness depends on the load direction (values below, sourced).
- **Friction**: one elasto-plastic (bristle) element per contact on its two tangential axes:
  it sticks while ``|kt * delta| <= mu_s N`` and slides at ``mu_k N``.

Integration is exact per piece: with the contact set, unit branches and stick/slip states
frozen, each axis is a linear mass-spring-damper driven by a ramp (the flange is piecewise
linear between controller cycles), whose 2x2 transition with ramp input is a matrix
exponential (no stability limit, no numerical damping). Pieces are ``macro_step_ticks`` long
(4 ms); a piece at whose end any mode differs is redone in ``substep_ticks`` (1 ms) pieces and
those, if needed, in single ticks (1/3 ms), so contact onsets, preload crossings and
stick-slip transitions are located to one tick. Sliding friction and the normal force that
scales it are taken from the start of each piece (explicit coupling between axes).

The model is advanced lazily: the driver appends flange knots (controller cycle boundaries)
with :meth:`ContactModel.add_flange_knot` and calls :meth:`ContactModel.advance_to`. The
committed trajectory lives on the ``macro_step_ticks`` grid and does not depend on when it
is queried; a query between grid points integrates a temporary piece from the last grid point.

The integration, geometry, friction and forces run in compiled kernels
(:mod:`latsim.plant._contact_kernel`, numba, cached on disk; :func:`compile_kernels` before
forking workers), bit-identical to the pure-Python model they replaced; the transition
coefficients still come from ``scipy.linalg.expm``, computed here on a table miss.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, Final, NamedTuple, final

import numpy as np
import numpy.typing as npt

from latsim.errors import ConfigError, LatsimError, TimeWentBackwards
from latsim.ticks import TICK_S, floor_ticks, seconds_to_ticks, ticks_to_seconds

Vec3 = tuple[float, float, float]
"""A Cartesian vector (x, y, z) in the task frame."""

# --------------------------------------------------------------------------- sourced values

C24_E0_PA: Final[float] = 11.0e9
"""C24 timber, mean modulus parallel to grain (Pa): EN 338 via claesenander.se
(reference/plant-model.md §2)."""

C24_E90_PA: Final[float] = 0.37e9
"""C24 timber, mean modulus perpendicular to grain (Pa), ~E0/30: EN 338 (reference/
plant-model.md §2 quotes it from memory)."""

STUD_WIDTH_M: Final[float] = 0.045
"""Narrow side of a 45 x 95 mm stud (m) (reference/plant-model.md §2)."""

STUD_DEPTH_M: Final[float] = 0.095
"""Wide side of a 45 x 95 mm stud (m)."""

PATCH_AREA_M2: Final[float] = 0.045 * 0.010
"""Effective bearing patch, 45 x 10 mm (m^2) (reference/plant-model.md §2)."""

PATCH_DEPTH_M: Final[float] = 0.010
"""Depth over which the bearing patch compresses (m) (reference/plant-model.md §2)."""

FIXED_STUD_SPAN_M: Final[float] = 1.0
"""Span of the fixed stud taken for its bending and axial stiffness (m) (plant-model.md §2)."""

WOOD_MU_STATIC: Final[float] = 0.5
"""Wood-on-wood static friction (howwhy.nfshost.com; eng-tips 218777; plant-model.md §2)."""

WOOD_MU_KINETIC: Final[float] = 0.3
"""Wood-on-wood kinetic friction (same sources)."""

MINDLIN_RATIO: Final[float] = 0.75
"""Tangential/normal contact stiffness ratio ``2(1-nu)/(2-nu)`` for ``nu = 0.4`` (Mindlin)."""

WOOD_RESTITUTION: Final[float] = 0.5
"""Coefficient of restitution assumed for a timber-on-timber landing (assumed)."""

DISTAL_MASS_KG: Final[float] = 10.0
"""Gripper + stud below the unit (kg): DESIGN "The simulated cell" (third prototype); a 1 m
C24 45 x 95 stud is 1.5 kg at 350 kg/m^3, the rest is the gripper (assumed)."""


def series_stiffness(*stiffnesses: float) -> float:
    """Stiffness (N/m) of springs in series: ``1 / sum(1 / k)``.

    :param stiffnesses: the springs' stiffnesses (N/m), each > 0.
    :raises ConfigError: if none is given or one is not a positive finite number.
    """
    if not stiffnesses or not all(math.isfinite(k) and k > 0.0 for k in stiffnesses):
        raise ConfigError(f"series_stiffness needs stiffnesses > 0 N/m, got {stiffnesses!r}")
    return 1.0 / sum(1.0 / k for k in stiffnesses)


def bearing_stiffness(modulus_pa: float, area_m2: float, depth_m: float) -> float:
    """Local stiffness ``E A / l`` (N/m) of a bearing patch."""
    return modulus_pa * area_m2 / depth_m


def midspan_bending_stiffness(
    modulus_pa: float, width_m: float, height_m: float, span_m: float
) -> float:
    """Stiffness ``48 E I / L^3`` (N/m) of a simply supported beam loaded at midspan,
    ``I = width * height^3 / 12`` with *height* along the load."""
    return 48.0 * modulus_pa * (width_m * height_m**3 / 12.0) / span_m**3


_K_BEAR_PERP = bearing_stiffness(C24_E90_PA, PATCH_AREA_M2, PATCH_DEPTH_M)  # 16.7 kN/mm
_K_BEAR_PAR = bearing_stiffness(C24_E0_PA, PATCH_AREA_M2, PATCH_DEPTH_M)  # 495 kN/mm
_K_FLOOR = series_stiffness(
    _K_BEAR_PERP,  # fixed stud's side grain under the notch floor
    _K_BEAR_PAR,  # moving stud's end grain
    midspan_bending_stiffness(C24_E0_PA, STUD_WIDTH_M, STUD_DEPTH_M, FIXED_STUD_SPAN_M),
)  # 1.54 kN/mm
_K_WALL = series_stiffness(
    _K_BEAR_PERP,  # moving stud's side grain
    _K_BEAR_PAR,  # shoulder: fixed stud's end grain
    C24_E0_PA * STUD_WIDTH_M * STUD_DEPTH_M / FIXED_STUD_SPAN_M,  # fixed stud axially, EA/L
)  # 12.0 kN/mm
_K_CHEEK = series_stiffness(
    _K_BEAR_PERP,  # moving stud's side grain
    _K_BEAR_PERP,  # cheek's side grain
    midspan_bending_stiffness(C24_E0_PA, STUD_DEPTH_M, STUD_WIDTH_M, FIXED_STUD_SPAN_M),
)  # 0.364 kN/mm
_ZETA_CONTACT = -math.log(WOOD_RESTITUTION) / math.hypot(math.pi, math.log(WOOD_RESTITUTION))


def _damping(ratio: float, stiffness: float, mass: float) -> float:
    return 2.0 * ratio * math.sqrt(stiffness * mass)


# --------------------------------------------------------------------------- parameters


@dataclass(frozen=True, slots=True)
class TaskGeometry:
    """Geometry of the lap joint in the task frame (see the module docstring). All in m.

    The paper gives no dimensions (its Fig. "task" shows only the sequence); the studs are the
    45 x 95 mm section of reference/plant-model.md §2, the rest is assumed.

    :param stud_size_x_m: the moving stud's size along the slot (45 mm).
    :param stud_size_y_m: its size across the slot (95 mm).
    :param stud_length_m: its length above the tip (1 m; only bounds its box).
    :param slot_width_m: width of the slot across ``y``: 1 mm clearance per side (assumed).
    :param notch_depth_m: depth of the notch, floor to rim: half of 95 mm (a half lap).
    :param notch_length_m: length of the notch floor along ``x``, open end to end wall
        (assumed 200 mm, room to land and slide).
    :param cheek_thickness_m: thickness of each slot cheek (assumed).
    :param floor_thickness_m: fixed stud below the notch floor: the other half of 95 mm.
    :param beyond_wall_m: length of the fixed stud past the end wall (assumed).
    :param sensor_above_tip_m: height of the F/T sensor origin above the TCP (assumed); moments
        are taken about it.
    :param seat_tolerance_m: the stud is seated when its tip is within this of the origin on
        every axis (assumed).
    """

    stud_size_x_m: float = STUD_WIDTH_M
    stud_size_y_m: float = STUD_DEPTH_M
    stud_length_m: float = 1.0
    slot_width_m: float = STUD_DEPTH_M + 0.002
    notch_depth_m: float = STUD_DEPTH_M / 2.0
    notch_length_m: float = 0.200
    cheek_thickness_m: float = 0.025
    floor_thickness_m: float = STUD_DEPTH_M / 2.0
    beyond_wall_m: float = 0.5
    sensor_above_tip_m: float = 0.5
    seat_tolerance_m: float = 0.002

    def __post_init__(self) -> None:
        for name in (
            "stud_size_x_m",
            "stud_size_y_m",
            "stud_length_m",
            "slot_width_m",
            "notch_depth_m",
            "notch_length_m",
            "cheek_thickness_m",
            "floor_thickness_m",
            "beyond_wall_m",
            "seat_tolerance_m",
        ):
            _positive(f"TaskGeometry.{name}", getattr(self, name))
        if not math.isfinite(self.sensor_above_tip_m):
            raise ConfigError(
                f"TaskGeometry.sensor_above_tip_m must be finite, got {self.sensor_above_tip_m!r}"
            )
        if self.slot_width_m < self.stud_size_y_m:
            raise ConfigError(
                f"TaskGeometry.slot_width_m ({self.slot_width_m!r} m) must be at least the stud "
                f"width stud_size_y_m ({self.stud_size_y_m!r} m)"
            )
        if self.notch_length_m < self.stud_size_x_m:
            raise ConfigError(
                f"TaskGeometry.notch_length_m ({self.notch_length_m!r} m) must be at least "
                f"stud_size_x_m ({self.stud_size_x_m!r} m)"
            )

    @property
    def wall_x_m(self) -> float:
        """``x`` of the notch end wall."""
        return 0.5 * self.stud_size_x_m

    @property
    def open_end_x_m(self) -> float:
        """``x`` where the notch floor begins (the fixed stud's free end)."""
        return self.wall_x_m - self.notch_length_m

    @property
    def clearance_m(self) -> float:
        """Lateral clearance per side in the slot."""
        return 0.5 * (self.slot_width_m - self.stud_size_y_m)

    def solids(self) -> tuple[tuple[float, float, float, float, float, float], ...]:
        """The fixed stud as boxes ``(x0, x1, y0, y1, z0, z1)``: floor, wall, cheek +y, -y."""
        x_open, x_wall = self.open_end_x_m, self.wall_x_m
        x_far = x_wall + self.beyond_wall_m
        y_slot = 0.5 * self.slot_width_m
        y_out = y_slot + self.cheek_thickness_m
        top = self.notch_depth_m
        return (
            (x_open, x_far, -y_out, y_out, -self.floor_thickness_m, 0.0),
            (x_wall, x_far, -y_out, y_out, 0.0, top),
            (x_open, x_wall, y_slot, y_out, 0.0, top),
            (x_open, x_wall, -y_out, -y_slot, 0.0, top),
        )


@dataclass(frozen=True, slots=True)
class ContactParams:
    """Anti-collision unit, distal mass, contact and friction parameters (SI units).

    Schunk OPR 081 (paper, "Experimental platform"; manual OPR 061-221 §4.1): pneumatic;
    yields under torsion, tilt or axial compression, not under tension; trigger force and
    moment scale with air pressure; the dead band is limited on every axis. No stiffness or
    breakaway figures are published (reference/plant-model.md §2), so the unit's values are
    assumed and meant to be calibrated to the demonstrations' medians. Defaults derived from
    other defaults (damping from a ratio) are plain numbers: changing the mass or a stiffness
    does not rescale them.

    :param distal_mass_kg: mass below the unit (10 kg, DESIGN).
    :param gravity_m_per_s2: gravity acting on the distal mass along -z.
    :param opr_stiff_n_per_m: the unit's stiffness below its preload, 2 kN/mm (seated piston,
        nearly rigid: 100x the soft branch; assumed).
    :param opr_axial_preload_n: axial (compression, +z on the stud) preload, 30 N: the air
        pressure sized to hold the tool's inertial load ``F = m a`` (the sizing rule of SCHUNK's
        OPS manual §4.4.1) with 10 kg x 3 m/s^2 (assumed). With gravity, a contact force must
        also lift the stud's weight (98 N) before the unit yields.
    :param opr_axial_soft_n_per_m: axial stiffness above the preload: 20 N/mm (DESIGN third
        prototype; plant-model.md §2 fits 14-27 N/mm to the demos).
    :param opr_axial_stroke_m: axial travel of the soft branch before the stop, 10 mm
        (assumed).
    :param opr_lateral_preload_n: lateral force at the stud tip that tips the unit, 15 N:
        ``M = F L`` with 10 kg x 3 m/s^2 at 0.25 m, over the 0.5 m lever (assumed).
    :param opr_lateral_soft_n_per_m: lateral stiffness at the tip above the preload (as axial).
    :param opr_lateral_stroke_m: lateral travel at the tip before the stop, 20 mm (assumed).
    :param opr_stop_n_per_m: stiffness of the stroke stop (metal, as the stiff branch).
    :param opr_damping_n_s_per_m: the unit's viscous damping, 179 N s/m: damping ratio 0.2 on
        the soft branch with the distal mass ("light damping", DESIGN; assumed).
    :param contact_stiffness_n_per_m: normal stiffness by normal axis (x: end wall, y: slot
        cheeks, z: notch floor and rims): series of bearing (``E A / l``, 45 x 10 mm patch,
        l = 10 mm) on both studs and the fixed stud's stiffness in that direction (z:
        48EI/L^3 = 1.70 kN/mm over 1 m; x: EA/L; y: 48EI/L^3 about the weak axis), C24
        moduli, all from reference/plant-model.md §2. 12.0 / 0.364 / 1.54 kN/mm.
    :param contact_damping_n_s_per_m: Kelvin-Voigt normal damping by normal axis, 4720 / 822 /
        1689 N s/m: damping ratio 0.215 with the distal mass, i.e. restitution 0.5 (assumed).
    :param friction_static: static coefficient mu_s, 0.5 (wood on wood, plant-model.md §2).
    :param friction_kinetic: kinetic coefficient mu_k, 0.3 (same source).
    :param friction_stiffness_n_per_m: bristle (tangential) stiffness, 1.15 kN/mm: Mindlin
        ratio 0.75 of the floor's normal stiffness (pre-sliding 43 um at 100 N normal).
    :param friction_damping_n_s_per_m: tangential damping while sticking, 1462 N s/m (same
        ratio as the normal damping).
    :param macro_step_ticks: length of an integration piece when no mode changes (12 ticks =
        4 ms, one controller cycle).
    :param substep_ticks: piece length when a macro piece had a mode change (3 ticks = 1 ms);
        pieces with a change are then redone tick by tick.
    """

    distal_mass_kg: float = DISTAL_MASS_KG
    gravity_m_per_s2: float = 9.81
    opr_stiff_n_per_m: float = 2.0e6
    opr_axial_preload_n: float = 30.0
    opr_axial_soft_n_per_m: float = 2.0e4
    opr_axial_stroke_m: float = 0.010
    opr_lateral_preload_n: float = 15.0
    opr_lateral_soft_n_per_m: float = 2.0e4
    opr_lateral_stroke_m: float = 0.020
    opr_stop_n_per_m: float = 2.0e6
    opr_damping_n_s_per_m: float = _damping(0.2, 2.0e4, DISTAL_MASS_KG)
    contact_stiffness_n_per_m: Vec3 = (_K_WALL, _K_CHEEK, _K_FLOOR)
    contact_damping_n_s_per_m: Vec3 = (
        _damping(_ZETA_CONTACT, _K_WALL, DISTAL_MASS_KG),
        _damping(_ZETA_CONTACT, _K_CHEEK, DISTAL_MASS_KG),
        _damping(_ZETA_CONTACT, _K_FLOOR, DISTAL_MASS_KG),
    )
    friction_static: float = WOOD_MU_STATIC
    friction_kinetic: float = WOOD_MU_KINETIC
    friction_stiffness_n_per_m: float = MINDLIN_RATIO * _K_FLOOR
    friction_damping_n_s_per_m: float = _damping(
        _ZETA_CONTACT, MINDLIN_RATIO * _K_FLOOR, DISTAL_MASS_KG
    )
    macro_step_ticks: int = 12
    substep_ticks: int = 3

    def __post_init__(self) -> None:
        for name in (
            "distal_mass_kg",
            "opr_stiff_n_per_m",
            "opr_axial_soft_n_per_m",
            "opr_axial_stroke_m",
            "opr_lateral_soft_n_per_m",
            "opr_lateral_stroke_m",
            "opr_stop_n_per_m",
            "friction_stiffness_n_per_m",
        ):
            _positive(f"ContactParams.{name}", getattr(self, name))
        for name in (
            "gravity_m_per_s2",
            "opr_axial_preload_n",
            "opr_lateral_preload_n",
            "opr_damping_n_s_per_m",
            "friction_damping_n_s_per_m",
        ):
            _non_negative(f"ContactParams.{name}", getattr(self, name))
        for name in ("contact_stiffness_n_per_m", "contact_damping_n_s_per_m"):
            values = getattr(self, name)
            if len(values) != 3:
                raise ConfigError(f"ContactParams.{name} needs 3 values (x, y, z), got {values!r}")
            for value in values:
                (_positive if name.startswith("contact_stiff") else _non_negative)(
                    f"ContactParams.{name}", value
                )
        if not 0.0 <= self.friction_kinetic <= self.friction_static:
            raise ConfigError(
                "ContactParams needs 0 <= friction_kinetic <= friction_static, got "
                f"{self.friction_kinetic!r} and {self.friction_static!r}"
            )
        if (
            self.substep_ticks < 1
            or self.macro_step_ticks < 1
            or self.macro_step_ticks % self.substep_ticks != 0
        ):
            raise ConfigError(
                "ContactParams.substep_ticks must be >= 1 and divide macro_step_ticks (>= 1), got "
                f"{self.substep_ticks!r} and {self.macro_step_ticks!r}"
            )


# --------------------------------------------------------------------------- outputs


class ContactPhase(StrEnum):
    """Task phase read off the current state (paper, "Task description")."""

    FREE = "free"
    """No contact force."""
    CONTACT = "contact"
    """Touching, friction sticking (landing, pressing)."""
    SLIDING = "sliding"
    """Touching with at least one contact sliding at kinetic friction."""
    SEATED = "seated"
    """Touching and the tip within ``seat_tolerance_m`` of the seat."""


@dataclass(frozen=True, slots=True)
class ContactSnapshot:
    """The distal mass and its contacts at one instant. Forces act on the stud, in N.

    :param time_s: time of the state (s).
    :param stud_position: stud tip (m).
    :param stud_velocity: stud tip velocity (m/s).
    :param flange_position: TCP position from the controller (m).
    :param opr_deflection: stud minus flange (m); +z is axial compression.
    :param contact_force: total contact force from the fixed stud (normal + friction).
    :param contact_moment: moment of the contact forces about the F/T sensor origin (N m).
    :param normal_force: sum of the contacts' normal force magnitudes.
    :param friction_force: friction part of :attr:`contact_force`.
    :param inertial_force: ``m a`` of the distal mass.
    :param transmitted_force: force the unit exerts on the flange side, i.e. what the F/T
        sensor sees from below: ``contact_force + gravity - m a``.
    :param penetration_m: deepest penetration over the contacts (0 without contact).
    :param phase: the task phase.
    :param seated: whether the tip is within tolerance of the seat.
    :param contacts: number of boxes of the fixed stud in contact.
    """

    time_s: float
    stud_position: Vec3
    stud_velocity: Vec3
    flange_position: Vec3
    opr_deflection: Vec3
    contact_force: Vec3
    contact_moment: Vec3
    normal_force: float
    friction_force: Vec3
    inertial_force: Vec3
    transmitted_force: Vec3
    penetration_m: float
    phase: ContactPhase
    seated: bool
    contacts: int


class ContactReadout(NamedTuple):
    """The part of :class:`ContactSnapshot` the cell reads every EGM cycle (same values).

    :param stud_position: stud tip (m).
    :param contact_force: total contact force from the fixed stud (N).
    :param normal_force: sum of the contacts' normal force magnitudes (N).
    :param phase: the task phase's value (a :class:`ContactPhase` value).
    :param seated: whether the tip is within tolerance of the seat.
    :param contacts: number of boxes of the fixed stud in contact.
    """

    stud_position: Vec3
    contact_force: Vec3
    normal_force: float
    phase: str
    seated: bool
    contacts: int


_FREE, _CONTACT, _SLIDING, _SEATED = (
    str(ContactPhase.FREE.value),
    str(ContactPhase.CONTACT.value),
    str(ContactPhase.SLIDING.value),
    str(ContactPhase.SEATED.value),
)
"""The phases' values as plain strings (what a trace stores)."""


# --------------------------------------------------------------------------- the model

_table: Any = None
"""The transition coefficients by (mass, stiffness, damping, ticks), shared by every model of
the process: the kernels read it, :meth:`ContactModel._fill` fills it on a miss (see
``_contact_kernel.new_table``; created with the first model)."""


def _coefficients(mass: float, stiffness: float, damping: float, ticks: int) -> tuple[float, ...]:
    """Exact transition of ``m p'' = -K p - C p' + u0 + u1 t`` over *ticks*.

    Returns ``(a1, a2, a3, a4, b1, b2, b3, b4)`` with ``p+ = a1 p + a2 v + a3 u0 + a4 u1``
    and ``v+ = b1 p + b2 v + b3 u0 + b4 u1`` (the augmented 4x4 matrix exponential).
    """
    from scipy.linalg import expm

    tau = ticks * TICK_S
    generator = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [-stiffness / mass, -damping / mass, 1.0 / mass, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [0.0, 0.0, 0.0, 0.0],
        ]
    )
    e = expm(generator * tau)
    return (
        float(e[0, 0]),
        float(e[0, 1]),
        float(e[0, 2]),
        float(e[0, 3]),
        float(e[1, 0]),
        float(e[1, 1]),
        float(e[1, 2]),
        float(e[1, 3]),
    )


def _coefficient_table() -> Any:
    global _table
    if _table is None:
        from latsim.plant._contact_kernel import new_table

        _table = new_table()
    return _table


_ZERO3: Final[Vec3] = (0.0, 0.0, 0.0)

_KNOTS: Final[int] = 256
"""Initial capacity of the flange-knot arrays (they grow when a caller adds more ahead)."""

Loads = tuple[Vec3, Vec3, Vec3]
"""Contact force, its moment about the F/T sensor origin, inertial force ``m a``."""


@final
class ContactModel:
    """Distal mass on the anti-collision unit, in contact with the notched fixed stud.

    :param geometry: lap-joint geometry.
    :param params: unit, mass, contact and friction parameters.
    :param initial_flange_position: TCP at *t0_s* (m, task frame); the first flange knot.
    :param t0_s: start time (s), on the 3 kHz tick grid.

    The stud starts at rest, hanging from the flange (sagging ``m g / k`` on the stiff
    branch). The integration runs in compiled kernels (:mod:`latsim.plant._contact_kernel`)
    on the model's arrays; this class validates every input and converts the outputs.
    """

    __slots__ = (
        "_KP",
        "_KT",
        "_N",
        "_P",
        "_W",
        "_geometry",
        "_kernel",
        "_last_knot",
        "_out",
        "_params",
        "_table",
        "_view_tick",
    )

    def __init__(
        self,
        geometry: TaskGeometry,
        params: ContactParams,
        initial_flange_position: Sequence[float],
        *,
        t0_s: float = 0.0,
    ) -> None:
        from latsim.plant import _contact_kernel as kernel

        self._kernel = kernel
        self._geometry = geometry
        self._params = params
        self._table = _coefficient_table()
        self._P = _kernel_params(geometry, params)
        tick0 = seconds_to_ticks(t0_s, what="ContactModel t0_s")
        flange = _vec3(initial_flange_position, "initial_flange_position")
        self._KT = np.zeros(_KNOTS, dtype=np.int64)
        self._KP = np.zeros((_KNOTS, 3))
        self._KT[0] = tick0
        self._KP[0] = flange
        self._W = np.zeros(kernel.W_LEN)
        self._N = np.zeros(kernel.I_LEN, dtype=np.int64)
        self._N[kernel.I_TICK] = self._N[kernel.I_VIEW] = tick0
        self._N[kernel.I_NK] = 1
        self._last_knot = tick0
        self._view_tick = tick0
        weight = params.distal_mass_kg * params.gravity_m_per_s2
        sag = -weight / params.opr_stiff_n_per_m
        kernel.init_state(
            self._P, self._W, self._N, flange[0], flange[1], flange[2] + sag, *flange
        )
        # the compiled step's output at the view (its loads and stud position), once the
        # fast path has returned it
        self._out: tuple[Any, ...] | None = None

    # ------------------------------------------------------------------ driving

    def add_flange_knot(self, t_s: float, position: Sequence[float]) -> None:
        """Append the flange (TCP) position at time *t_s*; between knots it moves linearly.

        :param t_s: time (s) on the 3 kHz grid, after the previous knot (controller cycle
            boundaries are).
        :param position: TCP position (m, task frame).
        :raises TimeWentBackwards: if *t_s* is not after the last knot.
        :raises ConfigError: if *t_s* is off the tick grid or *position* not 3 finite floats.
        """
        tick = seconds_to_ticks(t_s, what="flange knot time")
        if tick <= self._last_knot:
            raise TimeWentBackwards(
                f"flange knots must be in increasing time: last at "
                f"{ticks_to_seconds(self._last_knot)!r} s, got {t_s!r} s"
            )
        self._add_knot(tick, _vec3(position, "flange position"))

    def add_flange_knot_tick(self, tick: int, position: Vec3) -> None:
        """:meth:`add_flange_knot` at tick *tick* (an int after the last knot's) for a
        caller that guarantees both: a plant adding its controller's cycle boundaries.

        *position* must be a tuple of three finite floats; only its type is checked.
        """
        self._check_tick_knot(tick)
        self._add_knot(tick, _fast_vec3(position))

    def _check_tick_knot(self, tick: int) -> None:
        if tick <= self._last_knot:
            raise TimeWentBackwards(
                f"flange knots must be in increasing time: last at tick "
                f"{self._last_knot}, got tick {tick}"
            )

    def _add_knot(self, tick: int, position: Vec3) -> None:
        counts = self._N
        n = int(counts[self._kernel.I_NK])
        if n == len(self._KT):
            self._grow()
        self._KT[n] = tick
        self._KP[n] = position
        counts[self._kernel.I_NK] = n + 1
        self._last_knot = tick

    def _grow(self) -> None:
        self._KT = np.concatenate([self._KT, np.zeros_like(self._KT)])
        self._KP = np.concatenate([self._KP, np.zeros_like(self._KP)])

    def advance_to(self, t_s: float) -> None:
        """Advance the model to the last tick at or before *t_s*.

        :param t_s: time (s); not before the current time, not after the last flange knot.
        :raises TimeWentBackwards: if *t_s* is before the current state's time.
        :raises LatsimError: if *t_s* is after the last flange knot (the flange is unknown).
        """
        self.advance_to_tick(floor_ticks(t_s, what="advance_to time"))

    def advance_to_tick(self, target: int) -> None:
        """:meth:`advance_to` the tick *target* (1/3000 s, an int)."""
        if target < self._view_tick:
            raise TimeWentBackwards(
                f"ContactModel is at {ticks_to_seconds(self._view_tick)!r} s, "
                f"asked to advance to {ticks_to_seconds(target)!r} s"
            )
        if target > self._last_knot:
            raise LatsimError(
                f"ContactModel cannot advance to {ticks_to_seconds(target)!r} s: the flange "
                f"is known only up to {ticks_to_seconds(self._last_knot)!r} s "
                "(add_flange_knot first)"
            )
        if target == self._view_tick:
            return
        kernel = self._kernel
        while kernel.advance(self._P, self._W, self._N, self._table, self._KT, self._KP, target):
            self._fill()
        self._view_tick = target
        self._out = None

    def advance_knot_tick(self, tick: int, position: Vec3) -> tuple[Loads, Vec3]:
        """The plant's per-cycle path: :meth:`add_flange_knot_tick` then
        :meth:`advance_to_tick` to the same *tick*, returning :meth:`loads` and
        :attr:`stud_position` there (one compiled call; the same values)."""
        kernel = self._kernel
        position = _fast_vec3(position)
        out = kernel.step(
            self._P, self._W, self._N, self._table, self._KT, self._KP, tick, *position, True
        )
        if out[0] != kernel.OK:
            out = self.resume_step(tick, position, out)
        return self.commit_step(tick, out)

    def resume_step(self, tick: int, position: Vec3, out: tuple[Any, ...]) -> tuple[Any, ...]:
        """Finish a per-cycle step whose compiled call (``_contact_kernel.step`` with the knot
        appended, made by :meth:`advance_knot_tick` or by the plant's per-cycle kernel)
        returned *out* with a status other than OK: raise for a knot out of order, grow the
        knot arrays or fill a missed coefficient, and call again until it is OK."""
        kernel = self._kernel
        append = True
        while True:
            status = out[0]
            if status == kernel.OK:
                return out
            if status == kernel.BACKWARDS:
                self._check_tick_knot(tick)
            if status == kernel.FULL:
                self._grow()
            else:
                # a coefficient missed: the knot is in, resume the advance
                append = False
                self._last_knot = tick
                self._fill()
            out = kernel.step(
                self._P, self._W, self._N, self._table, self._KT, self._KP, tick, *position,
                append,
            )

    def commit_step(self, tick: int, out: tuple[Any, ...]) -> tuple[Loads, Vec3]:
        """The view at *tick* after a per-cycle step that returned *out* (status OK): its
        loads and stud position, as :meth:`advance_knot_tick` returns them."""
        self._last_knot = self._view_tick = tick
        self._out = out
        loads = ((out[1], out[2], out[3]), (out[4], out[5], out[6]), (out[7], out[8], out[9]))
        return (loads, (out[10], out[11], out[12]))

    def commit_out(self, tick: int, out: tuple[Any, ...]) -> None:
        """:meth:`commit_step` for a caller that reads nothing of the view now: the loads
        and stud position are built from *out* when asked."""
        self._last_knot = self._view_tick = tick
        self._out = out

    @property
    def kernel_state(self) -> tuple[Any, ...]:
        """``(P, W, N, table, KT, KP)``: the arrays the compiled step works on, for the
        plant's per-cycle kernel (valid until the knot arrays grow: ask again after
        :meth:`resume_step`)."""
        return self._P, self._W, self._N, self._table, self._KT, self._KP

    def _fill(self) -> None:
        """Compute the transition coefficients the kernel missed and put them in the table."""
        kernel, table = self._kernel, self._table
        stiffness, damping = self._W[kernel.W_MISS : kernel.W_MISS + 2].tolist()
        ticks = int(self._N[kernel.I_MISS_TICKS])
        mass = self._params.distal_mass_kg
        value = _coefficients(mass, stiffness, damping, ticks)
        kernel.table_put(table, mass, stiffness, damping, ticks, value)

    # ------------------------------------------------------------------ outputs

    @property
    def geometry(self) -> TaskGeometry:
        """The lap-joint geometry."""
        return self._geometry

    @property
    def params(self) -> ContactParams:
        """The model parameters."""
        return self._params

    @property
    def time_s(self) -> float:
        """Time of the current state (s)."""
        return ticks_to_seconds(self._view_tick)

    @property
    def stud_position(self) -> Vec3:
        """Stud tip position (m)."""
        out = self._out
        if out is not None:
            return (out[10], out[11], out[12])
        v = self._kernel.W_V
        x, y, z = self._W[v : v + 3].tolist()
        return (x, y, z)

    @property
    def stud_velocity(self) -> Vec3:
        """Stud tip velocity (m/s)."""
        v = self._kernel.W_V
        x, y, z = self._W[v + 3 : v + 6].tolist()
        return (x, y, z)

    def loads(self) -> Loads:
        """Contact force, its moment about the F/T sensor origin and the inertial force
        ``m a`` at the current state (N, N m, N): the part of :meth:`snapshot` that the F/T
        sensor needs at every controller cycle, with the same values."""
        out = self._out
        if out is not None:
            return (out[1], out[2], out[3]), (out[4], out[5], out[6]), (out[7], out[8], out[9])
        f = self._forces()
        return (f[0], f[1], f[2]), (f[3], f[4], f[5]), (f[6], f[7], f[8])

    def snapshot(self) -> ContactSnapshot:
        """Forces, phase and kinematics at the current state."""
        kernel = self._kernel
        f = self._forces()
        v = kernel.W_V
        px, py, pz, vx, vy, vz = self._W[v : v + 6].tolist()
        seated = f[kernel.F_SEATED] != 0.0
        if f[kernel.F_NORMAL] <= 0.0:
            phase = ContactPhase.FREE
        elif seated:
            phase = ContactPhase.SEATED
        elif f[kernel.F_SLIPPING] != 0.0:
            phase = ContactPhase.SLIDING
        else:
            phase = ContactPhase.CONTACT
        fx, fy, fz = f[15:18]
        ox, oy, oz = f[9:12]
        return ContactSnapshot(
            time_s=ticks_to_seconds(self._view_tick),
            stud_position=(px, py, pz),
            stud_velocity=(vx, vy, vz),
            flange_position=(fx, fy, fz),
            opr_deflection=(px - fx, py - fy, pz - fz),
            contact_force=(f[0], f[1], f[2]),
            contact_moment=(f[3], f[4], f[5]),
            normal_force=f[kernel.F_NORMAL],
            friction_force=(f[12], f[13], f[14]),
            inertial_force=(f[6], f[7], f[8]),
            transmitted_force=(-ox, -oy, -oz),
            penetration_m=f[kernel.F_DEPTH],
            phase=phase,
            seated=seated,
            contacts=int(f[kernel.F_COUNT]),
        )

    def readout(self) -> ContactReadout:
        """What the cell records and shows the device every EGM cycle (stud position,
        contact force, normal force, phase, seated, contacts): the same values as
        :meth:`snapshot`'s, without building the rest of it."""
        kernel = self._kernel
        f = self._forces()
        out = self._out
        if out is not None:
            stud = (out[10], out[11], out[12])
        else:
            v = kernel.W_V
            px, py, pz = self._W[v : v + 3].tolist()
            stud = (px, py, pz)
        normal = f[kernel.F_NORMAL]
        seated = f[kernel.F_SEATED] != 0.0
        if normal <= 0.0:
            phase = _FREE
        elif seated:
            phase = _SEATED
        elif f[kernel.F_SLIPPING] != 0.0:
            phase = _SLIDING
        else:
            phase = _CONTACT
        # built as the tuple it is: the named tuple's generated __new__ is a Python call
        return tuple.__new__(
            ContactReadout,
            (stud, (f[0], f[1], f[2]), normal, phase, seated, int(f[kernel.F_COUNT])),
        )

    def _forces(self) -> list[float]:
        """The view's forces (see ``_contact_kernel.F_*``), computed once per state."""
        kernel = self._kernel
        if not self._N[kernel.I_FORCES]:
            # the per-cycle step computed them already: skip the compiled call's dispatch
            kernel.compute_forces(self._P, self._W, self._N, self._KT, self._KP)
        forces: list[float] = self._W[kernel.W_F : kernel.W_F + kernel.F_LEN].tolist()
        return forces


def compile_kernels() -> None:
    """Compile (or load from numba's on-disk cache) the contact kernels now by running a
    tiny model: a parent calls it before forking workers, which then inherit them instead
    of each compiling them."""
    model = ContactModel(TaskGeometry(), ContactParams(), (0.0, 0.0, 0.01))
    model.advance_knot_tick(12, (0.0, 0.0, 0.0))
    model.add_flange_knot_tick(24, (0.0, 0.0, -0.001))
    model.advance_to_tick(20)
    model.snapshot()


def _fast_vec3(position: Vec3) -> Vec3:
    """*position* if it is a tuple of three finite floats, else validated by :func:`_vec3`."""
    if type(position) is tuple and len(position) == 3:
        x, y, z = position
        # one finiteness check for all three (a sum with a NaN or inf is not finite)
        if type(x) is float and type(y) is float and type(z) is float and math.isfinite(x + y + z):
            return position
    return _vec3(position, "flange position")


def _kernel_params(geometry: TaskGeometry, params: ContactParams) -> npt.NDArray[np.float64]:
    """The model's parameters in the kernels' layout (``_contact_kernel.P_*``)."""
    from latsim.plant import _contact_kernel as k

    P = np.zeros(k.P_LEN)
    P[k.P_MASS] = params.distal_mass_kg
    P[k.P_COPR] = params.opr_damping_n_s_per_m
    P[k.P_WEIGHT] = params.distal_mass_kg * params.gravity_m_per_s2
    P[k.P_KT] = params.friction_stiffness_n_per_m
    P[k.P_CT] = params.friction_damping_n_s_per_m
    P[k.P_MUS] = params.friction_static
    P[k.P_MUK] = params.friction_kinetic
    P[k.P_KC : k.P_KC + 3] = params.contact_stiffness_n_per_m
    P[k.P_CC : k.P_CC + 3] = params.contact_damping_n_s_per_m
    units = (
        _unit_axis(params, axial=False),
        _unit_axis(params, axial=False),
        _unit_axis(params, axial=True),
    )
    for axis, unit in enumerate(units):
        for index, (stiffness, offset) in enumerate(unit.pieces):
            P[k.P_PIECES + axis * 10 + index * 2] = stiffness
            P[k.P_PIECES + axis * 10 + index * 2 + 1] = offset
        P[k.P_YIELD + axis] = unit.yield_m
        P[k.P_STOP + axis] = unit.stop_m
    hx, hy = 0.5 * geometry.stud_size_x_m, 0.5 * geometry.stud_size_y_m
    P[k.P_BOX : k.P_BOX + 3] = (hx, hy, geometry.stud_length_m)
    solids = geometry.solids()
    if len(solids) != k.N_SOLIDS:  # pragma: no cover - TaskGeometry.solids() returns four
        raise LatsimError(f"the contact kernels expect {k.N_SOLIDS} solids, got {len(solids)}")
    P[k.P_BROAD : k.P_BROAD + 6] = (
        min(s[0] for s in solids) - hx,
        max(s[1] for s in solids) + hx,
        min(s[2] for s in solids) - hy,
        max(s[3] for s in solids) + hy,
        min(s[4] for s in solids) - geometry.stud_length_m,
        max(s[5] for s in solids),
    )
    for box, solid in enumerate(solids):
        P[k.P_SOLIDS + 6 * box : k.P_SOLIDS + 6 * box + 6] = solid
    P[k.P_SENSOR] = geometry.sensor_above_tip_m
    P[k.P_SEAT_TOL] = geometry.seat_tolerance_m
    P[k.P_MACRO] = params.macro_step_ticks
    P[k.P_SUB] = params.substep_ticks
    return P


# --------------------------------------------------------------------------- unit branches

_Pieces = tuple[tuple[float, float], ...]
"""The unit's force law per axis as linear pieces ``F = k d + a`` indexed 0 (stiff), 1 (soft,
positive side), 2 (stop, positive side), -2 (stop, negative side), -1 (soft, negative side)."""


@dataclass(frozen=True, slots=True)
class _UnitAxis:
    pieces: _Pieces
    yield_m: float
    stop_m: float


def _unit_axis(params: ContactParams, *, axial: bool) -> _UnitAxis:
    """Force law of the unit on one axis; axially the negative (tension) side stays stiff."""
    k1, ks = params.opr_stiff_n_per_m, params.opr_stop_n_per_m
    if axial:
        fb, k2, stroke = (
            params.opr_axial_preload_n,
            params.opr_axial_soft_n_per_m,
            params.opr_axial_stroke_m,
        )
    else:
        fb, k2, stroke = (
            params.opr_lateral_preload_n,
            params.opr_lateral_soft_n_per_m,
            params.opr_lateral_stroke_m,
        )
    yield_m = fb / k1
    stop_m = yield_m + stroke
    a_soft = fb - k2 * yield_m
    a_stop = fb + k2 * stroke - ks * stop_m
    if axial:
        pieces = ((k1, 0.0), (k2, a_soft), (ks, a_stop), (k1, 0.0), (k1, 0.0))
    else:
        pieces = ((k1, 0.0), (k2, a_soft), (ks, a_stop), (ks, -a_stop), (k2, -a_soft))
    return _UnitAxis(pieces, yield_m, stop_m)


# --------------------------------------------------------------------------- validation


def _vec3(values: Sequence[float], what: str) -> Vec3:
    try:
        seq = [float(value) for value in values]
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{what} must be three floats (m), got {values!r}") from exc
    if len(seq) != 3 or not all(math.isfinite(value) for value in seq):
        raise ConfigError(f"{what} must be three finite floats (m), got {values!r}")
    return (seq[0], seq[1], seq[2])


def _positive(name: str, value: float) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0.0):
        raise ConfigError(f"{name} must be a finite number > 0, got {value!r}")


def _non_negative(name: str, value: float) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0.0):
        raise ConfigError(f"{name} must be a finite number >= 0, got {value!r}")
