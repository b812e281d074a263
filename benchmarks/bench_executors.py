"""Cost of ``Executor.command(now)`` at the paper's cadence.

An 83 Hz command loop (12 ms EGM sample period) queries each executor while a new 16-step,
9-D chunk arrives every 100 ms (asked for whenever the executor wants one); an executor that
wants feedback gets one pose measurement per cycle (its last target, 4 ms old). Only the
``command`` calls are timed, each on its own with ``perf_counter_ns``, the garbage collector
off. The rows: the bare paper strategies and LAE with workspace and 6D projection added one
by one, then every strategy of the registry (``latsim.execution.STRATEGIES``, so a new one
appears by itself) built as a rollout builds it (``make_rollout_executor``: the paper
scenario's settings and workspace, the 6D Gram-Schmidt projection).

``--baseline REV`` measures the base revision *REV* too, back to back in one run (children
importing latsim from one tree or the other, alternating, best p50 of ``--repeats``); the
report puts each figure beside the base's.

Run: ``.venv/bin/python benchmarks/bench_executors.py [--calls N] [--repeats N]
[--baseline REV]``; a quick check that the script works: ``--calls 2000 --repeats 1
--no-report``.
"""

from __future__ import annotations

import argparse
import gc
import sys
import time
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _baseline import (
    CHILD_FLAG,
    Source,
    answer,
    check_child_imports,
    checkout,
    run_child,
    tree_source,
)

SCRIPT = Path(__file__).resolve()
PERIOD = 0.012
CHUNK_EVERY = 0.1
TP, DIM = 16, 9
TARGET_US = 6.0


def run(executor: Any, calls: int) -> np.ndarray:
    """Time *calls* command cycles of *executor*; returns nanoseconds per call."""
    from latsim.chunk import ActionChunk

    rng = np.random.default_rng(0)
    samples = np.empty(calls, dtype=np.int64)
    next_chunk = 0.0
    pending = False
    feedback = bool(getattr(executor, "wants_feedback", False))
    pose = np.zeros(DIM)
    gc.disable()
    try:
        for k in range(calls):
            now = k * PERIOD
            if feedback:
                previous = executor.previous_target
                executor.on_feedback(now - 0.004, pose if previous is None else previous, now)
            if executor.wants_inference(now):
                pending = True
            if pending and now >= next_chunk:
                anchor = rng.normal(size=DIM) * 0.1
                actions = np.cumsum(rng.normal(size=(TP, DIM)) * 1e-3, axis=0)
                executor.on_chunk(ActionChunk(max(now - 0.3, 0.0), 0.1, anchor, actions), now)
                pending = False
                next_chunk = now + CHUNK_EVERY
            t0 = time.perf_counter_ns()
            executor.command(now)
            samples[k] = time.perf_counter_ns() - t0
    finally:
        gc.enable()
    return samples


def cases() -> list[tuple[str, Any]]:
    """(label, executor) of every row, built fresh."""
    from latsim.execution import STRATEGIES, Workspace, make_executor
    from latsim.geometry import project_pose9
    from latsim.sim.runs import make_rollout_executor
    from latsim.sim.scenario import load

    box = Workspace(lower=np.full(3, -2.0), upper=np.full(3, 2.0))
    lae: dict[str, Any] = {"execution_latency": 0.225}
    rows: list[tuple[str, Any]] = [
        ("BE (n_exec 8)", make_executor("be")),
        ("NAE", make_executor("nae")),
        ("NAE paced", make_executor("nae-paced")),
        ("LAE (delta 225 ms)", make_executor("lae", **lae)),
        ("LAE + workspace clip", make_executor("lae", **lae, workspace=box)),
        (
            "LAE + workspace + 6D Gram-Schmidt",
            make_executor("lae", **lae, workspace=box, project=project_pose9),
        ),
    ]
    scenario = load("scenarios/paper.toml")
    for name, spec in STRATEGIES.items():
        rows.append((f"{spec.label}, as in a rollout", make_rollout_executor(scenario, name)))
    return rows


def child(argv: list[str]) -> None:
    check_child_imports()
    parser = argparse.ArgumentParser()
    parser.add_argument("--calls", type=int, required=True)
    args = parser.parse_args(argv)
    out: dict[str, dict[str, float]] = {}
    from _report import percentiles_us

    for label, executor in cases():
        out[label] = percentiles_us(run(executor, args.calls))
    answer(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--calls", type=int, default=200_000, help="command calls per row")
    parser.add_argument("--repeats", type=int, default=3, help="runs per source (best p50)")
    parser.add_argument("--baseline", metavar="REV", help="also measure this git revision")
    parser.add_argument("--no-report", action="store_true", help="print, do not write")
    args = parser.parse_args()
    results: dict[str, list[dict[str, dict[str, float]]]] = {}
    with ExitStack() as stack:
        sources: list[Source] = [tree_source()]
        if args.baseline:
            sources.insert(0, stack.enter_context(checkout(args.baseline)))
        for source in sources:
            results[source.label] = []
        for _ in range(args.repeats):
            for source in sources:  # alternating: base, tree, base, tree, ...
                results[source.label].append(
                    run_child(source, SCRIPT, ["--calls", str(args.calls)])
                )
    lines = report(args, sources, results)
    print("\n".join(lines))
    if not args.no_report:
        from _report import write_section

        write_section("executors", "\n".join(lines))


def _best(runs: list[dict[str, dict[str, float]]], label: str) -> dict[str, float] | None:
    """The figures of the run with the lowest p50 of row *label* (``None``: no such row)."""
    have = [r[label] for r in runs if label in r]
    return min(have, key=lambda f: f["p50"]) if have else None


def report(
    args: argparse.Namespace,
    sources: list[Source],
    results: dict[str, list[dict[str, dict[str, float]]]],
) -> list[str]:
    from _report import machine

    tree = sources[-1]
    labels = list(results[tree.label][0])
    baseline = f" --baseline {args.baseline}" if args.baseline else ""
    names = " and ".join(f"{s.label} ({s.revision})" for s in sources)
    header = " | ".join(f"p50 {s.label} (us)" for s in sources)
    lines = [
        "## Executor `command(now)`",
        "",
        f"Command: `.venv/bin/python benchmarks/bench_executors.py --calls {args.calls} "
        f"--repeats {args.repeats}{baseline}`  ",
        f"Machine: {machine()}  ",
        f"Cadence: one call every 12 ms (83 Hz), a new {TP}-step {DIM}-D chunk every 100 ms; "
        f"{args.calls} calls per row, each timed alone; the run with the best p50 of "
        f"{args.repeats} per row, for {names}"
        + (", alternating, in one run." if len(sources) > 1 else ".")
        + " Rows 'as in a rollout': `make_rollout_executor` on scenarios/paper.toml "
        "(its settings and workspace, the 6D Gram-Schmidt projection), one per registered "
        "strategy.",
        "",
        f"| executor | {header} | p90 (us) | p99 (us) | max (us) |",
        "|---|" + "---:|" * (len(sources) + 3),
    ]
    for label in labels:
        cells = []
        for source in sources:
            f = _best(results[source.label], label)
            cells.append("n/a" if f is None else f"{f['p50']:.2f}")
        t = _best(results[tree.label], label)
        assert t is not None
        lines.append(
            f"| {label} | {' | '.join(cells)} | {t['p90']:.2f} | {t['p99']:.2f} | {t['max']:.1f} |"
        )
    slow = [
        label
        for label in labels
        if (_best(results[tree.label], label) or {}).get("p50", 0.0) > TARGET_US
    ]
    lines += [
        "",
        f"Target: every row's p50 under {TARGET_US:g} us on this tree"
        + (f"; above it: {', '.join(slow)}." if slow else " (met)."),
    ]
    return lines


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == CHILD_FLAG:
        child(sys.argv[2:])
    else:
        main()
