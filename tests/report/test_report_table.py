"""table.md: hand-computed medians, bold on the closest to Ref., stars from the statistics,
counts, and the paper's published Table 1 (whose own bold the closest-rule must reproduce)."""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd
import pytest

from latsim.report.labels import METRICS
from latsim.report.paper_table import (
    PAPER_CLAIMS,
    PAPER_LATENCIES_MS,
    PAPER_STRATEGIES,
    PAPER_TABLE1,
    published,
)
from latsim.report.sweep_data import read_summary
from latsim.report.table import claim_value, closest_to_reference, median_table


def table_rows(markdown: str, section: str) -> dict[str, list[str]]:
    """Rows of the first Markdown table after the heading *section*: label -> cells."""
    lines = markdown.splitlines()
    start = lines.index(section)
    rows: dict[str, list[str]] = {}
    in_table = False
    for line in lines[start + 1 :]:
        if line.startswith("|"):
            in_table = True
            cells = [c.strip() for c in line.strip("|").split("|")]
            rows[cells[0]] = cells[1:]
        elif in_table:
            break
    return rows


@pytest.fixture(scope="module")
def sweep_rows(built_sweep: Path) -> dict[str, list[str]]:
    return table_rows((built_sweep / "table.md").read_text(), "## This sweep")


def test_header_has_ref_then_be_nae_lae_per_latency(sweep_rows: dict[str, list[str]]) -> None:
    assert sweep_rows["Evaluation metric"] == [
        "Ref.",
        "BE 100 ms",
        "NAE 100 ms",
        "LAE 100 ms",
        "BE 300 ms",
        "NAE 300 ms",
        "LAE 300 ms",
    ]


def test_task_duration_row_is_the_hand_computed_medians(
    sweep_rows: dict[str, list[str]],
) -> None:
    # Ref: median of the successful demos 12, 13, 14, 15 (the failed 9999 is left out);
    # BE 300 ms keeps its failed rollout, so its median stays the centre 20 (not 19.90);
    # LAE (12) is closest to 13.5 at both latencies; every baseline is fully separated from
    # LAE (6 vs 6): U = 0 or 36, p = 2/924, Bonferroni 4/924 = 0.0043 -> **
    assert sweep_rows["Task duration [s]"] == [
        "13.50",
        r"18.00 \*\*",
        r"9.00 \*\*",
        "**12.00**",
        r"20.00 \*\*",
        r"9.00 \*\*",
        "**12.00**",
    ]


def test_idle_ratio_is_shown_in_percent_with_nae_closest(
    sweep_rows: dict[str, list[str]],
) -> None:
    assert sweep_rows["Idle ratio [%]"] == [
        "5.50",
        r"23.00 \*\*",
        r"**5.00** \*\*",
        "1.50",
        r"37.00 \*\*",
        r"**5.00** \*\*",
        "4.00",
    ]


def test_nan_contact_force_is_left_out_and_be_wins_at_300(
    sweep_rows: dict[str, list[str]],
) -> None:
    # LAE 100 ms: the rollout with offset -2.5 has no contact force; the other five have
    # offsets -1.5..2.5, median 38 + 0.5 * 2 = 39
    assert sweep_rows["Contact force [N]"] == [
        "73.00",
        r"230.00 \*\*",
        r"320.00 \*\*",
        "**39.00**",
        r"**56.00** \*\*",
        r"180.00 \*\*",
        "35.00",
    ]


def test_a_tie_bolds_both_and_identical_groups_are_not_significant(
    sweep_rows: dict[str, list[str]],
) -> None:
    # BE and LAE at 100 ms have identical values (150 +- 5): both 4 N from Ref 154
    assert sweep_rows["Peak force [N]"][:4] == [
        "154.00",
        "**150.00** ns",
        r"830.00 \*\*",
        "**150.00**",
    ]


def test_stars_are_the_corrected_significance_of_stats_csv(
    built_sweep: Path, sweep_rows: dict[str, list[str]]
) -> None:
    stats = pd.read_csv(built_sweep / "stats.csv")
    columns = sweep_rows["Evaluation metric"]
    checked = 0
    for spec in METRICS:
        cells = sweep_rows[spec.label]
        for row in stats.itertuples(index=False):
            if row.metric != spec.column:
                continue
            baseline = str(row.comparison).removeprefix("lae vs ").upper()
            column = columns.index(f"{baseline} {row.inference_latency_ms:g} ms")
            assert cells[column].endswith(" " + str(row.stars).replace("*", r"\*"))
            checked += 1
    assert checked == 6 * 2 * 2


def test_counts_and_success_rates(built_sweep: Path) -> None:
    markdown = (built_sweep / "table.md").read_text()
    rows = table_rows(markdown, "### Rollouts per cell")
    assert rows["300 ms"] == [
        "n = 6, 5/6 seated (83 %)",
        "n = 6, 6/6 seated (100 %)",
        "n = 6, 6/6 seated (100 %)",
    ]
    assert "Ref.: 4 successful of 5 demonstrations." in markdown


def test_failures_per_cell_count_stops_and_timeouts(built_sweep: Path) -> None:
    markdown = (built_sweep / "table.md").read_text()
    lines = markdown.splitlines()
    start = lines.index("### Failures per cell")
    assert lines.index("### Rollouts per cell") > start > lines.index("## This sweep")
    table = [line for line in lines[start:] if line.startswith("|")]
    header = [c.strip() for c in table[0].strip("|").split("|")]
    assert header == [
        "Strategy",
        "Inference latency",
        "Runs",
        "Seated",
        "Protective stop",
        "Timeout",
    ]
    rows = {
        tuple(cells[:2]): cells[2:]
        for cells in ([c.strip() for c in line.strip("|").split("|")] for line in table[2:8])
    }
    assert rows[("BE", "300 ms")] == ["6", "5", "1", "0"]  # the stopped run is not seated
    assert rows[("LAE", "100 ms")] == ["6", "6", "0", "0"]
    assert len(rows) == 6


def test_paper_table_is_shown_as_transcribed(built_sweep: Path) -> None:
    rows = table_rows((built_sweep / "table.md").read_text(), "## The paper's published medians")
    assert rows["Task duration [s]"] == [
        "13.60",
        "18.36",
        "9.33",
        "**12.08**",
        "20.72",
        "9.03",
        "**12.18**",
        "23.64",
        "9.93",
        "**11.90**",
    ]
    assert rows["Force smoothness [N/s]"][-3:] == ["**33.15**", "1153.26", "33.03"]
    assert rows["Motion smoothness [m/s^3]"][0] == "0.47"


def test_ratio_table_pairs_sweep_and_paper_ratios(built_sweep: Path) -> None:
    rows = table_rows(
        (built_sweep / "table.md").read_text(), "## Ratio to Ref.: this sweep (paper)"
    )
    # BE 100 ms: 18 / 13.5 = 1.33 here; 18.36 / 13.60 = 1.35 in the paper
    assert rows["Task duration [s]"][0] == "13.50 / 13.60"
    assert rows["Task duration [s]"][1] == "1.33 (1.35)"


def test_closest_rule_reproduces_the_papers_bold() -> None:
    for row in PAPER_TABLE1:
        for latency in PAPER_LATENCIES_MS:
            values = {s: row.value(latency, s) for s in PAPER_STRATEGIES}
            finite = {s: v for s, v in values.items() if v is not None}
            assert closest_to_reference(row.ref, finite) == frozenset(row.bolded(latency)), (
                row.column,
                latency,
            )


def test_paper_claims_follow_from_its_table() -> None:
    for claim in PAPER_CLAIMS:
        row = published(claim.column)
        assert row is not None
        medians = {v: row.value(v, claim.strategy) or math.nan for v in PAPER_LATENCIES_MS}
        measured = claim_value(claim, PAPER_LATENCIES_MS, medians, row.ref)
        assert measured is not None
        if claim.kind == "ratio":
            # "roughly 5.1-5.5": the rounded range is the stated one
            assert (round(measured[0], 1), round(measured[1], 1)) == claim.stated
        else:
            assert measured[1] <= claim.stated[1]


def test_closest_to_reference_ties_nan_and_missing_ref() -> None:
    assert closest_to_reference(10.0, {"a": 8.0, "b": 12.0, "c": 15.0}) == {"a", "b"}
    assert closest_to_reference(10.0, {"a": math.nan, "b": 30.0}) == {"b"}
    assert closest_to_reference(math.nan, {"a": 1.0}) == frozenset()
    assert closest_to_reference(1.0, {}) == frozenset()


def test_median_table_units_and_missing_cells(synthetic_sweep: Path) -> None:
    summary = read_summary(synthetic_sweep / "summary.csv")
    table = median_table(summary)
    assert table.ref["idle_ratio"] == pytest.approx(5.5)
    assert table.cells[("idle_ratio", 100.0, "be")] == pytest.approx(23.0)
    # a strategy without rollouts at one latency gives NaN there, shown as "-"
    fewer = summary[~((summary["strategy"] == "nae") & (summary["inference_latency_ms"] == 300))]
    partial = median_table(fewer)
    assert math.isnan(partial.cells[("task_duration_s", 300.0, "nae")])
    assert partial.counts[(300.0, "nae")].rollouts == 0
