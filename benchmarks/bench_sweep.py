"""Speed of the paper sweep end to end, phase by phase: demos, fit, rollouts, report.

Runs ``latsim sweep scenarios/paper.toml`` (as :func:`latsim.sweep.runner.run_sweep` with
the CLI's defaults, then :func:`latsim.report.build_report`) into a fresh directory and
times each phase: recording the demonstrations, fitting the policy, the rollouts and the
report (in the sweep's process, as ``latsim sweep`` builds it, and once more as ``latsim
report DIR`` in a process of its own, start-up included). Compiled kernels are warm (a
short run before the timed sweep fills numba's on-disk cache, as any earlier sweep or test
run would have).

``--baseline REV`` measures the base revision *REV* too, back to back in the same run
(exported into a temporary directory, every sweep a child process importing latsim from one
tree or the other, alternating), and the report puts each phase beside the base's. The
sweep's ``summary.csv`` of both is compared byte for byte.

Run: ``.venv/bin/python benchmarks/bench_sweep.py [--repeats N] [--baseline REV]``; a quick
check that the script works: ``--scenario scenarios/smoke.toml --no-report``.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from contextlib import ExitStack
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
SCENARIO = "scenarios/paper.toml"
PHASES = ("start-up (imports)", "demos", "fit", "rollouts", "report")
STANDALONE = "report, own process"
"""``latsim report DIR`` on the finished sweep in a process of its own (start-up included)."""


def child_warm(args: argparse.Namespace) -> dict[str, Any]:
    """A short camera rollout on a tiny demo set: compiles (or loads) every kernel."""
    from dataclasses import replace

    from latsim.fitting import fit_knn_policy
    from latsim.policy import KNNPolicy
    from latsim.sim.runs import record_demos, run_rollout
    from latsim.sim.scenario import load

    t0 = time.perf_counter()
    scenario = load("scenarios/smoke.toml")
    scenario = replace(
        scenario,
        experiment=replace(scenario.experiment, demos=1),
        setup=replace(scenario.setup, timeout_s=1.0),
    )
    with tempfile.TemporaryDirectory() as tmp:
        record_demos(scenario, Path(tmp) / "demos")
        fit_knn_policy(Path(tmp) / "demos", Path(tmp) / "policy")
        run_rollout(scenario, "lae", 0, KNNPolicy.load(Path(tmp) / "policy"), latency_ms=100)
    return {"warm_s": time.perf_counter() - t0}


def child_compile(args: argparse.Namespace) -> dict[str, Any]:
    """First use of the compiled kernels: numba's import, then each kernel set's compile
    (or cache load), timed alone (a revision without one of them reports 0 for it)."""
    t0 = time.perf_counter()
    import numba  # noqa: F401

    out: dict[str, Any] = {"import_s": time.perf_counter() - t0, "kernels": {}}
    for name, module in (
        ("controller", "latsim.plant.controller"),
        ("contact", "latsim.plant.contact"),
        ("F/T", "latsim.plant.ft_sensor"),
        ("camera", "latsim.plant.camera"),
        # last of the plant's: the others are loaded by then, so this is the cycle kernel
        ("cycle", "latsim.plant.plant"),
        ("HOG", "latsim.sensing.hog"),
        ("lae-blend", "latsim.execution.switching"),
        ("ALAE estimator", "latsim.calibration.online"),
        ("k-NN policy", "latsim.policy"),
    ):
        compile_kernels = getattr(importlib.import_module(module), "compile_kernels", None)
        t1 = time.perf_counter()
        if compile_kernels is not None:
            compile_kernels()
        out["kernels"][name] = time.perf_counter() - t1
    out["compile_s"] = sum(out["kernels"].values())
    return out


def child_sweep(args: argparse.Namespace) -> dict[str, Any]:
    """One sweep into a fresh directory, timed phase by phase."""
    t0 = time.perf_counter()
    import latsim.sweep.runner as runner
    from latsim.report import build_report

    spent: dict[str, float] = {"start-up (imports)": time.perf_counter() - t0}
    calls: list[str] = []
    execute_all = runner._execute_all
    fitted_policy = runner._fitted_policy

    def timed(phase: Callable[[], str], work: Callable[..., Any]) -> Callable[..., Any]:
        def wrapper(*a: Any, **k: Any) -> Any:
            name = phase()
            t0 = time.perf_counter()
            try:
                return work(*a, **k)
            finally:
                spent[name] = spent.get(name, 0.0) + time.perf_counter() - t0

        return wrapper

    def execute_phase() -> str:
        calls.append("run")
        return "demos" if len(calls) == 1 else "rollouts"

    runner._execute_all = timed(execute_phase, execute_all)  # type: ignore[assignment]
    runner._fitted_policy = timed(lambda: "fit", fitted_policy)  # type: ignore[assignment]
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        out = Path(tmp) / "sweep"
        t0 = time.perf_counter()
        runner.run_sweep(args.scenario, out, jobs=args.jobs)
        sweep_s = time.perf_counter() - t0 + spent["start-up (imports)"]
        t1 = time.perf_counter()
        build_report(out)
        spent["report"] = time.perf_counter() - t1
        t2 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "latsim.cli", "report", str(out)],
            check=True,
            stdout=subprocess.DEVNULL,
        )
        spent[STANDALONE] = time.perf_counter() - t2
        summary = hashlib.sha256((out / "summary.csv").read_bytes()).hexdigest()
        # the fitted k-NN's arrays (its policy.json records paths and code versions)
        arrays = sorted(out.glob("cache/*/policy-*/arrays.npz"))
        policy = hashlib.sha256(b"".join(a.read_bytes() for a in arrays)).hexdigest()
    return {
        "phases": spent,
        "sweep_s": sweep_s,
        "summary_sha256": summary,
        "policy_arrays_sha256": policy,
    }


def child_main(argv: list[str]) -> None:
    check_child_imports()
    parser = argparse.ArgumentParser()
    parser.add_argument("mode", choices=("warm", "compile", "sweep"))
    parser.add_argument("--scenario", default=SCENARIO)
    parser.add_argument("--jobs", type=int)
    args = parser.parse_args(argv)
    modes = {"warm": child_warm, "compile": child_compile, "sweep": child_sweep}
    answer(modes[args.mode](args))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=1, help="sweeps per source")
    parser.add_argument("--baseline", metavar="REV", help="also measure this git revision")
    parser.add_argument("--scenario", default=SCENARIO, help="scenario (relative to a tree)")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="workers")
    parser.add_argument("--no-report", action="store_true", help="print, do not write")
    args = parser.parse_args()
    common = ["--scenario", args.scenario, "--jobs", str(args.jobs)]
    results: dict[str, list[dict[str, Any]]] = {}
    warm: dict[str, float] = {}
    with ExitStack() as stack:
        sources: list[Source] = [tree_source()]
        if args.baseline:
            sources.insert(0, stack.enter_context(checkout(args.baseline)))
        # the kernels' first use in a fresh clone (empty cache), then from the cache
        cache = stack.enter_context(tempfile.TemporaryDirectory(prefix="numba-cache-"))
        compiled = [
            run_child(sources[-1], SCRIPT, ["compile"], {"NUMBA_CACHE_DIR": cache})
            for _ in range(2)
        ]
        for source in sources:
            warm[source.label] = run_child(source, SCRIPT, ["warm"])["warm_s"]
            results[source.label] = []
        for repeat in range(args.repeats):
            for source in sources:
                result = run_child(source, SCRIPT, ["sweep", *common])
                results[source.label].append(result)
                print(
                    f"round {repeat + 1}: {source.label}: {result['sweep_s']:.1f} s sweep",
                    file=sys.stderr,
                )
    lines = report(args, sources, results, warm, compiled)
    print("\n".join(lines))
    if not args.no_report:
        from _report import write_section

        write_section("sweep", "\n".join(lines))


def _committed_summary() -> str:
    path = Path(__file__).resolve().parents[1] / "reports" / "paper" / "summary.csv"
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else "none"


def report(
    args: argparse.Namespace,
    sources: list[Source],
    results: dict[str, list[dict[str, Any]]],
    warm: dict[str, float],
    compiled: list[dict[str, float]],
) -> list[str]:
    from _report import machine

    baseline = f" --baseline {args.baseline}" if args.baseline else ""
    best = {
        label: min(runs, key=lambda r: r["sweep_s"] + r["phases"]["report"])
        for label, runs in results.items()
    }
    names = " and ".join(f"{s.label} ({s.revision})" for s in sources)
    lines = [
        "## Paper sweep, phase by phase",
        "",
        f"Command: `.venv/bin/python benchmarks/bench_sweep.py --repeats {args.repeats}"
        f"{baseline}`  ",
        f"Machine: {machine()}; `{args.scenario}` swept with {args.jobs} worker processes "
        "into a fresh directory, compiled kernels warm; wall seconds, the best of "
        f"{args.repeats} sweep(s) per source, measured for {names}"
        + (", alternating, in one run." if len(sources) > 1 else "."),
        "",
        "| phase | " + " | ".join(s.label for s in sources) + " |",
        "|---|" + "---:|" * len(sources),
    ]
    for phase in PHASES:
        cells = [f"{best[s.label]['phases'].get(phase, 0.0):.1f}" for s in sources]
        lines.append(f"| {phase} | " + " | ".join(cells) + " |")
    sweep = [f"**{best[s.label]['sweep_s']:.1f}**" for s in sources]
    lines.append("| **sweep (start-up to summary.csv)** | " + " | ".join(sweep) + " |")
    alone = [f"{best[s.label]['phases'].get(STANDALONE, 0.0):.1f}" for s in sources]
    lines.append(f"| {STANDALONE} (`latsim report DIR`) | " + " | ".join(alone) + " |")
    lines += [
        "",
        "The warm-up run before (compiles or loads the kernels, tiny demo set and rollout): "
        + ", ".join(f"{warm[s.label]:.1f} s ({s.label})" for s in sources)
        + ".",
    ]
    cold, cached = compiled
    each = ", ".join(
        f"{name} {seconds:.2f} s / {cached['kernels'][name]:.2f} s"
        for name, seconds in cold["kernels"].items()
    )
    lines.append(
        f"First use of the compiled kernels in {sources[-1].label}: numba's import "
        f"{cold['import_s']:.2f} s, then {cold['compile_s']:.2f} s to compile them with an empty "
        f"cache (once per clone: numba keeps them on disk) and {cached['compile_s']:.2f} s to "
        f"load them from the cache in a later process (compile / load: {each})."
    )
    if len(sources) > 1:
        digests = {best[s.label]["summary_sha256"] for s in sources}
        same = "identical" if len(digests) == 1 else "DIFFERENT"
        arrays = {best[s.label].get("policy_arrays_sha256") for s in sources}
        fitted = "identical" if len(arrays) == 1 else "DIFFERENT"
        lines.append(f"summary.csv of the two sweeps: {same}; the policy's arrays: {fitted}.")
    lines.append(
        "summary.csv SHA-256 "
        + ", ".join(f"{best[s.label]['summary_sha256'][:16]} ({s.label})" for s in sources)
        + f"; the committed reports/paper/summary.csv: {_committed_summary()[:16]}."
    )
    lines += [
        "",
        "Target (issue 14): the sweep in under 40 s on 2 cores, the report well under 10 s.",
    ]
    return lines


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == CHILD_FLAG:
        child_main(sys.argv[2:])
    else:
        main()
