"""ObservationAssembler: assemble_observation bound once, the same observation bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from latsim.errors import DataError, LatsimError
from latsim.sensing import (
    DEFAULT_ENCODERS,
    PAPER_LAYOUT,
    AssembledObservation,
    Measurement,
    ObservationAssembler,
    StreamBuffer,
    assemble_observation,
    encode_image_hog,
)

QUATERNIONS = [
    (1.0, 0.0, 0.0, 0.0),
    (1.0, -0.0, 0.0, -0.0),  # the same numbers, other bits: must not reuse the rotation
    (0.0, 1.0, 0.0, 0.0),
    (0.5, 0.5, -0.5, 0.5),
    (math.sqrt(0.5), 0.0, -math.sqrt(0.5), 0.0),
]


def _same(a: AssembledObservation, b: AssembledObservation) -> None:
    assert a.vector.tobytes() == b.vector.tobytes()
    assert a.anchor.tobytes() == b.anchor.tobytes()
    assert (a.t_obs, a.t_query) == (b.t_obs, b.t_query)
    assert dict(a.capture_times) == dict(b.capture_times)
    assert not a.vector.flags.writeable
    assert not a.anchor.flags.writeable


@settings(max_examples=60, deadline=None)
@given(
    poses=st.lists(
        st.tuples(
            st.floats(-1, 1, allow_subnormal=False),
            st.sampled_from(range(len(QUATERNIONS))),
        ),
        min_size=1,
        max_size=12,
    ),
    wrenches=st.lists(st.floats(-50, 50), min_size=1, max_size=8),
    queries=st.lists(st.floats(-0.05, 0.3), min_size=1, max_size=8),
    keep=st.sampled_from([None, 3]),
)
@example(poses=[(0.0, 0), (0.0, 1), (0.0, 0)], wrenches=[0.0], queries=[0.0, 0.02, 0.03], keep=None)
def test_bound_assembly_equals_assemble_observation(
    poses: list[tuple[float, int]], wrenches: list[float], queries: list[float], keep: int | None
) -> None:
    pose = StreamBuffer("pose", 7, keep_last=keep)
    for k, (x, q) in enumerate(poses):
        pose.append_sample(0.012 * k, 0.012 * k + 0.004, (x, -x, 0.5, *QUATERNIONS[q]))
    wrench = StreamBuffer("wrench", 6, keep_last=keep)
    for k, f in enumerate(wrenches):
        wrench.append_sample(k / 60, k / 60 + 0.004, (f, 0.0, -f, 0.1, 0.2, 0.3))
    buffers = {"pose": pose, "wrench": wrench}
    fixed = {"image": np.zeros(600)}
    assembler = ObservationAssembler(buffers, PAPER_LAYOUT, fixed=fixed)
    for t in queries:  # in any order: the pose cache must follow the quaternion's bits
        try:
            expected = assemble_observation(t, buffers, PAPER_LAYOUT, fixed=fixed)
        except LatsimError as exc:
            error = exc
        else:
            error = None
        if error is not None:
            with pytest.raises(type(error)) as raised:
                assembler.assemble(t)
            assert str(raised.value) == str(error)
            try:  # None, or the same error raised at once
                assert assembler.assemble_parts(t) is None
            except LatsimError as again:
                assert str(again) == str(error)  # noqa: PT017
            continue
        _same(assembler.assemble(t), expected)
        parts = assembler.assemble_parts(t)
        assert parts is not None
        assert parts[0].tobytes() == expected.vector.tobytes()


def test_a_frame_stream_goes_through_its_encoder() -> None:
    rng = np.random.default_rng(3)
    pose, wrench, image = StreamBuffer("pose", 7), StreamBuffer("wrench", 6), StreamBuffer("image")
    for k in range(4):
        pose.append_sample(0.012 * k, 0.012 * k + 0.004, (0.1 * k, 0, 0, 1, 0, 0, 0))
        wrench.append_sample(0.01 * k, 0.01 * k + 0.004, (k, 0, 0, 0, 0, 0))
        frame = rng.integers(0, 256, (60, 80, 3), dtype=np.uint8)
        image.append(Measurement("image", 0.01 * k, 0.01 * k + 0.002, frame))
    buffers = {"pose": pose, "wrench": wrench, "image": image}
    assembler = ObservationAssembler(buffers)
    for t in (0.0, 0.015, 0.05):
        _same(assembler.assemble(t), assemble_observation(t, buffers))
    np.testing.assert_array_equal(
        assembler.assemble(0.05).vector[15:], encode_image_hog(image.latest().value)
    )


def test_a_non_finite_block_is_left_to_the_policy_to_refuse() -> None:
    pose, wrench = StreamBuffer("pose", 7), StreamBuffer("wrench", 6)
    pose.append_sample(0.0, 0.0, (0, 0, 0, 1, 0, 0, 0))
    wrench.append_sample(0.0, 0.0, (0, 0, 0, 0, 0, 0))
    buffers = {"pose": pose, "wrench": wrench}
    bad = np.zeros(600)
    bad[5] = np.nan
    assert ObservationAssembler(buffers, fixed={"image": bad}).assemble_parts(0.0) is None
    image = StreamBuffer("image")
    image.append(Measurement("image", 0.0, 0.0, np.zeros((8, 8), np.uint8)))
    encoders = {**DEFAULT_ENCODERS, "image": lambda _: np.full(600, np.nan)}
    with_image = {**buffers, "image": image}
    assembler = ObservationAssembler(with_image, encoders=encoders)
    assert assembler.assemble_parts(0.0) is None
    # assemble_observation does not check finiteness (the policy's Observation does)
    _same(assembler.assemble(0.0), assemble_observation(0.0, with_image, encoders=encoders))


def test_row_at_or_before_is_latest_at_or_before_without_a_copy() -> None:
    buffer = StreamBuffer("wrench", 2, keep_last=3, capacity=2)
    assert buffer.row_at_or_before(1.0) is None
    for k in range(6):
        buffer.append_sample(float(k), float(k), (k, -k))
        for t in (-1.0, k - 0.5, float(k), k + 0.5, math.inf):
            try:
                expected = buffer.latest_at_or_before(t)
            except DataError:
                with pytest.raises(DataError, match="keep_last=3 discarded"):
                    buffer.row_at_or_before(t)
                continue
            found = buffer.row_at_or_before(t)
            if expected is None:
                assert found is None
                continue
            assert found is not None
            assert found[0] == expected.t_capture
            assert found[1].tolist() == expected.value.tolist()
            assert not found[1].flags.writeable
    with pytest.raises(DataError, match="holds frames"):
        StreamBuffer("image").row_at_or_before(0.0)
