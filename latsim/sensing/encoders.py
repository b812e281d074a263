"""Modality encoders: a raw measurement value in, the policy's vector for it out.

- pose: 7D ``(x, y, z, qw, qx, qy, qz)`` (EGM), 9D or a 4x4 transform -> 9D
  ``(x, y, z, 6D rotation)`` with the conventions of :mod:`latsim.geometry.pose`;
- wrench: 6D ``(fx, fy, fz, tx, ty, tz)`` -> the same 6 numbers, validated;
- image: any-size ``uint8`` BGR (OpenCV order) or grayscale frame -> 600D HOG exactly as
  the paper ("Vision"): resize to 96 x 96, grayscale, :func:`skimage.feature.hog` with 6
  orientations, 16 x 16 pixel cells, 2 x 2 cells per block, L2-Hys, flattened:
  5 x 5 blocks x 2 x 2 cells x 6 bins = 600. The HOG itself is
  :func:`latsim.sensing.hog.hog_descriptor`, a vectorised implementation whose output is
  bit-for-bit scikit-image's, at a third to a half of its cost.

The paper resizes before converting to grayscale; so do we (the other order is not the
same: it moves up to one pixel in six by one grey level). Resizing uses
``cv2.INTER_AREA`` (the paper does not say which filter; area averaging is OpenCV's
recommended filter for shrinking and avoids aliasing a 320 x 240 frame down to 96 x 96).
When it shrinks by a factor that is not an integer along both axes (320 x 240 -> 96 x 96:
10/3 and 5/2), OpenCV's area code sums in float32 for ``uint8`` and for float32 pixels
alike (``resizeArea_<uchar, float>`` and ``<float, float>`` in ``imgproc/src/resize.cpp``:
the same weights, the same order of ``sum += pixel * weight``), and the ``uint8`` version,
which converts each pixel as it reads it, is the slower one. BGR frames whose weights share
a small denominator (the camera's 320 x 240: tenths along x, fifths along y, so every mean
is ``n / 50``) are shrunk by a compiled kernel in exact integers
(:func:`latsim.sensing._hog_kernel.area_resize`): a mean that is not halfway between two
grey levels rounds as OpenCV's float32 sum of it does (they differ by under 3e-3; such a
mean is at least 1 / (2 * 64) from the halfway point), and at the 2 % of pixels that are exactly
halfway the kernel replays OpenCV's float32 sums for that pixel alone (about a quarter of
those round the other way than half-to-even would). Other frames are converted to float32
first, resized by OpenCV, and rounded to ``uint8`` as its ``saturate_cast`` rounds (half to
even, clamped): the same bytes either way.
"""

from __future__ import annotations

import functools
import math
from typing import Any, Final

import cv2
import numpy as np
import numpy.typing as npt

from latsim.chunk import FloatArray
from latsim.errors import DataError
from latsim.geometry import pose7_to_pose9, pose7_to_pose9_batch, pose9_from_matrix
from latsim.sensing.hog import HOG_BLOCK_NORM as HOG_BLOCK_NORM
from latsim.sensing.hog import (
    HOG_CELLS_PER_BLOCK,
    HOG_ORIENTATIONS,
    HOG_PIXELS_PER_CELL,
    hog_descriptor,
)

POSE_DIM = 9
"""Dimension of the encoded pose: position + 6D rotation."""
WRENCH_DIM = 6
"""Dimension of the encoded wrench: force then torque."""
HOG_IMAGE_SIZE = 96
"""Side (pixels) of the square image HOG is computed on."""
HOG_DIM = 600
"""Length of the HOG vector: (96/16 - 1)^2 blocks x 2 x 2 cells x 6 orientations."""


def encode_pose(pose: npt.ArrayLike) -> FloatArray:
    """Encode a TCP pose as the 9D vector ``(x, y, z, r00, r10, r20, r01, r11, r21)``.

    :param pose: shape ``(7,)`` ``(x, y, z, qw, qx, qy, qz)`` with a unit quaternion (scalar
        first, as EGM sends it), shape ``(9,)`` (already encoded; returned as a finite
        copy, not re-projected) or a ``(4, 4)`` homogeneous transform.
    :raises DataError: on another shape or non-finite values.
    """
    array = _finite("pose", pose)
    if array.shape == (7,):
        return pose7_to_pose9(array)
    if array.shape == (9,):
        return array.copy()
    if array.shape == (4, 4):
        return pose9_from_matrix(array)
    raise DataError(f"pose must have shape (7,), (9,) or (4, 4), got {array.shape}")


def encode_poses(poses: npt.ArrayLike) -> FloatArray:
    """Batch :func:`encode_pose` for rows of 7D or 9D poses: ``(n, 7|9)`` -> ``(n, 9)``."""
    array = _finite("poses", poses)
    if array.ndim == 2 and array.shape[1] == 7:
        return pose7_to_pose9_batch(array)
    if array.ndim == 2 and array.shape[1] == POSE_DIM:
        return array.copy()
    raise DataError(f"poses must have shape (n, 7) or (n, 9), got {array.shape}")


def encode_wrench(wrench: npt.ArrayLike) -> FloatArray:
    """Return the wrench ``(fx, fy, fz, tx, ty, tz)`` (N, N m) as a finite float copy.

    :raises DataError: on another shape or non-finite values.
    """
    array = _finite("wrench", wrench)
    if array.shape != (WRENCH_DIM,):
        raise DataError(f"wrench must have shape (6,), got {array.shape}")
    return array.copy()


def hog_input(image: npt.NDArray[Any]) -> npt.NDArray[np.uint8]:
    """The 96 x 96 grayscale image that :func:`encode_image_hog` computes HOG on.

    :param image: ``uint8`` array, ``(H, W)`` grayscale, ``(H, W, 1)``, ``(H, W, 3)`` BGR or
        ``(H, W, 4)`` BGRA, any ``H, W >= 1``.
    :raises DataError: on another dtype or shape.
    """
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8:
        kind = image.dtype if isinstance(image, np.ndarray) else type(image).__name__
        raise DataError(f"image must be a uint8 numpy array (OpenCV convention), got {kind}")
    channels = 1 if image.ndim == 2 else (image.shape[2] if image.ndim == 3 else -1)
    if channels not in (1, 3, 4) or image.shape[0] < 1 or image.shape[1] < 1:
        raise DataError(
            "image must have shape (H, W), (H, W, 1), (H, W, 3) BGR or (H, W, 4) BGRA, "
            f"got {image.shape}"
        )
    resized: npt.NDArray[Any]
    resized = _resize_area(np.ascontiguousarray(image), HOG_IMAGE_SIZE, HOG_IMAGE_SIZE)
    if resized.ndim == 3 and resized.shape[2] == 1:
        resized = resized[:, :, 0]
    if resized.ndim == 3:
        code = cv2.COLOR_BGR2GRAY if resized.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
        resized = cv2.cvtColor(resized, code)
    gray: npt.NDArray[np.uint8] = np.asarray(resized, dtype=np.uint8)
    return gray


def encode_image_hog(image: npt.NDArray[Any]) -> FloatArray:
    """Encode a camera frame as the paper's 600D HOG vector.

    :param image: ``uint8`` frame, BGR or grayscale, any size (e.g. 320 x 240), see
        :func:`hog_input`.
    :returns: shape ``(600,)``, float64, each 2 x 2-cell block L2-Hys normalised; equal
        to ``skimage.feature.hog`` of :func:`hog_input` with the paper's settings.
    :raises DataError: on a wrong dtype or shape.
    """
    return hog_descriptor(
        hog_input(image),
        orientations=HOG_ORIENTATIONS,
        pixels_per_cell=HOG_PIXELS_PER_CELL,
        cells_per_block=HOG_CELLS_PER_BLOCK,
    )


_DBL_EPSILON: Final = float(np.finfo(np.float64).eps)


@functools.cache
def _opencv_uses_general_area(src_w: int, src_h: int, dst_w: int, dst_h: int) -> bool:
    """Whether OpenCV resizes ``src -> dst`` with INTER_AREA by its general area code, the
    same float32 sums for ``uint8`` and float32 pixels (the decisions of ``cv::resize``)."""
    if src_w < dst_w or src_h < dst_h or (src_w, src_h) == (dst_w, dst_h):
        return False  # enlarging is bilinear (fixed point for uint8); the same size a copy
    scale_x, scale_y = 1.0 / (dst_w / src_w), 1.0 / (dst_h / src_h)
    # integer factors along both axes go to resizeAreaFast_ (integer sums for uint8)
    return not all(abs(v - round(v)) < _DBL_EPSILON for v in (scale_x, scale_y))


def _resize_area(image: npt.NDArray[np.uint8], width: int, height: int) -> npt.NDArray[np.uint8]:
    """``cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)``, the same bytes
    (see the module docstring)."""
    size = (width, height)
    if not _opencv_uses_general_area(image.shape[1], image.shape[0], width, height):
        return np.asarray(cv2.resize(image, size, interpolation=cv2.INTER_AREA), dtype=np.uint8)
    pixels = image if image.ndim == 3 else image[:, :, np.newaxis]
    tables = _area_tables(image.shape[1], image.shape[0], pixels.shape[2], width, height)
    if tables is not None:
        from latsim.sensing._hog_kernel import area_resize

        resized = area_resize(pixels, tables)
        # like cv2.resize: one channel comes back 2-D, (H, W, 1) included
        return resized[:, :, 0] if resized.shape[2] == 1 else resized
    sums = cv2.resize(image.astype(np.float32), size, interpolation=cv2.INTER_AREA)
    np.rint(sums, out=sums)  # saturate_cast<uchar>(float): half to even, then clamped
    np.clip(sums, 0.0, 255.0, out=sums)
    return sums.astype(np.uint8)


_MAX_DENOMINATOR: Final = 64
"""Largest common denominator of the area weights that the exact integer resize takes: the
float32 sums stay within 3e-3 of the exact means, well inside the 1 / (2 * 64) that
separates a mean which is not a tie from the nearest half grey level."""


def _area_table(
    src: int, dst: int
) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp], npt.NDArray[np.float32], int]:
    """One axis of OpenCV's general INTER_AREA table (``computeResizeAreaTab``): per
    destination pixel the offsets into the source pixels and their float32 weights, and the
    axis's unit: the source size over ``gcd(src, dst)``, in which every weight is whole."""
    scale = 1.0 / (dst / src)  # cv::resize: scale = 1 / inv_scale, inv_scale = dst / src
    offsets, sources, weights = [0], [], []
    for d in range(dst):
        fs1 = d * scale
        fs2 = fs1 + scale
        cell = min(scale, src - fs1)
        s1, s2 = math.ceil(fs1), math.floor(fs2)
        s2 = min(s2, src - 1)
        s1 = min(s1, s2)
        if s1 - fs1 > 1e-3:
            sources.append(s1 - 1)
            weights.append((s1 - fs1) / cell)
        for s in range(s1, s2):
            sources.append(s)
            weights.append(1.0 / cell)
        if fs2 - s2 > 1e-3:
            sources.append(s2)
            weights.append(min(min(fs2 - s2, 1.0), cell) / cell)
        offsets.append(len(sources))
    return (
        np.array(offsets, dtype=np.intp),
        np.array(sources, dtype=np.intp),
        np.array(weights, dtype=np.float64).astype(np.float32),
        src // math.gcd(src, dst),
    )


@functools.cache
def _area_tables(
    src_w: int, src_h: int, channels: int, dst_w: int, dst_h: int
) -> tuple[npt.NDArray[Any], ...] | None:
    """The tables of :func:`latsim.sensing._hog_kernel.area_resize`, or None where the
    weights have no small common denominator (OpenCV's float32 path is used there).

    Every weight of OpenCV's table is a whole number of units ``1 / unit`` (within float32
    rounding): a destination pixel's exact mean is then ``n / (unit_x * unit_y)`` with an
    integer ``n``, and its rounded value is OpenCV's unless the mean is exactly halfway
    between two grey levels, where the kernel replays OpenCV's float32 sums.
    """
    x_offsets, x_sources, x_weights, x_unit = _area_table(src_w, dst_w)
    y_offsets, y_sources, y_weights, y_unit = _area_table(src_h, dst_h)
    denominator = x_unit * y_unit
    if denominator > _MAX_DENOMINATOR or channels != 3:
        return None
    units = []
    for weights, unit in ((x_weights, x_unit), (y_weights, y_unit)):
        whole = np.rint(weights.astype(np.float64) * unit)
        if not np.all(np.abs(weights * unit - whole) <= 1e-5 * unit) or np.any(whole < 1):
            return None
        units.append(whole.astype(np.int32))
    x_units, y_units = units
    # the columns' taps padded to the same count per output, at least 4 (zero weights on
    # the padding: each adds nothing)
    counts = np.diff(x_offsets)
    n_taps = max(4, int(counts.max()))
    taps = np.zeros((n_taps, dst_w), dtype=np.intp)
    tap_units = np.zeros((n_taps, dst_w), dtype=np.int64)
    for d in range(dst_w):
        for m, k in enumerate(range(int(x_offsets[d]), int(x_offsets[d + 1]))):
            taps[m, d] = x_sources[k]
            tap_units[m, d] = x_units[k]
    # n -> n / denominator rounded (no ties), -1 where n / denominator is a tie
    n = np.arange(255 * denominator + 1)
    rounded = ((2 * n + denominator) // (2 * denominator)).astype(np.int16)
    rounded[2 * (n % denominator) == denominator] = -1
    tables = (
        y_offsets,
        y_sources,
        y_units,
        taps,
        tap_units,
        rounded,
        x_offsets,
        x_sources,
        x_weights,
        y_weights,
    )
    for table in tables:
        table.setflags(write=False)
    return tables


def _finite(name: str, value: npt.ArrayLike) -> FloatArray:
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DataError(f"{name} must be a numeric array, got {value!r}") from exc
    if not np.isfinite(array).all():  # the array method: np.all's dispatch costs more
        raise DataError(f"{name} must be finite, got {array}")
    return array
