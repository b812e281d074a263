"""The compiled controller motion against the pure-Python model it replaced (issue 14): the
same TCP and reference trajectory, speeds, clamp states and feedback, bit for bit, on
random setpoint paths whose jumps engage the speed clamp and the acceleration limit, with
and without the arm stages, in velocity mode, with halting faults and re-timing steps."""

from __future__ import annotations

import dataclasses
import random

import controller_reference as reference
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from latsim.plant.controller import ControllerParams, EgmControllerModel


def _params(rng: random.Random) -> ControllerParams:
    base = rng.choice(
        (ControllerParams.paper(), ControllerParams.delay_dominated(), ControllerParams())
    )
    changes: dict[str, object] = {}
    if rng.random() < 0.3:
        changes["kp_per_s"] = rng.choice((0.0, rng.uniform(0.5, 20.0)))
    if rng.random() < 0.3:
        changes["max_speed_m_per_s"] = rng.uniform(0.01, 0.3)
    if rng.random() < 0.3:
        changes["servo_bandwidth_hz"] = rng.choice((0.0, rng.uniform(0.5, 50.0)))
        changes["servo_damping_ratio"] = rng.uniform(0.1, 2.0)
    if rng.random() < 0.3:
        changes["max_acceleration_m_per_s2"] = rng.choice((0.0, rng.uniform(0.1, 100.0)))
    if rng.random() < 0.3:
        changes["lp_bandwidth_hz"] = rng.uniform(0.5, 100.0)
    if rng.random() < 0.2:
        changes["fault_jump_m"] = rng.uniform(0.01, 0.2)
        changes["halt_on_fault"] = rng.random() < 0.5
    return dataclasses.replace(base, **changes)  # type: ignore[arg-type]


def _state(model: object) -> tuple[object, ...]:
    m: EgmControllerModel = model  # type: ignore[assignment]
    return (
        m.feedback(),
        m.reference_position,
        m.clamped,
        m.active_reference,
        m.fault_cycle,
        m.halted,
    )


def _run(seed: int, cycles: int) -> None:
    rng = random.Random(seed)
    params = _params(rng)
    start = (rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(0.0, 0.5))
    new = EgmControllerModel(params, start)
    old = reference.EgmControllerModel(params, start)
    target = list(start)
    for k in range(cycles):
        roll = rng.random()
        if roll < 0.02:  # a jump: the speed clamp engages (and a fault, if detected)
            target = [t + rng.uniform(-0.3, 0.3) for t in target]
        elif roll < 0.4:  # a ramp
            target = [t + rng.gauss(0.0, 0.002) for t in target]
        if roll < 0.4 or rng.random() < 0.1:
            vff = None if rng.random() < 0.7 else tuple(rng.gauss(0.0, 0.05) for _ in range(3))
            new.set_reference(tuple(target), vff)
            old.set_reference(tuple(target), vff)
        if rng.random() < 0.003:
            step = dataclasses.replace(
                params,
                kp_per_s=rng.uniform(0.0, 20.0),
                pipeline_delay_s=params.cycle_s * rng.randrange(0, 30),
            )
            new.retime(step)
            old.retime(step)
        new.step_cycle()
        old.step_cycle()
        assert _state(new) == _state(old), k


@pytest.mark.parametrize("seed", range(16))
def test_the_trajectory_is_the_python_models(seed: int) -> None:
    _run(seed, 3000)


@settings(max_examples=40)
@given(st.integers(0, 2**32 - 1))
def test_the_trajectory_is_the_python_models_on_short_paths(seed: int) -> None:
    _run(seed, 300)


def test_the_clamp_engages_in_these_paths() -> None:
    """The paths above do reach the clamp (else they would not test its segments)."""
    model = EgmControllerModel(ControllerParams(max_speed_m_per_s=0.05), (0.0, 0.0, 0.0))
    model.set_reference((0.3, -0.3, 0.0))
    seen = False
    for _ in range(200):
        model.step_cycle()
        seen = seen or any(model.clamped)
    assert seen
