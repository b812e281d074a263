"""Reading a sweep directory: ``summary.csv`` and the run traces in ``runs/``.

Layout of a sweep directory DIR (written by :mod:`latsim.sweep`):

- ``DIR/summary.csv``: one row per run, columns
  :data:`latsim.metrics.SUMMARY_COLUMNS` (``inference_latency_ms`` empty for demos);
- ``DIR/runs/*.parquet``: one trace per run (``docs/traces.md``); what a run is comes from
  its metadata, never from its file name. Names starting with ``.`` (temporary files of
  an interrupted write) are skipped.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
import pandas as pd

from latsim.chunk import FloatArray
from latsim.errors import DataError
from latsim.metrics import METRIC_COLUMNS, SUMMARY_COLUMNS
from latsim.trace import Trace, read_trace

SUMMARY_FILE: Final[str] = "summary.csv"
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
    """Read and check ``summary.csv``: typed columns, ``kind`` demo or rollout.

    :returns: the table with ``kind``/``strategy`` as str, ``success`` as bool and the
        latency and metric columns as float (NaN where empty).
    :raises DataError: if the file is missing, a column is missing or a value is invalid.
    """
    source = Path(path)
    if not source.is_file():
        raise DataError(f"{source}: expected the sweep's summary table, found no file")
    table = pd.read_csv(source, dtype={"kind": str, "strategy": str})
    missing = [c for c in SUMMARY_COLUMNS if c not in table.columns]
    if missing:
        raise DataError(f"{source}: missing columns {missing} (have {list(table.columns)})")
    kinds = set(table["kind"].astype(str))
    if not kinds <= {"demo", "rollout"}:
        raise DataError(
            f"{source}: column 'kind' expected 'demo' or 'rollout', found {sorted(kinds)}"
        )
    out = table.copy()
    out["kind"] = out["kind"].astype(str)
    out["strategy"] = out["strategy"].astype(str)
    out["success"] = [
        _as_bool(v, f"{source}: column 'success' row {i}") for i, v in enumerate(out["success"])
    ]
    for column in ("inference_latency_ms", *METRIC_COLUMNS):
        try:
            out[column] = pd.to_numeric(out[column], errors="raise").astype("float64")
        except (ValueError, TypeError) as exc:
            raise DataError(f"{source}: column {column!r} expected numbers ({exc})") from exc
    rollouts = out[out["kind"] == "rollout"]
    if rollouts["inference_latency_ms"].isna().any():
        raise DataError(
            f"{source}: every rollout row needs an inference_latency_ms, some are empty"
        )
    return out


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


def trace_paths(sweep_dir: str | Path) -> tuple[Path, ...]:
    """``DIR/runs/*.parquet`` without hidden (temporary) files, sorted by name."""
    runs = Path(sweep_dir) / RUNS_DIR
    if not runs.is_dir():
        return ()
    return tuple(sorted(p for p in runs.glob("*.parquet") if not p.name.startswith(".")))


def run_progress(path: Path, trace: Trace) -> RunProgress:
    """The facts and task progression of one trace."""
    metadata = dict(trace.metadata)
    kind = str(_require(metadata, "kind", path))
    strategy = str(metadata.get("strategy", "demo" if kind == "demo" else ""))
    if kind not in {"demo", "rollout"} or not strategy:
        raise DataError(f"{path}: metadata kind {kind!r} / strategy {strategy!r} not usable")
    feedback = trace.stream("feedback")
    missing = [c for c in ("t", "x", "y", "z") if c not in feedback.columns]
    if missing:
        raise DataError(f"{path}: stream 'feedback' is missing columns {missing}")
    t = feedback["t"].to_numpy(dtype=np.float64)
    xyz = feedback[["x", "y", "z"]].to_numpy(dtype=np.float64)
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


def load_progress(sweep_dir: str | Path) -> tuple[RunProgress, ...]:
    """Task progression of every trace in ``DIR/runs``, ordered by kind, strategy, latency,
    seed and file name (so the figures do not depend on the directory listing)."""
    runs = [run_progress(p, read_trace(p)) for p in trace_paths(sweep_dir)]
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
