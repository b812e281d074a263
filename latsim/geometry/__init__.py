"""Geometry for poses and wrenches: 6D rotations, SO(3)/SE(3), the adjoint, gravity.

Conventions used throughout latsim (details in each module):

- 6D rotation = first two **columns** of ``R`` (Zhou et al. 2019), :mod:`.rotation6d`;
- 7D pose = ``(x, y, z, qw, qx, qy, qz)``, quaternion scalar first as ABB EGM sends it;
  9D pose = ``(x, y, z, 6D rotation)``, :mod:`.pose`;
- ``T_ab`` = pose of ``{b}`` in ``{a}``, :mod:`.se3`;
- wrenches are ``[f; m]`` in the API; the paper's adjoint matrix acts on ``[m; f]`` and
  maps ``{b}`` -> ``{a}`` for ``T_ab``, :mod:`.wrench`.
"""

from __future__ import annotations

from latsim.geometry.gravity import (
    DEFAULT_GRAVITY,
    PayloadModel,
    compensate_gravity,
    compensate_gravity_batch,
    gravity_wrench_in_sensor,
    gravity_wrench_in_sensor_batch,
    gravity_wrench_in_world,
)
from latsim.geometry.pose import (
    QUATERNION_NORM_TOL,
    matrix_from_pose9,
    pose7_to_pose9,
    pose7_to_pose9_batch,
    pose9_from_matrix,
    pose9_to_pose7,
    pose9_to_pose7_batch,
    project_pose9,
    project_pose9_batch,
    project_pose9_floats,
)
from latsim.geometry.rotation6d import (
    DEGENERACY_EPS,
    matrix_to_rot6d,
    matrix_to_rot6d_batch,
    rot6d_to_matrix,
    rot6d_to_matrix_batch,
)
from latsim.geometry.se3 import PoseLike, as_se3, se3_from_rp, se3_inverse, transform_point
from latsim.geometry.so3 import (
    ROTATION_TOL,
    check_rotation,
    skew,
    so3_exp,
    so3_exp_batch,
    so3_log,
    so3_log_batch,
)
from latsim.geometry.wrench import transform_wrench, wrench_adjoint

__all__ = [
    "DEFAULT_GRAVITY",
    "DEGENERACY_EPS",
    "QUATERNION_NORM_TOL",
    "ROTATION_TOL",
    "PayloadModel",
    "PoseLike",
    "as_se3",
    "check_rotation",
    "compensate_gravity",
    "compensate_gravity_batch",
    "gravity_wrench_in_sensor",
    "gravity_wrench_in_sensor_batch",
    "gravity_wrench_in_world",
    "matrix_from_pose9",
    "matrix_to_rot6d",
    "matrix_to_rot6d_batch",
    "pose7_to_pose9",
    "pose7_to_pose9_batch",
    "pose9_from_matrix",
    "pose9_to_pose7",
    "pose9_to_pose7_batch",
    "project_pose9",
    "project_pose9_batch",
    "project_pose9_floats",
    "rot6d_to_matrix",
    "rot6d_to_matrix_batch",
    "se3_from_rp",
    "se3_inverse",
    "skew",
    "so3_exp",
    "so3_exp_batch",
    "so3_log",
    "so3_log_batch",
    "transform_point",
    "transform_wrench",
    "wrench_adjoint",
]
