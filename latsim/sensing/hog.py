"""HOG descriptor, vectorised, bit-for-bit equal to :func:`skimage.feature.hog` (L2-Hys).

What scikit-image 0.26 computes (``feature/_hog.py`` and its Cython ``_hoghistogram``), and
so what this module computes:

1. the image as floats without rescaling (``uint8`` 0..255 stays 0..255): float32 for
   float16/float32 input, float64 for everything else;
2. gradients by central differences, zero on the first and last row (``g_row``) and
   column (``g_col``); ``magnitude = hypot(g_col, g_row)`` and
   ``orientation = rad2deg(arctan2(g_row, g_col)) % 180``;
3. for each cell of ``pixels_per_cell`` pixels (whole cells from the top-left; leftover
   rows and columns are ignored), bin ``i`` sums the magnitudes of the cell's pixels whose
   orientation lies in ``[e_i, e_{i+1})`` with float64 edges ``e_i = (180 / n) * i``, then
   divides by the cell's pixel count;
4. blocks of ``cells_per_block`` cells, every block position (stride one cell), each
   normalised L2-Hys: ``v / sqrt(|v|^2 + eps^2)``, clipped at 0.2, renormalised the same
   way, ``eps = 1e-5``;
5. the ravel of ``(n_blocks_row, n_blocks_col, block_row, block_col, orientation)``.

Step 3 is why this is not a plain ``np.bincount``: the Cython loop sums each cell's bin in a
C ``float`` (``cdef float total``), one pixel at a time in row-major order, each step
``total = (float)((double)total + magnitude)``, and divides in float too. Float64 sums
(``np.bincount``) change the 600D output by up to 4e-8 to 1.5e-7 on 96 x 96 frames. To be
identical, :func:`_float32_running_sums` replays exactly that float32 accumulation, one
pass per rank within a bin (the k-th pixel of every (cell, bin) at once), each pass three
NumPy calls on ``n_cells * orientations`` numbers, as long as more than
:data:`_PYTHON_TAIL` sums are still running; the few longest sums then finish one pixel
at a time in Python (a float32 ``array`` does the rounding), where a pass would cost as
much as five to ten such steps. The fullest bin of a cell has up to the cell's pixel count
of voting pixels (256 for the paper's cells; about 70 on noise, 110 to 130 on the
simulator's camera frames), the ninth fullest typically two thirds of that.

For ``uint8`` images the gradients are integers in ``[-255, 255]``, so magnitude and bin
come from a table over all 511 x 511 gradient pairs, computed once per orientation count
with the same NumPy calls as scikit-image (``hypot``, ``arctan2``, ``rad2deg``, ``%``),
instead of per pixel per frame.
"""

from __future__ import annotations

import functools
from array import array
from typing import Any, Final

import numpy as np
import numpy.typing as npt

from latsim.chunk import FloatArray
from latsim.errors import ConfigError, DataError

HOG_ORIENTATIONS: Final = 6
"""The paper's orientation bins over 0..180 degrees (unsigned gradients)."""
HOG_PIXELS_PER_CELL: Final = (16, 16)
"""The paper's cell size in pixels, (rows, columns)."""
HOG_CELLS_PER_BLOCK: Final = (2, 2)
"""The paper's block size in cells, (rows, columns)."""
HOG_BLOCK_NORM: Final = "L2-Hys"
"""The block normalisation (the only one implemented here, and the paper's)."""

_EPS: Final = 1e-5
"""scikit-image's ``_hog_normalize_block`` epsilon (enters squared)."""
_CLIP: Final = 0.2
"""L2-Hys clipping level."""
_U8_SPAN: Final = 511
"""Number of possible central differences of ``uint8`` pixels: -255..255."""

_U8_ZERO: Final = 255 * _U8_SPAN + 255
"""Table index of the gradient pair (0, 0)."""

_PYTHON_TAIL: Final = 8
"""Running sums left to finish in Python once no more than this many are still running."""

IntArray = npt.NDArray[np.intp]


def hog_descriptor(
    image: npt.NDArray[Any],
    *,
    orientations: int = HOG_ORIENTATIONS,
    pixels_per_cell: tuple[int, int] = HOG_PIXELS_PER_CELL,
    cells_per_block: tuple[int, int] = HOG_CELLS_PER_BLOCK,
) -> FloatArray:
    """HOG of a grayscale image, identical to ``skimage.feature.hog(..., block_norm='L2-Hys')``.

    With the defaults and a 96 x 96 image this is the paper's 600D vector:
    5 x 5 blocks x 2 x 2 cells x 6 orientations.

    :param image: ``(H, W)`` grayscale array of a real dtype (``uint8`` is the fast path;
        integers and bool are used as float64, float16/float32 as float32, like
        scikit-image); no rescaling, so ``uint8`` pixels count 0..255. Finite values only.
    :param orientations: number of orientation bins over ``[0, 180)`` degrees.
    :param pixels_per_cell: cell size ``(rows, columns)`` in pixels.
    :param cells_per_block: block size ``(rows, columns)`` in cells.
    :returns: float64 vector of length
        ``n_blocks_row * n_blocks_col * block_rows * block_cols * orientations`` in
        scikit-image's order (float32-valued for float16/float32 input, as scikit-image
        returns float32 there).
    :raises ConfigError: on a non-positive orientation count, cell or block size.
    :raises DataError: on a non-2-D, non-real or non-finite image, or one smaller than a
        block.
    """
    cell_rows, cell_cols = _positive_pair("pixels_per_cell", pixels_per_cell)
    block_rows, block_cols = _positive_pair("cells_per_block", cells_per_block)
    if isinstance(orientations, bool) or not isinstance(orientations, int | np.integer):
        raise ConfigError(f"orientations must be a positive int, got {orientations!r}")
    n_bins = int(orientations)
    if n_bins < 1:
        raise ConfigError(f"orientations must be a positive int, got {n_bins}")
    work_dtype = _check_image(image, (block_rows * cell_rows, block_cols * cell_cols))

    n_cells_row = image.shape[0] // cell_rows
    n_cells_col = image.shape[1] // cell_cols
    n_cells = n_cells_row * n_cells_col
    if image.dtype == np.uint8:
        # the compiled loop over the gradient tables (the same sums, see _hog_kernel)
        from latsim.sensing._hog_kernel import cell_sums

        magnitude_table, bin_table = _uint8_tables(n_bins)
        sums = cell_sums(
            image,
            magnitude_table,
            bin_table,
            n_bins,
            (cell_rows, cell_cols),
            (n_cells_row, n_cells_col),
        )
        return _blocks_of(
            sums,
            n_bins,
            (n_cells_row, n_cells_col),
            (cell_rows, cell_cols),
            (block_rows, block_cols),
            work_dtype,
        )
    magnitude, bins = _magnitude_and_bin(image, n_bins, work_dtype)
    region = np.s_[: n_cells_row * cell_rows, : n_cells_col * cell_cols]
    # One running sum per (bin, cell), numbered bin-major so that "no bin" (bin n_bins:
    # zero magnitude, or an orientation that rounded up to 180) sorts after every real one.
    # Raveling the region row-major visits each cell's pixels in the Cython loop's order.
    # uint8 or uint16 numbers when they fit: NumPy's stable argsort is then a radix sort
    # (one pass over uint8: the paper's 7 x 36 numbers fit).
    chain_type = np.dtype(_smallest_uint((n_bins + 1) * n_cells))
    cell = _cell_index(n_cells_row, n_cells_col, cell_rows, cell_cols, chain_type)
    chain: npt.NDArray[np.integer[Any]] = np.asarray(bins[region], dtype=chain_type) * n_cells
    chain += cell
    sums = _float32_running_sums(chain.ravel(), magnitude[region].ravel(), n_bins * n_cells)
    return _blocks_of(
        sums,
        n_bins,
        (n_cells_row, n_cells_col),
        (cell_rows, cell_cols),
        (block_rows, block_cols),
        work_dtype,
    )


def _blocks_of(
    sums: npt.NDArray[np.float32],
    n_bins: int,
    cells: tuple[int, int],
    cell_shape: tuple[int, int],
    block_shape: tuple[int, int],
    work_dtype: type[np.floating[Any]],
) -> FloatArray:
    """The descriptor from the bin-major float32 cell sums: per-cell means, blocks."""
    n_cells_row, n_cells_col = cells
    per_cell = sums / np.float32(cell_shape[0] * cell_shape[1])  # float32, like the C code
    histogram = np.ascontiguousarray(
        per_cell.reshape(n_bins, n_cells_row, n_cells_col).transpose(1, 2, 0), dtype=np.float64
    )
    features = _l2_hys_blocks(histogram, block_shape[0], block_shape[1])
    if work_dtype is np.float32:
        # scikit-image stores the normalised blocks in an array of the image's float type
        features = features.astype(np.float32).astype(np.float64)
    return features


def compile_kernels() -> None:
    """Compile (or load from numba's on-disk cache) the compiled HOG kernels now: a parent
    calls it before forking workers, which then inherit them instead of each compiling them.

    The HOG cell sums and the camera frame's resize (:func:`latsim.sensing.encoders.hog_input`)
    both: one paper-size BGR frame is encoded.
    """
    from latsim.sensing.encoders import encode_image_hog

    # the real calls: the tables are read-only arrays, another type to numba than writable
    hog_descriptor(np.zeros((HOG_PIXELS_PER_CELL[0] * 2, HOG_PIXELS_PER_CELL[1] * 2), np.uint8))
    encode_image_hog(np.zeros((240, 320, 3), np.uint8))


def _smallest_uint(count: int) -> type[np.integer[Any]]:
    """The smallest unsigned type holding ``0 .. count - 1`` (intp beyond 16 bits)."""
    if count <= 2**8:
        return np.uint8
    return np.uint16 if count <= 2**16 else np.intp


def _positive_pair(name: str, value: object) -> tuple[int, int]:
    pair = list(value) if isinstance(value, tuple | list) else []
    if len(pair) != 2 or not all(
        isinstance(v, int | np.integer) and not isinstance(v, bool) and v >= 1 for v in pair
    ):
        raise ConfigError(f"{name} must be two positive ints (rows, columns), got {value!r}")
    return int(pair[0]), int(pair[1])


def _check_image(image: object, minimum: tuple[int, int]) -> type[np.floating[Any]]:
    """Validate *image*; return scikit-image's working float type for it."""
    if not isinstance(image, np.ndarray) or image.dtype.kind not in "buif":
        kind = image.dtype if isinstance(image, np.ndarray) else type(image).__name__
        raise DataError(f"HOG image must be a numpy array of a real dtype, got {kind}")
    if image.ndim != 2:
        raise DataError(f"HOG image must be 2-D grayscale (H, W), got shape {image.shape}")
    if image.shape[0] < minimum[0] or image.shape[1] < minimum[1]:
        raise DataError(
            f"HOG image must be at least one block, {minimum[0]} x {minimum[1]} pixels, "
            f"got {image.shape[0]} x {image.shape[1]}"
        )
    if image.dtype.kind == "f" and not np.all(np.isfinite(image)):
        raise DataError("HOG image must be finite, got NaN or infinite pixels")
    if image.dtype == np.float16 or image.dtype == np.float32:
        return np.float32
    return np.float64


def _magnitude_and_bin(
    image: npt.NDArray[Any], n_bins: int, work_dtype: type[np.floating[Any]]
) -> tuple[FloatArray, npt.NDArray[np.integer[Any]]]:
    """Per-pixel gradient magnitude and bin; bin ``n_bins`` where nothing is voted."""
    if image.dtype == np.uint8:
        pixels = image.astype(np.int32)
        # index = (g_row + 255) * 511 + (g_col + 255); each gradient is 0 on its border
        index = np.full(image.shape, _U8_ZERO, dtype=np.int32)
        index[1:-1, :] += (pixels[2:, :] - pixels[:-2, :]) * _U8_SPAN
        index[:, 1:-1] += pixels[:, 2:] - pixels[:, :-2]
        magnitude_table, bin_table = _uint8_tables(n_bins)
        flat = index.astype(np.intp)
        return magnitude_table.take(flat), bin_table.take(flat)
    channel = image.astype(work_dtype)
    g_row = np.zeros(image.shape, dtype=work_dtype)
    g_col = np.zeros(image.shape, dtype=work_dtype)
    np.subtract(channel[2:, :], channel[:-2, :], out=g_row[1:-1, :])
    np.subtract(channel[:, 2:], channel[:, :-2], out=g_col[:, 1:-1])
    return _skimage_magnitude_and_bin(g_row.astype(np.float64), g_col.astype(np.float64), n_bins)


def _skimage_magnitude_and_bin(
    g_row: FloatArray, g_col: FloatArray, n_bins: int
) -> tuple[FloatArray, IntArray]:
    """The Cython code's magnitude and bin test, on float64 gradient arrays."""
    magnitude = np.asarray(np.hypot(g_col, g_row), dtype=np.float64)
    orientation = np.rad2deg(np.arctan2(g_row, g_col)) % 180
    # bin i holds e_i <= orientation < e_(i+1); an orientation >= e_n (rounded up to 180)
    # is in no bin, as the Cython comparisons leave it out
    bins = np.searchsorted(_bin_edges(n_bins), orientation, side="right") - 1
    # a zero magnitude adds 0.0, which changes no float32 sum: leave it out too
    bins[magnitude == 0.0] = n_bins
    return magnitude, np.asarray(bins, dtype=np.intp)


@functools.cache
def _bin_edges(n_bins: int) -> FloatArray:
    # the Cython code's edges: (180. / n) * i in double (not 180. * i / n, which can differ
    # in the last bit)
    edges = (180.0 / n_bins) * np.arange(n_bins + 1, dtype=np.float64)
    edges.setflags(write=False)
    return edges


@functools.cache
def _uint8_tables(n_bins: int) -> tuple[FloatArray, npt.NDArray[np.integer[Any]]]:
    """Magnitude and bin of every ``uint8`` gradient pair, index ``(g_row+255)*511+g_col+255``.

    Computed with the NumPy calls scikit-image makes per pixel, on the same float64 values.
    """
    values = np.arange(-255, 256, dtype=np.float64)
    g_row, g_col = np.meshgrid(values, values, indexing="ij")
    magnitude, bins = _skimage_magnitude_and_bin(g_row, g_col, n_bins)
    magnitude_table: FloatArray = magnitude.ravel()
    bin_table: npt.NDArray[np.integer[Any]] = np.asarray(
        bins.ravel(), dtype=_smallest_uint(n_bins + 1)
    )
    magnitude_table.setflags(write=False)
    bin_table.setflags(write=False)
    return magnitude_table, bin_table


@functools.cache
def _cell_index(
    n_cells_row: int, n_cells_col: int, cell_rows: int, cell_cols: int, dtype: np.dtype[Any]
) -> npt.NDArray[np.integer[Any]]:
    """Cell number (row-major over cells) of every pixel of the region the cells cover."""
    rows = np.arange(n_cells_row * cell_rows) // cell_rows
    cols = np.arange(n_cells_col * cell_cols) // cell_cols
    index = np.asarray(rows[:, None] * n_cells_col + cols[None, :], dtype=dtype)
    index.setflags(write=False)
    return index


def _float32_running_sums(
    chain: npt.NDArray[np.integer[Any]], values: FloatArray, n_chains: int
) -> npt.NDArray[np.float32]:
    """Per chain, ``t = float32(float64(t) + v)`` over its values in the given order.

    :param chain: chain number of each value; values of chains ``>= n_chains`` are dropped.
    :param values: the values (float64), in summation order within each chain.
    :returns: the ``n_chains`` float32 totals (0 for a chain without values).
    """
    totals = np.zeros(n_chains, dtype=np.float32)
    counts = np.bincount(chain, minlength=n_chains)[:n_chains]
    n_kept = int(counts.sum())
    if n_kept == 0:
        return totals
    longest = int(counts.max())
    # Lay the values out as (rank, chain), each rank one contiguous row: a stable sort keeps
    # the given order within each chain, and dropped chains sort last.
    order = np.argsort(chain, kind="stable")[:n_kept]
    starts = np.cumsum(counts) - counts
    # flat slot = rank * n_chains + chain = position * n_chains + offset[chain]
    offset = np.arange(n_chains) - starts * n_chains
    slots = np.arange(n_kept) * n_chains + np.repeat(offset, counts)
    flat = np.zeros(longest * n_chains, dtype=np.float64)
    flat[slots] = values[order]
    by_rank = flat.reshape(longest, n_chains)
    # Passes while more than _PYTHON_TAIL chains run: those up to the (tail + 1)-th
    # longest chain's length.
    shared = 0
    if n_chains > _PYTHON_TAIL:
        shared = int(np.partition(counts, n_chains - 1 - _PYTHON_TAIL)[n_chains - 1 - _PYTHON_TAIL])
    # One step of every chain per pass, the C statement `total += magnitude`: add in
    # float64 (exact inputs: `wide` always holds a float32 value), round to float32, widen
    # back. Chains with fewer values add 0.0, which leaves a float32 total unchanged.
    wide = np.zeros(n_chains, dtype=np.float64)
    add = np.add
    for step in by_rank[:shared]:
        add(wide, step, wide)
        totals[...] = wide
        wide[...] = totals
    if shared < longest:
        # The same statement per value: a Python float add is the float64 add, and storing
        # into a float32 array rounds like the C cast.
        total = array("f", [0.0])
        for c in np.flatnonzero(counts > shared).tolist():
            t = float(totals[c])
            for v in by_rank[shared : counts[c], c].tolist():
                total[0] = t + v
                t = total[0]
            totals[c] = t
    return totals


def _l2_hys_blocks(histogram: FloatArray, block_rows: int, block_cols: int) -> FloatArray:
    """Every block of the C-contiguous cell histograms, L2-Hys normalised, raveled."""
    n_cells_row, n_cells_col, n_bins = histogram.shape
    n_blocks_row = n_cells_row - block_rows + 1
    n_blocks_col = n_cells_col - block_cols + 1
    row_stride, col_stride, bin_stride = histogram.strides
    windows: FloatArray = np.ndarray(
        (n_blocks_row, n_blocks_col, block_rows, block_cols, n_bins),
        dtype=np.float64,
        buffer=histogram,
        strides=(row_stride, col_stride, row_stride, col_stride, bin_stride),
    )
    # each row one contiguous block in (block_row, block_col, bin) order: np.sum over a
    # contiguous row adds in the same order as scikit-image's np.sum over one block
    # (np.add.reduce is what np.sum calls, and np.square what ** 2 calls, without the
    # Python layers around them)
    blocks = windows.reshape(n_blocks_row * n_blocks_col, -1)
    out = blocks / np.sqrt(np.add.reduce(np.square(blocks), axis=1, keepdims=True) + _EPS**2)
    out = np.minimum(out, _CLIP)
    out = out / np.sqrt(np.add.reduce(np.square(out), axis=1, keepdims=True) + _EPS**2)
    return np.asarray(out.ravel(), dtype=np.float64)
