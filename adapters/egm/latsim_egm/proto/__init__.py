"""ABB's ``egm.proto`` for RobotWare 6 (>= 6.07) and RobotWare 7, as generated Python.

``rw6.egm_pb2`` and ``rw7.egm_pb2`` are protoc's output for ``adapters/egm/proto/rw6`` and
``rw7`` (see ``adapters/egm/proto/README.md`` for where the files come from and how they
differ). Both declare package ``abb.egm`` with the same message names, exactly as ABB ships
them. One descriptor pool cannot hold two files defining the same full names, so each module
loads its file into a private ``DescriptorPool`` instead of the default one: the only change
to protoc's output (see :func:`latsim_egm.protogen.postprocess`). The wire format
depends only on field numbers and types, so it is exactly ABB's; both import in one process.

Use :func:`schema` (or :mod:`latsim_egm.codec`, which hides the generated classes).
"""

from __future__ import annotations

from types import ModuleType

from latsim_egm.proto.rw6 import egm_pb2 as rw6
from latsim_egm.proto.rw7 import egm_pb2 as rw7

__all__ = ["rw6", "rw7", "schema"]


def schema(robotware: int) -> ModuleType:
    """The generated module for RobotWare generation ``robotware`` (6 or 7).

    :raises ValueError: for any other number.
    """
    if robotware == 6:
        return rw6
    if robotware == 7:
        return rw7
    raise ValueError(f"robotware: expected 6 or 7, got {robotware!r}")
