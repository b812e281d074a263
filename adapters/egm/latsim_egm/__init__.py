"""latsim-egm: the ABB Externally Guided Motion (EGM) adapter of latsim.

Modules:

- :mod:`latsim_egm.proto`: ABB's ``egm.proto`` for RobotWare 6 and 7, generated Python.
- :mod:`latsim_egm.codec`: exact typed mirrors of EgmRobot / EgmSensor, encode and decode.
- :mod:`latsim_egm.session`: the sans-IO EGM session (bytes and times in, events and bytes out).
- :mod:`latsim_egm.cli`: the ``latsim-egm`` command.
"""

from __future__ import annotations

__version__ = "0.1.0"
