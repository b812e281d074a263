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
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, final

import numpy as np
import numpy.typing as npt
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from latsim.atomic import write_file_atomic
from latsim.errors import DataError

METADATA_KEY = b"latsim"


RowWriter = Callable[[tuple[Any, ...]], None]
"""Appends one row ``(t, value, ...)`` to a stream: see :meth:`TraceRecorder.writer`."""


@final
class TraceRecorder:
    """Collects rows per stream as tuples in plain Python lists (one append per row on the
    hot path); the table is built column by column when asked for."""

    __slots__ = ("_names", "_rows")

    def __init__(self) -> None:
        self._rows: dict[str, list[tuple[Any, ...]]] = {}
        self._names: dict[str, tuple[str, ...]] = {}

    def add(self, stream: str, t: float, **values: Any) -> None:
        """Append one row at time *t* (s) to *stream*; a stream's columns are fixed by its
        first row."""
        rows = self._rows.get(stream)
        if rows is None:
            self._rows[stream] = rows = []
            self._names[stream] = tuple(values)
            rows.append((float(t), *values.values()))
            return
        names = self._names[stream]
        if tuple(values) == names:
            rows.append((float(t), *values.values()))
            return
        # the same columns in another order are fine; others are not
        if len(values) != len(names) or not all(name in values for name in names):
            raise DataError(
                f"trace stream {stream!r} expected columns {sorted(names)}, got {sorted(values)}"
            )
        rows.append((float(t), *(values[name] for name in names)))

    def writer(self, stream: str, columns: tuple[str, ...]) -> RowWriter:
        """The fast path for a caller that writes many rows of one stream: a function that
        appends the tuple ``(t, *values)`` as one row, *values* in the order of *columns*
        and *t* a float (seconds). It checks nothing per row (the table checks every row's
        length once, when it is built).

        :raises DataError: *stream* exists with other columns.
        """
        rows = self._rows.get(stream)
        if rows is None:
            self._rows[stream] = rows = []
            self._names[stream] = tuple(columns)
        elif self._names[stream] != tuple(columns):
            raise DataError(
                f"trace stream {stream!r} expected columns {list(self._names[stream])}, "
                f"got {list(columns)}"
            )
        return rows.append

    def streams(self) -> list[str]:
        """Names of the streams recorded so far, in first-appearance order."""
        return [name for name, rows in self._rows.items() if rows]

    def count(self, stream: str) -> int:
        """Number of rows in *stream* (0 if it never appeared)."""
        return len(self._rows.get(stream, ()))

    def columns(self, stream: str) -> dict[str, list[Any]]:
        """One stream's rows as lists by column (``t`` first), in row order.

        :raises DataError: a row has not as many values as the stream has columns.
        """
        names = ("t", *self._names.get(stream, ()))
        rows = self._rows.get(stream, [])
        width = len(names)
        for index, row in enumerate(rows):
            if len(row) != width:
                raise DataError(
                    f"trace stream {stream!r} row {index} has {len(row)} values for the "
                    f"{width} columns {list(names)}"
                )
        if not rows:
            return {name: [] for name in names}
        columns = zip(*rows, strict=True)
        return {name: list(column) for name, column in zip(names, columns, strict=True)}

    def frame(self, stream: str) -> pd.DataFrame:
        """One stream as a DataFrame (columns ``t`` and the stream's own)."""
        if not self._rows.get(stream):
            return pd.DataFrame({"t": pd.Series(dtype="float64")})
        return pd.DataFrame(self.columns(stream))

    def extend(
        self, stream: str, columns: tuple[str, ...], values: Sequence[Sequence[Any]]
    ) -> None:
        """Append many rows given by column: ``values[0]`` the times (s, floats), then one
        sequence per name in *columns*, all of one length (what :meth:`writer` appends one
        row at a time, without a call per row).

        :raises DataError: *stream* exists with other columns, or the lengths differ.
        """
        if len(values) != len(columns) + 1 or len({len(v) for v in values}) > 1:
            raise DataError(
                f"trace stream {stream!r}: extend needs the times and one sequence per column "
                f"{list(columns)}, all of one length; got {len(values)} sequences of lengths "
                f"{[len(v) for v in values]}"
            )
        self.writer(stream, columns)  # checks the columns, creates the stream
        self._rows[stream].extend(zip(*values, strict=True))

    def to_frame(self) -> pd.DataFrame:
        """The union table: ``stream``, ``t`` and every stream's columns, sorted stably by time.

        Built column by column in numpy: each stream's column takes the dtype pandas would
        infer for it (float64, int64, bool or str), and the union the dtype
        ``pandas.concat`` gives (a column some streams lack: float64 with NaN, ``str`` with
        NaN, or object bools with NaN). Columns of other kinds (mixed, ``None``, other
        scalar types) are left to ``pandas.concat`` itself: the same table either way.
        """
        names = self.streams()
        if not names:
            return pd.DataFrame({"stream": pd.Series(dtype="str"), "t": pd.Series(dtype="float64")})
        table = self._union_by_column(names)
        return self._union_by_concat(names) if table is None else table

    def _union_by_concat(self, names: list[str]) -> pd.DataFrame:
        parts = []
        for name in names:
            part = self.frame(name)
            part.insert(0, "stream", name)
            parts.append(part)
        table = pd.concat(parts, ignore_index=True, sort=False)
        return table.sort_values("t", kind="stable", ignore_index=True)

    def _union_by_column(self, names: list[str]) -> pd.DataFrame | None:
        """:meth:`_union_by_concat`'s table without a DataFrame per stream, or ``None``."""
        # per union column, in concat's order (first appearance): (first row, values, kind)
        union: dict[str, list[tuple[int, Any, str]]] = {}
        lengths: list[int] = []
        offset = 0
        for name in names:
            rows = self._rows[name]
            columns = ("t", *self._names[name])
            if set(map(len, rows)) != {len(columns)}:
                self.columns(name)  # raises, naming the row
            for column, values in zip(columns, zip(*rows, strict=True), strict=True):
                kind = _kind(frozenset(map(type, values)))
                if kind is None or column == "stream":
                    return None  # other scalars, or the union's own column: concat decides
                n = len(values)
                if kind == "s":
                    union.setdefault(column, []).append((offset, values, kind))
                    continue
                try:
                    array = np.fromiter(values, _DTYPES[kind], count=n)
                except OverflowError:  # an int beyond int64: pandas makes it an object
                    return None
                union.setdefault(column, []).append((offset, array, kind))
            lengths.append(len(rows))
            offset += len(rows)
        total = offset
        built: dict[str, Any] = {}
        for column, pieces in union.items():
            kinds = {kind for _, _, kind in pieces}
            covered = sum(len(values) for _, values, _ in pieces) == total
            out: npt.NDArray[Any]
            if kinds <= {"f", "i"}:
                if covered and kinds == {"i"}:
                    out = np.empty(total, dtype=np.int64)
                else:  # as concat: ints with floats, or with missing rows, are floats
                    out = np.full(total, np.nan)
            elif kinds == {"b"}:
                # as concat: bools with missing rows are Python bools and NaN in objects
                out = np.empty(total, np.bool_) if covered else np.full(total, np.nan, object)
            elif kinds == {"s"}:
                out = np.full(total, np.nan, dtype=object)
            else:
                return None
            for start, values, _ in pieces:
                out[start : start + len(values)] = values
            built[column] = out
        order = np.argsort(built["t"], kind="stable")
        stream = np.repeat(np.array(names, dtype=object), lengths)[order]
        frame: dict[str, Any] = {"stream": pd.array(stream, dtype="str")}
        for column, out in built.items():
            ordered = out[order]
            text = union[column][0][2] == "s"
            frame[column] = pd.array(ordered, dtype="str") if text else ordered
        return pd.DataFrame(frame, copy=False)


_KINDS: dict[frozenset[type], str] = {
    frozenset({float}): "f",
    frozenset({np.float64}): "f",
    frozenset({float, np.float64}): "f",
    frozenset({int}): "i",
    frozenset({np.int64}): "i",
    frozenset({int, np.int64}): "i",
    frozenset({bool}): "b",
    frozenset({np.bool_}): "b",
    frozenset({bool, np.bool_}): "b",
    frozenset({str}): "s",
}
"""The scalar types of a column's values -> the kind pandas infers for them: float64,
int64, bool or str (any other mix goes through pandas)."""
_DTYPES = {"f": np.dtype(np.float64), "i": np.dtype(np.int64), "b": np.dtype(np.bool_)}


def _kind(types: frozenset[type]) -> str | None:
    """The kind of a column holding values of *types*: :data:`_KINDS`, or ``"s"`` for str
    and its subclasses (a ``StrEnum``, stored as its text), or ``None`` (leave it to pandas)."""
    kind = _KINDS.get(types)
    if kind is None and types and all(issubclass(t, str) for t in types):
        return "s"
    return kind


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
