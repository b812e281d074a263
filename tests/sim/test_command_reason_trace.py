"""``Command.reason`` is a ``str`` enum; the trace's ``reason`` column stays plain strings,
in memory and in the Parquet file (same dtype, same values as before the enum)."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from latsim.execution import CommandReason
from latsim.sim.path_policy import PathPolicy
from latsim.sim.runs import run_rollout
from latsim.sim.scenario import Scenario


def test_the_reason_column_holds_plain_strings(smoke: Scenario, tmp_path: Path) -> None:
    policy = PathPolicy.insertion(smoke.task, 0.02, start=tuple(smoke.setup.start_tcp_m))
    result = run_rollout(smoke, "be", 0, policy, render_camera=False)
    commands = result.table[result.table["stream"] == "command"]["reason"]
    plain = pd.Series([str(CommandReason(v).value) for v in commands], index=commands.index)
    assert commands.dtype == plain.dtype
    assert {type(v) for v in commands} == {str}
    assert set(commands) == {"new", "no-chunk", "buffer-end", "inference-in-flight"}
    path = tmp_path / "be.parquet"
    result.write(path)
    field = pq.read_table(path).schema.field("reason")
    assert field.type in (pa.string(), pa.large_string())
    read = pd.read_parquet(path)
    pd.testing.assert_frame_equal(read, result.table, check_exact=True)
    assert {type(v) for v in read["reason"].dropna()} == {str}
