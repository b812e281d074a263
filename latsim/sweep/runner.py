"""Run a sweep: demonstrations, the fitted policy, every rollout; resumable and parallel.

Layout of a sweep directory ``DIR``::

    DIR/cache/<demos key>/demos/          the demonstration dataset (latsim.data format)
    DIR/cache/<demos key>/policy-<key>/   the k-NN fitted on it
    DIR/runs/<run id>.parquet             the trace of every demo and rollout
    DIR/runs/<run id>.json                its metrics row, written after the trace
    DIR/summary.csv                       one row per demo and per rollout

Every file is written atomically and a run counts as done only when its ``.json`` exists,
so a killed sweep reruns only what it had not finished and ends with the same summary as
an uninterrupted one. The cache keys are content hashes of the parameters that shape the
demonstrations and the policy, so editing only the rollout grid reuses them.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from latsim.atomic import write_bytes_atomic, write_json_atomic
from latsim.data import create_dataset, list_episodes, refresh_dataset_summary, write_episode
from latsim.errors import ConfigError, DataError
from latsim.fitting import fit_knn_policy
from latsim.metrics import SUMMARY_COLUMNS, metrics_from_trace, metrics_row
from latsim.policy import KNNPolicy
from latsim.sim.runs import demo_name, record_demo, run_rollout
from latsim.sim.scenario import Scenario, load
from latsim.sweep.plan import RunSpec, demo_specs, demos_key, policy_key, rollout_specs
from latsim.trace import read_trace

Progress = Callable[[int, int, RunSpec, dict[str, Any] | None], None]
"""Called after each run: (done so far, total, the run, its row or None if it was skipped)."""


@dataclass(frozen=True, slots=True)
class SweepPaths:
    """Where a sweep keeps its files."""

    root: Path
    demos: Path
    policy: Path

    @property
    def runs(self) -> Path:
        return self.root / "runs"

    @property
    def summary(self) -> Path:
        return self.root / "summary.csv"

    @classmethod
    def of(cls, root: Path, scenario: Scenario) -> SweepPaths:
        cache = root / "cache" / demos_key(scenario)
        return cls(root, cache / "demos", cache / f"policy-{policy_key(scenario)}")


# -- one run (runs in a worker process) -----------------------------------------------------

_WORKER: dict[str, Any] = {}


def _worker_state(scenario_path: str, policy_dir: str | None) -> tuple[Scenario, KNNPolicy | None]:
    """Scenario and policy, loaded once per worker process."""
    key = (scenario_path, policy_dir)
    if _WORKER.get("key") != key:
        _WORKER["key"] = key
        _WORKER["scenario"] = load(scenario_path)
        _WORKER["policy"] = None if policy_dir is None else KNNPolicy.load(policy_dir)
    return _WORKER["scenario"], _WORKER["policy"]


def execute_run(
    spec: RunSpec, scenario_path: str, runs_dir: str, policy_dir: str | None, demos_dir: str | None
) -> dict[str, Any]:
    """Run *spec*, write its trace then its metrics row (both atomically), return the row."""
    scenario, policy = _worker_state(scenario_path, policy_dir)
    runs = Path(runs_dir)
    if spec.kind == "demo":
        if spec.demo_index is None or demos_dir is None:
            raise ConfigError(f"demo run {spec.run_id} needs its index and the demos directory")
        demo = record_demo(scenario, spec.demo_index)
        result = demo.run
        name = demo_name(spec.demo_index)
        if not (Path(demos_dir) / "episodes" / name).exists():
            write_episode(demos_dir, demo.episode, name)
    else:
        if policy is None:
            raise ConfigError("a rollout needs the fitted policy")
        assert spec.latency_ms is not None
        result = run_rollout(scenario, spec.strategy, spec.seed, policy, latency_ms=spec.latency_ms)
    trace_path = runs / f"{spec.run_id}.parquet"
    result.write(trace_path)
    row = metrics_row(metrics_from_trace(read_trace(trace_path)))
    row["run_id"] = spec.run_id
    write_json_atomic(runs / f"{spec.run_id}.json", row)
    return row


# -- the sweep -----------------------------------------------------------------------------


def _finished(runs: Path, spec: RunSpec) -> dict[str, Any] | None:
    path = runs / f"{spec.run_id}.json"
    if not path.exists():
        return None
    try:
        row: dict[str, Any] = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise DataError(f"{path}: not valid JSON ({exc}); delete it to rerun that run") from exc
    return row


def _execute_all(
    specs: list[RunSpec],
    scenario_path: str,
    paths: SweepPaths,
    policy_dir: str | None,
    jobs: int,
    progress: Progress | None,
    done_before: int,
    total: int,
) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    todo: list[RunSpec] = []
    count = done_before
    for spec in specs:
        row = _finished(paths.runs, spec)
        if row is None:
            todo.append(spec)
            continue
        rows.append(row)
        count += 1
        if progress is not None:
            progress(count, total, spec, None)
    args = (scenario_path, str(paths.runs), policy_dir, str(paths.demos))
    if jobs <= 1 or len(todo) <= 1:
        for spec in todo:
            row = execute_run(spec, *args)
            rows.append(row)
            count += 1
            if progress is not None:
                progress(count, total, spec, row)
        return rows
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        pending: dict[Future[dict[str, Any]], RunSpec] = {
            pool.submit(execute_run, spec, *args): spec for spec in todo
        }
        while pending:
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in finished:
                spec = pending.pop(future)
                row = future.result()
                rows.append(row)
                count += 1
                if progress is not None:
                    progress(count, total, spec, row)
    return rows


def run_sweep(
    scenario_path: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    jobs: int | None = None,
    progress: Progress | None = None,
) -> pd.DataFrame:
    """Record the demos, fit the policy, run every rollout, write ``summary.csv``.

    :param jobs: worker processes (default: the CPU count).
    :returns: the summary table.
    """
    scenario_file = Path(scenario_path).resolve()
    scenario = load(scenario_file)
    root = Path(out)
    paths = SweepPaths.of(root, scenario)
    paths.runs.mkdir(parents=True, exist_ok=True)
    workers = jobs if jobs is not None else max(1, os.cpu_count() or 1)
    demos, rollouts = demo_specs(scenario), rollout_specs(scenario)
    total = len(demos) + len(rollouts)

    create_dataset(
        paths.demos,
        f"{scenario.name}-demos",
        source_scenario=str(scenario_file),
        extra={"demos_key": demos_key(scenario)},
        exist_ok=True,
    )
    demo_rows = _execute_all(demos, str(scenario_file), paths, None, workers, progress, 0, total)
    if len(list_episodes(paths.demos)) != len(demos):
        raise DataError(
            f"{paths.demos}: expected {len(demos)} demo episodes, found "
            f"{len(list_episodes(paths.demos))}; delete the cache directory to re-record"
        )
    refresh_dataset_summary(paths.demos)
    if not (paths.policy / "policy.json").exists():
        fit_knn_policy(paths.demos, paths.policy, k=scenario.policy.k)
    rollout_rows = _execute_all(
        rollouts,
        str(scenario_file),
        paths,
        str(paths.policy),
        workers,
        progress,
        len(demos),
        total,
    )
    summary = summary_frame(demo_rows + rollout_rows)
    write_bytes_atomic(paths.summary, summary.to_csv(index=False).encode())
    return summary


def summary_frame(rows: Iterable[dict[str, Any]]) -> pd.DataFrame:
    """The summary table: documented columns, demos first, then rollouts in grid order."""
    frame = pd.DataFrame(list(rows))
    missing = [c for c in SUMMARY_COLUMNS if c not in frame.columns]
    if missing:
        raise DataError(f"run rows lack summary columns {missing}")
    order = {"demo": 0, "be": 1, "nae": 2, "lae": 3}
    frame = frame.assign(
        _kind=frame["kind"].map({"demo": 0, "rollout": 1}),
        _strategy=frame["strategy"].map(lambda s: order.get(s, 9)),
        _latency=frame["inference_latency_ms"].fillna(-1.0),
    ).sort_values(["_kind", "_latency", "_strategy", "strategy", "seed"], kind="stable")
    return frame.loc[:, list(SUMMARY_COLUMNS)].reset_index(drop=True)


def print_progress(stream: Any = sys.stderr) -> Progress:
    """A progress callback printing one line per run with the elapsed time."""
    started = time.perf_counter()

    def report(done: int, total: int, spec: RunSpec, row: dict[str, Any] | None) -> None:
        elapsed = time.perf_counter() - started
        if row is None:
            state = "done earlier"
        elif row["success"]:
            state = f"seated, {row['task_duration_s']:.1f} s"
        else:
            state = "FAILED"
        print(f"[{done:4d}/{total}] {spec.run_id}: {state} ({elapsed:.0f} s)", file=stream)

    return report
