"""Speed of the simulated cell: one closed-loop rollout with the k-NN policy.

Records the smoke scenario's demonstrations, fits the paper's k-NN on them, then times
rollouts under LAE at 100 ms inference latency (the most inferences per second of the
paper's conditions) with and without camera rendering, and reports how many times faster
than real time they run on one core (best of the repeats).

The rollout timed is picked by rule, not by hand: the first seed whose rollout seats the
stud both with and without the camera (``--max-seed`` bounds the search; if no seed does,
the first that seats without it), so the two cases are the same task done to the end.

``--baseline REV`` measures the base revision *REV* too, back to back in the same run: the
base is exported into a temporary directory and every measurement runs as a child process
importing latsim from one tree or the other, alternating base and tree, so a change in the
machine's load hits both. Both use the policy fitted once by this tree (the policy format
is the same) and the same seed. The report puts each figure beside the base's.

A second, instrumented rollout per case splits the wall time by component (each timed
method wrapped with ``perf_counter``), so the report shows where the time goes and which
part of it does not depend on the plant model or the policy at all.

Run: ``.venv/bin/python benchmarks/bench_sim.py [--repeats N] [--baseline REV]``; a quick
check that the script works: ``--repeats 1 --seed 0 --timeout 2 --no-report``.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import replace
from pathlib import Path
from typing import Any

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
SCENARIO = "scenarios/smoke.toml"
STRATEGY, LATENCY_MS = "lae", 100.0

# (component, module, owner, attribute): wall time spent inside owner.attribute is charged
# to the component, exclusive of the other timed methods it calls. Looked up by name, so a
# revision without one of them simply does not charge it.
TIMED: tuple[tuple[str, str, str, str], ...] = (
    ("plant: controller, contact, F/T input (every 4 ms cycle)", "latsim.plant", "Plant",
     "advance_to_tick"),
    ("F/T output samples (read once per observation)", "latsim.plant", "FTSensorModel",
     "samples_after"),
    ("camera render", "latsim.plant", "Plant", "render"),
    ("HOG encode", "latsim.runtime.loop", "", "encode_image_hog"),
    ("observation assembly", "latsim.runtime", "Runtime", "_observe"),
    ("policy: k-NN predict", "latsim.policy", "KNNPolicy", "predict"),
    ("executor: command, on_chunk, wants_inference", "latsim.execution", "ExecutorBase",
     "command"),
    ("executor: command, on_chunk, wants_inference", "latsim.execution", "ExecutorBase",
     "on_chunk"),
    ("executor: command, on_chunk, wants_inference", "latsim.execution", "ExecutorBase",
     "wants_inference"),
    ("trace rows and table", "latsim.trace", "TraceRecorder", "add"),
    ("trace rows and table", "latsim.sim.runs", "", "_finish_trace"),
)
GLUE = "SimPy events, EGM loop and glue"
FIXED = ("executor: command, on_chunk, wants_inference", "trace rows and table", GLUE)
"""Costs that stay whatever the plant model and the policy cost."""


# -- the child: runs in the source tree being measured ------------------------------------


@contextmanager
def instrumented() -> Iterator[dict[str, float]]:
    """Charge the wall time of every :data:`TIMED` method to its component while inside,
    exclusive of the timed methods it calls (the plant runs inside observe, for one)."""
    spent: dict[str, float] = defaultdict(float)
    nested: list[float] = []  # per active timed call: time spent in timed calls inside it
    originals = []
    for component, module_name, owner_name, name in TIMED:
        module = importlib.import_module(module_name)
        owner = getattr(module, owner_name) if owner_name else module
        original = getattr(owner, name, None)
        if original is None:
            continue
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


def _scenario(path: str, timeout: float | None) -> Any:
    from latsim.sim.scenario import load

    scenario = load(path)
    if timeout is not None:
        scenario = replace(scenario, setup=replace(scenario.setup, timeout_s=timeout))
    return scenario


def _rollout(scenario: Any, policy: Any, seed: int, camera: bool) -> Any:
    from latsim.sim.runs import run_rollout

    return run_rollout(
        scenario, STRATEGY, seed, policy, latency_ms=LATENCY_MS, render_camera=camera
    )


def child_prepare(args: argparse.Namespace) -> dict[str, Any]:
    """Record the demos, fit the policy into ``--work``, pick the seed (unless given)."""
    from latsim.fitting import fit_knn_policy
    from latsim.policy import KNNPolicy
    from latsim.sim.runs import record_demos

    work = Path(args.work)
    scenario = _scenario(args.scenario, args.timeout)
    record_demos(scenario, work / "demos")
    fit_knn_policy(work / "demos", work / "policy")
    if args.seed is not None:
        return {"seed": args.seed, "rule": "given"}
    policy = KNNPolicy.load(work / "policy")
    first_without: int | None = None
    for seed in range(args.max_seed + 1):
        if _rollout(scenario, policy, seed, False).outcome.reason != "seated":
            continue
        if first_without is None:
            first_without = seed
        if _rollout(scenario, policy, seed, True).outcome.reason == "seated":
            return {"seed": seed, "rule": "first seed seated with and without the camera"}
    if first_without is None:
        raise SystemExit(f"no seed 0..{args.max_seed} seats the stud; raise --max-seed")
    return {
        "seed": first_without,
        "rule": f"no seed 0..{args.max_seed} seats with the camera: the first seated "
        "without it",
    }


def child_time(args: argparse.Namespace) -> dict[str, Any]:
    """One warm-up rollout per case, then ``--runs`` timed ones; the best of each case."""
    from latsim.policy import KNNPolicy

    scenario = _scenario(args.scenario, args.timeout)
    policy = KNNPolicy.load(Path(args.work) / "policy")
    from _report import python_loop_seconds

    out: dict[str, Any] = {"loop_s": min(python_loop_seconds() for _ in range(2))}
    for camera in (True, False):
        _rollout(scenario, policy, args.seed, camera)  # warm: caches, compiled kernels
        best: dict[str, Any] | None = None
        for _ in range(args.runs):
            t0 = time.perf_counter()
            result = _rollout(scenario, policy, args.seed, camera)
            wall = time.perf_counter() - t0
            if best is None or wall < best["wall_s"]:
                best = {
                    "wall_s": wall,
                    "simulated_s": result.outcome.end_s,
                    "reason": result.outcome.reason,
                    "inferences": result.metadata["inferences"],
                }
        out["camera" if camera else "nocamera"] = best
    return out


def child_split(args: argparse.Namespace) -> dict[str, Any]:
    """Instrumented rollouts: seconds per component, the least disturbed of ``--runs``."""
    from latsim.policy import KNNPolicy

    scenario = _scenario(args.scenario, args.timeout)
    policy = KNNPolicy.load(Path(args.work) / "policy")
    out: dict[str, Any] = {}
    for camera in (True, False):
        _rollout(scenario, policy, args.seed, camera)
        best: tuple[float, dict[str, float]] | None = None
        for _ in range(args.runs):
            with instrumented() as spent:
                t0 = time.perf_counter()
                result = _rollout(scenario, policy, args.seed, camera)
                wall = time.perf_counter() - t0
            parts = dict(spent)
            parts[GLUE] = wall - sum(parts.values())
            if best is None or wall < sum(best[1].values()):
                best = (result.outcome.end_s, parts)
        assert best is not None
        out["camera" if camera else "nocamera"] = {"simulated_s": best[0], "parts": best[1]}
    return out


def child_main(argv: list[str]) -> None:
    check_child_imports()
    parser = argparse.ArgumentParser()
    parser.add_argument("mode", choices=("prepare", "time", "split"))
    parser.add_argument("--work", required=True)
    parser.add_argument("--scenario", default=SCENARIO)
    parser.add_argument("--seed", type=int)
    parser.add_argument("--max-seed", type=int, default=40)
    parser.add_argument("--runs", type=int, default=1)
    parser.add_argument("--timeout", type=float)
    args = parser.parse_args(argv)
    mode = {"prepare": child_prepare, "time": child_time, "split": child_split}[args.mode]
    answer(mode(args))


# -- the parent: alternates the sources, writes the report --------------------------------

CASES = (("camera", "with camera rendering + HOG"), ("nocamera", "without camera rendering"))


def _common(args: argparse.Namespace) -> list[str]:
    extra = ["--scenario", args.scenario]
    if args.timeout is not None:
        extra += ["--timeout", str(args.timeout)]
    return extra


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=5, help="timed rollouts per case")
    parser.add_argument("--baseline", metavar="REV", help="also measure this git revision")
    parser.add_argument("--seed", type=int, help="the rollout's seed (default: by the rule)")
    parser.add_argument("--max-seed", type=int, default=40, help="last seed the rule tries")
    parser.add_argument("--scenario", default=SCENARIO, help="scenario (relative to a tree)")
    parser.add_argument("--timeout", type=float, help="cut every rollout at this time (s)")
    parser.add_argument("--no-report", action="store_true", help="print, do not write")
    args = parser.parse_args()
    with ExitStack() as stack:
        sources: list[Source] = [tree_source()]
        if args.baseline:
            sources.insert(0, stack.enter_context(checkout(args.baseline)))
        work = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="bench-sim-")))
        tree = sources[-1]
        prep = ["prepare", "--work", str(work), "--max-seed", str(args.max_seed)]
        if args.seed is not None:
            prep += ["--seed", str(args.seed)]
        picked = run_child(tree, SCRIPT, prep + _common(args))
        seed = int(picked["seed"])
        print(f"seed {seed} ({picked['rule']})", file=sys.stderr)
        timing: dict[str, list[dict[str, Any]]] = {s.label: [] for s in sources}
        split: dict[str, list[dict[str, Any]]] = {s.label: [] for s in sources}
        common = ["--work", str(work), "--seed", str(seed), *_common(args)]
        for repeat in range(args.repeats):
            for source in sources:  # alternating: base, tree, base, tree, ...
                timing[source.label].append(run_child(source, SCRIPT, ["time", *common]))
                print(f"round {repeat + 1}: {source.label} timed", file=sys.stderr)
        for source in sources:
            runs = ["--runs", str(max(1, min(3, args.repeats)))]
            split[source.label].append(run_child(source, SCRIPT, ["split", *common, *runs]))
    lines = report(args, sources, seed, picked["rule"], timing, split)
    print("\n".join(lines))
    if not args.no_report:
        from _report import write_section

        write_section("sim", "\n".join(lines))


def _best(runs: list[dict[str, Any]], case: str) -> dict[str, Any]:
    return min((run[case] for run in runs), key=lambda r: r["wall_s"])


def report(
    args: argparse.Namespace,
    sources: list[Source],
    seed: int,
    rule: str,
    timing: dict[str, list[dict[str, Any]]],
    split: dict[str, list[dict[str, Any]]],
) -> list[str]:
    from _report import machine

    loop_s = min(run["loop_s"] for runs in timing.values() for run in runs)
    baseline = f" --baseline {args.baseline}" if args.baseline else ""
    names = " and ".join(f"{s.label} ({s.revision})" for s in sources)
    lines = [
        "## Simulated rollout speed",
        "",
        f"Command: `.venv/bin/python benchmarks/bench_sim.py --repeats {args.repeats}"
        f"{baseline}`  ",
        f"Machine: {machine()}; one process, one core; a 10-million-step pure-Python loop "
        f"takes {loop_s:.2f} s here.  ",
        f"Rollout: {args.scenario} (the paper's cell), k-NN fitted on its demos, "
        f"{STRATEGY.upper()} at {LATENCY_MS:g} ms inference latency, seed {seed} ({rule}); "
        f"best of {args.repeats}, measured for {names}"
        + (", alternating, in one run." if len(sources) > 1 else "."),
        "",
        "| case | source | simulated (s) | end | wall (s) | x real time | inferences |",
        "|---|---|---:|---|---:|---:|---:|",
    ]
    for case, label in CASES:
        for source in sources:
            best = _best(timing[source.label], case)
            factor = best["simulated_s"] / best["wall_s"]
            lines.append(
                f"| {label} | {source.label} | {best['simulated_s']:.2f} | {best['reason']} | "
                f"{best['wall_s']:.3f} | {factor:.0f} | {best['inferences']} |"
            )
    if len(sources) > 1:
        ratios = []
        for case, label in CASES:
            base = _best(timing[sources[0].label], case)["wall_s"]
            new = _best(timing[sources[-1].label], case)["wall_s"]
            ratios.append(f"{label}: {base / new:.1f}x")
        lines += ["", "Speed-up over the base: " + "; ".join(ratios) + "."]
    lines += [
        "",
        "Targets (issue 14): at least 50x real time with the camera, 150x without.",
        "",
        "Where the time goes (the same rollout instrumented, the least disturbed of up to 3; "
        "wall ms per simulated second, so 20 ms/s is 50x and 6.7 ms/s is 150x):",
        "",
    ]
    columns = [(source, case, label) for case, label in CASES for source in sources]
    lines += [
        "| component | "
        + " | ".join(f"{label}, {source.label}" for source, _, label in columns)
        + " |",
        "|---|" + "---:|" * len(columns),
    ]
    components = list(dict.fromkeys([c for c, *_ in TIMED] + [GLUE]))
    cells = {}
    for source, case, _ in columns:
        entry = split[source.label][0][case]
        cells[(source.label, case)] = (entry["simulated_s"], entry["parts"])
    for name in components:
        row = [
            f"{1000 * parts.get(name, 0.0) / simulated:.2f}"
            for simulated, parts in (cells[(s.label, c)] for s, c, _ in columns)
        ]
        lines.append(f"| {name} | " + " | ".join(row) + " |")
    totals = [
        1000 * sum(parts.values()) / simulated
        for simulated, parts in (cells[(s.label, c)] for s, c, _ in columns)
    ]
    lines.append("| **total** | " + " | ".join(f"**{t:.2f}**" for t in totals) + " |")
    fixed = []
    for source, case, label in columns:
        simulated, parts = cells[(source.label, case)]
        ms = 1000 * sum(parts.get(name, 0.0) for name in FIXED) / simulated
        fixed.append(f"{ms:.2f} ms/s ({label}, {source.label}; at most {1000 / ms:.0f}x)")
    lines += [
        "",
        "Costs that do not depend on the plant model or the policy (executor, trace, SimPy "
        "and the EGM loop), with the speed a free plant and a free policy would allow: "
        + "; ".join(fixed)
        + ".",
    ]
    return lines


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == CHILD_FLAG:
        child_main(sys.argv[2:])
    else:
        main()
