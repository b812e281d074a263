"""The paper's Table 1 for a sweep: medians per metric, strategy and latency, in Markdown.

Rules (documented in the table's legend too):

- Ref. is the median over the *successful* demonstrations (a demonstration the operator
  ended unseated is not a reference for the task).
- Rollout medians use *every* rollout of a cell, failed (timed-out) ones included, measured
  up to where they stopped: the paper kept all rollouts (all 180 succeeded there), and
  dropping failures would hide a strategy's worst runs. Success rates are listed beside.
- Metric values that are NaN (a run that never exceeded the 5 N contact threshold has no
  contact force) are left out of that metric's median.
- Bold: per metric and latency, the strategy median closest to Ref. (absolute difference;
  ties all bold), the paper's rule.
- Stars beside BE and NAE: LAE against that baseline, two-sided Mann-Whitney U with
  Bonferroni correction (from :func:`latsim.metrics.compare_strategies`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np
import pandas as pd

from latsim.report.labels import (
    BASELINES,
    METRICS,
    REFERENCE,
    MetricSpec,
    latency_label,
    order_strategies,
    strategy_name,
)
from latsim.report.paper_table import (
    PAPER_CLAIMS,
    PAPER_DEMOS,
    PAPER_LATENCIES_MS,
    PAPER_ROLLOUTS_PER_CELL,
    PAPER_SOURCE,
    PAPER_STRATEGIES,
    PAPER_SUCCESSFUL_ROLLOUTS,
    PublishedClaim,
    published,
)

MISSING: Final[str] = "-"
"""Shown for a cell without values."""

CellKey = tuple[str, float, str]
"""(metric column, latency ms, strategy)."""


def _median(values: pd.Series) -> float:
    array = values.to_numpy(dtype=np.float64)
    array = array[np.isfinite(array)]
    return float(np.median(array)) if array.size else math.nan


@dataclass(frozen=True, slots=True)
class CellCount:
    """Rollouts of one strategy at one latency."""

    rollouts: int
    successful: int
    protective_stops: int = 0
    timeouts: int = 0


@dataclass(frozen=True, slots=True)
class MedianTable:
    """Medians in the shown units (:class:`~latsim.report.labels.MetricSpec` scale applied).

    :param ref: metric column -> median over the successful demonstrations (NaN if none).
    :param cells: (metric, latency, strategy) -> median over the rollouts (NaN if none).
    """

    latencies: tuple[float, ...]
    strategies: tuple[str, ...]
    ref: Mapping[str, float]
    cells: Mapping[CellKey, float]
    counts: Mapping[tuple[float, str], CellCount]
    demos: int
    successful_demos: int


def median_table(summary: pd.DataFrame, metrics: Sequence[MetricSpec] = METRICS) -> MedianTable:
    """Medians of a ``summary.csv`` table (as read by
    :func:`~latsim.report.sweep_data.read_summary`) by the rules of the module docstring."""
    demos = summary[summary["kind"] == "demo"]
    good_demos = demos[demos["success"].astype(bool)]
    rollouts = summary[summary["kind"] == "rollout"]
    latencies = tuple(sorted(float(v) for v in rollouts["inference_latency_ms"].unique()))
    strategies = order_strategies(sorted(set(rollouts["strategy"])))
    ref = {m.column: _median(good_demos[m.column]) * m.scale for m in metrics}
    cells: dict[CellKey, float] = {}
    counts: dict[tuple[float, str], CellCount] = {}
    for latency in latencies:
        at = rollouts[rollouts["inference_latency_ms"] == latency]
        for strategy in strategies:
            group = at[at["strategy"] == strategy]
            reasons = group["reason"] if "reason" in group.columns else pd.Series(dtype=str)
            counts[(latency, strategy)] = CellCount(
                len(group),
                int(group["success"].sum()),
                int((reasons == "protective-stop").sum()),
                int((reasons == "timeout").sum()),
            )
            for m in metrics:
                cells[(m.column, latency, strategy)] = _median(group[m.column]) * m.scale
    return MedianTable(latencies, strategies, ref, cells, counts, len(demos), len(good_demos))


def closest_to_reference(ref: float, values: Mapping[str, float]) -> frozenset[str]:
    """The keys of *values* nearest to *ref* (all of them on a tie); NaNs never win.

    Empty if *ref* is NaN or no value is finite.
    """
    if not math.isfinite(ref):
        return frozenset()
    gaps = {k: abs(v - ref) for k, v in values.items() if math.isfinite(v)}
    if not gaps:
        return frozenset()
    best = min(gaps.values())
    return frozenset(k for k, gap in gaps.items() if gap == best)


def stars_by_cell(stats: pd.DataFrame) -> dict[CellKey, str]:
    """(metric, latency, baseline) -> stars of "lae vs <baseline>" from a
    :func:`~latsim.metrics.compare_strategies` table."""
    out: dict[CellKey, str] = {}
    prefix = f"{REFERENCE} vs "
    for row in stats.itertuples(index=False):
        comparison = str(row.comparison)
        if comparison.startswith(prefix):
            key = (str(row.metric), float(row.inference_latency_ms), comparison[len(prefix) :])
            out[key] = str(row.stars)
    return out


def format_value(value: float) -> str:
    """Two decimals, as in the paper; :data:`MISSING` for NaN."""
    return f"{value:.2f}" if math.isfinite(value) else MISSING


def _escape_stars(stars: str) -> str:
    return stars.replace("*", r"\*")


def _cell(value: float, bold: bool, stars: str | None) -> str:
    text = format_value(value)
    if bold and math.isfinite(value):
        text = f"**{text}**"
    if stars is not None:
        text = f"{text} {_escape_stars(stars)}"
    return text


def _row(cells: Sequence[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def _header(latencies: Sequence[float], strategies: Sequence[str]) -> list[str]:
    names = ["Evaluation metric", "Ref."]
    for latency in latencies:
        names += [f"{strategy_name(s)} {latency_label(latency)} ms" for s in strategies]
    return [_row(names), _row(["---"] + ["---:"] * (len(names) - 1))]


def sweep_table_lines(
    table: MedianTable, stats: pd.DataFrame, metrics: Sequence[MetricSpec] = METRICS
) -> list[str]:
    """The sweep's Table 1 as Markdown table lines (bold closest, stars beside baselines)."""
    stars = stars_by_cell(stats)
    lines = _header(table.latencies, table.strategies)
    for m in metrics:
        ref = table.ref[m.column]
        cells = [m.label, format_value(ref)]
        for latency in table.latencies:
            values = {s: table.cells[(m.column, latency, s)] for s in table.strategies}
            bold = closest_to_reference(ref, values)
            for s in table.strategies:
                mark = stars.get((m.column, latency, s)) if s in BASELINES else None
                cells.append(_cell(values[s], s in bold, mark))
        lines.append(_row(cells))
    return lines


def paper_table_lines(metrics: Sequence[MetricSpec] = METRICS) -> list[str]:
    """The paper's published Table 1 as Markdown table lines, bold as published."""
    lines = _header(PAPER_LATENCIES_MS, PAPER_STRATEGIES)
    for m in metrics:
        row = published(m.column)
        if row is None:
            cells = [m.label, "not in the paper"]
            cells += ["not in the paper"] * (len(PAPER_LATENCIES_MS) * len(PAPER_STRATEGIES))
            lines.append(_row(cells))
            continue
        cells = [m.label, format_value(row.ref)]
        for latency in PAPER_LATENCIES_MS:
            for s in PAPER_STRATEGIES:
                value = row.value(latency, s)
                shown = math.nan if value is None else value
                cells.append(_cell(shown, s in row.bolded(latency), None))
        lines.append(_row(cells))
    return lines


def ratio_table_lines(table: MedianTable, metrics: Sequence[MetricSpec] = METRICS) -> list[str]:
    """Each median divided by its Ref., as "sweep (paper)", to compare shapes across scales."""
    lines = _header(table.latencies, table.strategies)
    lines[0] = lines[0].replace("| Ref. |", "| Ref. (sweep / paper) |", 1)
    for m in metrics:
        ref = table.ref[m.column]
        row = published(m.column)
        ref_text = f"{format_value(ref)} / {format_value(row.ref) if row else MISSING}"
        cells = [m.label, ref_text]
        for latency in table.latencies:
            for s in table.strategies:
                ours = _ratio(table.cells[(m.column, latency, s)], ref)
                theirs = None if row is None else row.value(latency, s)
                paper = _ratio(theirs, row.ref) if row is not None and theirs is not None else None
                paper_text = MISSING if paper is None else format_value(paper)
                cells.append(f"{format_value(ours)} ({paper_text})")
        lines.append(_row(cells))
    return lines


def _ratio(value: float | None, ref: float) -> float:
    if value is None or not math.isfinite(value) or not math.isfinite(ref) or ref == 0.0:
        return math.nan
    return value / ref


def count_lines(table: MedianTable) -> list[str]:
    """Rollouts and success rate per strategy and latency, as Markdown table lines."""
    lines = [
        _row(["Inference latency", *(strategy_name(s) for s in table.strategies)]),
        _row(["---"] + ["---:"] * len(table.strategies)),
    ]
    for latency in table.latencies:
        cells = [f"{latency_label(latency)} ms"]
        for s in table.strategies:
            count = table.counts[(latency, s)]
            cells.append(_success_text(count))
        lines.append(_row(cells))
    return lines


def failure_lines(table: MedianTable) -> list[str]:
    """Rollouts by how they ended, per strategy and latency, as Markdown table lines: runs,
    seated (success: seated without a stop), protective stops and timeouts."""
    lines = [
        _row(["Strategy", "Inference latency", "Runs", "Seated", "Protective stop", "Timeout"]),
        _row(["---", "---:", "---:", "---:", "---:", "---:"]),
    ]
    for strategy in table.strategies:
        for latency in table.latencies:
            count = table.counts[(latency, strategy)]
            lines.append(
                _row(
                    [
                        strategy_name(strategy),
                        f"{latency_label(latency)} ms",
                        str(count.rollouts),
                        str(count.successful),
                        str(count.protective_stops),
                        str(count.timeouts),
                    ]
                )
            )
    return lines


def _success_text(count: CellCount) -> str:
    if count.rollouts == 0:
        return "n = 0"
    percent = 100.0 * count.successful / count.rollouts
    return f"n = {count.rollouts}, {count.successful}/{count.rollouts} seated ({percent:.0f} %)"


def claim_value(
    claim: PublishedClaim,
    latencies: Sequence[float],
    median: Mapping[float, float],
    ref: float,
) -> tuple[float, float] | None:
    """What *claim* measures on a set of medians: the (min, max) of median / Ref over
    *latencies* for a ratio claim, (0, max |median / Ref - 1|) for a deviation claim.

    None if a median or Ref is missing.
    """
    ratios = [_ratio(median.get(latency), ref) for latency in latencies]
    if not ratios or not all(math.isfinite(r) for r in ratios):
        return None
    if claim.kind == "ratio":
        return min(ratios), max(ratios)
    return 0.0, max(abs(r - 1.0) for r in ratios)


def _claim_text(claim: PublishedClaim, value: tuple[float, float] | None) -> str:
    if value is None:
        return MISSING
    if claim.kind == "ratio":
        return f"{value[0]:.2f}-{value[1]:.2f} x"
    return f"within {100.0 * value[1]:.1f} %"


def claim_lines(table: MedianTable) -> list[str]:
    """The paper's "Results and discussion" numbers, from its Table 1 and from the sweep."""
    lines = [
        _row(["Claim (Results and discussion)", "Stated", "Paper Table 1", "This sweep"]),
        _row(["---", "---", "---", "---"]),
    ]
    for claim in PAPER_CLAIMS:
        row = published(claim.column)
        stated = (
            f"{claim.stated[0]:.1f}-{claim.stated[1]:.1f} x"
            if claim.kind == "ratio"
            else f"within {100.0 * claim.stated[1]:.0f} %"
        )
        paper_value = None
        if row is not None:
            medians = {
                latency: value
                for latency in PAPER_LATENCIES_MS
                if (value := row.value(latency, claim.strategy)) is not None
            }
            paper_value = claim_value(claim, PAPER_LATENCIES_MS, medians, row.ref)
        ours = {
            latency: table.cells[(claim.column, latency, claim.strategy)]
            for latency in table.latencies
            if (claim.column, latency, claim.strategy) in table.cells
        }
        sweep_value = claim_value(claim, table.latencies, ours, table.ref[claim.column])
        lines.append(
            _row(
                [
                    claim.text,
                    stated,
                    _claim_text(claim, paper_value),
                    _claim_text(claim, sweep_value),
                ]
            )
        )
    return lines


LEGEND: Final[str] = (
    "Legend. Values are medians. Ref. = median over the successful demonstrations. "
    "Rollout medians include every rollout of a cell, failed ones (timed out or stopped) "
    "too, measured up to where they stopped (the paper kept all rollouts; all of its 180 "
    "succeeded); see the failures and success rates below. NaN metric values (no contact "
    "above 5 N) are left out of a "
    "median; " + MISSING + " marks a cell without values. **Bold**: per metric and latency, "
    "the median closest to Ref. (ties all bold). Stars beside BE and NAE: LAE vs that "
    "baseline, two-sided Mann-Whitney U on the rollout values, Bonferroni corrected over the "
    "two comparisons of a metric and latency: ns (not significant), \\* p < 0.05, "
    "\\*\\* p < 0.01, \\*\\*\\* p < 0.001; n/a: not testable (fewer than 2 values in a group). "
    "U and raw and corrected p are in stats.csv. Idle ratio is in % of the task duration."
)


def report_markdown(
    table: MedianTable,
    stats: pd.DataFrame,
    figure_links: Sequence[tuple[str, str]] = (),
) -> str:
    """The whole ``table.md``: sweep table, legend, counts, paper table, ratios, claims.

    :param figure_links: (caption, relative path) of the figures to link at the end.
    """
    latencies = ", ".join(f"{latency_label(v)} ms" for v in table.latencies) or "none"
    paper_rollouts = PAPER_ROLLOUTS_PER_CELL
    successful, total = PAPER_SUCCESSFUL_ROLLOUTS
    parts: list[str] = [
        "# Evaluation metrics: this sweep against the paper's Table 1",
        "",
        "## This sweep",
        "",
        f"Median evaluation metrics at inference latencies (IL) {latencies}. "
        f"Ref.: {table.successful_demos} successful of {table.demos} demonstrations.",
        "",
        *sweep_table_lines(table, stats),
        "",
        LEGEND,
        "",
        "### Failures per cell",
        "",
        "How the rollouts ended. Seated counts only runs seated without a protective stop; "
        "a protective stop (the anti-collision unit at the end of its stroke or the F/T "
        "overloaded) and a timeout are failures.",
        "",
        *failure_lines(table),
        "",
        "### Rollouts per cell",
        "",
        *count_lines(table),
        "",
        "## The paper's published medians",
        "",
        f"Transcribed from the {PAPER_SOURCE}. Bold as published (the closest to Ref.). "
        f"{PAPER_DEMOS} demonstrations, {paper_rollouts} rollouts per cell, "
        f"{successful}/{total} rollouts successful. The paper's significance stars are "
        "shown only in its box-plot figure (an image), not in its text: not transcribed.",
        "",
        *paper_table_lines(),
        "",
        "## Ratio to Ref.: this sweep (paper)",
        "",
        "Each median divided by its own Ref., so that the shape can be compared where the "
        "absolute scales differ. Paper ratios exist only at its latencies (100, 300, 500 ms).",
        "",
        *ratio_table_lines(table),
        "",
        "## The paper's quantitative claims",
        "",
        *claim_lines(table),
        "",
    ]
    if figure_links:
        parts += ["## Figures", ""]
        parts += [f"- [{caption}]({link})" for caption, link in figure_links]
        parts.append("")
    return "\n".join(parts)
