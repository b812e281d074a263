"""The physical cell, without SimPy, sockets or wall time.

- :mod:`~latsim.plant.controller`: the EGM position-guidance controller model (4 ms cycles);
- :mod:`~latsim.plant.contact`: the anti-collision unit, the distal mass and the timber
  lap-joint contact task;
- :mod:`~latsim.plant.ft_sensor`: the F/T sensor (bias, drift, noise, quantisation, IIR,
  60 Hz sample-and-hold);
- :mod:`~latsim.plant.camera`: the eye-in-hand camera renderer and the QR monitor;
- :class:`Plant`: all of them composed, advanced to any instant on the 3 kHz tick grid.

Driven by :mod:`latsim.sim` (SimPy) and, in wall time, by the EGM adapter's virtual
controller.
"""

from __future__ import annotations

from latsim.plant.camera import CameraParams, CameraRenderer
from latsim.plant.contact import (
    ContactParams,
    ContactPhase,
    ContactReadout,
    ContactSnapshot,
    TaskGeometry,
)
from latsim.plant.controller import (
    ControllerFeedback,
    ControllerParams,
    ControllerStep,
    EgmControllerModel,
)
from latsim.plant.ft_sensor import FTSample, FTSensorModel, FTSensorParams
from latsim.plant.plant import (
    TOOL_QUATERNION,
    TOOL_ROTATION,
    CameraShot,
    Plant,
    PlantParams,
    compile_kernels,
    drift_schedule,
    look_at,
)

__all__ = [
    "TOOL_QUATERNION",
    "TOOL_ROTATION",
    "CameraParams",
    "CameraRenderer",
    "CameraShot",
    "ContactParams",
    "ContactPhase",
    "ContactReadout",
    "ContactSnapshot",
    "ControllerFeedback",
    "ControllerParams",
    "ControllerStep",
    "EgmControllerModel",
    "FTSample",
    "FTSensorModel",
    "FTSensorParams",
    "Plant",
    "PlantParams",
    "TaskGeometry",
    "compile_kernels",
    "drift_schedule",
    "look_at",
]
