"""``metric-choices.md`` / ``.csv``: the six metrics under each signal choice, and
``demos-vs-paper.md``: the demonstrations' metrics beside the paper's Ref. column.

Metric choices (:mod:`latsim.metrics.choices`, ``docs/metrics.md``): per group (the
successful demonstrations, then every strategy and latency, all rollouts, as in
``table.md``) the median of each metric computed from the run traces (a) on the raw 12 ms
feedback and 60 Hz F/T with plain differences, (b) by ``summary.csv``'s definition, (c) on
the 10 Hz grid; for the contact force also under the ``threshold`` and ``inertia`` contact
rules. The file also says whether (b), recomputed from the traces, reproduces
``summary.csv`` run by run.

Demos vs paper: the Ref. medians of ``table.md`` (from ``summary.csv``) over the paper's
Ref. with their ratio, flagged outside 0.5-2x. The explanation of each ratio is text the
report does not write: it comes from ``DIR/demos-vs-paper.toml`` (``column = "text"`` per
metric), when there is one.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Final

import numpy as np
import pandas as pd

from latsim.errors import DataError
from latsim.metrics import METRIC_COLUMNS
from latsim.metrics.bandwidth import (
    bandwidth_3db,
    difference_kernel,
    fir_gain,
    savgol_kernel,
)
from latsim.metrics.choices import GRID_PERIOD_S, SignalChoice, choice_metrics
from latsim.metrics.signals import JERK_POLYORDER, JERK_WINDOW
from latsim.metrics.trace_metrics import (
    ContactRule,
    RunMetrics,
    contact_force_metric,
    run_signals,
)
from latsim.report.labels import METRICS, MetricSpec, latency_label, strategy_name
from latsim.report.paper_table import published
from latsim.report.sweep_data import trace_paths
from latsim.trace import Trace, read_trace

CHOICES_MD: Final[str] = "metric-choices.md"
CHOICES_CSV: Final[str] = "metric-choices.csv"
DEMOS_MD: Final[str] = "demos-vs-paper.md"
NOTES_FILE: Final[str] = "demos-vs-paper.toml"
"""Optional input: per metric column, the explanation of the demos' ratio to the paper."""
RATIO_RANGE: Final[tuple[float, float]] = (0.5, 2.0)
"""Ratios of the demos' median to the paper's Ref. outside this range are flagged."""

VARIANTS: Final[tuple[tuple[str, SignalChoice, ContactRule], ...]] = (
    ("raw", "raw", "auto"),
    ("chosen", "chosen", "auto"),
    ("grid", "grid", "auto"),
    ("threshold rule", "chosen", "threshold"),
    ("inertia rule", "chosen", "inertia"),
)
"""(variant name, signal choice, contact rule). The contact-rule variants are shown for the
contact force only (no other metric depends on the rule)."""
_RULE_VARIANTS: Final[frozenset[str]] = frozenset({"threshold rule", "inertia rule"})
CSV_COLUMNS: Final[tuple[str, ...]] = (
    "kind",
    "strategy",
    "inference_latency_ms",
    "metric",
    "variant",
    "median",
    "values",
)
_FEEDBACK_S: Final[float] = 0.012
_FT_S: Final[float] = 1.0 / 60.0
_SAME_RTOL: Final[float] = 1e-9

GroupKey = tuple[str, float | None]
"""(strategy or "demo", latency ms or None)."""


@dataclass(frozen=True, slots=True)
class ChoiceTable:
    """Per group, variant and metric column, the values of the runs (NaN where undefined).

    :param groups: in display order: the demos, then per latency each strategy.
    :param checked: runs whose "chosen" metrics were compared with ``summary.csv``.
    :param mismatches: descriptions of runs whose "chosen" metrics differ from their row.
    :param unmatched: trace files with no row in ``summary.csv``.
    """

    groups: tuple[GroupKey, ...]
    values: Mapping[tuple[GroupKey, str, str], tuple[float, ...]]
    checked: int
    mismatches: tuple[str, ...]
    unmatched: tuple[str, ...]

    def median(self, group: GroupKey, variant: str, column: str) -> float:
        """The median of the finite values, NaN if there are none."""
        array = np.asarray(self.values.get((group, variant, column), ()), dtype=np.float64)
        array = array[np.isfinite(array)]
        return float(np.median(array)) if array.size else math.nan

    def count(self, group: GroupKey, variant: str, column: str) -> int:
        """How many finite values the median is of."""
        array = np.asarray(self.values.get((group, variant, column), ()), dtype=np.float64)
        return int(np.isfinite(array).sum())


def _key(metrics: RunMetrics) -> tuple[str, str, float | None, int]:
    return (metrics.kind, metrics.strategy, metrics.inference_latency_ms, metrics.seed)


def _summary_rows(summary: pd.DataFrame) -> dict[tuple[str, str, float | None, int], pd.Series]:
    rows: dict[tuple[str, str, float | None, int], pd.Series] = {}
    for _, row in summary.iterrows():
        latency = float(row["inference_latency_ms"])
        rows[
            (
                str(row["kind"]),
                str(row["strategy"]),
                None if math.isnan(latency) else latency,
                int(row["seed"]),
            )
        ] = row
    return rows


def _same(a: float, b: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return math.isclose(a, b, rel_tol=_SAME_RTOL, abs_tol=1e-12)


@dataclass(frozen=True, slots=True)
class TraceChoices:
    """The metric variants of one trace, as :func:`choice_table` collects them.

    :param name: the trace's file name.
    :param group: its ``table.md`` group.
    :param computed: per variant the run's metrics (None where the variant does not apply).
    """

    name: str
    group: GroupKey
    computed: Mapping[str, RunMetrics | None]


def trace_choices(path: Path, trace: Trace) -> TraceChoices | None:
    """Every variant's metrics of one trace (None for a failed demonstration, which no
    group counts).

    :raises DataError: naming *path* (and the variant) when a metric cannot be computed.
    """
    try:
        signals = run_signals(trace)
    except DataError as exc:
        raise DataError(f"{path}: {exc}") from exc
    if signals.kind == "demo" and not signals.success:
        return None
    group: GroupKey = ("demo", None)
    if signals.kind != "demo":
        group = (signals.strategy, signals.inference_latency_ms)
    computed: dict[str, RunMetrics | None] = {}
    for variant, choice, rule in VARIANTS:
        if rule == "inertia" and signals.payload_mass_kg is None:
            computed[variant] = None
            continue
        try:
            base = computed.get(choice) if variant in _RULE_VARIANTS else None
            if base is not None:  # only the contact force depends on the rule
                force = contact_force_metric(signals, contact_rule=rule)
                computed[variant] = replace(base, contact_force_rms_n=force)
            else:
                computed[variant] = choice_metrics(signals, choice, contact_rule=rule)
        except DataError as exc:
            raise DataError(f"{path}: metric variant {variant!r}: {exc}") from exc
    return TraceChoices(path.name, group, computed)


def collect_choices(
    traces: Sequence[TraceChoices | None],
    summary: pd.DataFrame,
    latencies: Sequence[float],
    strategies: Sequence[str],
) -> ChoiceTable:
    """The :class:`ChoiceTable` of the :func:`trace_choices` of every trace, in trace-name
    order, checked against *summary*."""
    rows = _summary_rows(summary)
    values: dict[tuple[GroupKey, str, str], list[float]] = {}
    checked = 0
    mismatches: list[str] = []
    unmatched: list[str] = []
    for entry in traces:
        if entry is None:
            continue
        for variant, metrics in entry.computed.items():
            columns = ("contact_force_rms_n",) if variant in _RULE_VARIANTS else METRIC_COLUMNS
            for column in columns:
                value = math.nan if metrics is None else float(getattr(metrics, column))
                values.setdefault((entry.group, variant, column), []).append(value)
        chosen = entry.computed["chosen"]
        assert chosen is not None
        row = rows.get(_key(chosen))
        if row is None:
            unmatched.append(entry.name)
            continue
        checked += 1
        differ = [c for c in METRIC_COLUMNS if not _same(float(getattr(chosen, c)), float(row[c]))]
        if differ:
            mismatches.append(f"{entry.name}: {', '.join(differ)}")
    groups: list[GroupKey] = [("demo", None)]
    groups += [(s, float(v)) for v in latencies for s in strategies]
    return ChoiceTable(
        groups=tuple(groups),
        values={k: tuple(v) for k, v in values.items()},
        checked=checked,
        mismatches=tuple(mismatches),
        unmatched=tuple(unmatched),
    )


def choice_table(
    sweep_dir: str | Path,
    summary: pd.DataFrame,
    latencies: Sequence[float],
    strategies: Sequence[str],
    run_ids: frozenset[str] | None = None,
) -> ChoiceTable:
    """Every variant's metrics of every trace in ``DIR/runs`` (of *run_ids* when given),
    grouped as ``table.md`` groups the summary (successful demos; all rollouts)."""
    traces = [trace_choices(p, read_trace(p)) for p in trace_paths(sweep_dir, run_ids)]
    return collect_choices(traces, summary, latencies, strategies)


def _group_name(group: GroupKey) -> str:
    strategy, latency = group
    if latency is None:
        return "Ref. (successful demos)"
    return f"{strategy_name(strategy)} {latency_label(latency)} ms"


def _variants_for(column: str) -> tuple[str, ...]:
    if column == "contact_force_rms_n":
        return tuple(v for v, _, _ in VARIANTS)
    return tuple(v for v, _, _ in VARIANTS if v not in _RULE_VARIANTS)


def choices_csv_text(table: ChoiceTable) -> str:
    """``metric-choices.csv``: one row per group, metric and variant, medians in
    ``summary.csv`` units (idle ratio as a fraction); ``values``: how many are finite."""
    records = []
    for group in table.groups:
        strategy, latency = group
        for column in METRIC_COLUMNS:
            for variant in _variants_for(column):
                records.append(
                    {
                        "kind": "demo" if latency is None else "rollout",
                        "strategy": strategy,
                        "inference_latency_ms": math.nan if latency is None else latency,
                        "metric": column,
                        "variant": variant,
                        "median": table.median(group, variant, column),
                        "values": table.count(group, variant, column),
                    }
                )
    frame = pd.DataFrame(records, columns=list(CSV_COLUMNS))
    text: str = frame.to_csv(index=False, lineterminator="\n")
    return text


def _fmt(value: float) -> str:
    return f"{value:.2f}" if math.isfinite(value) else "-"


def _row(cells: Sequence[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def _hz(value: float) -> str:
    return "full band" if math.isinf(value) else f"{value:.1f} Hz"


def bandwidth_lines() -> list[str]:
    """The -3 dB bandwidth of each differentiator, per metric and variant."""
    grid = GRID_PERIOD_S

    def diff(order: int, step: float) -> float:
        return bandwidth_3db(fir_gain(difference_kernel(order, step), order, step), 0.5 / step)

    sg = bandwidth_3db(
        fir_gain(savgol_kernel(JERK_WINDOW, JERK_POLYORDER, 3, _FEEDBACK_S), 3, _FEEDBACK_S),
        0.5 / _FEEDBACK_S,
    )
    lines = [
        _row(["Differentiator (-3 dB vs ideal)", "raw", "chosen", "10 Hz grid"]),
        _row(["---", "---:", "---:", "---:"]),
        _row(
            [
                "TCP speed (idle ratio): first difference",
                _hz(diff(1, _FEEDBACK_S)),
                _hz(diff(1, _FEEDBACK_S)),
                _hz(diff(1, grid)),
            ]
        ),
        _row(
            [
                "d\\|F\\|/dt (force smoothness): first difference, before the F/T's own low-pass",
                _hz(diff(1, _FT_S)),
                _hz(diff(1, _FT_S)),
                _hz(diff(1, grid)),
            ]
        ),
        _row(
            [
                f"jerk: third difference (raw, grid) / {JERK_WINDOW}-sample cubic Savitzky-Golay",
                _hz(diff(3, _FEEDBACK_S)),
                _hz(sg),
                _hz(diff(3, grid)),
            ]
        ),
    ]
    return lines


def choices_markdown(table: ChoiceTable, metrics: Sequence[MetricSpec] = METRICS) -> str:
    """The whole ``metric-choices.md``."""
    header = ["Group", *(_variant_title(v) for v, _, _ in VARIANTS)]
    lines = [
        "# How the six metrics move with the signal choice",
        "",
        "Medians per group of the metrics recomputed from the run traces (docs/metrics.md): "
        "**raw** = the 12 ms EGM feedback and the 60 Hz F/T as recorded, plain finite "
        "differences (jerk by third differences at 12 ms); **chosen** = the definition of "
        "summary.csv and table.md (jerk by the 9-sample cubic Savitzky-Golay filter at 12 ms; "
        "every other metric uses no filter, so it equals raw); **10 Hz grid** = feedback and "
        "F/T linearly interpolated onto the paper's 10 Hz synchronisation grid first, "
        "task interval on the grid, jerk by third differences at 100 ms. The contact force "
        "also under two other contact rules on the chosen signals: **threshold rule** = "
        "every sample above 5 N (the paper's words; counts the payload's inertia), "
        "**inertia rule** = the measured force plus the payload's m a, averaged over 0.2 s, "
        "above 5 N (what works on a real trace; needs payload_mass_kg in the trace "
        "metadata, - without it). Raw, chosen and grid use the trace's contact flag where it "
        "has one. Groups as in table.md: Ref. = successful demonstrations, every rollout of a "
        "cell. Idle ratio in %; metric-choices.csv has the same medians in summary.csv units.",
        "",
        *bandwidth_lines(),
        "",
    ]
    for m in metrics:
        variants = _variants_for(m.column)
        lines += [f"## {m.label}", ""]
        columns = [h for h, (v, _, _) in zip(header[1:], VARIANTS, strict=True) if v in variants]
        lines.append(_row(["Group", *columns]))
        lines.append(_row(["---"] + ["---:"] * len(columns)))
        for group in table.groups:
            cells = [_group_name(group)]
            cells += [_fmt(table.median(group, v, m.column) * m.scale) for v in variants]
            lines.append(_row(cells))
        lines.append("")
    lines += ["## Check against summary.csv", ""]
    agree = table.checked - len(table.mismatches)
    lines.append(
        f"The chosen variant, recomputed from the traces, reproduces summary.csv for {agree} "
        f"of {table.checked} runs (relative tolerance {_SAME_RTOL:g})."
    )
    if table.mismatches:
        lines += ["", "Runs whose traces do not give their summary.csv row (stale traces?):", ""]
        lines += [f"- {text}" for text in table.mismatches]
    if table.unmatched:
        lines += ["", "Traces without a summary.csv row:", ""]
        lines += [f"- {name}" for name in table.unmatched]
    lines.append("")
    return "\n".join(lines)


def _variant_title(variant: str) -> str:
    return "10 Hz grid" if variant == "grid" else variant


def read_notes(sweep_dir: str | Path) -> dict[str, str]:
    """``DIR/demos-vs-paper.toml``: metric column -> explanation (empty if no file).

    :raises DataError: malformed TOML, an unknown column or a value that is not text.
    """
    path = Path(sweep_dir) / NOTES_FILE
    if not path.exists():
        return {}
    try:
        document = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise DataError(f'{path}: expected TOML, metric column = "explanation": {exc}') from None
    notes: dict[str, str] = {}
    for key, value in document.items():
        if key not in METRIC_COLUMNS:
            raise DataError(f"{path}: key {key!r}: expected one of {list(METRIC_COLUMNS)}")
        if not isinstance(value, str):
            raise DataError(f"{path}: key {key!r}: expected a string, got {type(value).__name__}")
        notes[key] = " ".join(value.split())
    return notes


def demos_vs_paper_markdown(
    ref: Mapping[str, float],
    demos: int,
    successful: int,
    notes: Mapping[str, str],
    metrics: Sequence[MetricSpec] = METRICS,
) -> str:
    """The whole ``demos-vs-paper.md``: per metric the demos' median (table.md's Ref.),
    the paper's Ref., their ratio, the flag and the explanation.

    :param ref: metric column -> the demos' median in the shown units.
    """
    low, high = RATIO_RANGE
    lines = [
        "# The demonstrations against the paper's Ref. column",
        "",
        f"Demos: the median over the {successful} successful of {demos} demonstrations "
        "(table.md's Ref.). Paper: its Table 1 Ref. (20 demonstrations). Ratio = demos / "
        f"paper; **outside** marks a ratio outside {low:g}-{high:g}x. Explanations come from "
        f'{NOTES_FILE} in this directory (one `metric_column = "text"` per metric; '
        "written by hand, not by the report). metric-choices.md shows how each median "
        "moves with the signal choice.",
        "",
        _row(["Metric", "Demos", "Paper Ref.", "Ratio", f"{low:g}-{high:g}x", "Explanation"]),
        _row(["---", "---:", "---:", "---:", "---", "---"]),
    ]
    for m in metrics:
        paper = published(m.column)
        ours = ref.get(m.column, math.nan)
        theirs = math.nan if paper is None else paper.ref
        ratio = (
            ours / theirs if math.isfinite(ours) and math.isfinite(theirs) and theirs else math.nan
        )
        if not math.isfinite(ratio):
            flag = "-"
        elif low <= ratio <= high:
            flag = "within"
        else:
            flag = "**outside**"
        default = f"_to be written_ ({m.column} in {NOTES_FILE})" if flag == "**outside**" else ""
        lines.append(
            _row(
                [
                    m.label,
                    _fmt(ours),
                    _fmt(theirs),
                    "-" if not math.isfinite(ratio) else f"{ratio:.2f}",
                    flag,
                    notes.get(m.column, default),
                ]
            )
        )
    lines.append("")
    return "\n".join(lines)
