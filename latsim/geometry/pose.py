"""TCP poses as 7D (EGM) and 9D (policy) vectors, and the 9D target projection.

- **7D pose** ``(x, y, z, qw, qx, qy, qz)``: position in metres and a unit quaternion,
  scalar **first**, as ABB EGM sends it (``EgmQuaternion.u0`` is the scalar). Quaternions
  produced here are canonical: ``qw >= 0`` (``q`` and ``-q`` are the same rotation).
- **9D pose** ``(x, y, z, r00, r10, r20, r01, r11, r21)``: position in metres and the 6D
  rotation of :mod:`latsim.geometry.rotation6d` (first two *columns* of ``R``). This is the
  space in which the policy's observations, actions and the executors' interpolation live
  (paper, "Proprioception").
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from latsim.chunk import FloatArray
from latsim.errors import DataError
from latsim.geometry._arrays import as_float_array
from latsim.geometry.quaternion import (
    matrix_to_quat_batch,
    matrix_to_quat_floats,
    quat_to_matrix_batch,
)
from latsim.geometry.rotation6d import (
    DEGENERACY_EPS,
    gram_schmidt_columns,
    matrix_to_rot6d_batch,
    rot6d_to_columns,
    rot6d_to_matrix,
    rot6d_to_matrix_batch,
)
from latsim.geometry.se3 import as_se3

QUATERNION_NORM_TOL = 1e-3
"""A 7D pose's quaternion must have norm within this of 1; it is then normalised."""


def _unit_quaternions(q: FloatArray, tol: float) -> FloatArray:
    norms = np.linalg.norm(q, axis=-1)
    bad = np.abs(norms - 1.0) > tol
    if np.any(bad):
        i = int(np.argmax(bad.reshape(-1)))
        raise DataError(
            f"7D pose quaternion (qw, qx, qy, qz) must have unit norm (within {tol}), "
            f"found {q.reshape(-1, 4)[i].tolist()} with norm {norms.reshape(-1)[i]:.6g}"
        )
    return np.asarray(q / norms[..., None], dtype=np.float64)


def pose7_to_pose9(p7: npt.ArrayLike, quat_tol: float = QUATERNION_NORM_TOL) -> FloatArray:
    """Convert ``(x, y, z, qw, qx, qy, qz)`` to ``(x, y, z, 6D rotation)``.

    :param p7: shape ``(7,)``; quaternion scalar first, unit within *quat_tol*.
    :returns: shape ``(9,)``.
    :raises DataError: on a wrong shape, non-finite values or a non-unit quaternion.
    """
    px, py, pz, w, x, y, z = as_float_array("7D pose", p7, (7,)).tolist()
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if abs(n - 1.0) > quat_tol:
        raise DataError(
            f"7D pose quaternion (qw, qx, qy, qz) must have unit norm (within {quat_tol}), "
            f"found {[w, x, y, z]} with norm {n:.6g}"
        )
    # the first two columns of quat_to_matrix_floats(w / n, ...), term for term (the same
    # floats): this runs for every observation, and the 3 x 3 array is not needed
    w, x, y, z = w / n, x / n, y / n, z / n
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    return np.array(
        (
            px,
            py,
            pz,
            1.0 - 2.0 * (yy + zz),
            2.0 * (xy + wz),
            2.0 * (xz - wy),
            2.0 * (xy - wz),
            1.0 - 2.0 * (xx + zz),
            2.0 * (yz + wx),
        ),
        dtype=np.float64,
    )


def pose7_to_pose9_batch(p7: npt.ArrayLike, quat_tol: float = QUATERNION_NORM_TOL) -> FloatArray:
    """Batch form of :func:`pose7_to_pose9`: ``(N, 7)`` -> ``(N, 9)``."""
    poses = as_float_array("7D poses", p7, (None, 7))
    out = np.empty((len(poses), 9), dtype=np.float64)
    out[:, :3] = poses[:, :3]
    if len(poses):
        q = _unit_quaternions(poses[:, 3:], quat_tol)
        out[:, 3:] = matrix_to_rot6d_batch(quat_to_matrix_batch(q))
    return out


def pose9_to_pose7(p9: npt.ArrayLike, eps: float = DEGENERACY_EPS) -> FloatArray:
    """Convert ``(x, y, z, 6D rotation)`` to ``(x, y, z, qw, qx, qy, qz)`` with ``qw >= 0``.

    The rotation part is projected by Gram-Schmidt first, so any non-degenerate 9D vector
    (e.g. a sum of an anchor and an action) gives a valid unit quaternion.

    :param p9: shape ``(9,)``.
    :returns: shape ``(7,)``.
    :raises DataError: on a wrong shape, non-finite values or a degenerate 6D rotation.
    """
    x = as_float_array("9D pose", p9, (9,)).tolist()
    b1, b2, b3 = rot6d_to_columns(x[3:], eps)
    rows = [[b1[i], b2[i], b3[i]] for i in range(3)]
    return np.array((x[0], x[1], x[2], *matrix_to_quat_floats(rows)), dtype=np.float64)


def pose9_to_pose7_batch(p9: npt.ArrayLike, eps: float = DEGENERACY_EPS) -> FloatArray:
    """Batch form of :func:`pose9_to_pose7`: ``(N, 9)`` -> ``(N, 7)``."""
    poses = as_float_array("9D poses", p9, (None, 9))
    out = np.empty((len(poses), 7), dtype=np.float64)
    out[:, :3] = poses[:, :3]
    if len(poses):
        R = rot6d_to_matrix_batch(poses[:, 3:], eps)
        out[:, 3:] = matrix_to_quat_batch(R)
    return out


def pose9_from_matrix(T: npt.ArrayLike) -> FloatArray:
    """Return the 9D pose ``(p, R[:, 0], R[:, 1])`` of a 4x4 homogeneous transform.

    :param T: shape ``(4, 4)``; orthonormality of its rotation is not checked.
    :returns: shape ``(9,)``.
    """
    M = as_se3(T, "transform")
    out = np.empty(9, dtype=np.float64)
    out[:3] = M[:3, 3]
    out[3:6] = M[:3, 0]
    out[6:9] = M[:3, 1]
    return out


def matrix_from_pose9(p9: npt.ArrayLike, eps: float = DEGENERACY_EPS) -> FloatArray:
    """Return the 4x4 transform of a 9D pose, its rotation projected by Gram-Schmidt.

    :param p9: shape ``(9,)``.
    :returns: shape ``(4, 4)``.
    :raises DataError: on a degenerate 6D rotation.
    """
    pose = as_float_array("9D pose", p9, (9,))
    T = np.eye(4)
    T[:3, :3] = rot6d_to_matrix(pose[3:], eps)
    T[:3, 3] = pose[:3]
    return T


def project_pose9(p9: npt.ArrayLike, eps: float = DEGENERACY_EPS) -> FloatArray:
    """Project a 9D vector onto the valid poses: Gram-Schmidt on its two rotation columns.

    The executors apply this to targets after adding actions or interpolating linearly
    (paper, "Proprioception"). It is idempotent, leaves the position unchanged, and runs
    on Python floats (a few microseconds) because it sits on the per-command path.

    :param p9: shape ``(9,)``.
    :returns: a new array of shape ``(9,)`` whose rotation part is two orthonormal columns.
    :raises DataError: on a wrong shape, non-finite position, or a degenerate rotation.
    """
    if isinstance(p9, np.ndarray) and p9.dtype == np.float64 and p9.shape == (9,):
        x = p9.tolist()
    else:
        x = np.asarray(as_float_array("9D pose", p9, (9,)), dtype=np.float64).tolist()
    return np.array(project_pose9_floats(x, eps), dtype=np.float64)


def project_pose9_floats(x: list[float], eps: float = DEGENERACY_EPS) -> list[float]:
    """:func:`project_pose9` on nine Python floats, returning a new list: the same numbers
    bit for bit and the same errors (the executors' per-command path uses this form).

    :raises DataError: on a length other than 9, a non-finite position, or a degenerate
        rotation.
    """
    if len(x) != 9:
        raise DataError(f"9D pose must have shape (9,), got shape ({len(x)},)")
    px, py, pz, a1x, a1y, a1z, a2x, a2y, a2z = x
    if not (math.isfinite(px) and math.isfinite(py) and math.isfinite(pz)):
        raise DataError(f"9D pose position must be finite, got {[px, py, pz]}")
    # gram_schmidt_columns inlined (the same operations in the same order): a call and
    # four tuples cost as much as the arithmetic here; it raises when a check fails
    n1 = math.sqrt(a1x * a1x + a1y * a1y + a1z * a1z)
    if n1 > eps and math.isfinite(n1):
        b1x, b1y, b1z = a1x / n1, a1y / n1, a1z / n1
        d = b1x * a2x + b1y * a2y + b1z * a2z
        ux, uy, uz = a2x - d * b1x, a2y - d * b1y, a2z - d * b1z
        n2 = math.sqrt(ux * ux + uy * uy + uz * uz)
        norm_a2 = math.sqrt(a2x * a2x + a2y * a2y + a2z * a2z)
        if n2 > eps * max(1.0, norm_a2) and math.isfinite(n2):
            return [px, py, pz, b1x, b1y, b1z, ux / n2, uy / n2, uz / n2]
    b1, b2 = gram_schmidt_columns((a1x, a1y, a1z), (a2x, a2y, a2z), eps)
    return [px, py, pz, *b1, *b2]  # a check above failed: the call raised its message


def project_pose9_batch(p9: npt.ArrayLike, eps: float = DEGENERACY_EPS) -> FloatArray:
    """Batch form of :func:`project_pose9`: ``(N, 9)`` -> ``(N, 9)``."""
    poses = as_float_array("9D poses", p9, (None, 9))
    out = np.empty_like(poses)
    out[:, :3] = poses[:, :3]
    if len(poses):
        R = rot6d_to_matrix_batch(poses[:, 3:], eps)
        out[:, 3:] = matrix_to_rot6d_batch(R)
    return out
