"""The simulated sensors as the runtime's measurement source: what is received by when."""

from __future__ import annotations

import numpy as np
import pytest

from latsim.errors import ConfigError
from latsim.plant import TOOL_QUATERNION, Plant
from latsim.sensing import LazyFrame, StreamBuffer
from latsim.sim.cell import plant_params
from latsim.sim.scenario import Scenario
from latsim.sim.sensors import SimulatedSensors


def make(smoke: Scenario, *, camera: bool = True) -> tuple[Plant, SimulatedSensors]:
    ft, cam = np.random.default_rng(0).spawn(2)
    plant = Plant(plant_params(smoke), ft_rng=ft, camera_rng=cam)
    return plant, SimulatedSensors(plant, 0.008, 0.004, 0.082, camera=camera)


def test_poses_arrive_after_their_latency_with_the_tool_orientation(smoke: Scenario) -> None:
    _, sensors = make(smoke)
    times = [k * 36 / 3000 for k in range(10)]  # EGM cycles on the tick grid
    for k, t in enumerate(times):
        sensors.capture_pose(t, (0.001 * k, 0.0, 0.25))
    pose = StreamBuffer("pose", 7)
    sensors.receive(0.0199, {"pose": pose})
    assert pose.times.tolist() == [0.0]
    assert pose.receive_times.tolist() == [0.008]
    assert pose.values[0].tolist() == [0.0, 0.0, 0.25, *TOOL_QUATERNION]
    # cycle 8 (0.096 s) is received at 0.096 + 0.008 = 0.10400000000000001 > 0.104 = 312
    # ticks: within float error of now, it counts as received
    assert times[8] + 0.008 > 312 / 3000
    sensors.receive(312 / 3000, {"pose": pose})
    assert pose.times.tolist() == times[:9]
    sensors.receive(1.0, {"pose": pose})
    assert len(pose) == 10  # each delivered once


def test_wrenches_are_read_up_to_now_compensated_and_delayed(smoke: Scenario) -> None:
    plant, sensors = make(smoke)
    wrench = StreamBuffer("wrench", 6)
    sensors.receive(0.1, {"wrench": wrench})
    assert plant.time_s == pytest.approx(0.1)  # read up to now, never past it
    # samples at k/60 captured by 0.1 s and received 4 ms later
    assert wrench.times.tolist() == pytest.approx([k / 60 for k in range(6)])
    raw = plant.ft.samples_after(-np.inf)
    np.testing.assert_array_equal(
        wrench.values, np.array([s.wrench for s in raw[:6]]) - plant.gravity_in_sensor
    )
    sensors.receive(0.1 + 0.004, {"wrench": wrench})  # the sample at 0.1 s is in now
    assert len(wrench) == 7


def test_frames_are_lazy_clamped_to_those_filmed_and_rendered_when_used(
    smoke: Scenario,
) -> None:
    plant, sensors = make(smoke)
    for j in range(4):
        sensors.capture_frame(j * plant.frame_ticks)
    frames = StreamBuffer("image")
    assert sensors.latest_frame_index(0.081) is None
    sensors.receive(0.082 + 1.5 / 60, {"image": frames})
    assert frames.times.tolist() == pytest.approx([0.0, 1 / 60])
    sensors.receive(1.0, {"image": frames})  # later frames were never filmed
    assert len(frames) == 4
    latest = frames.latest()
    assert isinstance(latest, LazyFrame)
    assert sensors.rendered_frames == []
    assert latest.value.shape == (240, 320, 3)
    assert sensors.rendered_frames == [3]
    with pytest.raises(ConfigError, match=r"streams \['pose', 'wrench'\], not 'image'"):
        make(smoke, camera=False)[1].receive(1.0, {"image": StreamBuffer("image")})


def test_frames_filmed_as_tuples_are_the_shots_the_plant_takes(smoke: Scenario) -> None:
    # the sensors keep each frame's TCP and stud as tuples and build its CameraShot only when
    # rendered: the same shot, bit for bit, as Plant.shoot at the frame's instant
    plant, sensors = make(smoke)
    twin, _ = make(smoke)
    target = [float(v) for v in np.add(smoke.setup.start_tcp_m, (0.01, -0.02, -0.03))]
    plant.set_setpoint(target)
    twin.set_setpoint(target)
    shots = []
    for j in range(12):
        sensors.capture_frame(j * plant.frame_ticks)
        shots.append(twin.shoot(j * twin.frame_ticks))
    assert sensors.frame_times == [shot.t_s for shot in shots]
    assert sensors.frame_ticks == [j * plant.frame_ticks for j in range(12)]
    assert len(sensors.shots) == 12
    for j, expected in enumerate(shots):
        for got in (sensors.shot(j), sensors.shots[j]):
            assert got.t_s == expected.t_s
            np.testing.assert_array_equal(got.T_wc, expected.T_wc)
            np.testing.assert_array_equal(got.stud_position, expected.stud_position)
    assert not np.array_equal(shots[0].T_wc, shots[-1].T_wc)  # the camera moved
