"""The cell's per-cycle path: a device's setpoint is checked before the controller trusts it,
and the feedback rows hold the contact readout's values (the snapshot's)."""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt
import pytest

from latsim.errors import ConfigError
from latsim.sim.cell import FEEDBACK_COLUMNS, Cell
from latsim.sim.devices import CellPort, RobotView
from latsim.sim.scenario import Scenario


class FixedDevice:
    """Sends one fixed setpoint every cycle (whatever its dtype or values)."""

    def __init__(self, setpoint: npt.NDArray[np.generic], cycles: int = 20) -> None:
        self.setpoint = setpoint
        self.cycles = cycles
        self.sent = 0

    def attach(self, port: CellPort) -> None:
        self.port = port

    def on_cycle(self, now: float, view: RobotView) -> Any:  # any dtype, as a device may
        self.sent += 1
        return self.setpoint

    @property
    def finished(self) -> bool:
        return self.sent >= self.cycles


def start(smoke: Scenario) -> npt.NDArray[np.float64]:
    return np.array(smoke.setup.start_tcp_m, dtype=np.float64)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_a_device_setpoint_that_is_not_finite_is_refused(smoke: Scenario, bad: float) -> None:
    setpoint = start(smoke)
    setpoint[1] = bad
    cell = Cell(smoke, 0, FixedDevice(setpoint), render_camera=False)
    with pytest.raises(ConfigError, match="setpoint position must be three finite floats"):
        cell.run()


def test_a_device_setpoint_of_the_wrong_shape_is_refused(smoke: Scenario) -> None:
    cell = Cell(smoke, 0, FixedDevice(np.zeros(4)), render_camera=False)
    with pytest.raises(ConfigError, match="setpoint position must be three"):
        cell.run()


def test_an_integer_setpoint_moves_the_robot_as_the_same_floats_do(smoke: Scenario) -> None:
    # ints take the checked path (converted to floats), floats the trusted one: same motion
    target = np.round(start(smoke) * 1000.0) / 1000.0 + np.array([0.0, 0.0, 1.0])
    runs = []
    for setpoint in (target, target.astype(np.int64) + 0.0, target.astype(np.int64)):
        cell = Cell(smoke, 0, FixedDevice(setpoint, cycles=40), render_camera=False)
        cell.run()
        runs.append(cell.trace.frame("feedback"))
    assert runs[1].equals(runs[2])


def test_feedback_rows_hold_the_snapshot_values(smoke: Scenario) -> None:
    device = FixedDevice(start(smoke) + np.array([0.0, 0.0, -0.05]), cycles=60)
    cell = Cell(smoke, 0, device, render_camera=False)
    cell.run()
    plant = cell.plant
    snap = plant.snapshot
    row = cell.trace.frame("feedback").iloc[-1]
    expected = (
        *plant.position,
        *snap.stud_position,
        *snap.contact_force,
        snap.normal_force,
        snap.phase.value,
        snap.seated,
    )
    assert tuple(row[list(FEEDBACK_COLUMNS)]) == expected
