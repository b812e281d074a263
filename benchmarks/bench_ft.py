"""Cost of the simulated F/T sensor in a rollout's call pattern.

The cell calls ``FTSensorModel.update`` after every 4 ms controller cycle and
``FTSensorModel.samples_after`` whenever an observation is assembled: every 100 ms at the
paper's shortest inference latency, so each read processes 6 output periods of 50 internal
3 kHz samples (``--read-every 1`` replays one read per 60 Hz period, the worst case). This
replays that pattern for 18 s of
simulated time with the smoke scenario's sensor parameters and a contact load that
sweeps Fx through the 330 N range (so some periods saturate), and reports the best of
``--repeats`` runs: total seconds per rollout and microseconds per call.

Run: ``.venv/bin/python benchmarks/bench_ft.py [--repeats N] [--report]``; with
``--report`` the section ``<!-- bench:ft -->`` of reports/benchmarks.md is rewritten.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _report import machine, write_section

# the whole plant package, as in any simulation: numba and the other kernels are loaded
# (with them the garbage collector has more objects to scan, which a lone F/T model hides)
import latsim.plant  # noqa: F401
from latsim.plant.ft_sensor import FTSensorModel, FTSensorParams
from latsim.sim.scenario import load

SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "smoke.toml"
SECONDS = 18.0
CYCLE_TICKS = 12  # 4 ms at the sensor's 3 kHz
R_TOOL = np.diag([1.0, -1.0, -1.0])


def rollout(params: FTSensorParams, read_every: int) -> tuple[float, float, int, int]:
    """One simulated rollout: seconds in update and in samples_after, and call counts."""
    model = FTSensorModel(params, np.random.default_rng(0))
    spo = params.samples_per_output
    clock = time.perf_counter
    t_update = t_read = 0.0
    updates = reads = 0
    recorded = -math.inf
    cycle = 0
    for period in range(round(SECONDS * params.output_rate_hz)):
        # the plant runs through the cycle containing the output tick, then the read
        end = -(-(period * spo) // CYCLE_TICKS) * CYCLE_TICKS
        while cycle * CYCLE_TICKS <= end:
            t = cycle * CYCLE_TICKS / params.internal_rate_hz
            wrench = (400.0 * math.sin(0.5 * t), 3.0, -20.0 - 5.0 * t, 0.1, -0.2, 0.01)
            start = clock()
            model.update(t, wrench, R_TOOL, (0.0, 0.0, 0.2 * math.sin(t)))
            t_update += clock() - start
            updates += 1
            cycle += 1
        if (period + 1) % read_every:
            continue
        start = clock()
        samples = model.samples_after(recorded)
        t_read += clock() - start
        reads += 1
        recorded = samples[-1].t_capture if samples else recorded
    return t_update, t_read, updates, reads


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=15, help="rollouts; the best counts")
    parser.add_argument(
        "--read-every", type=int, default=6, help="output periods per samples_after read"
    )
    parser.add_argument("--report", action="store_true", help="rewrite reports/benchmarks.md")
    args = parser.parse_args()
    params = load(SCENARIO).ft
    # the first run warms up
    runs = [rollout(params, args.read_every) for _ in range(args.repeats + 1)][1:]
    t_update, t_read, updates, reads = min(runs, key=lambda r: r[0] + r[1])
    lines = [
        "## F/T sensor model (`benchmarks/bench_ft.py`)",
        "",
        f"Command: `.venv/bin/python benchmarks/bench_ft.py --read-every {args.read_every} "
        f"--report`. Machine: {machine()}. {SECONDS:g} s simulated, one read per "
        f"{args.read_every} output periods, best of {args.repeats} runs.",
        "",
        "| call | calls | total (s) | per call (us) |",
        "|---|---:|---:|---:|",
        f"| update | {updates} | {t_update:.4f} | {t_update / updates * 1e6:.2f} |",
        f"| samples_after | {reads} | {t_read:.4f} | {t_read / reads * 1e6:.2f} |",
        f"| both | | {t_update + t_read:.4f} | |",
    ]
    print("\n".join(lines))
    if args.report:
        write_section("ft", "\n".join(lines))


if __name__ == "__main__":
    main()
