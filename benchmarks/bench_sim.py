"""Speed of the simulated cell: one closed-loop rollout with the k-NN policy.

Records the smoke scenario's demonstrations, fits the paper's k-NN on them, then times
rollouts under LAE at 100 ms inference latency (the most inferences per second of the
paper's conditions) with and without camera rendering, and reports how many times faster
than real time they run on one core.

A second, instrumented rollout per case splits the wall time by component (each timed
method wrapped with ``perf_counter``), so the report shows where the time goes and which
part of it does not depend on the plant model or the policy at all.

Run: ``.venv/bin/python benchmarks/bench_sim.py [--repeats N]``
"""

from __future__ import annotations

import argparse
import functools
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _report import machine, write_section

import latsim.runtime.loop as runtime_module
import latsim.sim.runs as runs_module
from latsim.execution import ExecutorBase
from latsim.fitting import fit_knn_policy
from latsim.plant import FTSensorModel, Plant
from latsim.policy import KNNPolicy
from latsim.runtime import Runtime
from latsim.sim.runs import record_demos, run_rollout
from latsim.sim.scenario import load
from latsim.trace import TraceRecorder

SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "smoke.toml"
SEED = 0
"""The rollout timed (it seats the stud in both cases)."""

# (component, owner, attribute): wall time spent inside owner.attribute is charged to the
# component, exclusive of the other timed methods it calls.
TIMED: tuple[tuple[str, Any, str], ...] = (
    ("plant: controller, contact, F/T input (every 4 ms cycle)", Plant, "advance_to_tick"),
    ("F/T output samples (read once per observation)", FTSensorModel, "samples_after"),
    ("camera render", Plant, "render"),
    ("HOG encode", runtime_module, "encode_image_hog"),
    ("observation assembly", Runtime, "_observe"),
    ("policy: k-NN predict", KNNPolicy, "predict"),
    ("executor: command, on_chunk, wants_inference", ExecutorBase, "command"),
    ("executor: command, on_chunk, wants_inference", ExecutorBase, "on_chunk"),
    ("executor: command, on_chunk, wants_inference", ExecutorBase, "wants_inference"),
    ("trace rows and table", TraceRecorder, "add"),
    ("trace rows and table", runs_module, "_finish_trace"),
)
FIXED = (
    "executor: command, on_chunk, wants_inference",
    "trace rows and table",
    "SimPy events, EGM loop and glue",
)
"""Costs that stay whatever the plant model and the policy cost."""


def python_loop_seconds() -> float:
    """Seconds for a 10-million-step pure-Python integer loop: a yardstick for the machine."""
    t0 = time.perf_counter()
    total = 0
    for i in range(10_000_000):
        total += i
    return time.perf_counter() - t0


@contextmanager
def instrumented() -> Iterator[dict[str, float]]:
    """Charge the wall time of every :data:`TIMED` method to its component while inside,
    exclusive of the timed methods it calls (the plant runs inside observe, for one)."""
    spent: dict[str, float] = defaultdict(float)
    nested: list[float] = []  # per active timed call: time spent in timed calls inside it
    originals = []
    for component, owner, name in TIMED:
        original = getattr(owner, name)
        originals.append((owner, name, original))

        def timed(
            *args: Any, _f: Callable[..., Any] = original, _c: str = component, **kwargs: Any
        ) -> Any:
            nested.append(0.0)
            t0 = time.perf_counter()
            try:
                return _f(*args, **kwargs)
            finally:
                elapsed = time.perf_counter() - t0
                inside = nested.pop()
                spent[_c] += elapsed - inside
                if nested:
                    nested[-1] += elapsed

        setattr(owner, name, functools.wraps(original)(timed))
    try:
        yield spent
    finally:
        for owner, name, original in reversed(originals):
            setattr(owner, name, original)


def breakdown(scenario: Any, policy: KNNPolicy, camera: bool) -> tuple[float, dict[str, float]]:
    """One instrumented rollout: its simulated duration and seconds per component."""
    with instrumented() as spent:
        t0 = time.perf_counter()
        result = run_rollout(scenario, "lae", SEED, policy, latency_ms=100, render_camera=camera)
        wall = time.perf_counter() - t0
    parts = dict(spent)
    parts["SimPy events, EGM loop and glue"] = wall - sum(parts.values())
    return result.outcome.end_s, parts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=3, help="rollouts timed per case")
    args = parser.parse_args()
    scenario = load(SCENARIO)
    with tempfile.TemporaryDirectory() as tmp:
        record_demos(scenario, Path(tmp) / "demos")
        fit_knn_policy(Path(tmp) / "demos", Path(tmp) / "policy")
        policy = KNNPolicy.load(Path(tmp) / "policy")
    loop_s = min(python_loop_seconds() for _ in range(3))
    rows = []
    splits = []
    for camera in (True, False):
        best = None
        for _ in range(args.repeats):
            # the same rollout every time: the repeats differ only by the machine's noise
            t0 = time.perf_counter()
            result = run_rollout(
                scenario, "lae", SEED, policy, latency_ms=100, render_camera=camera
            )
            wall = time.perf_counter() - t0
            simulated = result.outcome.end_s
            factor = simulated / wall
            if best is None or factor > best[2]:
                best = (simulated, wall, factor, result.metadata["inferences"])
        assert best is not None
        label = "with camera rendering + HOG" if camera else "without camera rendering"
        rows.append((label, *best))
        # the instrumented run with the least total: the one least disturbed by the machine
        simulated, parts = min(
            (breakdown(scenario, policy, camera) for _ in range(args.repeats)),
            key=lambda split: sum(split[1].values()),
        )
        splits.append((label, simulated, parts))
        print(
            f"{label:32s} {best[0]:6.2f} s simulated in {best[1]:.3f} s: {best[2]:6.0f}x real time"
        )
    lines = [
        "## Simulated rollout speed",
        "",
        f"Command: `.venv/bin/python benchmarks/bench_sim.py --repeats {args.repeats}`  ",
        f"Machine: {machine()}; one process, one core; a 10-million-step pure-Python loop "
        f"takes {loop_s:.2f} s here.  ",
        f"Rollout: smoke scenario (the paper's cell), k-NN fitted on its 3 demos, LAE at 100 ms "
        f"inference latency, seed {SEED}, until seated; best of the repeats.",
        "",
        "| case | simulated (s) | wall (s) | x real time | inferences |",
        "|---|---:|---:|---:|---:|",
    ]
    for label, simulated, wall, factor, inferences in rows:
        lines.append(f"| {label} | {simulated:.2f} | {wall:.3f} | {factor:.0f} | {inferences} |")
    lines += [
        "",
        "Targets (issue 4): at least 50x real time with the camera, 500x without.",
        "",
        "Where the time goes (the same rollout instrumented, the least disturbed of the "
        "repeats; wall ms per simulated second, so 2 ms/s is 500x and 20 ms/s is 50x):",
        "",
        "| component | " + " | ".join(label for label, *_ in splits) + " |",
        "|---|" + "---:|" * len(splits),
    ]
    names = list(dict.fromkeys([c for c, _, _ in TIMED] + ["SimPy events, EGM loop and glue"]))
    for name in names:
        cells = [f"{1000 * parts.get(name, 0.0) / simulated:.2f}" for _, simulated, parts in splits]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    totals = [1000 * sum(parts.values()) / simulated for _, simulated, parts in splits]
    lines.append("| **total** | " + " | ".join(f"**{t:.2f}**" for t in totals) + " |")
    fixed = [
        1000 * sum(parts.get(name, 0.0) for name in FIXED) / simulated
        for _, simulated, parts in splits
    ]
    lines += [
        "",
        "Costs that do not depend on the plant model or the policy (executor, trace, SimPy and "
        "the EGM loop): " + ", ".join(f"{f:.2f} ms/s" for f in fixed) + "; with a free plant "
        "and a free policy the rollout could run at most "
        + ", ".join(f"{1000 / f:.0f}x" for f in fixed)
        + " real time on this machine.",
    ]
    write_section("sim", "\n".join(lines))


if __name__ == "__main__":
    main()
