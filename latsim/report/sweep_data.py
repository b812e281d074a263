"""Reading a sweep directory: ``summary.csv`` and the run traces in ``runs/``.

Layout of a sweep directory DIR (written by :mod:`latsim.sweep`):

- ``DIR/summary.csv``: one row per run, columns
  :data:`latsim.metrics.SUMMARY_COLUMNS` (``inference_latency_ms`` empty for demos);
- ``DIR/summary.json``: what produced ``summary.csv`` (written by the sweep after it), with
  the SHA-256 of its bytes and the id of every run; when present, :func:`read_summary_record`
  refuses a summary.csv whose bytes differ (cut at a line end, edited, or from another
  sweep) and the report reads only the traces of the runs it lists;
- ``DIR/runs/*.parquet``: one trace per run (``docs/traces.md``); what a run is comes from
  its metadata, never from its file name. Names starting with ``.`` (temporary files of
  an interrupted write) are skipped.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
import pandas as pd

from latsim.chunk import FloatArray
from latsim.errors import DataError
from latsim.metrics import FAILURE_REASONS, METRIC_COLUMNS, REASONS, SUMMARY_COLUMNS
from latsim.metrics.trace_metrics import stream_arrays, stream_mask
from latsim.trace import Trace, read_trace

SUMMARY_FILE: Final[str] = "summary.csv"
SUMMARY_RECORD_FILE: Final[str] = "summary.json"
RUNS_DIR: Final[str] = "runs"
_TRUE: Final[frozenset[str]] = frozenset({"true", "1", "yes"})
_FALSE: Final[frozenset[str]] = frozenset({"false", "0", "no"})


def _as_bool(value: Any, where: str) -> bool:
    if isinstance(value, bool | np.bool_):
        return bool(value)
    text = str(value).strip().lower()
    if text in _TRUE:
        return True
    if text in _FALSE:
        return False
    raise DataError(f"{where}: expected true or false, got {value!r}")


def read_summary(path: str | Path) -> pd.DataFrame:
    """Read ``summary.csv`` and check it against its schema before anything uses it.

    The schema: a final newline (a file cut mid-row has none); the header is exactly
    :data:`SUMMARY_COLUMNS`; every row has one field per column; ``kind`` is ``demo`` (with
    strategy ``demo`` and no latency) or ``rollout`` (with a known strategy and a latency in
    ms); ``seed`` is an integer >= 0; ``success`` true or false; every metric a finite number
    >= 0, empty only for ``contact_force_rms_n`` (a run without contact) and
    ``peak_contact_force_n`` (a trace without the true contact force), and every metric empty
    on a row whose ``reason`` is ``error`` (a run that raised); ``reason`` one of
    :data:`~latsim.metrics.REASONS`, never a failure reason on a successful row; at least one demo
    and one rollout; no run twice; and every (strategy, latency) group of rollouts has the
    same seeds as every other (no group is short or missing).

    :returns: the table with ``kind``/``strategy`` as str, ``seed`` as int64, ``success`` as
        bool and the latency and metric columns as float64 (NaN where empty).
    :raises DataError: naming the file, the line and column, and what was expected.
    """
    source = Path(path)
    if not source.is_file():
        raise DataError(f"{source}: expected the sweep's summary table, found no file")
    try:
        text = source.read_bytes().decode("utf-8")
    except OSError as exc:
        raise DataError(f"{source}: cannot read the summary table: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise DataError(
            f"{source}: expected a UTF-8 CSV table, byte {exc.start} is not UTF-8"
        ) from None
    header = ",".join(SUMMARY_COLUMNS)
    if not text.strip():
        raise DataError(
            f"{source}: the file is empty; expected the header {header} and one row per run "
            f"(rerun the sweep to rewrite it)"
        )
    if not text.endswith("\n"):
        raise DataError(
            f"{source}: line {text.count(chr(10)) + 1}: the file ends without a final newline, "
            f"so it was cut off (truncated); rerun the sweep to rewrite it"
        )
    reader = csv.reader(io.StringIO(text, newline=""))
    columns = next(reader)
    if columns != list(SUMMARY_COLUMNS):
        missing = [c for c in SUMMARY_COLUMNS if c not in columns]
        extra = [c for c in columns if c not in SUMMARY_COLUMNS]
        detail = "; ".join(
            part
            for part in (
                f"missing {missing}" if missing else "",
                f"unexpected {extra}" if extra else "",
                "" if missing or extra else "wrong order",
            )
            if part
        )
        raise DataError(
            f"{source}: line 1: expected the header {header}, got {','.join(columns)} ({detail})"
        )
    parsed = _SummaryRows(source)
    for fields in reader:
        parsed.add(reader.line_num, fields)
    return parsed.frame()


_NO_VALUE: Final[frozenset[str]] = frozenset({"contact_force_rms_n"})
ERROR_REASON: Final[str] = "error"
"""The ``reason`` of a run that raised: its metric fields are empty."""


class _SummaryRows:
    """The checked rows of one ``summary.csv``; the first problem found is raised."""

    def __init__(self, source: Path) -> None:
        from latsim.execution import strategy_names

        self.source = source
        self.strategies = list(strategy_names())
        self.rows: list[dict[str, Any]] = []
        self.lines: dict[tuple[str, str, float | None, int], int] = {}

    def fail(self, line: int, column: str | None, problem: str) -> DataError:
        where = f"line {line}" if column is None else f"line {line}, column {column!r}"
        return DataError(f"{self.source}: {where}: {problem}")

    def number(self, line: int, column: str, text: str, *, empty_ok: bool) -> float:
        if text == "":
            if empty_ok:
                return math.nan
            raise self.fail(line, column, "expected a number, got an empty field")
        try:
            value = float(text)
        except ValueError:
            raise self.fail(line, column, f"expected a number, got {text!r}") from None
        if not (math.isfinite(value) and value >= 0.0):
            raise self.fail(line, column, f"expected a finite number >= 0, got {text!r}")
        return value

    def add(self, line: int, fields: list[str]) -> None:
        if len(fields) != len(SUMMARY_COLUMNS):
            got = "an empty line" if not fields else f"{len(fields)} fields"
            raise self.fail(line, None, f"expected {len(SUMMARY_COLUMNS)} fields, got {got}")
        cell = dict(zip(SUMMARY_COLUMNS, fields, strict=True))
        kind, strategy = cell["kind"], cell["strategy"]
        latency: float | None
        if kind == "demo":
            if strategy != "demo":
                raise self.fail(line, "strategy", f"expected 'demo' for a demo, got {strategy!r}")
            if cell["inference_latency_ms"] != "":
                raise self.fail(
                    line,
                    "inference_latency_ms",
                    f"expected an empty field for a demo, got {cell['inference_latency_ms']!r}",
                )
            latency = None
        elif kind == "rollout":
            if strategy not in self.strategies:
                raise self.fail(
                    line, "strategy", f"expected one of {self.strategies}, got {strategy!r}"
                )
            latency = self.number(
                line, "inference_latency_ms", cell["inference_latency_ms"], empty_ok=False
            )
        else:
            raise self.fail(line, "kind", f"expected 'demo' or 'rollout', got {kind!r}")
        if not cell["seed"].isdigit():
            raise self.fail(line, "seed", f"expected an integer >= 0, got {cell['seed']!r}")
        seed = int(cell["seed"])
        row: dict[str, Any] = {
            "kind": kind,
            "strategy": strategy,
            "inference_latency_ms": math.nan if latency is None else latency,
            "seed": seed,
            "success": _as_bool(cell["success"], f"{self.source}: line {line}, column 'success'"),
        }
        reason = cell["reason"]
        if reason not in REASONS:
            raise self.fail(line, "reason", f"expected one of {list(REASONS)}, got {reason!r}")
        errored = reason == ERROR_REASON  # a run that raised has no metrics
        for column in METRIC_COLUMNS:
            row[column] = self.number(
                line, column, cell[column], empty_ok=errored or column in _NO_VALUE
            )
        row["peak_contact_force_n"] = self.number(
            line, "peak_contact_force_n", cell["peak_contact_force_n"], empty_ok=True
        )
        if row["success"] and reason in FAILURE_REASONS:
            raise self.fail(
                line, "reason", f"a run that ended at a {reason} is a failure, but success is true"
            )
        row["reason"] = reason
        key = (kind, strategy, latency, seed)
        if key in self.lines:
            raise self.fail(line, None, f"the same run as line {self.lines[key]} ({_run(key)})")
        self.lines[key] = line
        self.rows.append(row)

    def frame(self) -> pd.DataFrame:
        kinds = {key[0] for key in self.lines}
        for kind in ("demo", "rollout"):
            if kind not in kinds:
                raise DataError(
                    f"{self.source}: expected {kind} rows, found none (a sweep writes the "
                    f"demos first, then every rollout); rerun the sweep to rewrite it"
                )
        groups: dict[tuple[str, float], set[int]] = {}
        for kind, strategy, latency, seed in self.lines:
            if kind == "rollout" and latency is not None:
                groups.setdefault((strategy, latency), set()).add(seed)
        strategies = sorted({strategy for strategy, _ in groups})
        latencies = sorted({latency for _, latency in groups})
        cells = [(s, v, frozenset(groups.get((s, v), ()))) for s in strategies for v in latencies]
        # the seed set most groups share is the expected one; ties go to the larger set
        counts = Counter(seeds for _, _, seeds in cells)
        expected = max(counts, key=lambda seeds: (counts[seeds], len(seeds)))
        for strategy, latency, have in cells:
            if have != expected:
                detail = ", ".join(
                    f"{label} {_seeds(part)}"
                    for label, part in (("missing", expected - have), ("extra", have - expected))
                    if part
                )
                raise DataError(
                    f"{self.source}: rollouts of {strategy!r} at {latency:g} ms: expected seeds "
                    f"{_seeds(expected)} like the other groups, got {_seeds(have) or 'none'} "
                    f"({detail}); the file is incomplete or mixed, rerun the sweep"
                )
        table = pd.DataFrame(self.rows, columns=list(SUMMARY_COLUMNS))
        return table.astype(
            {"seed": "int64", "success": "bool"}
            | dict.fromkeys(
                ("inference_latency_ms", *METRIC_COLUMNS, "peak_contact_force_n"), "float64"
            )
        )


def _run(key: tuple[str, str, float | None, int]) -> str:
    kind, strategy, latency, seed = key
    if latency is None:
        return f"{kind} seed {seed}"
    return f"{kind} {strategy} at {latency:g} ms, seed {seed}"


def _seeds(seeds: frozenset[int]) -> str:
    ordered = sorted(seeds)
    if len(ordered) > 2 and ordered == list(range(ordered[0], ordered[-1] + 1)):
        return f"{ordered[0]}-{ordered[-1]}"
    return ", ".join(map(str, ordered))


def rollout_latencies(summary: pd.DataFrame) -> tuple[float, ...]:
    """The inference latencies (ms) with rollouts, ascending."""
    rollouts = summary[summary["kind"] == "rollout"]
    return tuple(sorted(float(v) for v in rollouts["inference_latency_ms"].dropna().unique()))


def middle_latency(latencies: Sequence[float], preferred: float = 300.0) -> float | None:
    """*preferred* if present, else the middle of the sorted *latencies* (None if empty)."""
    if not latencies:
        return None
    ordered = sorted(latencies)
    for latency in ordered:
        if math.isclose(latency, preferred):
            return latency
    return ordered[len(ordered) // 2]


@dataclass(frozen=True, slots=True, eq=False)
class RunProgress:
    """One run's facts and its task progression (see :func:`normalised_distance`).

    :param tau_s: time since motion onset (s), from 0 to the end of the run.
    :param distance: TCP distance to the seat over its initial distance, at *tau_s*.
    """

    path: Path
    kind: str
    strategy: str
    latency_ms: float | None
    seed: int
    success: bool
    tau_s: FloatArray = field(repr=False)
    distance: FloatArray = field(repr=False)


def normalised_distance(
    t: FloatArray, positions: FloatArray, onset_s: float | None
) -> tuple[FloatArray, FloatArray]:
    """Task progression: ``|p(t)| / |p(t_0)|`` against ``t - onset``, for ``t >= onset``.

    The seat is the task frame's origin (``docs/traces.md``), so ``|p|`` is the TCP's
    distance to the goal and ``p(t_0)`` is its first (start) position.

    :param t: feedback times (s), increasing.
    :param positions: ``(n, 3)`` TCP positions (m).
    :param onset_s: motion onset; None uses the first sample.
    :raises DataError: if there are no samples or the start is at the goal.
    """
    if t.size == 0 or positions.shape != (t.size, 3):
        raise DataError(
            f"task progression needs (n, 3) positions for n > 0 times, got {positions.shape} "
            f"for {t.size} times"
        )
    start = float(np.linalg.norm(positions[0]))
    if start == 0.0:
        raise DataError("task progression: the run starts at the goal (distance 0)")
    onset = float(t[0]) if onset_s is None else float(onset_s)
    keep = t >= onset
    if not keep.any():
        keep = t >= t[-1]
    distance = np.linalg.norm(positions[keep], axis=1) / start
    return (
        np.asarray(t[keep] - onset, dtype=np.float64),
        np.asarray(distance, dtype=np.float64),
    )


def _metadata_float(metadata: dict[str, Any], key: str) -> float | None:
    value = metadata.get(key)
    if value is None:
        return None
    number = float(value)
    return number if math.isfinite(number) else None


def _require(metadata: dict[str, Any], key: str, path: Path) -> Any:
    if key not in metadata:
        raise DataError(f"{path}: trace metadata is missing {key!r} (have {sorted(metadata)})")
    return metadata[key]


@dataclass(frozen=True, slots=True)
class SummaryRecord:
    """The checked contents of ``summary.json``.

    :param path: the file.
    :param summary_sha256: SHA-256 of the summary.csv bytes it describes.
    :param run_ids: every run of the sweep (the trace file stems under ``runs/``).
    :param code_version: the latsim that wrote the summary.
    """

    path: Path
    summary_sha256: str
    run_ids: frozenset[str]
    code_version: str


def read_summary_record(sweep_dir: str | Path) -> SummaryRecord | None:
    """``DIR/summary.json`` checked against ``DIR/summary.csv``; None if the sweep wrote none
    (a sweep of an older latsim, or a summary assembled by hand).

    :raises DataError: the record is malformed, or summary.csv's bytes are not the ones it
        records (the message names both files).
    """
    root = Path(sweep_dir)
    path = root / SUMMARY_RECORD_FILE
    if not path.exists():
        return None
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DataError(f"{path}: expected the sweep's summary record (JSON): {exc}") from None
    digest = document.get("summary_sha256") if isinstance(document, dict) else None
    run_keys = document.get("run_keys") if isinstance(document, dict) else None
    if not isinstance(digest, str) or not isinstance(run_keys, dict):
        raise DataError(
            f"{path}: expected an object with 'summary_sha256' (string) and 'run_keys' "
            f"(object); rerun the sweep to rewrite it"
        )
    summary = root / SUMMARY_FILE
    try:
        actual = hashlib.sha256(summary.read_bytes()).hexdigest()
    except OSError as exc:
        raise DataError(f"{summary}: cannot read the summary table: {exc.strerror}") from None
    if actual != digest:
        raise DataError(
            f"{summary}: its bytes (sha256 {actual[:16]}) are not the ones {path.name} records "
            f"(sha256 {digest[:16]}): the table was cut, edited or copied from another sweep; "
            f"rerun the sweep to rewrite both"
        )
    return SummaryRecord(
        path=path,
        summary_sha256=digest,
        run_ids=frozenset(str(k) for k in run_keys),
        code_version=str(document.get("code_version", "")),
    )


def trace_paths(sweep_dir: str | Path, run_ids: frozenset[str] | None = None) -> tuple[Path, ...]:
    """``DIR/runs/*.parquet`` without hidden (temporary) files, sorted by name; only the
    runs in *run_ids* when given (traces of runs no longer in the sweep are left out)."""
    runs = Path(sweep_dir) / RUNS_DIR
    if not runs.is_dir():
        return ()
    return tuple(
        sorted(
            p
            for p in runs.glob("*.parquet")
            if not p.name.startswith(".") and (run_ids is None or p.stem in run_ids)
        )
    )


def run_progress(path: Path, trace: Trace) -> RunProgress:
    """The facts and task progression of one trace."""
    metadata = dict(trace.metadata)
    kind = str(_require(metadata, "kind", path))
    strategy = str(metadata.get("strategy", "demo" if kind == "demo" else ""))
    if kind not in {"demo", "rollout"} or not strategy:
        raise DataError(f"{path}: metadata kind {kind!r} / strategy {strategy!r} not usable")
    feedback = stream_mask(trace, "feedback")
    if not feedback.any():
        present = sorted(set(trace.table["stream"])) if "stream" in trace.table else []
        raise DataError(f"trace has no stream 'feedback'; it has {present}")
    arrays, missing = stream_arrays(trace, feedback, ("t", "x", "y", "z"))
    if missing:
        raise DataError(f"{path}: stream 'feedback' is missing columns {missing}")
    t = arrays["t"]
    xyz = np.column_stack([arrays["x"], arrays["y"], arrays["z"]])
    tau, distance = normalised_distance(t, xyz, _metadata_float(metadata, "onset_s"))
    success = _require(metadata, "success", path)
    return RunProgress(
        path=path,
        kind=kind,
        strategy="demo" if kind == "demo" else strategy,
        latency_ms=None if kind == "demo" else _metadata_float(metadata, "inference_latency_ms"),
        seed=int(_require(metadata, "seed", path)),
        success=_as_bool(success, f"{path}: metadata 'success'"),
        tau_s=tau,
        distance=distance,
    )


def load_progress(
    sweep_dir: str | Path, run_ids: frozenset[str] | None = None
) -> tuple[RunProgress, ...]:
    """Task progression of every trace in ``DIR/runs`` (of *run_ids* only, when given),
    ordered by kind, strategy, latency, seed and file name (so the figures do not depend on
    the directory listing)."""
    return sort_progress([run_progress(p, read_trace(p)) for p in trace_paths(sweep_dir, run_ids)])


def sort_progress(runs: Sequence[RunProgress]) -> tuple[RunProgress, ...]:
    """*runs* ordered as :func:`load_progress` orders them."""
    return tuple(
        sorted(
            runs,
            key=lambda r: (
                r.kind,
                r.strategy,
                -1.0 if r.latency_ms is None else r.latency_ms,
                r.seed,
                r.path.name,
            ),
        )
    )
