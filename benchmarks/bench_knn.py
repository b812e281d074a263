"""Cost of one k-NN policy inference, ``KNNPolicy.predict``, at the paper's data size.

20 synthetic demonstrations of 130 steps on the 10 Hz grid (N = 2600 observations of
615 = 9 pose + 6 wrench + 600 HOG dimensions, 16-step 9-D action chunks) are fitted with
the paper's settings (k = 5, q = 0.01/0.99, sqrt(1/d_m) modality weights). Each timed call
is a full ``predict`` on one fresh 615-D observation: normalise, modality-scale, search,
average the neighbours' normalised chunks, de-normalise, build the ActionChunk. If
``latsim.sensing.encoders.encode_image_hog`` is importable, HOG on a 320 x 240 BGR frame
is timed too (it precedes every inference in the real pipeline). ``predict`` is also timed on
queries whose HOG block is a constant zero (a rollout without camera rendering), and after
32 MB of other memory traffic per call (inside a rollout the training rows are pushed out of
cache between queries).

Run: ``.venv/bin/python benchmarks/bench_knn.py [--calls N]``; the section
``<!-- bench:knn -->`` of reports/benchmarks.md is rewritten (``--no-report`` skips it).
"""

from __future__ import annotations

import argparse
import gc
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _report import machine, percentile_table_ms, percentiles_us, time_calls_ns, write_section

from latsim.chunk import FloatArray
from latsim.policy import KNNPolicy, Observation
from latsim.sensing import PAPER_LAYOUT, encode_image_hog

DEMOS, STEPS, TP, DIM = 20, 130, 16, 9
TARGET_MS = 3.0


def synthetic_demos(rng: np.random.Generator) -> tuple[FloatArray, FloatArray]:
    """Observations ``(N, 615)`` and chunks ``(N, 16, 9)`` shaped like processed demos.

    Each demo descends, lands and slides (smooth position path with per-demo variation,
    orientation held up to feedback noise), the wrench rises after landing, and the HOG
    features (non-negative, about 0.1) drift with task progress plus per-frame noise.
    """
    observations, actions = [], []
    pattern = rng.uniform(0.0, 0.2, size=(2, 600))
    for _ in range(DEMOS):
        s = np.linspace(0.0, 1.0, STEPS)[:, None]
        start = rng.normal(0.0, 0.01, size=3)
        path = start + np.hstack(
            [0.3 * np.clip(2 * s - 1, 0, None), 0.01 * s, -0.2 * np.clip(2 * s, None, 1)]
        )
        path += np.cumsum(rng.normal(0.0, 2e-4, size=(STEPS, 3)), axis=0)
        rotation = np.array([1.0, 0.0, 0.0, 0.0, 1.0, 0.0]) + rng.normal(0.0, 1e-5, (STEPS, 6))
        pose = np.hstack([path, rotation])
        contact = (s > 0.5).astype(float)
        wrench = contact * np.array([5.0, 1.0, -40.0, 0.2, 0.5, 0.01]) + rng.normal(
            0.0, 0.5, (STEPS, 6)
        )
        image = (1 - s) * pattern[0] + s * pattern[1] + rng.normal(0.0, 0.02, (STEPS, 600))
        observations.append(np.hstack([pose, wrench, np.abs(image)]))
        future = np.vstack([pose, np.repeat(pose[-1:], TP, axis=0)])
        actions.append(np.stack([future[i + 1 : i + 1 + TP] - pose[i] for i in range(STEPS)]))
    return np.vstack(observations), np.concatenate(actions)


def time_after_eviction(calls: int, work: Callable[[int], object]) -> np.ndarray:
    """Nanoseconds of each call ``work(i)``, each after writing 32 MB of other memory (this
    machine's L3), untimed: the caches as a query finds them inside a rollout."""
    evict = np.ones(4_000_000)
    for i in range(50):
        work(i)
    samples = np.empty(calls, dtype=np.int64)
    gc.disable()
    try:
        for i in range(calls):
            evict += 1.0
            t0 = time.perf_counter_ns()
            work(i)
            samples[i] = time.perf_counter_ns() - t0
    finally:
        gc.enable()
    return samples


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--calls", type=int, default=2000, help="timed calls per figure")
    parser.add_argument("--no-report", action="store_true", help="print only")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    observations, actions = synthetic_demos(rng)
    layout = PAPER_LAYOUT

    t0 = time.perf_counter()
    policy = KNNPolicy.fit(observations, actions, layout, {"dataset": "synthetic"})
    fit_ms = (time.perf_counter() - t0) * 1e3
    # Fresh observations near the demonstrations, as a rollout would see them.
    picks = rng.integers(0, policy.n_samples, size=args.calls + 50)
    noise = rng.normal(0.0, 0.01, size=(args.calls + 50, layout.dim)) * observations.std(axis=0)
    queries = [
        Observation(t_obs=0.1 * i, vector=observations[p] + noise[i], anchor=observations[p, :DIM])
        for i, p in enumerate(picks)
    ]
    load = os.getloadavg()[0]
    rows: list[tuple[str, dict[str, float]]] = []
    knn = percentiles_us(time_calls_ns(args.calls, lambda i: policy.predict([queries[i]])))
    rows.append(("`KNNPolicy.predict` (615-D, N = 2600, k = 5)", knn))
    # A rollout without camera feeds a constant zero HOG: the repeated-block search.
    blind = [
        Observation(q.t_obs, np.concatenate([q.vector[: DIM + 6], np.zeros(600)]), q.anchor)
        for q in queries
    ]
    no_camera = percentiles_us(time_calls_ns(args.calls, lambda i: policy.predict([blind[i]])))
    rows.append(("`predict`, constant (zero) HOG block, as without camera", no_camera))
    # Inside a rollout the rows are pushed out of cache between queries (rendering, plant).
    cold = percentiles_us(time_after_eviction(args.calls, lambda i: policy.predict([queries[i]])))
    rows.append(("`predict` after 32 MB of other memory traffic (as in a rollout)", cold))
    cold_blind = percentiles_us(
        time_after_eviction(args.calls, lambda i: policy.predict([blind[i]]))
    )
    rows.append(("the same, constant (zero) HOG block", cold_blind))
    frames = rng.integers(0, 256, size=(8, 240, 320, 3), dtype=np.uint8)
    hog = percentiles_us(time_calls_ns(args.calls, lambda i: encode_image_hog(frames[i % 8])))
    rows.append(("`encode_image_hog` (320 x 240 BGR frame -> 600-D)", hog))

    def full_inference(i: int) -> object:
        vector = queries[i].vector.copy()
        vector[DIM + 6 :] = encode_image_hog(frames[i % 8])
        return policy.predict([Observation(queries[i].t_obs, vector, queries[i].anchor)])

    full = percentiles_us(time_calls_ns(args.calls, full_inference))
    rows.append(("HOG + normalise + query (`predict`): one full inference", full))
    for label, f in rows:
        print(f"{label:64s} p50 {f['p50'] / 1e3:6.3f} ms  p99 {f['p99'] / 1e3:6.3f} ms")
    verdict = "meets" if full["p50"] / 1e3 <= TARGET_MS else "MISSES"
    print(f"full inference p50 {verdict} the {TARGET_MS:g} ms target; fit took {fit_ms:.0f} ms")
    if args.no_report:
        return
    lines = [
        "## k-NN policy inference",
        "",
        f"Command: `.venv/bin/python benchmarks/bench_knn.py --calls {args.calls}`  ",
        f"Machine: {machine()}; load average {load:.2f} when the timing started "
        "(other processes on the cores lengthen the tail)  ",
        f"Data: {DEMOS} synthetic demos x {STEPS} steps (N = {policy.n_samples}), observations "
        f"{layout.dim}-D ({' + '.join(map(str, layout.sizes))}), chunks {TP} x {DIM}; "
        f"{args.calls} calls per row, each timed alone on a fresh observation.",
        "",
        *percentile_table_ms(rows),
    ]
    lines += [
        "",
        f"Target: one full inference (HOG + normalise + query) at most {TARGET_MS:g} ms per "
        f"call at the median ({verdict.lower()}). "
        f"One-off `KNNPolicy.fit` on this data: {fit_ms:.0f} ms.",
    ]
    write_section("knn", "\n".join(lines))


if __name__ == "__main__":
    main()
