"""The compiled parts of :mod:`latsim.sensing.hog` and of the HOG input (numba, cached on disk).

- :func:`cell_sums`: per-cell float32 running sums of ``uint8`` frames. The loop is the
  Cython loop of scikit-image's ``_hoghistogram`` over the gradient tables of
  :mod:`latsim.sensing.hog`: every pixel of the cells' region in row-major order adds its
  magnitude to its (bin, cell) sum as ``total = (float)((double)total + magnitude)``, so each
  sum sees its pixels in the same order and rounds the same way as scikit-image (and as the
  NumPy replay, :func:`latsim.sensing.hog._float32_running_sums`, which it replaces for
  ``uint8`` frames: about ten times faster).
- :func:`area_resize`: OpenCV's general INTER_AREA shrink of a BGR frame, the same bytes, in
  exact integer sums with OpenCV's float32 sums replayed where a mean is exactly halfway
  between two grey levels (see :mod:`latsim.sensing.encoders`); about half of the time of
  converting to float32, ``cv2.resize`` and rounding back.

Imported only when a ``uint8`` HOG is computed (numba takes a while to import).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt
from numba import njit

_U8_SPAN = 511
"""Number of possible central differences of ``uint8`` pixels: -255..255."""


@njit(cache=True, nogil=True)
def _cell_sums(
    image: npt.NDArray[np.uint8],
    magnitude_table: npt.NDArray[np.float64],
    bin_table: npt.NDArray[Any],
    n_bins: int,
    cell_rows: int,
    cell_cols: int,
    n_cells_row: int,
    n_cells_col: int,
) -> npt.NDArray[np.float32]:  # pragma: no cover - compiled
    height, width = image.shape
    n_cells = n_cells_row * n_cells_col
    totals = np.zeros(n_bins * n_cells, dtype=np.float32)
    for r in range(n_cells_row * cell_rows):
        cell_row = (r // cell_rows) * n_cells_col
        for c in range(n_cells_col * cell_cols):
            # central differences, zero on the first and last row / column
            g_row = np.int64(0)
            if 0 < r < height - 1:
                g_row = np.int64(image[r + 1, c]) - np.int64(image[r - 1, c])
            g_col = np.int64(0)
            if 0 < c < width - 1:
                g_col = np.int64(image[r, c + 1]) - np.int64(image[r, c - 1])
            index = (g_row + 255) * _U8_SPAN + (g_col + 255)
            b = np.int64(bin_table[index])
            if b < n_bins:
                k = b * n_cells + cell_row + c // cell_cols
                totals[k] = np.float32(np.float64(totals[k]) + magnitude_table[index])
    return totals


def cell_sums(
    image: npt.NDArray[np.uint8],
    magnitude_table: npt.NDArray[np.float64],
    bin_table: npt.NDArray[Any],
    n_bins: int,
    cell_shape: tuple[int, int],
    cells: tuple[int, int],
) -> npt.NDArray[np.float32]:
    """The ``n_bins * n_cells`` float32 sums, bin-major (sum ``b * n_cells + cell``)."""
    sums: npt.NDArray[np.float32] = _cell_sums(
        np.ascontiguousarray(image),
        magnitude_table,
        bin_table,
        n_bins,
        cell_shape[0],
        cell_shape[1],
        cells[0],
        cells[1],
    )
    return sums


@njit(cache=True, nogil=True)
def _area_resize(
    image: npt.NDArray[np.uint8],
    y_offsets: npt.NDArray[np.intp],
    y_sources: npt.NDArray[np.intp],
    y_units: npt.NDArray[np.int32],
    x_taps: npt.NDArray[np.intp],
    x_tap_units: npt.NDArray[np.int64],
    rounded: npt.NDArray[np.int16],
    x_offsets: npt.NDArray[np.intp],
    x_sources: npt.NDArray[np.intp],
    x_weights: npt.NDArray[np.float32],
    y_weights: npt.NDArray[np.float32],
) -> npt.NDArray[np.uint8]:  # pragma: no cover - compiled
    height = y_offsets.size - 1
    n_taps, width = x_taps.shape
    src_width = image.shape[1]
    flat = image.reshape(image.shape[0], src_width * 3)
    column_sums = np.empty(src_width * 3, dtype=np.int32)
    packed = np.empty(src_width, dtype=np.int64)
    out = np.empty((height, width, 3), dtype=np.uint8)
    for dy in range(height):
        # exact integer sums: the rows' weights first (contiguous rows), then the columns'
        j0, j1 = y_offsets[dy], y_offsets[dy + 1]
        row = flat[y_sources[j0]]
        w = y_units[j0]
        for i in range(column_sums.size):
            column_sums[i] = w * np.int32(row[i])
        for j in range(j0 + 1, j1):
            row = flat[y_sources[j]]
            w = y_units[j]
            for i in range(column_sums.size):
                column_sums[i] += w * np.int32(row[i])
        # a pixel's three channel sums packed 16 bits apart (no sum reaches 2**16:
        # 255 * 64 at most), so that one multiply-add serves the three channels
        for x in range(src_width):
            packed[x] = (
                np.int64(column_sums[3 * x])
                | (np.int64(column_sums[3 * x + 1]) << 16)
                | (np.int64(column_sums[3 * x + 2]) << 32)
            )
        for dx in range(width):
            # at least four taps per output (zero weights pad the shorter ones)
            v = (
                x_tap_units[0, dx] * packed[x_taps[0, dx]]
                + x_tap_units[1, dx] * packed[x_taps[1, dx]]
                + x_tap_units[2, dx] * packed[x_taps[2, dx]]
                + x_tap_units[3, dx] * packed[x_taps[3, dx]]
            )
            for m in range(4, n_taps):
                v += x_tap_units[m, dx] * packed[x_taps[m, dx]]
            for c in range(3):
                r = rounded[(v >> (16 * c)) & 0xFFFF]
                if r >= 0:
                    out[dy, dx, c] = np.uint8(r)
                    continue
                # exactly halfway between two grey levels: OpenCV's float32 sums decide,
                # replayed (ResizeArea_Invoker: per source row the columns' sum, then
                # the rows', each product and sum rounded to float32)
                total = np.float32(0.0)
                for j in range(j0, j1):
                    sy = y_sources[j]
                    acc = np.float32(0.0)
                    for k in range(x_offsets[dx], x_offsets[dx + 1]):
                        acc = acc + np.float32(flat[sy, 3 * x_sources[k] + c]) * x_weights[k]
                    # (0 + the first product is that product: OpenCV's sum starts at 0 too)
                    total = total + y_weights[j] * acc
                # np.rint (half to even), then clamped to 0..255
                f = np.float32(np.floor(total))
                d = total - f
                if d > np.float32(0.5) or (d == np.float32(0.5) and f % 2 == 1):
                    f = f + np.float32(1.0)
                out[dy, dx, c] = np.uint8(min(max(f, np.float32(0.0)), np.float32(255.0)))
    return out


def area_resize(
    image: npt.NDArray[np.uint8], tables: tuple[npt.NDArray[Any], ...]
) -> npt.NDArray[np.uint8]:
    """OpenCV's general INTER_AREA shrink of ``(H, W, C)`` ``uint8`` pixels, the same bytes,
    with the tables of :func:`latsim.sensing.encoders._area_tables`."""
    resized: npt.NDArray[np.uint8] = _area_resize(np.ascontiguousarray(image), *tables)
    return resized
