"""Traces: every stream of one run, with timestamps, as one Parquet table.

Written by the simulated cell and by the run loop (:mod:`latsim.runtime`), read by the
metrics, the reports, the calibration and the EGM runner: this module needs neither the
simulator nor the plant.

A trace is a union ("long") table: each row belongs to one ``stream`` and carries the time
``t`` (s) plus the columns that stream defines; columns a stream does not use are null.
The streams and their columns are listed in ``docs/traces.md``. Run-level facts (scenario
hash, seed, strategy, success, ...) live in the Parquet schema metadata under ``latsim``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, final

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from latsim.atomic import write_file_atomic
from latsim.errors import DataError

METADATA_KEY = b"latsim"


@final
class TraceRecorder:
    """Collects rows per stream in plain Python lists (cheap appends on the hot path)."""

    __slots__ = ("_names", "_streams")

    def __init__(self) -> None:
        self._streams: dict[str, dict[str, list[Any]]] = {}
        self._names: dict[str, tuple[str, ...]] = {}

    def add(self, stream: str, t: float, **values: Any) -> None:
        """Append one row at time *t* (s) to *stream*; a stream's columns are fixed by its
        first row."""
        columns = self._streams.get(stream)
        if columns is None:
            columns = {"t": []}
            for name in values:
                columns[name] = []
            self._streams[stream] = columns
            self._names[stream] = tuple(values)
        elif tuple(values) != self._names[stream] and (
            # the same columns in another order are fine; others are not
            len(values) != len(columns) - 1 or not all(name in columns for name in values)
        ):
            known = sorted(set(columns) - {"t"})
            raise DataError(
                f"trace stream {stream!r} expected columns {known}, got {sorted(values)}"
            )
        columns["t"].append(float(t))
        for name, value in values.items():
            columns[name].append(value)

    def streams(self) -> list[str]:
        """Names of the streams recorded so far, in first-appearance order."""
        return list(self._streams)

    def count(self, stream: str) -> int:
        """Number of rows in *stream* (0 if it never appeared)."""
        columns = self._streams.get(stream)
        return 0 if columns is None else len(columns["t"])

    def frame(self, stream: str) -> pd.DataFrame:
        """One stream as a DataFrame (columns ``t`` and the stream's own)."""
        columns = self._streams.get(stream)
        if columns is None:
            return pd.DataFrame({"t": pd.Series(dtype="float64")})
        return pd.DataFrame(columns)

    def to_frame(self) -> pd.DataFrame:
        """The union table: ``stream``, ``t`` and every stream's columns, sorted stably by time."""
        parts = []
        for name in self._streams:
            part = self.frame(name)
            part.insert(0, "stream", name)
            parts.append(part)
        if not parts:
            return pd.DataFrame({"stream": pd.Series(dtype="str"), "t": pd.Series(dtype="float64")})
        table = pd.concat(parts, ignore_index=True, sort=False)
        return table.sort_values("t", kind="stable", ignore_index=True)


@dataclass(frozen=True, slots=True)
class Trace:
    """A trace read back from disk: the union table and the run's metadata."""

    table: pd.DataFrame
    metadata: dict[str, Any]

    def stream(self, name: str) -> pd.DataFrame:
        """Rows of one stream with only the columns it uses.

        :raises DataError: the trace holds no such stream (the message lists those it has).
        """
        rows = self.table[self.table["stream"] == name]
        if rows.empty:
            present = sorted(set(self.table["stream"])) if "stream" in self.table else []
            raise DataError(f"trace has no stream {name!r}; it has {present}")
        return rows.dropna(axis=1, how="all").drop(columns="stream").reset_index(drop=True)


def write_trace(
    path: str | os.PathLike[str], table: pd.DataFrame, metadata: Mapping[str, Any]
) -> None:
    """Write *table* with *metadata* to *path* atomically (a crash leaves no partial file)."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    arrow = pa.Table.from_pandas(table, preserve_index=False)
    existing = arrow.schema.metadata or {}
    merged = {**existing, METADATA_KEY: json.dumps(dict(metadata), sort_keys=True).encode()}
    arrow = arrow.replace_schema_metadata(merged)

    def write(temporary: Path) -> None:
        pq.write_table(arrow, temporary, compression="zstd")

    # Safe against a crashed process; not fsynced against power loss (nor was it before).
    write_file_atomic(target, write, durable=False)


def read_trace(path: str | os.PathLike[str]) -> Trace:
    """Read a trace written by :func:`write_trace`; raises :class:`DataError` naming the file."""
    source = Path(path)
    try:
        arrow = pq.read_table(source)
    except (OSError, pa.ArrowInvalid) as exc:
        raise DataError(f"{source}: not a readable Parquet trace ({exc})") from exc
    raw = (arrow.schema.metadata or {}).get(METADATA_KEY)
    if raw is None:
        raise DataError(f"{source}: Parquet file has no 'latsim' metadata; not a latsim trace")
    return Trace(arrow.to_pandas(), json.loads(raw))
