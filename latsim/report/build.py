"""``build_report(DIR)``: the paper-style report of a sweep directory, from its files alone.

Reads ``DIR/summary.csv`` and ``DIR/runs/*.parquet`` and writes, each atomically:

- ``DIR/stats.csv``: :func:`latsim.metrics.compare_strategies` on the rollouts (LAE vs
  BE and vs NAE per metric and latency: U, raw and Bonferroni-corrected p, stars);
- ``DIR/table.md``: the paper's Table 1 for the sweep beside the published one
  (:mod:`latsim.report.table`);
- ``DIR/figures/boxplots.png``, ``DIR/figures/progress_<latency>ms.png`` per latency and
  ``DIR/figures/timing_<latency>ms.png`` at 300 ms (or the middle latency present);
- ``DIR/report.json``: what produced the report (the SHA-256 of summary.csv, the latsim
  code version) and the SHA-256 of every file above.

When the sweep wrote ``DIR/summary.json``, summary.csv must be the table it records and
only the traces of the runs it lists are read.

The same directory gives the same bytes: nothing depends on the clock, the directory
listing order or a random draw.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import pandas as pd

from latsim.atomic import write_json_atomic, write_text_atomic
from latsim.errors import DataError
from latsim.metrics import compare_strategies
from latsim.provenance import code_version
from latsim.report.boxplots import boxplot_figure
from latsim.report.labels import BASELINES, REFERENCE, latency_label
from latsim.report.progress import progress_figure
from latsim.report.sweep_data import (
    SUMMARY_FILE,
    load_progress,
    middle_latency,
    read_summary,
    read_summary_record,
    trace_paths,
)
from latsim.report.table import median_table, report_markdown
from latsim.report.timing import pick_timing_runs, timing_figure

STATS_FILE: Final[str] = "stats.csv"
TABLE_FILE: Final[str] = "table.md"
RECORD_FILE: Final[str] = "report.json"
FIGURES_DIR: Final[str] = "figures"


@dataclass(frozen=True, slots=True)
class ReportFiles:
    """The files :func:`build_report` wrote.

    :param progress: one figure per latency, in the order of *latencies_ms*.
    :param timing: the timing diagram, None if no rollout trace exists at its latency.
    """

    stats_csv: Path
    table_md: Path
    boxplots_png: Path
    latencies_ms: tuple[float, ...]
    progress_png: tuple[Path, ...]
    timing_png: Path | None

    def paths(self) -> tuple[Path, ...]:
        """Every file written, table and statistics first."""
        timing = () if self.timing_png is None else (self.timing_png,)
        return (self.table_md, self.stats_csv, self.boxplots_png, *self.progress_png, *timing)


def stats_csv_text(stats: pd.DataFrame) -> str:
    """The ``stats.csv`` text: full float precision, ``\\n`` line ends, no index."""
    text: str = stats.to_csv(index=False, lineterminator="\n")
    return text


def build_report(sweep_dir: str | Path) -> ReportFiles:
    """Build the report of the sweep in *sweep_dir* (see the module docstring).

    :raises DataError: if ``summary.csv`` is missing or malformed, there are no rollouts,
        or ``runs/`` holds no trace.
    """
    root = Path(sweep_dir)
    summary = read_summary(root / SUMMARY_FILE)
    record = read_summary_record(root)
    run_ids = None if record is None else record.run_ids
    rollouts = summary[summary["kind"] == "rollout"]
    if rollouts.empty:
        raise DataError(f"{root / SUMMARY_FILE}: expected rollout rows, found none")
    if not trace_paths(root, run_ids):
        raise DataError(f"{root}: expected run traces in runs/*.parquet, found none")

    stats = compare_strategies(summary, REFERENCE, BASELINES)
    table = median_table(summary)
    figures = root / FIGURES_DIR
    figures.mkdir(parents=True, exist_ok=True)

    runs = load_progress(root, run_ids)
    boxplots = boxplot_figure(
        summary, stats, figures / "boxplots.png", table.latencies, table.strategies
    )
    progress = tuple(
        progress_figure(
            runs, latency, table.strategies, figures / f"progress_{latency_label(latency)}ms.png"
        )
        for latency in table.latencies
    )
    timing: Path | None = None
    middle = middle_latency(table.latencies)
    if middle is not None:
        chosen = pick_timing_runs(runs, middle, table.strategies)
        if chosen:
            timing = timing_figure(
                chosen, middle, figures / f"timing_{latency_label(middle)}ms.png"
            )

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
    files = ReportFiles(
        stats_csv=stats_path,
        table_md=table_path,
        boxplots_png=boxplots,
        latencies_ms=table.latencies,
        progress_png=progress,
        timing_png=timing,
    )
    write_json_atomic(
        root / RECORD_FILE,
        {
            "summary_sha256": hashlib.sha256((root / SUMMARY_FILE).read_bytes()).hexdigest(),
            "code_version": code_version(),
            "files": {
                p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
                for p in files.paths()
            },
        },
    )
    return files
