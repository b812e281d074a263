"""Cost of one simulated camera observation: render the 320 x 240 frame, encode it to HOG.

The smoke scenario's first demonstration is run (the simulated operator teleoperates the
cell; nothing is rendered while it runs), and its camera poses, one per 60 Hz frame with
the held stud where it was, are replayed: ``Plant.render`` renders frame i (scene,
held stud, lighting jitter, pixel noise) and ``encode_image_hog`` turns it into the 600-D
HOG (resize to 96 x 96, grey, HOG), which is what every inference of a camera rollout
costs. ``--frames`` frames spread evenly over the demonstration are timed one call at a
time, after one untimed pass over them (the noise field and the HOG tables are built
once per cell and per process).

Run: ``.venv/bin/python benchmarks/bench_camera.py [--frames N] [--repeats R]``; the
section ``<!-- bench:camera -->`` of reports/benchmarks.md is rewritten (``--no-report``
skips it).
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _report import machine, percentile_table_ms, percentiles_us, time_calls_ns, write_section

from latsim.sensing import encode_image_hog
from latsim.sim.cell import Cell
from latsim.sim.devices import spawn_generators
from latsim.sim.operator import SimulatedOperator
from latsim.sim.runs import TeleopDevice, demo_seed
from latsim.sim.scenario import load

SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "smoke.toml"
FRAMES_PER_ROLLOUT = 200
"""About one camera rollout's inferences: 20 s at 10 Hz."""


def demo_cell() -> Cell:
    """The cell after the smoke scenario's demonstration 0 (as ``record_demo`` runs it)."""
    scenario = load(SCENARIO)
    seed = demo_seed(scenario, 0)
    start = np.array(scenario.setup.start_tcp_m, dtype=np.float64)
    operator = SimulatedOperator(
        scenario.operator, scenario.task, tuple(start.tolist()), spawn_generators(seed)["operator"]
    )
    cell = Cell(scenario, seed, TeleopDevice(operator, start))
    cell.run()
    return cell


def timed(indices: list[int], repeats: int, work: Callable[[int], object]) -> np.ndarray:
    """Nanoseconds of each call ``work(i)``, every index *repeats* times, after one pass."""
    return time_calls_ns(
        repeats * len(indices), lambda k: work(indices[k % len(indices)]), warmup=len(indices)
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=200, help="frames of the demo timed")
    parser.add_argument("--repeats", type=int, default=5, help="timed calls per frame")
    parser.add_argument("--no-report", action="store_true", help="print only")
    args = parser.parse_args()
    cell = demo_cell()
    frame_image = cell.sensors.frame_image
    count = len(cell.sensors.shots)
    indices = np.linspace(0, count - 1, min(args.frames, count)).round().astype(int).tolist()
    images = [frame_image(i) for i in indices]
    load_average = os.getloadavg()[0]
    render = percentiles_us(timed(indices, args.repeats, frame_image))
    by_index = dict(zip(indices, images, strict=True))
    hog = percentiles_us(timed(indices, args.repeats, lambda i: encode_image_hog(by_index[i])))
    both = percentiles_us(
        timed(indices, args.repeats, lambda i: encode_image_hog(frame_image(i)))
    )
    rows = [
        ("`Plant.render`: render one 320 x 240 frame", render),
        ("`encode_image_hog` of that frame (-> 600-D)", hog),
        ("both: one camera observation", both),
    ]
    for label, f in rows:
        print(f"{label:48s} p50 {f['p50'] / 1e3:6.3f} ms  p90 {f['p90'] / 1e3:6.3f} ms")
    per_rollout = FRAMES_PER_ROLLOUT * both["p50"] / 1e3
    print(f"{FRAMES_PER_ROLLOUT} observations (one camera rollout): {per_rollout:.0f} ms")
    if args.no_report:
        return
    lines = [
        "## Camera observation (render + HOG)",
        "",
        f"Command: `.venv/bin/python benchmarks/bench_camera.py --frames {args.frames} "
        f"--repeats {args.repeats}`  ",
        f"Machine: {machine()}; load average {load_average:.2f} when the timing started.  ",
        f"Frames: {len(indices)} of the {count} camera poses of the smoke scenario's "
        f"demonstration 0, evenly spaced, {args.repeats} timed calls each.",
        "",
        *percentile_table_ms(rows),
    ]
    lines += [
        "",
        f"{FRAMES_PER_ROLLOUT} observations, about one 20 s camera rollout's inferences: "
        f"{per_rollout:.0f} ms at the median.",
    ]
    write_section("camera", "\n".join(lines))


if __name__ == "__main__":
    main()
