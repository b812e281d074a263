"""``build_report(DIR)``: the paper-style report of a sweep directory, from its files alone.

Reads ``DIR/summary.csv`` and ``DIR/runs/*.parquet`` and writes, each atomically:

- ``DIR/stats.csv``: :func:`latsim.metrics.compare_strategies` on the rollouts (LAE vs
  BE and vs NAE per metric and latency: U, raw and Bonferroni-corrected p, stars);
- ``DIR/table.md``: the paper's Table 1 for the sweep beside the published one
  (:mod:`latsim.report.table`);
- ``DIR/figures/boxplots.png``, ``DIR/figures/progress_<latency>ms.png`` per latency and
  ``DIR/figures/timing_<latency>ms.png`` at 300 ms (or the middle latency present);
- ``DIR/metric-choices.md`` and ``.csv``: the six metrics recomputed from the traces under
  each signal choice (raw 12 ms feedback, the chosen filter, the 10 Hz grid) and contact
  rule, with a check that the chosen one reproduces summary.csv (:mod:`latsim.report.choices`);
- ``DIR/demos-vs-paper.md``: the demonstrations' medians beside the paper's Ref. column with
  the ratio, flagged outside 0.5-2x, and the explanations of ``DIR/demos-vs-paper.toml``;
- ``DIR/report.json``: what produced the report (the SHA-256 of summary.csv and, when there
  is one, of demos-vs-paper.toml; the latsim code version) and the SHA-256 of every file
  above.

The new files do not change the others: table.md, stats.csv and the figures are the bytes
they were before metric-choices and demos-vs-paper existed (tested).

When the sweep wrote ``DIR/summary.json``, summary.csv must be the table it records and
only the traces of the runs it lists are read.

The same directory gives the same bytes: nothing depends on the clock, the directory
listing order or a random draw.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import pandas as pd

from latsim.atomic import write_json_atomic, write_text_atomic
from latsim.errors import DataError
from latsim.metrics import compare_strategies
from latsim.provenance import code_version
from latsim.report.boxplots import boxplot_figure
from latsim.report.choices import (
    CHOICES_CSV,
    CHOICES_MD,
    DEMOS_MD,
    NOTES_FILE,
    TraceChoices,
    choices_csv_text,
    choices_markdown,
    collect_choices,
    demos_vs_paper_markdown,
    read_notes,
    trace_choices,
)
from latsim.report.labels import BASELINES, REFERENCE, latency_label
from latsim.report.progress import progress_figure
from latsim.report.sweep_data import (
    SUMMARY_FILE,
    RunProgress,
    middle_latency,
    read_summary,
    read_summary_record,
    rollout_latencies,
    run_progress,
    sort_progress,
    trace_paths,
)
from latsim.report.table import median_table, report_markdown
from latsim.report.timing import pick_timing_runs, timing_figure
from latsim.sweep.pool import InterruptiblePool, default_workers
from latsim.trace import read_trace

STATS_FILE: Final[str] = "stats.csv"
TABLE_FILE: Final[str] = "table.md"
RECORD_FILE: Final[str] = "report.json"
FIGURES_DIR: Final[str] = "figures"
TABLE_MAX_LATENCIES: Final[int] = 6
"""The most inference latencies a Table-1 report is built for: its table has a column per
latency and strategy, its box plots a group and its progress figures a file per latency.
A wider sweep (a latency curve) gets :func:`latsim.report.curves.build_curve_report`."""
CHUNKS_PER_WORKER: Final[int] = 4
"""The traces are read in this many batches per worker process (small enough that the
workers finish together, large enough that sending the results back costs little)."""


@dataclass(frozen=True, slots=True)
class ReportFiles:
    """The files :func:`build_report` wrote.

    :param progress: one figure per latency, in the order of *latencies_ms*.
    :param timing: the timing diagram, None if no rollout trace exists at its latency.
    :param choices_md: ``metric-choices.md``; *choices_csv* its table;
        *demos_md* ``demos-vs-paper.md`` (None only for a ReportFiles built by hand).
    """

    stats_csv: Path
    table_md: Path
    boxplots_png: Path
    latencies_ms: tuple[float, ...]
    progress_png: tuple[Path, ...]
    timing_png: Path | None
    choices_md: Path | None = None
    choices_csv: Path | None = None
    demos_md: Path | None = None

    def paths(self) -> tuple[Path, ...]:
        """Every file written, table and statistics first, then the figures, then the
        metric-choices and demos-vs-paper files."""
        timing = () if self.timing_png is None else (self.timing_png,)
        extra = tuple(p for p in (self.choices_md, self.choices_csv, self.demos_md) if p)
        return (
            self.table_md,
            self.stats_csv,
            self.boxplots_png,
            *self.progress_png,
            *timing,
            *extra,
        )


def stats_csv_text(stats: pd.DataFrame) -> str:
    """The ``stats.csv`` text: full float precision, ``\\n`` line ends, no index."""
    text: str = stats.to_csv(index=False, lineterminator="\n")
    return text


def _batches(paths: Sequence[Path], count: int) -> list[tuple[Path, ...]]:
    """*paths* cut into at most *count* consecutive batches of near-equal size."""
    size = -(-len(paths) // count) if paths else 1
    return [tuple(paths[i : i + size]) for i in range(0, len(paths), size)]


def _read_batch(paths: tuple[Path, ...]) -> list[tuple[RunProgress, TraceChoices | None]]:
    """Each trace read once: its task progression and its metric variants."""
    out = []
    for path in paths:
        trace = read_trace(path)
        out.append((run_progress(path, trace), trace_choices(path, trace)))
    return out


def _call(function: Callable[..., Any], args: tuple[Any, ...]) -> Any:
    return function(*args)


Task = tuple[Callable[..., Any], tuple[Any, ...]]
"""A function and its arguments, run in the report's pool."""


def _in_pool(pool: InterruptiblePool, tasks: Sequence[Task]) -> list[Any]:
    """``function(*args)`` of every task in *pool*, the results in task order."""
    results: list[Any] = [None] * len(tasks)
    for index, result in pool.imap_unordered(_call, list(tasks)):
        results[index] = result
    return results


def build_report(sweep_dir: str | Path, *, jobs: int | None = None) -> ReportFiles:
    """Build the report of the sweep in *sweep_dir* (see the module docstring).

    The traces are read, and the figures drawn, in *jobs* worker processes (default: the
    CPU count; 1: in this process); the files do not depend on it.

    :raises DataError: if ``summary.csv`` is missing or malformed, there are no rollouts,
        they have more than :data:`TABLE_MAX_LATENCIES` latencies, or ``runs/`` holds no
        trace.
    """
    root = Path(sweep_dir)
    summary = read_summary(root / SUMMARY_FILE)
    record = read_summary_record(root)
    run_ids = None if record is None else record.run_ids
    rollouts = summary[summary["kind"] == "rollout"]
    if rollouts.empty:
        raise DataError(f"{root / SUMMARY_FILE}: expected rollout rows, found none")
    latencies = rollout_latencies(summary)
    if len(latencies) > TABLE_MAX_LATENCIES:
        raise DataError(
            f"{root / SUMMARY_FILE}: {len(latencies)} inference latencies "
            f"({latency_label(latencies[0])} to {latency_label(latencies[-1])} ms) are too many "
            f"for the Table-1 report (at most {TABLE_MAX_LATENCIES}); build the latency-curve "
            f"report instead (latsim report DIR --curves)"
        )
    paths = trace_paths(root, run_ids)
    if not paths:
        raise DataError(f"{root}: expected run traces in runs/*.parquet, found none")

    stats = compare_strategies(summary, REFERENCE, BASELINES)
    table = median_table(summary)
    figures = root / FIGURES_DIR
    figures.mkdir(parents=True, exist_ok=True)
    middle = middle_latency(table.latencies)
    boxplots_png = figures / "boxplots.png"
    progress_pngs = tuple(
        figures / f"progress_{latency_label(latency)}ms.png" for latency in table.latencies
    )
    workers = default_workers(jobs)
    with InterruptiblePool(workers if workers > 1 else 0) as pool:
        # the box plots need no trace: drawn while the traces are read
        first: list[Task] = [
            (
                boxplot_figure,
                (summary, stats, boxplots_png, table.latencies, table.strategies),
            )
        ]
        batches = _batches(paths, max(1, workers) * CHUNKS_PER_WORKER)
        first += [(_read_batch, (batch,)) for batch in batches]
        done = _in_pool(pool, first)
        boxplots = done[0]
        read: list[tuple[RunProgress, TraceChoices | None]] = [
            entry for batch in done[1:] for entry in batch
        ]
        runs = sort_progress([progress for progress, _ in read])
        second: list[Task] = [
            (progress_figure, (runs, latency, table.strategies, png))
            for latency, png in zip(table.latencies, progress_pngs, strict=True)
        ]
        chosen = () if middle is None else pick_timing_runs(runs, middle, table.strategies)
        if chosen and middle is not None:
            png = figures / f"timing_{latency_label(middle)}ms.png"
            second.append((timing_figure, (chosen, middle, png)))
        drawn = _in_pool(pool, second)
    progress = tuple(drawn[: len(progress_pngs)])
    timing: Path | None = drawn[-1] if chosen else None

    links = [("Box plots of the six metrics", f"{FIGURES_DIR}/{boxplots.name}")]
    links += [
        (f"Task progression at {latency_label(v)} ms", f"{FIGURES_DIR}/{p.name}")
        for v, p in zip(table.latencies, progress, strict=True)
    ]
    if timing is not None and middle is not None:
        links.append(
            (f"Timing diagram at {latency_label(middle)} ms", f"{FIGURES_DIR}/{timing.name}")
        )
    stats_path = write_text_atomic(root / STATS_FILE, stats_csv_text(stats))
    table_path = write_text_atomic(root / TABLE_FILE, report_markdown(table, stats, links))
    choices = collect_choices(
        [choices for _, choices in read], summary, table.latencies, table.strategies
    )
    choices_md = write_text_atomic(root / CHOICES_MD, choices_markdown(choices))
    choices_csv = write_text_atomic(root / CHOICES_CSV, choices_csv_text(choices))
    notes = read_notes(root)
    demos_md = write_text_atomic(
        root / DEMOS_MD,
        demos_vs_paper_markdown(table.ref, table.demos, table.successful_demos, notes),
    )
    files = ReportFiles(
        stats_csv=stats_path,
        table_md=table_path,
        boxplots_png=boxplots,
        latencies_ms=table.latencies,
        progress_png=progress,
        timing_png=timing,
        choices_md=choices_md,
        choices_csv=choices_csv,
        demos_md=demos_md,
    )
    provenance: dict[str, object] = {
        "summary_sha256": hashlib.sha256((root / SUMMARY_FILE).read_bytes()).hexdigest(),
        "code_version": code_version(),
        "files": {
            p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in files.paths()
        },
    }
    if (root / NOTES_FILE).exists():
        provenance["inputs"] = {
            NOTES_FILE: hashlib.sha256((root / NOTES_FILE).read_bytes()).hexdigest()
        }
    write_json_atomic(root / RECORD_FILE, provenance)
    return files
