"""Review of the compiled repeated-block query (latsim.policy._knn_kernel): cases where it
does not answer as the numpy path, the oracle."""

from __future__ import annotations

import copy

import numpy as np
from knn_oracle import pair

from latsim.sensing import ObservationLayout


def test_a_shallow_copy_s_kernel_answers_as_the_numpy_path_after_the_original_moves_on() -> None:
    # copy.copy shares the policy's _kernel_floats array, whose [0] (the repeated block's
    # |q_block|^2, in the tie check's tolerance) each prepare_block overwrites in place: the
    # original preparing a small block leaves the copy's huge block with a tolerance far
    # below the proof's, so the copy returns candidates the rule does not choose.
    # (Before the kernel a shallow copy shared no mutable state: attributes are rebound.)
    rng = np.random.default_rng(22)
    layout = ObservationLayout.of(("a", 3), ("img", 40), anchor="a")
    observations = rng.normal(size=(200, 43))
    observations[:, 3:] = rng.normal(size=40)  # one training image, as without camera
    actions = rng.normal(size=(200, 3, 2))
    original, oracle = pair(observations, actions, layout, 5)
    duplicate = copy.copy(original)
    huge = observations[0].copy()
    huge[3:] = 1e8 * rng.normal(size=40)
    small = observations[0].copy()
    for _ in range(3):
        vector = huge.copy()
        vector[:3] = rng.normal(size=3)
        assert duplicate.neighbours(vector).tolist() == oracle.neighbours(vector).tolist()
    for _ in range(3):  # the original, with its own (small) repeated block
        vector = small.copy()
        vector[:3] = rng.normal(size=3)
        original.neighbours(vector)
    answers = []
    for _ in range(3):
        vector = huge.copy()
        vector[:3] = rng.normal(size=3)
        answers.append((duplicate.neighbours(vector).tolist(), oracle.neighbours(vector).tolist()))
    assert [fast for fast, _ in answers] == [slow for _, slow in answers]


def test_one_number_chunks_are_averaged_as_numpy_does_for_k_of_8_or_more() -> None:
    # Chunks of shape (Tp, d) = (1, 1): numpy's add.reduce over the k neighbours then runs
    # along one contiguous axis, i.e. pairwise_sum with eight accumulators once k >= 8; the
    # kernel adds the k chunks in order from 0 (right only while Tp * d > 1 or k < 8), so
    # the policy averages such chunks with numpy.
    from latsim.policy import Observation

    rng = np.random.default_rng(3)
    layout = ObservationLayout.of(("a", 3), ("img", 40), anchor="a")
    observations = rng.normal(size=(120, 43))
    actions = rng.normal(size=(120, 1, 1)) * 10.0 ** rng.uniform(-5, 5, size=(120, 1, 1))
    fast, oracle = pair(observations, actions, layout, 9)
    anchor = np.zeros(1)
    vector = observations[0].copy()
    fast_bytes, oracle_bytes = [], []
    for step in range(20):
        vector[:3] = rng.normal(size=3)
        observation = Observation(0.1 * step, vector.copy(), anchor)
        fast_bytes.append(fast.predict([observation]).actions.tobytes())
        oracle_bytes.append(oracle.predict([observation]).actions.tobytes())
    assert fast_bytes == oracle_bytes


def test_compile_kernels_leaves_nothing_for_a_forked_worker_to_compile() -> None:
    # compile_kernels imports latsim.policy._knn_kernel (prepare_block and
    # predict_repeated_block have signatures, so they are ready), but block_plan calls the
    # lazily typed sum_plan from Python: every forked worker loads (or, with a cold cache,
    # compiles) it at its first repeated-block query.
    import subprocess
    import sys

    code = (
        "from latsim.policy import compile_kernels\n"
        "compile_kernels()\n"
        "from latsim.policy import _knn_kernel as k\n"
        "print(len(k.sum_plan.signatures))\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    )
    assert result.stdout.strip() == "1"
