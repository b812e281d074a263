"""The report's pipeline (issue 14): each trace read once, the traces read and the figures
drawn in worker processes, the files the same whatever the number of workers."""

from __future__ import annotations

import shutil
from collections import Counter
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from latsim.metrics.trace_metrics import stream_arrays, stream_mask
from latsim.report import build_report
from latsim.report.sweep_data import trace_paths
from latsim.trace import Trace


def _files(root: Path) -> dict[str, bytes]:
    return {
        p.relative_to(root).as_posix(): p.read_bytes()
        for p in root.rglob("*")
        if p.is_file() and p.suffix in {".png", ".md", ".csv"}
    }


def test_the_report_is_the_same_in_one_process_and_in_a_pool(
    built_sweep: Path, tmp_path: Path
) -> None:
    one = tmp_path / "one"
    two = tmp_path / "two"
    for target in (one, two):
        shutil.copytree(built_sweep, target, ignore=shutil.ignore_patterns("figures", "*.md"))
    build_report(one, jobs=1)
    build_report(two, jobs=2)
    assert _files(one) == _files(two)
    assert _files(one) == _files(built_sweep)


def test_each_trace_is_read_once(
    built_sweep: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    root = tmp_path / "sweep"
    shutil.copytree(built_sweep, root)
    reads: Counter[str] = Counter()
    real = pq.read_table

    def counting(source: object, *args: object, **kwargs: object) -> object:
        reads[Path(str(source)).name] += 1
        return real(source, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(pq, "read_table", counting)
    files = build_report(root, jobs=1)  # in this process, where the patch is
    traces = sorted(p.name for p in trace_paths(root))
    assert sorted(reads) == traces
    # the timing diagram reads the few traces it draws once more; no other trace twice
    assert files.timing_png is not None
    twice = [name for name, count in reads.items() if count > 1]
    assert all(reads[name] == 2 for name in twice)
    assert len(twice) <= 3


def _trace(columns: dict[str, list[float]], streams: list[str]) -> Trace:
    table = pd.DataFrame({"stream": pd.Series(streams, dtype="str"), **columns})
    return Trace(table, {})


@settings(max_examples=60, deadline=None)
@given(
    streams=st.lists(st.sampled_from(["feedback", "wrench", "command"]), min_size=1, max_size=12),
    data=st.data(),
)
def test_stream_arrays_are_the_columns_trace_stream_gives(
    streams: list[str], data: st.DataObject
) -> None:
    n = len(streams)
    value = st.one_of(st.just(float("nan")), st.floats(-1e3, 1e3, allow_nan=False))
    columns = {name: data.draw(st.lists(value, min_size=n, max_size=n)) for name in ("t", "x", "y")}
    trace = _trace(columns, streams)
    for stream in ("feedback", "wrench", "command"):
        mask = stream_mask(trace, stream)
        arrays, missing = stream_arrays(trace, mask, ("t", "x", "y", "absent"))
        if not mask.any():
            assert sorted(missing) == ["absent", "t", "x", "y"]
            continue
        frame = trace.stream(stream)
        assert missing == [c for c in ("t", "x", "y", "absent") if c not in frame.columns]
        for name, array in arrays.items():
            expected = frame[name].to_numpy(dtype=np.float64)
            assert array.dtype == np.float64
            assert array.tobytes() == expected.tobytes()
