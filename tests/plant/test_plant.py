"""The composed plant without SimPy: stepping, F/T reads, the gravity wrench, frames."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from latsim.errors import ConfigError
from latsim.geometry import gravity_wrench_in_sensor
from latsim.plant import EgmControllerModel, Plant, PlantParams, _cycle_kernel
from latsim.plant.contact import ContactModel
from latsim.plant.ft_sensor import FTSample, FTSensorModel
from latsim.plant.plant import TOOL_ROTATION
from latsim.plant.safety import ProtectiveStop, ProtectiveStopMonitor, ProtectiveStopParams
from latsim.sim.cell import plant_params
from latsim.sim.scenario import load

PAPER = plant_params(load(Path(__file__).resolve().parents[2] / "scenarios" / "paper.toml"))
PARAMS = replace(PAPER, safety=ProtectiveStopParams(enabled=False))
"""The paper's plant without its protective stop: the setpoint path below presses 20 mm into
the floor, past the unit's 10 mm stroke, which would stop the robot."""


FORMER = plant_params(
    load(Path(__file__).resolve().parents[2] / "scenarios" / "paper-delay-dominated.toml")
)
"""The former delay-dominated plant without arm stages: its fast P loop presses the setpoint
path's 20 mm into the floor before the slide loads the F/T's Ty (the default arm's slower
loop trips Ty first)."""


def make_plant(params: PlantParams = PARAMS, seed: int = 0) -> Plant:
    ft, camera = np.random.default_rng(seed).spawn(2)
    return Plant(params, ft_rng=ft, camera_rng=camera)


def setpoint(k: int) -> list[float]:
    """A setpoint path that descends, lands on the notch floor and slides (cycle k)."""
    x0, y0, z0 = PARAMS.start_tcp_m
    s = min(k / 400, 1.0)
    return [x0 + 0.12 * s, y0, z0 - 0.27 * min(2 * s, 1.0)]


def test_a_protective_stop_freezes_stepped_and_lazy_plants_at_the_same_cycle() -> None:
    stepped, lazy = make_plant(FORMER), make_plant(FORMER)
    cycles_per_sample = stepped.sample_ticks // stepped.cycle_ticks
    for k in range(700):
        for plant in (stepped, lazy):
            plant.set_setpoint(setpoint(k))
        for _ in range(cycles_per_sample):
            stepped.step_cycle()
        lazy.advance_to_tick((k + 1) * lazy.sample_ticks)
    assert stepped.stop is not None
    assert stepped.stop == lazy.stop
    assert stepped.stop.cause == "opr-z"  # pressed straight down past the axial stroke
    assert stepped.time_s == lazy.time_s == stepped.stop.t_s < 700 * 0.012
    assert stepped.stop.value >= stepped.stop.limit
    position = stepped.position
    stepped.step_cycle()  # the robot stands still
    assert stepped.position == position
    assert stepped.time_s == stepped.stop.t_s


def test_stepping_once_per_controller_cycle_equals_advancing_lazily() -> None:
    # A virtual controller steps every 4 ms cycle; the SimPy cell advances only to the
    # instants it needs. The physics, the F/T samples and the snapshots must not differ.
    stepped, lazy = make_plant(), make_plant()
    cycles_per_sample = stepped.sample_ticks // stepped.cycle_ticks
    samples = 700
    seen_stepped, seen_lazy = [], []
    for k in range(samples):
        for plant in (stepped, lazy):
            plant.set_setpoint(setpoint(k))
        for _ in range(cycles_per_sample):
            stepped.step_cycle()
        lazy.advance_to_tick((k + 1) * lazy.sample_ticks)
        for plant, seen in ((stepped, seen_stepped), (lazy, seen_lazy)):
            snap = plant.snapshot
            seen.append((plant.tick, plant.position, snap.contact_force, snap.phase, snap.seated))
    assert seen_stepped == seen_lazy
    assert stepped.time_s == pytest.approx(samples * 0.012)
    assert stepped.feedback().position == stepped.position
    assert max(abs(f[2][2]) for f in seen_stepped) > 20.0  # it did land
    end = stepped.time_s
    ft_stepped = stepped.read_ft(end, -np.inf)
    ft_lazy = lazy.read_ft(end, -np.inf)
    assert [(s.t_capture, s.wrench) for s in ft_stepped] == [
        (s.t_capture, s.wrench) for s in ft_lazy
    ]
    assert len(ft_stepped) == pytest.approx(60 * end, abs=2)


def test_read_ft_advances_to_the_time_asked_and_no_further() -> None:
    plant = make_plant()
    plant.set_setpoint(setpoint(200))
    first = plant.read_ft(0.11, -np.inf)
    assert plant.time_s == pytest.approx(0.108, abs=1e-12)  # the 27 cycles done by 0.11 s
    # the 60 Hz samples up to 0.108 s; the one at 0.1167 s needs cycles not yet run
    assert [s.t_capture for s in first] == pytest.approx([k / 60 for k in range(7)])
    assert plant.read_ft(0.109, first[-1].t_capture) == []
    assert plant.time_s == pytest.approx(0.108, abs=1e-12)
    later = plant.read_ft(0.2, first[-1].t_capture)
    assert later[0].t_capture > first[-1].t_capture
    assert plant.time_s <= 0.2 + 1e-12


@settings(max_examples=25, deadline=None)
@given(st.tuples(*[st.floats(-0.5, 0.5) for _ in range(3)]))
def test_the_constant_gravity_wrench_is_the_papers_compensation_at_any_position(
    tcp: tuple[float, float, float],
) -> None:
    # The tool never rotates, so the plant subtracts one precomputed wrench; it must equal
    # the paper's adjoint-based compensation at every TCP position.
    plant = make_plant()
    ft = PARAMS.ft
    expected = gravity_wrench_in_sensor(
        ft.payload_mass_kg, ft.payload_com_m, plant.sensor_pose(np.array(tcp))
    )
    np.testing.assert_allclose(plant.gravity_in_sensor, expected, rtol=0, atol=1e-9)
    assert abs(plant.gravity_in_sensor[2]) > 1.0  # the payload weighs something


def test_a_shot_renders_later_from_where_it_was_filmed() -> None:
    plant, twin = make_plant(seed=3), make_plant(seed=3)
    shot = plant.shoot(50)
    assert shot.t_s == 50 / 3000
    assert plant.tick == 48  # the state of the last controller cycle before the frame
    np.testing.assert_array_equal(shot.T_wc[:3, 3], np.add(PARAMS.start_tcp_m, (-0.1, 0, 0.3)))
    image = plant.render(shot)
    assert image.shape == (240, 320, 3)
    np.testing.assert_array_equal(image, twin.render(twin.shoot(50)))
    assert not np.array_equal(image, plant.render(shot))  # each render draws new noise


def test_periods_off_the_tick_grid_are_rejected_with_their_key() -> None:
    camera = replace(PARAMS.camera, frame_rate_hz=70.0)
    with pytest.raises(ConfigError, match=r"camera\.frame_rate_hz"):
        make_plant(replace(PARAMS, camera=camera))


def test_the_trusted_setpoint_path_drives_the_plant_as_the_checked_one() -> None:
    """Plant.set_setpoint_trusted (and the controller's set_reference_trusted) for a caller
    that validated its tuples: the same trajectory, loads and F/T stream, bit for bit."""
    checked, trusted = make_plant(), make_plant()
    for k in range(900):
        if k % 3 == 0:
            x, y, z = setpoint(k)
            checked.set_setpoint([x, y, z])
            trusted.set_setpoint_trusted((x, y, z))
        checked.step_cycle()
        trusted.step_cycle()
        assert trusted.feedback() == checked.feedback()
    assert trusted.snapshot == checked.snapshot
    assert trusted.read_ft(3.6, -np.inf) == checked.read_ft(3.6, -np.inf)


def test_the_tool_rows_the_ft_model_reads_are_the_tool_rotation() -> None:
    from latsim.plant.plant import _TOOL_ROWS, TOOL_ROTATION

    assert [list(row) for row in _TOOL_ROWS] == TOOL_ROTATION.tolist()


@settings(max_examples=300)
@given(
    st.lists(
        st.one_of(
            st.floats(-2000.0, 2000.0),
            st.sampled_from([330.0, -330.0, 990.0, 30.0, -30.0, 29.9, float("nan")]),
        ),
        min_size=6,
        max_size=6,
    )
)
def test_the_stops_ft_check_trips_on_the_first_axis_at_its_limit(load_: list[float]) -> None:
    """The monitor's F/T test: the first axis at or over its limit trips, a NaN never
    trips."""
    from latsim.plant.safety import FT_AXES

    monitor = make_plant(PAPER).safety
    limits = [monitor.thresholds[f"ft-{axis}"] for axis in FT_AXES]
    expected = next(
        (
            (f"ft-{axis}", value, limit)
            for axis, value, limit in zip(FT_AXES, load_, limits, strict=True)
            if abs(value) >= limit
        ),
        None,
    )
    stop = monitor.check(1.0, (0.0, 0.0, 0.0), load_)
    got = None if stop is None else (stop.cause, stop.value, stop.limit)
    assert got == expected


def test_filming_a_frame_gives_the_shot_that_shoot_takes() -> None:
    plant, twin = make_plant(seed=3), make_plant(seed=3)
    for k in range(0, 600, 7):
        for p in (plant, twin):
            p.set_setpoint(setpoint(k))
        tick = (k + 1) * plant.frame_ticks
        tcp, stud = plant.film(tick)
        assert (tcp, stud) == (plant.position, plant.snapshot.stud_position)
        shot, expected = plant.shot(tick, tcp, stud), twin.shoot(tick)
        assert shot.t_s == expected.t_s
        np.testing.assert_array_equal(shot.T_wc, expected.T_wc)
        np.testing.assert_array_equal(shot.stud_position, expected.stud_position)


def test_the_readout_is_the_snapshots_part_at_every_state() -> None:
    # along a path that lands, presses and slides: every phase the readout names
    plant = make_plant()
    phases = set()
    for k in range(700):
        plant.set_setpoint(setpoint(k))
        plant.advance_to_tick((k + 1) * plant.sample_ticks)
        readout, snap = plant.readout, plant.contact.snapshot()
        assert readout == (
            snap.stud_position,
            snap.contact_force,
            snap.normal_force,
            snap.phase.value,
            snap.seated,
            snap.contacts,
        )
        assert type(readout.phase) is str
        assert type(readout.seated) is bool
        assert plant.readout is readout  # once per state
        phases.add(readout.phase)
    assert {"free", "contact", "sliding"} <= phases


def test_a_second_plant_of_the_same_controller_reuses_the_servo_transition(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import scipy.linalg

    first = make_plant()
    monkeypatch.setattr(scipy.linalg, "expm", lambda *_: pytest.fail("expm computed again"))
    second = make_plant()
    np.testing.assert_array_equal(first.controller._C, second.controller._C)


@pytest.mark.parametrize("halt", [False, True])
def test_the_per_cycle_kernel_is_the_controller_then_the_contact_model(halt: bool) -> None:
    # the plant's one compiled call per cycle against the two models stepped in turn, with a
    # halt on a setpoint jump (no motion, the contact still runs) and well past the knot
    # arrays' first 256 entries
    controller = replace(PARAMS.controller, fault_jump_m=0.05, halt_on_fault=True)
    params = replace(PARAMS, controller=controller) if halt else PARAMS
    plant = make_plant(params)
    ctl = EgmControllerModel(params.controller, params.start_tcp_m)
    contact = ContactModel(params.task, params.contact, params.start_tcp_m)
    for k in range(1500):
        target = setpoint(k) if k != 300 else [0.0, 0.0, 0.5]
        if k % 3 == 0:
            plant.set_setpoint(target)
            ctl.set_reference(target)
        plant.step_cycle()
        ctl.step_cycle()
        loads = contact.advance_knot_tick(plant.tick, ctl.position)
        assert plant.position == ctl.position
        assert plant.contact.loads() == loads[0]
        assert plant.contact.stud_position == loads[1]
    assert ctl.fault is halt


def test_a_controller_position_that_is_not_finite_is_refused_by_the_contact_model() -> None:
    plant = make_plant()
    plant.step_cycle()
    C, at = plant.controller.motion_state
    C[at + 1] = np.nan  # a broken motion state: the contact model must not take it
    with pytest.raises(ConfigError, match="three finite floats"):
        plant.step_cycle()


def _reference_run(
    params: PlantParams, cycles: int, seed: int = 0
) -> tuple[list[list[float]], list[FTSample], ProtectiveStop | None, int]:
    """The plant's cycle as the Python models stepped in turn: controller, contact, the F/T
    sensor's checked update and the protective stop's monitor (the oracle of the compiled
    per-cycle call). Returns the loads, the F/T samples, the stop and the cycles run."""
    ft_rng, _ = np.random.default_rng(seed).spawn(2)
    ctl = EgmControllerModel(params.controller, params.start_tcp_m)
    contact = ContactModel(params.task, params.contact, params.start_tcp_m)
    ft = FTSensorModel(params.ft, ft_rng)
    unit = params.contact
    monitor = ProtectiveStopMonitor(
        params.safety,
        axial_yield_m=unit.opr_axial_preload_n / unit.opr_stiff_n_per_m,
        axial_stroke_m=unit.opr_axial_stroke_m,
        lateral_yield_m=unit.opr_lateral_preload_n / unit.opr_stiff_n_per_m,
        lateral_stroke_m=unit.opr_lateral_stroke_m,
        ft_range=params.ft.range_limit,
    )
    cycle_ticks = round(params.controller.cycle_s * 3000)
    loads, stop, k = [], None, 0
    for k in range(cycles):
        if k % 3 == 0:
            ctl.set_reference(setpoint(k // 3))
        ctl.step_cycle()
        (force, moment, inertial), stud = contact.advance_knot_tick(
            (k + 1) * cycle_ticks, ctl.position
        )
        wrench = np.array([*force, *moment]) * [1, -1, -1, 1, -1, -1]
        accel = np.array(inertial) / unit.distal_mass_kg
        load = ft.update(ctl.time_s, wrench, TOOL_ROTATION, accel)
        loads.append(load)
        deflection = tuple(s - p for s, p in zip(stud, ctl.position, strict=True))
        stop = monitor.check(ctl.time_s, deflection, load)  # type: ignore[arg-type]
        if stop is not None:
            break
    return loads, ft.samples_after(-math.inf), stop, k + 1


@pytest.mark.parametrize(
    ("params", "cause"),
    [
        (PARAMS, None),
        (FORMER, "opr-z"),
        (replace(FORMER, safety=ProtectiveStopParams(ft_overload_fraction=0.5)), "ft-ty"),
        (replace(PAPER, safety=ProtectiveStopParams(opr_trip_fraction=0.3)), "opr-z"),
    ],
    ids=["no-stop", "opr-stop", "ft-stop", "opr-stop-early"],
)
def test_the_per_cycle_call_loads_the_ft_sensor_and_stops_as_the_python_models(
    params: PlantParams, cause: str | None
) -> None:
    # the compiled per-cycle call computes the F/T's noise-free load and runs the stop's
    # comparisons: every F/T sample and the stop (its cycle, cause and values) must be what
    # the Python models compute, stepped in turn
    cycles = 3000
    loads, samples, stop, ran = _reference_run(params, cycles)
    plant = make_plant(params)
    for k in range(cycles):
        if k % 3 == 0:
            plant.set_setpoint(setpoint(k // 3))
        plant.step_cycle()
        if plant.stop is not None:
            break
    assert plant.stop == stop
    assert plant.controller.cycle == ran
    assert plant.ft.samples_after(-math.inf) == samples
    assert list(plant.ft._knot_w[-6:]) == loads[-1]
    assert (stop and stop.cause) == cause


def test_the_plants_entry_point_is_the_dispatchers_compiled_cycle() -> None:
    # the plant calls the compiled cycle's entry point, skipping the dispatcher: it must be
    # the overload the dispatcher picks for the plant's arguments, and give its results
    plant = make_plant()
    plant.set_setpoint(setpoint(0))
    plant.step_cycle()
    C, at = plant.controller.motion_state
    P, W, N, table, KT, KP = plant.contact.kernel_state
    S = plant._kernel_constants
    args = (C, True, 0.01, 0.0, 0.2, 0.0, 0.0, 0.0, at, P, W, N, table, KT, KP, 0, S)
    sig = tuple(numba.typeof(a) for a in args)
    assert plant._run is _cycle_kernel.cycle.overloads[sig].entry_point
    saved = [a.copy() for a in (C, P, W, N, table, KT, KP)]
    tick = plant.tick + plant.cycle_ticks
    via_dispatcher = _cycle_kernel.cycle(*args[:15], tick, S)
    for a, b in zip((C, P, W, N, table, KT, KP), saved, strict=True):
        a[...] = b
    assert plant._run(*args[:15], tick, S) == via_dispatcher


def test_the_ft_knots_are_stamped_with_the_controllers_cycle_times_across_drift() -> None:
    # the plant computes each cycle's time inline from the controller's time base; across
    # a gain and a delay step (retimes) it must stay time_of_cycle, bit for bit
    from latsim.plant import ControllerStep

    steps = (
        ControllerStep(at_s=0.2, pipeline_delay_s=0.032),
        ControllerStep(at_s=0.5, kp_per_s=9.0),
    )
    plant = make_plant(replace(PARAMS, controller_drift=steps))
    for k in range(100):
        plant.set_setpoint(setpoint(k))
        plant.advance_to_tick((k + 1) * plant.sample_ticks)
        first = plant.controller.cycle - len(plant.ft._knot_t) + 1
        expected = [plant.controller.time_of_cycle(c) for c in range(first, first + 3)]
        assert list(plant.ft._knot_t[:3]) == expected[: len(plant.ft._knot_t[:3])]
        assert plant.ft._knot_t[-1] == plant.controller.time_s
    assert plant.controller.params.kp_per_s == 9.0
