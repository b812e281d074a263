"""Scenario sweeps: demos, the fitted policy and strategies x latencies x seeds of rollouts,
run in a process pool, resumable; each run's trace and metrics row are written atomically
and record the key of what produced them, so stale or invalid runs are rerun, never reused
(``docs/sweeps.md``).

The names below are imported on first use, so that ``latsim.sweep.pool`` (the
interruptible process pool, which the report uses too) comes without the simulator.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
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

_HOMES = {
    "SUMMARY_COLUMNS": "latsim.metrics",
    "RunSpec": "latsim.sweep.plan",
    "demo_specs": "latsim.sweep.plan",
    "demos_key": "latsim.sweep.plan",
    "duplicate_entries": "latsim.sweep.plan",
    "policy_key": "latsim.sweep.plan",
    "rollout_specs": "latsim.sweep.plan",
    "SweepPaths": "latsim.sweep.runner",
    "print_progress": "latsim.sweep.runner",
    "run_sweep": "latsim.sweep.runner",
    "summary_frame": "latsim.sweep.runner",
}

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


def __getattr__(name: str) -> Any:
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'latsim.sweep' has no attribute {name!r}")
    value = getattr(importlib.import_module(home), name)
    globals()[name] = value
    return value
