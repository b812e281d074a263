"""Run a sweep: demonstrations, the fitted policy, every rollout; resumable and parallel.

Layout of a sweep directory ``DIR``::

    DIR/cache/<demos key>/demos/          the demonstration dataset (latsim.data format)
    DIR/cache/<demos key>/policy-<key>/   the k-NN fitted on it
    DIR/runs/<run id>.parquet             the trace of every demo and rollout
    DIR/runs/<run id>.json                its metrics row, written after the trace
    DIR/summary.csv                       one row per demo and per rollout
    DIR/summary.json                      what produced summary.csv (below)

Every file is written atomically. A run counts as done only when its trace and its metrics
row are both present, valid and record the *run key* expected now
(:mod:`latsim.sweep.results`): a content hash of the scenario parameters that shape the
run, the run's strategy, latency and seed (or demo index), the fitted policy's content
hash and the code version (:mod:`latsim.sim.keys`). A run whose files are missing or
invalid is rerun, naming the file and why; one whose key differs (the scenario, the
policy or the code changed since) is *stale* and rerun, and the sweep says how many. So
a killed sweep reruns only what it had not finished and ends with the same summary as an
uninterrupted one, and an edited scenario never reuses results it did not produce.

The cache keys are content hashes of the parameters that shape the demonstrations and the
policy (and the code version), so editing only the rollout grid reuses them, and editing
e.g. ``[controller]`` records the demos afresh into a new cache directory.

``summary.json`` records what produced ``summary.csv``: ``scenario_sha256``
(:meth:`Scenario.digest`), ``scenario`` (name), ``code_version``, ``demos_key``,
``policy_key``, ``policy_sha256``, ``run_count``, ``run_keys`` (run id -> run key, in
summary order) and ``summary_sha256`` (SHA-256 of summary.csv's bytes). It is written
after summary.csv; both are rewritten by every finished sweep. ``docs/sweeps.md`` has
the details.
"""

from __future__ import annotations

import hashlib
import math
import os
import signal
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import pandas as pd

from latsim.atomic import write_bytes_atomic, write_json_atomic
from latsim.calibration.online import compile_kernels as compile_estimator_kernels
from latsim.data import (
    Episode,
    ProcessedDemos,
    create_dataset,
    list_episodes,
    process_episode,
    refresh_dataset_summary,
    write_episode,
)
from latsim.errors import ConfigError, DataError, Interrupted
from latsim.execution import STRATEGIES
from latsim.execution.switching import compile_kernels as compile_execution_kernels
from latsim.fitting import fit_knn_policy
from latsim.metrics import NUMBER_COLUMNS, SUMMARY_COLUMNS, metrics_from_trace, metrics_row
from latsim.metrics import preload as preload_metrics
from latsim.plant import compile_kernels as compile_plant_kernels
from latsim.policy import ARRAYS_FILE, POLICY_FILE, KNNPolicy
from latsim.policy import compile_kernels as compile_policy_kernels
from latsim.provenance import code_version
from latsim.sensing.hog import compile_kernels as compile_hog_kernels
from latsim.sim.keys import dataset_provenance
from latsim.sim.runs import demo_name, record_demo, run_rollout
from latsim.sim.scenario import Scenario, load
from latsim.sweep.plan import (
    RunSpec,
    demo_specs,
    demos_key,
    duplicate_entries,
    policy_key,
    rollout_specs,
)
from latsim.sweep.pool import InterruptiblePool, WorkerDied, default_workers
from latsim.sweep.results import (
    ERROR_KEY,
    ERROR_REASON,
    RUN_KEY,
    RunState,
    encode_row,
    finished_run,
    policy_sha256,
    run_provenance,
)
from latsim.trace import read_trace, write_trace

POLICY_FILES = (POLICY_FILE, ARRAYS_FILE)
"""The files of a fitted policy directory."""

Progress = Callable[[int, int, RunSpec, dict[str, Any] | None], None]
"""Called after each run: (done so far, total, the run, its row or None if it was skipped)."""

Notify = Callable[[str], None]
"""Called with each message of a sweep (duplicate grid entries, stale or invalid runs)."""

MAX_PROBLEM_LINES = 10
"""Invalid runs named one per line; beyond that, one line says how many more."""

PROCESSED_KEY = "_processed_demo"
"""Key of a demo's training rows in the row :func:`execute_run` returns (taken out before
the row is kept): the fit uses them instead of reading and processing the episode again."""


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

    @property
    def summary_provenance(self) -> Path:
        """``summary.json``: what produced ``summary.csv``."""
        return self.root / "summary.json"

    @classmethod
    def of(cls, root: Path, scenario: Scenario) -> SweepPaths:
        cache = root / "cache" / demos_key(scenario)
        return cls(root, cache / "demos", cache / f"policy-{policy_key(scenario)}")


@dataclass(frozen=True, slots=True)
class RunInputs:
    """What the runs of one sweep phase share (sent to every worker).

    The digests pin the scenario and the policy the sweep planned with: a worker that
    loads different ones (the file was edited during the sweep) refuses to run.
    """

    scenario_path: str
    scenario_sha256: str
    runs_dir: str
    demos_dir: str
    policy_dir: str | None = None
    policy_sha256: str | None = None


# -- one run (runs in a worker process) -----------------------------------------------------

_WORKER: dict[str, Any] = {}


def _worker_state(inputs: RunInputs) -> tuple[Scenario, KNNPolicy | None]:
    """Scenario and policy, loaded once per worker process (and again when they change)."""
    key = (inputs.scenario_path, inputs.scenario_sha256, inputs.policy_dir, inputs.policy_sha256)
    if _WORKER.get("key") != key:
        _WORKER.clear()
        scenario = load(inputs.scenario_path)
        if scenario.digest() != inputs.scenario_sha256:
            raise ConfigError(
                f"{inputs.scenario_path}: changed while the sweep ran (content hash "
                f"{scenario.digest()[:16]}, planned {inputs.scenario_sha256[:16]}); "
                "run the sweep again"
            )
        policy = None
        if inputs.policy_dir is not None:
            found = policy_sha256(inputs.policy_dir)
            if found != inputs.policy_sha256:
                raise DataError(
                    f"{inputs.policy_dir}: changed while the sweep ran (content hash "
                    f"{found[:16]}, planned {str(inputs.policy_sha256)[:16]}); "
                    "run the sweep again"
                )
            policy = KNNPolicy.load(inputs.policy_dir)
        _WORKER.update(key=key, scenario=scenario, policy=policy)
    return _WORKER["scenario"], _WORKER["policy"]


def _simulate(
    spec: RunSpec,
    scenario: Scenario,
    policy: KNNPolicy | None,
    policy_digest: str | None,
    demos_dir: str | None,
    trace_path: Path,
) -> tuple[dict[str, Any], ProcessedDemos | None]:
    """Simulate *spec*, write its trace to *trace_path*, return its metrics row (computed
    from the trace as written) with the run's provenance, and for a demo whose episode it
    wrote the episode's training rows (:func:`_process_demo`)."""
    provenance = run_provenance(scenario, spec, policy_digest)
    processed: ProcessedDemos | None = None
    if spec.kind == "demo":
        if spec.demo_index is None:
            raise ConfigError(f"demo run {spec.run_id} needs its index")
        if demos_dir is None:
            raise ConfigError(f"demo run {spec.run_id} needs the demos directory")
        demo = record_demo(scenario, spec.demo_index)
        result = demo.run
        name = demo_name(spec.demo_index)
        if not (Path(demos_dir) / "episodes" / name).exists():
            # as durable as the traces (no fsync); the dataset summary is refreshed once,
            # after the demos
            write_episode(demos_dir, demo.episode, name, durable=False, refresh_summary=False)
            processed = _process_demo(scenario, demo.episode, name)
    else:
        if policy is None:
            raise ConfigError("a rollout needs the fitted policy")
        assert spec.latency_ms is not None
        result = run_rollout(scenario, spec.strategy, spec.seed, policy, latency_ms=spec.latency_ms)
    write_trace(trace_path, result.table, {**result.metadata, "run_id": spec.run_id, **provenance})
    row = metrics_row(metrics_from_trace(read_trace(trace_path)))
    for column in NUMBER_COLUMNS:
        row[column] = float(row[column])
    row["run_id"] = spec.run_id
    row.update(provenance)
    return row, processed


def _process_demo(scenario: Scenario, episode: Episode, name: str) -> ProcessedDemos | None:
    """The training rows of a demo episode this worker has just written, for the fit
    (None where the fit skips the episode: a failed one when only successful ones count;
    and where processing fails: the demo run itself succeeded, so the fit processes the
    episode again from disk and stops there with the error, as it did before)."""
    config = scenario.policy.demo_processing()
    if config.successful_only and episode.success is False:
        return None
    try:
        return process_episode(episode, config, name)
    except Exception:
        return None


def error_row(
    spec: RunSpec, scenario: Scenario, policy_digest: str | None, exc: BaseException
) -> dict[str, Any]:
    """The metrics row of a run that raised *exc*: a failure with reason ``error``, no
    metrics, and the error (type, message and traceback) under ``error``."""
    row: dict[str, Any] = dict.fromkeys(NUMBER_COLUMNS, math.nan)
    row.update(
        kind=spec.kind,
        strategy=spec.strategy,
        inference_latency_ms=spec.latency_ms,
        seed=spec.seed,
        success=False,
        reason=ERROR_REASON,
        run_id=spec.run_id,
    )
    row.update(run_provenance(scenario, spec, policy_digest))
    text = "".join(traceback.format_exception_only(type(exc), exc)).strip()
    row[ERROR_KEY] = {
        "message": text,
        "traceback": "".join(traceback.format_exception(type(exc), exc, exc.__traceback__)),
    }
    return row


def _guarded(
    spec: RunSpec, scenario: Scenario, policy_digest: str | None, run: Callable[[], dict[str, Any]]
) -> dict[str, Any]:
    """``run()``, or the :func:`error_row` of what it raised. A stop signal goes on, and so
    does an ``OSError`` (a full disk or a lost directory is the machine's problem, not the
    run's: the sweep stops rather than record every later run as failed)."""
    try:
        return run()
    except (Interrupted, OSError):
        raise
    except Exception as exc:
        return error_row(spec, scenario, policy_digest, exc)


def _record(runs: Path, row: dict[str, Any], trace: bytes | None = None) -> None:
    """Write a finished run's trace bytes (if given) then its metrics row, atomically."""
    if trace is not None:
        write_bytes_atomic(runs / f"{row['run_id']}.parquet", trace, durable=False)
    write_json_atomic(runs / f"{row['run_id']}.json", encode_row(row))


def execute_run(spec: RunSpec, inputs: RunInputs) -> dict[str, Any]:
    """Run *spec*, write its trace then its metrics row (both atomically), return the row.

    Both record the run's provenance (:func:`latsim.sweep.results.run_provenance`). A run
    that raises leaves no trace and an :func:`error_row`.
    """
    scenario, policy = _worker_state(inputs)
    runs = Path(inputs.runs_dir)
    trace_path = runs / f"{spec.run_id}.parquet"
    processed: list[ProcessedDemos | None] = [None]

    def run() -> dict[str, Any]:
        row, processed[0] = _simulate(
            spec, scenario, policy, inputs.policy_sha256, inputs.demos_dir, trace_path
        )
        return row

    row = _guarded(spec, scenario, inputs.policy_sha256, run)
    _record(runs, row)
    if processed[0] is not None:
        # handed to the fit with the row, never written (the episode on disk is the record)
        return {**row, PROCESSED_KEY: processed[0]}
    return row


# -- one rollout on a Dask worker (no shared file system) ---------------------------------


@dataclass(frozen=True, slots=True)
class PolicyFiles:
    """A fitted policy's files as bytes, sent once to every worker of a cluster."""

    sha256: str
    files: tuple[tuple[str, bytes], ...]

    @classmethod
    def read(cls, policy_dir: Path, sha256: str) -> PolicyFiles:
        return cls(sha256, tuple((n, (policy_dir / n).read_bytes()) for n in POLICY_FILES))


def remote_policy(files: PolicyFiles) -> KNNPolicy:
    """The policy of *files*, loaded once per worker process (per content hash)."""
    cached = _WORKER.get("remote_policy")
    if cached is not None and cached[0] == files.sha256:
        policy: KNNPolicy = cached[1]
        return policy
    with tempfile.TemporaryDirectory(prefix="latsim-policy-") as tmp:
        for name, data in files.files:
            (Path(tmp) / name).write_bytes(data)
        if policy_sha256(tmp) != files.sha256:
            raise DataError(f"policy {files.sha256[:16]}: damaged on its way to this worker")
        policy = KNNPolicy.load(tmp)
    _WORKER["remote_policy"] = (files.sha256, policy)
    return policy


def execute_remote(
    spec: RunSpec, scenario: Scenario, files: PolicyFiles
) -> tuple[dict[str, Any], bytes | None]:
    """Run rollout *spec* on a worker; return its metrics row and its trace's bytes (None
    for a run that raised), for the client to write (:func:`_record`)."""

    def run() -> dict[str, Any]:
        policy = remote_policy(files)
        trace_path = Path(tmp) / f"{spec.run_id}.parquet"
        return _simulate(spec, scenario, policy, files.sha256, None, trace_path)[0]

    with tempfile.TemporaryDirectory(prefix="latsim-run-") as tmp:
        row = _guarded(spec, scenario, files.sha256, run)
        trace_path = Path(tmp) / f"{spec.run_id}.parquet"
        trace = trace_path.read_bytes() if ERROR_KEY not in row else None
    return row, trace


# -- the sweep -----------------------------------------------------------------------------


def _prime_workers(inputs: RunInputs, dispatch: Dispatch) -> None:
    """Load the phase's scenario and policy here, before the pool forks, so that every
    worker starts with them (:func:`_worker_state` finds them loaded); the Dask workers
    load their own."""
    if dispatch.scheduler is None or inputs.policy_dir is None:
        _worker_state(inputs)


def _stderr(message: str) -> None:
    print(f"latsim: {message}", file=sys.stderr)


def _episode_exists(paths: SweepPaths, spec: RunSpec) -> bool:
    assert spec.demo_index is not None
    return (paths.demos / "episodes" / demo_name(spec.demo_index)).is_dir()


def _partition(
    specs: list[RunSpec],
    paths: SweepPaths,
    keys: Mapping[RunSpec, str],
    notify: Notify,
) -> tuple[dict[RunSpec, dict[str, Any]], list[RunSpec]]:
    """The runs already done (with their rows) and those to run; says why runs are rerun."""
    done: dict[RunSpec, dict[str, Any]] = {}
    todo: list[RunSpec] = []
    stale: list[RunState] = []
    problems: list[str] = []
    for spec in specs:
        state = finished_run(paths.runs, spec, keys[spec])
        if state.row is not None and spec.kind == "demo" and not _episode_exists(paths, spec):
            state = RunState(problem=f"{paths.demos}: has no episode {spec.demo_index}")
        if state.row is not None:
            done[spec] = state.row
            continue
        todo.append(spec)
        if state.stale:
            stale.append(state)
        elif state.problem is not None:
            problems.append(f"{state.problem}; rerunning {spec.run_id}")
    for line in problems[:MAX_PROBLEM_LINES]:
        notify(line)
    if len(problems) > MAX_PROBLEM_LINES:
        notify(f"... and {len(problems) - MAX_PROBLEM_LINES} more invalid runs; rerunning them")
    if stale:
        kind = "demo" if specs[0].kind == "demo" else "rollout"
        plural = "s" if len(stale) > 1 else ""
        now = code_version()
        recorded = {s.recorded_code_version or "an older latsim" for s in stale} - {now}
        code = f"; recorded with code {', '.join(sorted(recorded))}, now {now}" if recorded else ""
        notify(
            f"{len(stale)} {kind} run{plural} stale (scenario, policy or code changed since "
            f"{'they' if plural else 'it'} ran{code}), rerunning"
        )
    return done, todo


WORKER_RETRIES = 3
"""How often the local pool is restarted after a worker died mid-run (the runs it had
finished are kept; the others are run again) before the sweep gives up."""


@dataclass(frozen=True, slots=True)
class Dispatch:
    """Where the runs of a phase go: the local process pool (``jobs`` processes) or, when
    ``scheduler`` is set, a Dask cluster (rollouts only)."""

    jobs: int
    scheduler: str | None = None


def _run_locally(
    todo: list[RunSpec], inputs: RunInputs, jobs: int, notify: Notify
) -> Iterator[tuple[RunSpec, dict[str, Any]]]:
    """Every run of *todo* in the process pool, each row as it finishes; a worker that dies
    mid-run is replaced and its run retried (:data:`WORKER_RETRIES`)."""
    remaining = list(todo)
    for attempt in range(WORKER_RETRIES + 1):
        workers = 0 if jobs <= 1 or len(remaining) <= 1 else jobs  # 0: in this process
        finished: set[str] = set()
        try:
            with InterruptiblePool(workers) as pool:
                for index, row in pool.imap_unordered(
                    execute_run,
                    [(spec, inputs) for spec in remaining],
                    names=[s.run_id for s in remaining],
                ):
                    finished.add(remaining[index].run_id)
                    yield remaining[index], row
            return
        except WorkerDied as exc:
            if attempt == WORKER_RETRIES:
                raise
            remaining = [spec for spec in remaining if spec.run_id not in finished]
            notify(f"{exc}; restarting the pool for the {len(remaining)} runs not finished")


def _run_on_dask(
    todo: list[RunSpec], inputs: RunInputs, dispatch: Dispatch, runs: Path
) -> Iterator[tuple[RunSpec, dict[str, Any]]]:
    """Every rollout of *todo* on the Dask cluster; each run's files written here as its
    result arrives (the workers need no shared file system)."""
    from latsim.sweep.dask_backend import DaskBackend

    assert dispatch.scheduler is not None
    if inputs.policy_dir is None or inputs.policy_sha256 is None:
        raise ConfigError("rollouts on Dask need the fitted policy")
    scenario = load(inputs.scenario_path)
    files = PolicyFiles.read(Path(inputs.policy_dir), inputs.policy_sha256)
    with DaskBackend(dispatch.scheduler, dispatch.jobs) as backend:
        shared = backend.scatter(files)
        for index, (row, trace) in backend.imap_unordered(
            execute_remote,
            [(spec, scenario, shared) for spec in todo],
            names=[s.run_id for s in todo],
        ):
            _record(runs, row, trace)
            yield todo[index], row


def _execute_all(
    specs: list[RunSpec],
    inputs: RunInputs,
    paths: SweepPaths,
    keys: Mapping[RunSpec, str],
    notify: Notify,
    dispatch: Dispatch,
    progress: Progress | None,
    done_before: int,
    total: int,
    rows: list[dict[str, Any]],
    processed: dict[str, ProcessedDemos] | None = None,
) -> list[dict[str, Any]]:
    """Run every spec not yet done; append each finished row to *rows* as it comes (so a
    caller interrupted mid-way still holds every finished row) and return *rows*. The
    training rows of the demo episodes written go into *processed* (by episode name)."""
    count = done_before
    done, todo = _partition(specs, paths, keys, notify)
    for spec, row in done.items():
        rows.append(row)
        count += 1
        if progress is not None:
            progress(count, total, spec, None)
    on_dask = dispatch.scheduler is not None and bool(todo) and todo[0].kind == "rollout"
    results = (
        _run_on_dask(todo, inputs, dispatch, paths.runs)
        if on_dask
        else _run_locally(todo, inputs, dispatch.jobs, notify)
    )
    for spec, row in results:
        part = row.pop(PROCESSED_KEY, None)
        if part is not None and processed is not None and spec.demo_index is not None:
            processed[demo_name(spec.demo_index)] = part
        rows.append(row)
        count += 1
        if ERROR_KEY in row:
            notify(
                f"{spec.run_id} raised {row[ERROR_KEY]['message']}; recorded as failed "
                f"(reason {ERROR_REASON!r}, traceback in {paths.runs / spec.run_id}.json)"
            )
        if progress is not None:
            progress(count, total, spec, row)
    return rows


def _check_keys(rows: list[dict[str, Any]], keys: Mapping[RunSpec, str], paths: SweepPaths) -> None:
    """Every row records the run key the sweep planned with (else inputs changed mid-way)."""
    expected = {spec.run_id: key for spec, key in keys.items()}
    for row in rows:
        if row.get(RUN_KEY) != expected.get(row["run_id"]):
            raise DataError(
                f"{paths.runs / row['run_id']}.json: computed from other inputs than planned "
                "(the scenario, the policy or latsim's code changed during the sweep); "
                "run the sweep again"
            )


def _fitted_policy(
    scenario: Scenario,
    paths: SweepPaths,
    notify: Notify,
    processed: Mapping[str, ProcessedDemos] | None = None,
) -> str:
    """Fit the policy unless a readable one is cached; return its content hash.

    :param processed: training rows of episodes already processed (by episode name, from
        the workers that recorded them); the other episodes are read and processed here.
    """
    refit = False
    if paths.policy.exists():
        try:
            KNNPolicy.load(paths.policy)
        except DataError as exc:
            notify(f"{exc}; fitting the policy again")
            refit = True
    if refit or not paths.policy.exists():
        fit_knn_policy(
            paths.demos,
            paths.policy,
            k=scenario.policy.k,
            processing=scenario.policy.demo_processing(),
            overwrite=refit,
            processed=processed,
        )
    return policy_sha256(paths.policy)


def _write_summary(
    paths: SweepPaths,
    scenario: Scenario,
    rows: list[dict[str, Any]],
    policy_digest: str | None,
    *,
    complete: bool,
) -> pd.DataFrame:
    """Write ``summary.csv`` of *rows*, then ``summary.json`` recording what produced it."""
    summary = summary_frame(rows)
    csv = summary.to_csv(index=False).encode()
    write_bytes_atomic(paths.summary, csv)
    write_json_atomic(
        paths.summary_provenance,
        {
            "scenario": scenario.name,
            "scenario_sha256": scenario.digest(),
            "code_version": code_version(),
            "demos_key": demos_key(scenario),
            "policy_key": policy_key(scenario),
            "policy_sha256": policy_digest,
            "complete": complete,
            "run_count": len(summary),
            "run_keys": {row["run_id"]: row[RUN_KEY] for row in rows},
            "errors": {r["run_id"]: r[ERROR_KEY]["message"] for r in rows if ERROR_KEY in r},
            "summary_sha256": hashlib.sha256(csv).hexdigest(),
        },
    )
    return summary


def _interrupted(
    paths: SweepPaths,
    scenario: Scenario,
    rows: list[dict[str, Any]],
    policy_digest: str | None,
    total: int,
    exc: Interrupted,
) -> Interrupted:
    """Write the summary of the runs that finished; the error saying how to resume."""
    where = ""
    if rows:
        _write_summary(paths, scenario, rows, policy_digest, complete=False)
        where = f", summarised in {paths.summary}"
    return Interrupted(
        exc.signal_number,
        f"{exc}: {len(rows)} of {total} runs done{where}; rerun the same command to resume",
    )


def run_sweep(
    scenario_path: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    jobs: int | None = None,
    scheduler: str | None = None,
    progress: Progress | None = None,
    notify: Notify | None = None,
) -> pd.DataFrame:
    """Record the demos, fit the policy, run every rollout, write ``summary.csv``.

    Runs already done with the expected run key are reused; stale or invalid ones are
    rerun (see the module docstring).

    :param jobs: worker processes (default: the CPU count); with ``scheduler`` ``local-dask``
        also the local cluster's workers.
    :param scheduler: ``None`` for the local process pool, ``local-dask`` for a Dask
        ``LocalCluster`` or a Dask scheduler address ``tcp://HOST:PORT``: the rollouts run
        there (the demos and the fit stay here). Every backend gives the same summary.
    :param notify: called with each message (duplicate grid entries, runs rerun and why);
        default: printed to stderr as ``latsim: <message>``.
    :returns: the summary table.
    """
    say = notify if notify is not None else _stderr
    scenario_file = Path(scenario_path).resolve()
    scenario = load(scenario_file)
    root = Path(out)
    paths = SweepPaths.of(root, scenario)
    paths.runs.mkdir(parents=True, exist_ok=True)
    workers = default_workers(jobs)
    if scheduler is not None:
        from latsim.sweep.dask_backend import check_scheduler

        check_scheduler(scheduler)
    dispatch = Dispatch(workers, scheduler)
    for line in duplicate_entries(scenario):
        say(f"{scenario_file}: {line}")
    demos, rollouts = demo_specs(scenario), rollout_specs(scenario)
    total = len(demos) + len(rollouts)

    create_dataset(
        paths.demos,
        f"{scenario.name}-demos",
        source_scenario=str(scenario_file),
        extra=dataset_provenance(scenario),
        exist_ok=True,
    )
    inputs = RunInputs(str(scenario_file), scenario.digest(), str(paths.runs), str(paths.demos))
    rows: list[dict[str, Any]] = []
    policy_digest: str | None = None
    # what every run needs, loaded (and compiled) once here so the forked workers inherit it
    preload_metrics()
    compile_plant_kernels()
    compile_hog_kernels()
    compile_execution_kernels()
    compile_estimator_kernels()
    compile_policy_kernels()
    try:
        demo_keys = {spec: run_provenance(scenario, spec, None)[RUN_KEY] for spec in demos}
        processed: dict[str, ProcessedDemos] = {}
        _prime_workers(inputs, dispatch)
        _execute_all(
            demos, inputs, paths, demo_keys, say, dispatch, progress, 0, total, rows, processed
        )
        _check_keys(rows, demo_keys, paths)
        if len(list_episodes(paths.demos)) != len(demos):
            raise DataError(
                f"{paths.demos}: expected {len(demos)} demo episodes, found "
                f"{len(list_episodes(paths.demos))}; delete the cache directory to re-record"
            )
        refresh_dataset_summary(paths.demos)
        policy_digest = _fitted_policy(scenario, paths, say, processed)
        del processed
        inputs = replace(inputs, policy_dir=str(paths.policy), policy_sha256=policy_digest)
        _prime_workers(inputs, dispatch)
        rollout_keys = {
            spec: run_provenance(scenario, spec, policy_digest)[RUN_KEY] for spec in rollouts
        }
        first_rollout = len(rows)
        _execute_all(
            rollouts, inputs, paths, rollout_keys, say, dispatch, progress, len(demos), total, rows
        )
        _check_keys(rows[first_rollout:], rollout_keys, paths)
    except KeyboardInterrupt:  # SIGINT outside a pool (while the policy is fitted)
        stop = Interrupted(signal.SIGINT, "interrupted by SIGINT")
        raise _interrupted(paths, scenario, rows, policy_digest, total, stop) from None
    except Interrupted as exc:
        raise _interrupted(paths, scenario, rows, policy_digest, total, exc) from None
    return _write_summary(paths, scenario, rows, policy_digest, complete=True)


def summary_frame(rows: Iterable[dict[str, Any]]) -> pd.DataFrame:
    """The summary table: documented columns, demos first, then rollouts by latency, then
    strategy in :data:`~latsim.execution.STRATEGIES` order (unregistered ones last, by name),
    then seed."""
    frame = pd.DataFrame(list(rows))
    missing = [c for c in SUMMARY_COLUMNS if c not in frame.columns]
    if missing:
        raise DataError(f"run rows lack summary columns {missing}")
    order = {"demo": 0, **{name: rank for rank, name in enumerate(STRATEGIES, start=1)}}
    frame = frame.assign(
        _kind=frame["kind"].map({"demo": 0, "rollout": 1}),
        _strategy=frame["strategy"].map(lambda s: order.get(s, len(order))),
        _latency=frame["inference_latency_ms"].fillna(-1.0),
    ).sort_values(["_kind", "_latency", "_strategy", "strategy", "seed"], kind="stable")
    return frame.loc[:, list(SUMMARY_COLUMNS)].reset_index(drop=True)


def _clock(seconds: float) -> str:
    """``1:05:09``, ``5:09`` or ``9 s``."""
    whole = round(seconds)
    hours, rest = divmod(whole, 3600)
    minutes, secs = divmod(rest, 60)
    if hours:
        return f"{hours}:{minutes:02d}:{secs:02d}"
    return f"{minutes}:{secs:02d}" if minutes else f"{secs} s"


def print_progress(stream: Any = sys.stderr, *, bar: bool | None = None) -> Progress:
    """A progress callback: runs done / total, the elapsed time and the estimated time left
    (from the runs that ran in this sweep, per phase: demos and rollouts take different
    times).

    :param bar: one line redrawn in place (a terminal), or one line per run (a log); default:
        a bar when *stream* is a terminal.
    """
    started = time.perf_counter()
    in_place = bar if bar is not None else bool(getattr(stream, "isatty", lambda: False)())
    phase: dict[str, Any] = {"kind": None, "since": started, "ran": 0}

    def report(done: int, total: int, spec: RunSpec, row: dict[str, Any] | None) -> None:
        now = time.perf_counter()
        counted = row is not None
        if spec.kind != phase["kind"]:
            if phase["kind"] is not None:  # a new phase: time it from its first result
                phase.update(since=now, ran=0)
                counted = False
            phase["kind"] = spec.kind
        if counted:
            phase["ran"] += 1
        if row is None:
            state = "done earlier"
        else:
            if ERROR_KEY in row:
                state = "ERROR"
            elif row["success"]:
                state = f"seated, {row['task_duration_s']:.1f} s"
            else:
                state = f"FAILED ({row['reason']})"
        left = ""
        if phase["ran"] and done < total:
            per_run = (now - phase["since"]) / phase["ran"]
            left = f", about {_clock(per_run * (total - done))} left"
        elapsed = _clock(now - started)
        if in_place:
            width = 30
            filled = width * done // max(total, 1)
            line = f"[{'#' * filled}{'.' * (width - filled)}] {done}/{total} {elapsed}{left}"
            end = "\n" if done == total else ""
            print(f"\r{line:<79}", end=end, file=stream, flush=True)
        else:
            print(f"[{done:4d}/{total}] {spec.run_id}: {state} ({elapsed}{left})", file=stream)

    return report
