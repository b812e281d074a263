"""Save, or compare against, reference traces of the paper scenario (refactor guard).

A refactor or speed-up must keep every trace bit-identical. This script records the
scenario's demonstrations, fits the k-NN on them, runs BE / NAE / LAE / nae-paced rollouts
with and without the camera, and either saves every trace under DIR or compares the new
traces with the saved ones (``pandas.testing.assert_frame_equal(check_exact=True)`` on every
stream; the Parquet metadata, which records code versions and hashes, is not compared).

Run::

    .venv/bin/python scripts/reference_traces.py save /tmp/ref       # before the change
    .venv/bin/python scripts/reference_traces.py compare /tmp/ref    # after it

``--scenario`` picks another scenario (default scenarios/paper.toml), ``--demos N`` records
only the first N demonstrations (default: all of the scenario's). ``--ignore-columns a,b``
drops those columns from the new traces before comparing (columns a change added on
purpose; the traces must match in every other column), and ``--ignore-after-stop`` compares a
run that ended at a protective stop only up to its stop (rows with ``t`` <= the stop time),
listing it with the stop's time and cause.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import pandas as pd

from latsim.fitting import fit_knn_policy
from latsim.policy import KNNPolicy
from latsim.sim.runs import record_demos, run_rollout
from latsim.sim.scenario import load
from latsim.trace import read_trace

ROLLOUTS = [
    (strategy, 300.0, camera)
    for camera in (True, False)
    for strategy in ("be", "nae", "lae", "nae-paced")
] + [("lae", 100.0, True), ("lae", 500.0, True), ("be", 100.0, True), ("nae", 500.0, True)]


STOPS: dict[str, dict[str, object]] = {}
"""Runs that ended at a protective stop: the stop's metadata, by trace name."""


def _note_stop(name: str, path: Path) -> None:
    stop = read_trace(path).metadata.get("protective_stop")
    if stop:
        STOPS[name] = dict(stop)


def _traces(scenario_path: Path, demos: int | None, work: Path) -> dict[str, pd.DataFrame]:
    scenario = load(scenario_path)
    if demos is not None:
        scenario = replace(scenario, experiment=replace(scenario.experiment, demos=demos))
    dataset = work / "demos"
    record_demos(scenario, dataset, source=str(scenario_path))
    out: dict[str, pd.DataFrame] = {}
    for path in sorted((dataset / "traces").glob("*.parquet")):
        out[path.stem] = pd.read_parquet(path)
        _note_stop(path.stem, path)
        print(f"  {path.stem}: {len(out[path.stem])} rows", file=sys.stderr)
    fit_knn_policy(
        dataset, work / "policy", k=scenario.policy.k, processing=scenario.policy.demo_processing()
    )
    policy = KNNPolicy.load(work / "policy")
    for strategy, latency, camera in ROLLOUTS:
        name = f"rollout-{strategy}-{latency:g}ms-{'camera' if camera else 'nocamera'}"
        result = run_rollout(
            scenario, strategy, 0, policy, latency_ms=latency, render_camera=camera
        )
        path = work / f"{name}.parquet"
        result.write(path)
        out[name] = pd.read_parquet(path)
        _note_stop(name, path)
        print(f"  {name}: {result.outcome.reason}, {len(out[name])} rows", file=sys.stderr)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("action", choices=("save", "compare"))
    parser.add_argument("directory", type=Path)
    parser.add_argument("--scenario", type=Path, default=Path("scenarios/paper.toml"))
    parser.add_argument("--demos", type=int, default=None)
    parser.add_argument("--ignore-columns", default="", help="comma-separated new columns")
    parser.add_argument("--ignore-after-stop", action="store_true")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        traces = _traces(args.scenario, args.demos, Path(tmp))
    if args.action == "save":
        args.directory.mkdir(parents=True, exist_ok=True)
        for name, frame in traces.items():
            frame.to_parquet(args.directory / f"{name}.parquet")
        print(f"saved {len(traces)} traces to {args.directory}")
        return 0
    saved = {p.stem for p in args.directory.glob("*.parquet")}
    failures = sorted(saved ^ set(traces))
    ignored = [c for c in args.ignore_columns.split(",") if c]
    stopped: list[str] = []
    for name in sorted(saved & set(traces)):
        reference = pd.read_parquet(args.directory / f"{name}.parquet")
        new = traces[name].drop(columns=ignored, errors="ignore")
        stop = STOPS.get(name)
        if stop is not None and args.ignore_after_stop:
            t_stop = float(stop["t_s"])  # type: ignore[arg-type]
            print(f"STOPPED {name}: at {t_stop:.3f} s ({stop['cause']})", file=sys.stderr)
            # the stopped run's last feedback row is the stopped state at the stop instant,
            # which the reference never recorded: compare what both ran before the stop
            new = new[new["t"] < t_stop].reset_index(drop=True)
            # an inference in flight at the stop never arrives in the stopped run, so its
            # row (stamped with its start, recorded at its arrival) exists only in the reference
            in_flight = reference["stream"] == "inference"
            if "t_arrival" in reference.columns:
                in_flight &= reference["t_arrival"] >= t_stop
            reference = reference[(reference["t"] < t_stop) & ~in_flight].reset_index(drop=True)
            stopped.append(name)
        try:
            pd.testing.assert_frame_equal(new, reference, check_exact=True)
        except AssertionError as exc:
            failures.append(name)
            print(f"DIFFERS {name}: {str(exc).splitlines()[0]}", file=sys.stderr)
            for stream in sorted(set(reference["stream"]) | set(new["stream"])):
                a = new[new["stream"] == stream].reset_index(drop=True)
                b = reference[reference["stream"] == stream].reset_index(drop=True)
                if not a.equals(b):
                    print(f"  stream {stream}: {len(a)} rows, reference {len(b)}", file=sys.stderr)
    if stopped:
        print(f"{len(stopped)} runs ended at a protective stop (compared before it): {stopped}")
    if failures:
        print(f"{len(failures)} of {len(saved)} traces differ or are missing: {failures}")
        return 1
    print(f"all {len(saved)} traces identical (assert_frame_equal, check_exact=True)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
