"""table.md's stars where the uncorrected p is significant and the Bonferroni-corrected one
is not (issue 9, finding 12: no other case has p < 0.05 <= p_bonferroni)."""

from __future__ import annotations

import pandas as pd

from latsim.metrics import compare_strategies
from latsim.report.labels import BASELINES, METRICS, REFERENCE
from latsim.report.table import median_table, sweep_table_lines


def summary(n: int) -> pd.DataFrame:
    """Two demos and *n* rollouts per strategy at 100 ms; every metric of LAE lies below
    every value of BE and NAE (fully separated groups)."""
    rows = []
    for k in range(2):
        rows.append({"kind": "demo", "strategy": "demo", "inference_latency_ms": float("nan")})
        rows[-1] |= {"seed": 1000 + k, "success": True} | {m.column: 1.0 + k for m in METRICS}
    for strategy, base in (("be", 10.0), ("nae", 20.0), ("lae", 0.0)):
        for k in range(n):
            rows.append({"kind": "rollout", "strategy": strategy, "inference_latency_ms": 100.0})
            rows[-1] |= {"seed": k, "success": True} | {m.column: base + k for m in METRICS}
    return pd.DataFrame(rows)


def baseline_cells(n: int) -> list[str]:
    table = summary(n)
    stats = compare_strategies(table, REFERENCE, BASELINES)
    lines = sweep_table_lines(median_table(table), stats)
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    columns = [header.index("BE 100 ms"), header.index("NAE 100 ms")]
    cells = []
    for line in lines[2:]:
        row = [c.strip() for c in line.strip("|").split("|")]
        cells += [row[c] for c in columns]
    return cells


def test_raw_p_below_005_but_corrected_above_shows_ns() -> None:
    # 4 vs 4 fully separated: exact p = 2/70 = 0.029, corrected 0.057
    cells = baseline_cells(4)
    assert len(cells) == 2 * len(METRICS)
    assert all(cell.endswith(" ns") for cell in cells), cells


def test_raw_p_below_001_but_corrected_above_shows_one_star() -> None:
    # 5 vs 5 fully separated: exact p = 2/252 = 0.0079, corrected 0.016
    cells = baseline_cells(5)
    assert all(cell.endswith(r" \*") and not cell.endswith(r"\*\*") for cell in cells), cells
