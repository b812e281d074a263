"""Encoders: 9D pose, 6D wrench, 600D HOG exactly as the paper configures it."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from latsim.errors import DataError
from latsim.sensing import (
    HOG_DIM,
    encode_image_hog,
    encode_pose,
    encode_poses,
    encode_wrench,
    hog_input,
)
from latsim.sensing.encoders import _area_tables, _opencv_uses_general_area, _resize_area


def test_hog_of_a_320x240_bgr_frame_has_600_dims() -> None:
    frame = np.random.default_rng(1).integers(0, 256, (240, 320, 3), dtype=np.uint8)
    features = encode_image_hog(frame)
    assert features.shape == (600,) == (HOG_DIM,)
    assert features.dtype == np.float64
    assert np.all(np.isfinite(features))
    np.testing.assert_array_equal(features, encode_image_hog(frame.copy()))  # deterministic


def test_hog_blocks_are_l2_hys_normalised() -> None:
    frame = np.random.default_rng(2).integers(0, 256, (240, 320), dtype=np.uint8)
    blocks = encode_image_hog(frame).reshape(5, 5, 2, 2, 6)
    norms = np.linalg.norm(blocks.reshape(25, 24), axis=1)
    np.testing.assert_allclose(norms, 1.0, atol=1e-6)  # renormalised after the 0.2 clip
    assert np.all(blocks >= 0.0)


def test_vertical_edge_gives_the_hand_computed_hog() -> None:
    # Left half black, right half white, edge between columns 47 and 48. Central
    # differences put equal gradient magnitude in pixel columns 47 (cell 2) and 48 (cell 3),
    # all along x (0 deg: the first of 6 bins of 30 deg). Block column j holds cells j, j+1:
    # blocks 1 and 3 hold one non-zero cell per row -> 1/sqrt(2) after L2-Hys (clip at 0.2,
    # renormalise); block 2 holds four equal cells -> 0.5 each; blocks 0 and 4 are zero.
    frame = np.zeros((96, 96), dtype=np.uint8)
    frame[:, 48:] = 255
    blocks = encode_image_hog(frame).reshape(5, 5, 2, 2, 6)  # block row, col, cell r, c, bin
    assert np.all(blocks[..., 1:] == 0.0)
    r = 1 / math.sqrt(2)
    expected_bin0 = np.zeros((5, 2, 2))  # block column, cell row, cell column
    expected_bin0[1, :, 1] = r
    expected_bin0[2] = 0.5
    expected_bin0[3, :, 0] = r
    for block_row in range(5):
        np.testing.assert_allclose(blocks[block_row, :, :, :, 0], expected_bin0, atol=1e-9)
    # a uniform image has no gradients at all
    assert np.all(encode_image_hog(np.full((240, 320, 3), 128, dtype=np.uint8)) == 0.0)


def test_bgr_with_equal_channels_matches_grayscale() -> None:
    gray = np.random.default_rng(3).integers(0, 256, (240, 320), dtype=np.uint8)
    bgr = np.repeat(gray[:, :, None], 3, axis=2)
    np.testing.assert_allclose(encode_image_hog(bgr), encode_image_hog(gray), atol=1e-12)
    assert hog_input(bgr).shape == (96, 96)


def test_hog_resizes_before_grayscale_like_the_paper() -> None:
    # the blue channel only: gray = round(0.114 * resized blue)
    frame = np.zeros((240, 320, 3), dtype=np.uint8)
    frame[:, :160, 0] = 200
    gray = hog_input(frame)
    assert int(gray[0, 0]) == round(0.114 * 200)
    assert int(gray[0, 95]) == 0


@settings(max_examples=80, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.sampled_from([(240, 320), (96, 96), (192, 288), (97, 301), (60, 40), (480, 640), (100, 96)]),
    st.sampled_from([None, 1, 3, 4]),
    st.sampled_from(["noise", "flat", "two-level", "extremes"]),
)
def test_the_resize_is_opencvs_inter_area_byte_for_byte(
    seed: int, shape: tuple[int, int], channels: int | None, kind: str
) -> None:
    # Shrinking by non-integer factors goes through float32 pixels; integer factors,
    # enlarging and the same size straight to OpenCV. Either way: cv2.resize's bytes.
    rng = np.random.default_rng(seed)
    full = shape if channels is None else (*shape, channels)
    if kind == "noise":
        image = rng.integers(0, 256, full, dtype=np.uint8)
    elif kind == "flat":  # sums of equal pixels: weights summing to 1 up to float32 error
        image = np.full(full, int(rng.integers(0, 256)), dtype=np.uint8)
    elif kind == "two-level":
        image = (rng.integers(0, 2, full) * int(rng.integers(1, 256))).astype(np.uint8)
    else:
        image = rng.choice(np.array([0, 1, 254, 255], dtype=np.uint8), full)
    want = cv2.resize(image, (96, 96), interpolation=cv2.INTER_AREA)
    got = _resize_area(image, 96, 96)
    assert got.dtype == np.uint8
    np.testing.assert_array_equal(got, want)


def test_the_camera_frame_size_takes_the_float32_resize() -> None:
    assert _opencv_uses_general_area(320, 240, 96, 96)
    assert not _opencv_uses_general_area(192, 288, 96, 96)  # factors 2 and 3: integer box sums
    assert not _opencv_uses_general_area(60, 40, 96, 96)  # enlarging
    assert not _opencv_uses_general_area(96, 96, 96, 96)
    assert _opencv_uses_general_area(96, 100, 96, 96)  # one axis shrinks by 1.04


@pytest.mark.parametrize(
    "bad",
    [
        np.zeros((240, 320, 3), dtype=np.float32),
        np.zeros((240, 320, 2), dtype=np.uint8),
        np.zeros((2, 2, 2, 2), dtype=np.uint8),
    ],
)
def test_hog_rejects_what_is_not_a_uint8_frame(bad: np.ndarray) -> None:
    with pytest.raises(DataError, match="image"):
        encode_image_hog(bad)


def test_pose_identity_and_rotation_about_z() -> None:
    assert encode_pose([1, 2, 3, 1, 0, 0, 0]).tolist() == [1, 2, 3, 1, 0, 0, 0, 1, 0]
    c = math.cos(math.pi / 4)
    # 90 deg about z: R = [[0,-1,0],[1,0,0],[0,0,1]]; columns 0 and 1 are (0,1,0), (-1,0,0)
    np.testing.assert_allclose(
        encode_pose([0, 0, 0, c, 0, 0, c]), [0, 0, 0, 0, 1, 0, -1, 0, 0], atol=1e-12
    )
    T = np.eye(4)
    T[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    T[:3, 3] = [0.5, 0.25, 1.0]
    np.testing.assert_allclose(encode_pose(T), [0.5, 0.25, 1.0, 0, 1, 0, -1, 0, 0], atol=1e-12)
    nine = np.arange(9.0)
    assert encode_pose(nine).tolist() == nine.tolist()


def test_pose_batch_matches_single() -> None:
    rng = np.random.default_rng(5)
    q = rng.normal(size=(20, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    poses = np.hstack([rng.normal(size=(20, 3)), q])
    np.testing.assert_allclose(
        encode_poses(poses), np.array([encode_pose(p) for p in poses]), atol=1e-12
    )


def test_pose_and_wrench_validation() -> None:
    with pytest.raises(DataError, match="shape"):
        encode_pose(np.zeros(6))
    with pytest.raises(DataError, match="unit"):
        encode_pose([0, 0, 0, 2, 0, 0, 0])
    with pytest.raises(DataError, match="finite"):
        encode_pose([0, 0, math.inf, 1, 0, 0, 0])
    assert encode_wrench([1, 2, 3, 4, 5, 6]).tolist() == [1, 2, 3, 4, 5, 6]
    with pytest.raises(DataError, match=r"shape \(6,\)"):
        encode_wrench(np.zeros(3))
    with pytest.raises(DataError, match="finite"):
        encode_wrench([0, 0, 0, 0, 0, math.nan])


def _exact_area_sums(image: np.ndarray) -> np.ndarray:
    """The integer numerators of the 320 x 240 -> 96 x 96 area means (denominator 50)."""
    tables = _area_tables(320, 240, 3, 96, 96)
    assert tables is not None
    y_offsets, y_sources, y_units, taps, tap_units = tables[:5]
    pixels = image.astype(np.int64)
    rows = np.stack(
        [
            sum(y_units[j] * pixels[y_sources[j]] for j in range(y_offsets[d], y_offsets[d + 1]))
            for d in range(96)
        ]
    )
    return np.asarray(
        sum(tap_units[m][None, :, None] * rows[:, taps[m], :] for m in range(taps.shape[0]))
    )


@pytest.mark.parametrize("seed", range(4))
def test_camera_frames_shrink_by_exact_integer_sums_and_opencvs_float32_ties(seed: int) -> None:
    # 320 x 240 -> 96 x 96: every weight is a whole number of 1/10 (x) and 1/5 (y), so a
    # mean is n / 50. Away from ties its rounding is exact; at a tie (n = 50 k + 25) the
    # float32 sums OpenCV computes round it up or down, and only their replay gets it right.
    image = np.random.default_rng(seed).integers(0, 256, (240, 320, 3), dtype=np.uint8)
    n = _exact_area_sums(image)
    want = cv2.resize(image, (96, 96), interpolation=cv2.INTER_AREA)
    tie = n % 50 == 25
    up, down = want[tie].astype(np.int64) * 50 > n[tie], want[tie].astype(np.int64) * 50 < n[tie]
    assert up.sum() > 50  # both ways, and not as half-to-even says
    assert down.sum() > 50
    assert np.any(np.rint(n[tie] / 50) != want[tie])
    np.testing.assert_array_equal(_resize_area(image, 96, 96), want)


def test_the_integer_resize_is_taken_for_three_channels_and_small_denominators() -> None:
    assert _area_tables(320, 240, 3, 96, 96) is not None  # the camera frame
    assert _area_tables(100, 96, 3, 96, 96) is not None  # 25/24 along x: denominator 25
    assert _area_tables(320, 240, 1, 96, 96) is None  # grey and BGRA: OpenCV's float path
    assert _area_tables(320, 240, 4, 96, 96) is None
    assert _area_tables(301, 97, 3, 96, 96) is None  # denominator 301 * 97
