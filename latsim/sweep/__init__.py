"""Scenario sweeps: demos, the fitted policy and strategies x latencies x seeds of rollouts,
run in a process pool, resumable; each run's trace and metrics row are written atomically
and record the key of what produced them, so stale or invalid runs are rerun, never reused
(``docs/sweeps.md``)."""

from __future__ import annotations

from latsim.metrics import SUMMARY_COLUMNS
from latsim.sweep.plan import (
    RunSpec,
    demo_specs,
    demos_key,
    duplicate_entries,
    policy_key,
    rollout_specs,
)
from latsim.sweep.runner import (
    SweepPaths,
    print_progress,
    run_sweep,
    summary_frame,
)

__all__ = [
    "SUMMARY_COLUMNS",
    "RunSpec",
    "SweepPaths",
    "demo_specs",
    "demos_key",
    "duplicate_entries",
    "policy_key",
    "print_progress",
    "rollout_specs",
    "run_sweep",
    "summary_frame",
]
