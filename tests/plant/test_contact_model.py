"""Anti-collision unit, distal mass and lap-joint contact: physical sanity checks."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from latsim.errors import ConfigError, LatsimError, TimeWentBackwards
from latsim.plant import _contact_kernel
from latsim.plant.contact import (
    ContactModel,
    ContactParams,
    ContactPhase,
    ContactSnapshot,
    TaskGeometry,
    series_stiffness,
)
from latsim.plant.controller import ControllerParams, EgmControllerModel

CYCLE = 0.004
GEOMETRY = TaskGeometry()
PARAMS = ContactParams()
M, G = PARAMS.distal_mass_kg, PARAMS.gravity_m_per_s2
K_FLOOR = PARAMS.contact_stiffness_n_per_m[2]
K_SOFT = PARAMS.opr_axial_soft_n_per_m
Path = Callable[[float], tuple[float, float, float]]


def drive(
    path: Path, duration: float, params: ContactParams = PARAMS, every: int = 1
) -> tuple[ContactModel, list[ContactSnapshot]]:
    """Flange knots from *path* at every 4 ms boundary; a snapshot every *every* cycles."""
    model = ContactModel(GEOMETRY, params, path(0.0))
    snaps = []
    for j in range(1, round(duration / CYCLE) + 1):
        t = j * CYCLE
        model.add_flange_knot(t, path(t))
        model.advance_to(t)
        if j % every == 0:
            snaps.append(model.snapshot())
    return model, snaps


def press(depth: float, x: float = -0.08, y: float = 0.0, start_z: float = 0.010) -> Path:
    """Descend at 20 mm/s from *start_z* above the floor to *depth* below it, then hold."""

    def path(t: float) -> tuple[float, float, float]:
        return (x, y, max(-depth, start_z - 0.020 * t))

    return path


def static_penetration(depth: float) -> float:
    """Hand-solved floor penetration when the flange is *depth* below the floor, at rest:
    k_floor d = m g + F_b + k_soft (depth - d - F_b / k_stiff)."""
    fb, k1 = PARAMS.opr_axial_preload_n, PARAMS.opr_stiff_n_per_m
    return (M * G + fb + K_SOFT * (depth - fb / k1)) / (K_FLOOR + K_SOFT)


def test_sourced_stiffnesses_have_their_documented_values() -> None:
    kx, ky, kz = PARAMS.contact_stiffness_n_per_m
    # plant-model.md §2: 17 kN/mm bearing in series with 1.7 kN/mm bending (and 495 kN/mm).
    assert kz == pytest.approx(series_stiffness(16.65e6, 495e6, 1.6976e6), rel=1e-3)
    assert kz == pytest.approx(1.536e6, rel=1e-3)
    assert kx == pytest.approx(1.200e7, rel=1e-3)
    assert ky == pytest.approx(3.642e5, rel=1e-3)


def test_free_space_contact_force_is_exactly_zero() -> None:
    def wander(t: float) -> tuple[float, float, float]:
        return (
            -0.1 + 0.05 * math.sin(3 * t),
            0.02 * math.cos(5 * t),
            0.12 + 0.03 * math.sin(7 * t),
        )

    _, snaps = drive(wander, 2.0)
    for s in snaps:
        assert s.contact_force == (0.0, 0.0, 0.0)
        assert s.contact_moment == (0.0, 0.0, 0.0)
        assert s.normal_force == 0.0
        assert s.penetration_m == 0.0
        assert s.phase is ContactPhase.FREE
        assert s.contacts == 0


def test_at_rest_the_stud_hangs_from_the_stiff_unit() -> None:
    _, snaps = drive(lambda t: (0.0, 0.0, 0.2), 0.5)
    s = snaps[-1]
    assert s.opr_deflection[2] == pytest.approx(-M * G / PARAMS.opr_stiff_n_per_m, rel=1e-6)
    assert s.transmitted_force == pytest.approx((0.0, 0.0, -M * G), abs=1e-6)
    assert s.inertial_force == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)


def test_pressed_at_rest_the_forces_balance_as_hand_computed() -> None:
    depth = 0.003
    _, snaps = drive(press(depth), 2.0)
    s = snaps[-1]
    d = static_penetration(depth)
    assert s.penetration_m == pytest.approx(d, rel=1e-6)
    assert s.contact_force[2] == pytest.approx(K_FLOOR * d, rel=1e-6)
    # The unit carries the push; the floor carries the push and the stud's weight.
    assert s.transmitted_force[2] == pytest.approx(K_FLOOR * d - M * G, rel=1e-6)
    assert s.phase is ContactPhase.CONTACT
    # Contact below the flange: a vertical force has no moment about the sensor above it.
    assert s.contact_moment == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)


def test_free_motion_is_the_exact_damped_oscillation() -> None:
    # The flange starts moving at 2 mm/s along y: below the lateral preload the stud hangs on
    # the stiff branch, so the lag e = y - y_flange obeys m e'' + c e' + k e = 0, e'(0) = -v.
    v, k, c = 0.002, PARAMS.opr_stiff_n_per_m, PARAMS.opr_damping_n_s_per_m
    model = ContactModel(GEOMETRY, PARAMS, (0.0, 0.0, 0.2))
    model.add_flange_knot(1.0, (0.0, v, 0.2))
    omega = math.sqrt(k / M)
    zeta = c / (2.0 * math.sqrt(k * M))
    omega_d = omega * math.sqrt(1.0 - zeta**2)
    for ticks in (1, 7, 12, 50, 301, 1000):
        t = ticks / 3000.0
        model.advance_to(t)
        lag = model.stud_position[1] - v * t
        exact = -(v / omega_d) * math.exp(-zeta * omega * t) * math.sin(omega_d * t)
        assert lag == pytest.approx(exact, rel=1e-9, abs=1e-15)
        assert model.snapshot().contact_force == (0.0, 0.0, 0.0)


def test_inertial_force_is_mass_times_the_integrated_acceleration() -> None:
    model = ContactModel(GEOMETRY, PARAMS, (0.0, 0.0, 0.2))
    model.add_flange_knot(0.004, (0.0, 0.0004, 0.2))  # a 0.1 m/s kick rings the unit
    model.add_flange_knot(0.1, (0.0, 0.0004, 0.2))
    tick = 1.0 / 3000.0
    for k in (20, 45, 90):
        model.advance_to((k - 1) * tick)
        v0 = model.stud_velocity[1]
        model.advance_to(k * tick)
        s = model.snapshot()
        model.advance_to((k + 1) * tick)
        v1 = model.stud_velocity[1]
        assert s.inertial_force[1] == pytest.approx(M * (v1 - v0) / (2 * tick), rel=0.02)


def test_landing_peak_force_grows_with_approach_speed() -> None:
    depth = 0.002
    peaks = []
    for speed in (0.01, 0.05, 0.1, 0.2):

        def path(t: float, speed: float = speed) -> tuple[float, float, float]:
            return (-0.08, 0.0, max(-depth, 0.004 - speed * t))

        _, snaps = drive(path, 1.2)
        peaks.append(max(s.contact_force[2] for s in snaps))
        assert snaps[-1].contact_force[2] == pytest.approx(K_FLOOR * static_penetration(depth))
    assert peaks == sorted(peaks)
    assert peaks[-1] > 1.5 * peaks[0]
    # The 10 kg stud's momentum into the floor spring: about m g + v sqrt(k m) at landing.
    assert peaks[-1] == pytest.approx(M * G + 0.2 * math.sqrt(K_FLOOR * M), rel=0.3)


def test_sticking_holds_below_mu_s_n_and_slides_above() -> None:
    depth = 0.003
    n = K_FLOOR * static_penetration(depth)
    fb, k_lat = PARAMS.opr_lateral_preload_n, PARAMS.opr_lateral_soft_n_per_m

    def push(offset: float) -> Path:
        def path(t: float) -> tuple[float, float, float]:
            x = -0.08 + offset * min(max(t - 1.0, 0.0) / 0.5, 1.0)
            return (x, 0.0, max(-depth, 0.010 - 0.020 * t))

        return path

    small = 0.002  # unit force 15 + 20 N/mm * 2 mm = 55 N < 0.5 N = 94 N
    assert fb + k_lat * small < PARAMS.friction_static * n
    _, snaps = drive(push(small), 2.5)
    after = [s for s in snaps if s.time_s > 1.0]
    assert all(s.phase is ContactPhase.CONTACT for s in after)
    s = snaps[-1]
    assert abs(s.friction_force[0]) <= PARAMS.friction_static * s.normal_force
    # Unit force fb + k (offset - yield - pre-slide) with pre-slide = F / kt, solved for F.
    k1, kt = PARAMS.opr_stiff_n_per_m, PARAMS.friction_stiffness_n_per_m
    held = (fb + k_lat * (small - fb / k1)) / (1.0 + k_lat / kt)
    assert s.friction_force[0] == pytest.approx(-held, rel=1e-6)
    assert abs(s.stud_position[0] + 0.08) < 1e-4, "only the bristle's pre-sliding"

    large = 0.005  # 15 + 100 = 115 N > 94 N
    _, snaps = drive(push(large), 2.5)
    assert any(s.phase is ContactPhase.SLIDING for s in snaps)
    assert snaps[-1].stud_position[0] > -0.08 + 0.001


def test_sliding_friction_is_mu_k_times_the_normal_force() -> None:
    depth = 0.003

    def slide(speed: float) -> Path:
        def path(t: float) -> tuple[float, float, float]:
            return (-0.12 + speed * max(t - 0.8, 0.0), 0.0, max(-depth, 0.010 - 0.020 * t))

        return path

    mu_k = PARAMS.friction_kinetic
    # Without a static peak (mu_s = mu_k) sliding is steady at any speed.
    params = replace(PARAMS, friction_static=mu_k)
    _, snaps = drive(slide(0.02), 3.0, params)
    steady = [s for s in snaps if s.time_s > 1.5]
    assert all(s.phase is ContactPhase.SLIDING for s in steady)
    for s in steady:
        assert s.friction_force[0] == pytest.approx(-mu_k * s.normal_force, rel=1e-9)
        assert s.stud_velocity[0] == pytest.approx(0.02, rel=0.01)
    # Moment about the sensor: r x F with r from the sensor to the floor contact point.
    s = steady[-1]
    rx = s.stud_position[0] - s.flange_position[0]
    rz = 0.0 - (s.flange_position[2] + GEOMETRY.sensor_above_tip_m)
    assert s.contact_moment[1] == pytest.approx(
        rz * s.contact_force[0] - rx * s.contact_force[2], rel=1e-9
    )

    # With mu_s > mu_k: stick-slip at 20 mm/s, steady sliding above the critical speed
    # (Delta F / sqrt(k m) = 0.2 * 188 N / 447 kg/s = 84 mm/s); every slip is at mu_k N.
    _, snaps = drive(slide(0.02), 3.0)
    phases = {s.phase for s in snaps if s.time_s > 1.5}
    assert phases == {ContactPhase.CONTACT, ContactPhase.SLIDING}
    for s in snaps:
        if s.phase is ContactPhase.SLIDING:
            assert abs(s.friction_force[0]) == pytest.approx(mu_k * s.normal_force, rel=1e-9)
        if s.phase is not ContactPhase.FREE:
            assert abs(s.friction_force[0]) <= PARAMS.friction_static * s.normal_force * 1.02
    _, snaps = drive(slide(0.15), 1.4)
    late = [s for s in snaps if s.time_s > 1.25]
    assert late
    assert all(s.phase is ContactPhase.SLIDING for s in late)


def test_phases_follow_the_task_and_seating_is_detected() -> None:
    def demo(t: float) -> tuple[float, float, float]:
        if t < 1.0:
            return (-0.1, 0.0, 0.03 - 0.033 * t)
        return (min(-0.1 + 0.1 * (t - 1.0), 0.003), 0.0, -0.003)

    _, snaps = drive(demo, 2.6)
    first: dict[ContactPhase, float] = {}
    for s in snaps:
        first.setdefault(s.phase, s.time_s)
    assert list(first) == [
        ContactPhase.FREE,
        ContactPhase.CONTACT,
        ContactPhase.SLIDING,
        ContactPhase.SEATED,
    ]
    end = snaps[-1]
    assert end.seated
    assert end.phase is ContactPhase.SEATED
    assert end.contacts == 2, "on the notch floor and against the end wall"
    assert end.contact_force[0] < -50.0, "the end wall pushes back"
    assert abs(end.stud_position[0]) < 1e-3
    assert not any(s.seated for s in snaps if s.time_s < 1.5)


def test_a_stud_off_the_slot_lands_on_the_cheek_and_one_inside_reaches_the_floor() -> None:
    rim = GEOMETRY.notch_depth_m
    outside = GEOMETRY.clearance_m + 0.002
    _, snaps = drive(press(0.003 - rim, y=outside, start_z=rim + 0.01), 2.5)
    assert snaps[-1].stud_position[2] == pytest.approx(rim - static_penetration(0.003), rel=1e-3)
    assert snaps[-1].contacts == 1, "resting on the rim, not against the cheek"
    assert abs(snaps[-1].contact_force[1]) < 1e-6
    _, snaps = drive(press(0.003, y=0.5 * GEOMETRY.clearance_m, start_z=rim + 0.01), 5.0)
    assert snaps[-1].stud_position[2] == pytest.approx(-static_penetration(0.003), rel=1e-3)
    assert snaps[-1].contacts == 1, "inside the clearance: on the floor only, no cheek"


def test_the_trajectory_does_not_depend_on_when_it_is_queried() -> None:
    path = press(0.003)
    regular, _ = drive(path, 1.0)
    model = ContactModel(GEOMETRY, PARAMS, path(0.0))
    for j in range(1, 251):
        t = j * CYCLE
        model.add_flange_knot(t, path(t))
        if j % 7 == 0:
            # Queries off the controller grid (a 60 Hz sensor, odd ticks) in between.
            model.advance_to(t - 0.0014)
            model.snapshot()
            model.advance_to(t - 1.0 / 3000.0)
    model.advance_to(1.0)
    assert model.snapshot() == regular.snapshot()


def test_mode_refined_macro_steps_agree_with_tick_steps() -> None:
    fine = replace(PARAMS, macro_step_ticks=1, substep_ticks=1)

    def path(t: float) -> tuple[float, float, float]:
        return (-0.1 + 0.04 * max(t - 0.5, 0.0), 0.0, max(-0.003, 0.005 - 0.1 * t))

    _, coarse_snaps = drive(path, 1.0)
    _, fine_snaps = drive(path, 1.0, fine)
    peak_c = max(s.contact_force[2] for s in coarse_snaps)
    peak_f = max(s.contact_force[2] for s in fine_snaps)
    assert peak_c == pytest.approx(peak_f, rel=0.03)
    for a, b in zip(coarse_snaps, fine_snaps, strict=True):
        assert a.stud_position == pytest.approx(b.stud_position, abs=2e-4)


@settings(max_examples=25, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.floats(min_value=-0.004, max_value=0.004),
            st.floats(min_value=-0.002, max_value=0.002),
            st.floats(min_value=-0.004, max_value=0.004),
        ),
        min_size=10,
        max_size=80,
    ),
    st.floats(min_value=-0.15, max_value=0.05),
    st.floats(min_value=-0.004, max_value=0.004),
)
def test_bounded_random_flange_trajectories_never_produce_nan(
    steps: list[tuple[float, float, float]], x0: float, y0: float
) -> None:
    position = (x0, y0, 0.01)
    model = ContactModel(GEOMETRY, PARAMS, position)
    for j, (dx, dy, dz) in enumerate(steps, start=1):
        x, y, z = position
        position = (
            min(max(x + dx, -0.2), 0.1),
            min(max(y + dy, -0.01), 0.01),
            min(max(z + dz, -0.03), 0.06),
        )
        model.add_flange_knot(j * CYCLE, position)
        model.advance_to(j * CYCLE - 0.0015)
        model.advance_to(j * CYCLE)
        s = model.snapshot()
        values = (
            *s.stud_position,
            *s.stud_velocity,
            *s.contact_force,
            *s.contact_moment,
            *s.inertial_force,
            *s.transmitted_force,
            s.penetration_m,
        )
        assert all(math.isfinite(v) for v in values)
        assert s.normal_force >= 0.0
        assert s.penetration_m >= 0.0


def test_misuse_is_rejected_with_clear_errors() -> None:
    model = ContactModel(GEOMETRY, PARAMS, (0.0, 0.0, 0.1))
    model.add_flange_knot(0.004, (0.0, 0.0, 0.1))
    with pytest.raises(LatsimError, match=r"known only up to 0\.004"):
        model.advance_to(0.008)
    model.advance_to(0.004)
    with pytest.raises(TimeWentBackwards, match="asked to advance"):
        model.advance_to(0.002)
    with pytest.raises(TimeWentBackwards, match="increasing time"):
        model.add_flange_knot(0.004, (0.0, 0.0, 0.1))
    with pytest.raises(ConfigError, match="whole number of 1/3000 s ticks"):
        model.add_flange_knot(0.0041, (0.0, 0.0, 0.1))
    with pytest.raises(ConfigError, match="three finite floats"):
        model.add_flange_knot(0.008, (0.0, math.inf, 0.1))
    with pytest.raises(ConfigError, match="friction_kinetic <= friction_static"):
        replace(PARAMS, friction_kinetic=0.6)
    with pytest.raises(ConfigError, match="divide macro_step_ticks"):
        replace(PARAMS, substep_ticks=5)
    with pytest.raises(ConfigError, match="slot_width_m"):
        replace(GEOMETRY, slot_width_m=0.09)


def demo_setpoint(t: float) -> tuple[float, float, float]:
    """A 15 s demonstration-like path: descend 4 s, slide 8 s onto the seat, hold."""
    if t < 4.0:
        return (-0.10, 0.0, 0.08 - 0.084 * t / 4.0)
    if t < 12.0:
        return (-0.10 + 0.104 * (t - 4.0) / 8.0, 0.0, -0.004)
    return (0.004, 0.0, -0.004)


def test_a_15_s_episode_of_controller_and_contact_seats_the_stud() -> None:
    """(Its cost is measured in benchmarks/bench_plant.py: tests assert no time budget.)"""
    ctl = EgmControllerModel(ControllerParams.paper(), demo_setpoint(0.0))
    model = ContactModel(GEOMETRY, PARAMS, demo_setpoint(0.0))
    for j in range(round(15.0 / CYCLE)):
        if j % 3 == 0:
            ctl.set_reference(demo_setpoint(ctl.time_s))
        ctl.step_cycle()
        model.add_flange_knot(ctl.time_s, ctl.position)
        model.advance_to(ctl.time_s)
    assert model.snapshot().seated


def test_forces_are_computed_once_per_state(monkeypatch: pytest.MonkeyPatch) -> None:
    """Issue 14: loads() every cycle and snapshot() of the same state share one computation
    (with the same values), and the tick path matches the seconds path."""
    calls = []
    original = _contact_kernel.compute_forces

    def counted(P: object, W: object, N: Any, KT: object, KP: object) -> None:
        if not N[_contact_kernel.I_FORCES]:  # the kernel computes only then
            calls.append(N[_contact_kernel.I_VIEW])
        original(P, W, N, KT, KP)

    monkeypatch.setattr(_contact_kernel, "compute_forces", counted)
    by_ticks = ContactModel(GEOMETRY, PARAMS, (0.0, 0.0, 0.004))
    by_seconds = ContactModel(GEOMETRY, PARAMS, (0.0, 0.0, 0.004))
    for cycle in range(1, 40):
        position = (0.0, 0.0, 0.004 - 0.0001 * cycle)
        by_ticks.add_flange_knot_tick(12 * cycle, position)
        by_ticks.advance_to_tick(12 * cycle)
        by_seconds.add_flange_knot(cycle * CYCLE, position)
        by_seconds.advance_to(cycle * CYCLE)
        force, moment, inertial = by_ticks.loads()
        snap = by_ticks.snapshot()
        assert (snap.contact_force, snap.contact_moment, snap.inertial_force) == (
            force,
            moment,
            inertial,
        )
        assert by_seconds.snapshot() == snap
    # one computation per state of each model, however often it is read
    assert len(calls) == 2 * 39
    with pytest.raises(TimeWentBackwards):
        by_ticks.add_flange_knot_tick(12 * 39, (0.0, 0.0, 0.0))


@settings(max_examples=25, deadline=None)
@given(
    st.floats(-0.12, -0.04),
    st.floats(-0.01, 0.01),
    st.floats(0.0, 0.004),
    st.sampled_from([1, 2, 5]),
    st.booleans(),
)
def test_the_readout_is_the_snapshots_part(
    x: float, y: float, depth: float, every: int, per_cycle_path: bool
) -> None:
    # advanced by the plant's per-cycle call (forces computed by the step) or by the general
    # path (forces computed when asked), read at cycle boundaries and between them
    path = press(depth, x=x, y=y)
    model = ContactModel(GEOMETRY, PARAMS, path(0.0))

    def check() -> str:
        readout, snap = model.readout(), model.snapshot()
        assert readout == (
            snap.stud_position,
            snap.contact_force,
            snap.normal_force,
            snap.phase.value,
            snap.seated,
            snap.contacts,
        )
        return readout.phase

    phases = {check()}
    for j in range(1, 160):
        tick = j * 12
        if per_cycle_path:
            model.advance_knot_tick(tick, path(j * CYCLE))
        else:
            model.add_flange_knot_tick(tick, path(j * CYCLE))
            model.advance_to_tick(tick - 12 + (j % 12))
            if j % every == 0:
                phases.add(check())
            model.advance_to_tick(tick)
        if j % every == 0:
            phases.add(check())
    assert phases <= {"free", "contact", "sliding", "seated"}
