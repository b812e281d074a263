"""Per-cycle cost of the plant and of each of its parts measured alone.

The paper's plant (protective stop off) follows a setpoint path that descends, lands on the
notch floor and slides (a new setpoint every third 4 ms cycle, as EGM's 12 ms feed). The
inputs every part received are recorded, then each part is timed alone replaying them on a
fresh instance: the controller's ``set_reference`` and ``step_cycle``, the contact model
(add the cycle's flange knot, advance to it, read the loads), the F/T sensor's ``update``
(its 60 Hz output processing included, which ``update`` runs every few periods) and the
protective-stop check. Also the 15 s episode of controller and contact that a test used to
time (moved here: tests assert no time budgets). CPU time (``time.process_time``), the best
of ``--repeats``, in microseconds per controller cycle.

``--baseline REV`` measures the base revision *REV* too, back to back in one run (children
importing latsim from one tree or the other, alternating); the report puts each figure
beside the base's.

Run: ``.venv/bin/python benchmarks/bench_plant.py [--repeats N] [--baseline REV]``; a quick
check that the script works: ``--repeats 1 --cycles 300 --no-report``.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import replace
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _baseline import (
    CHILD_FLAG,
    Source,
    answer,
    check_child_imports,
    checkout,
    run_child,
    tree_source,
)

SCRIPT = Path(__file__).resolve()
PARTS = (
    ("plant", "Plant.step_cycle (all of the below and the plant's loop)"),
    ("set_reference", "controller set_reference (every third cycle, per cycle)"),
    ("controller", "controller step_cycle"),
    ("contact", "contact: add the knot, advance, read the loads"),
    ("ft", "F/T update, the plant's call (with its 60 Hz output processing)"),
    ("safety", "protective-stop check"),
    ("episode", "15 s episode of controller and contact (a former test)"),
    ("feedback", "the cell's per-sample contact read (readout; a revision without: snapshot)"),
    ("frame", "a camera frame noted (film; a revision without: shoot), per frame"),
    ("construction", "Plant construction (milliseconds, a process's second plant on)"),
)


def child(argv: list[str]) -> None:
    check_child_imports()
    parser = argparse.ArgumentParser()
    parser.add_argument("--cycles", type=int, required=True)
    parser.add_argument("--repeats", type=int, required=True)
    args = parser.parse_args(argv)
    import numpy as np

    from latsim.plant import Plant
    from latsim.plant.contact import ContactModel
    from latsim.plant.ft_sensor import FTSensorModel
    from latsim.plant.safety import ProtectiveStopParams
    from latsim.sim.cell import plant_params
    from latsim.sim.scenario import load

    params = replace(
        plant_params(load("scenarios/paper.toml")), safety=ProtectiveStopParams(enabled=False)
    )
    n = args.cycles
    x0, y0, z0 = params.start_tcp_m

    def setpoint(k: int) -> list[float]:
        s = min(k / 400, 1.0)
        return [x0 + 0.12 * s, y0, z0 - 0.27 * min(2 * s, 1.0)]

    def make() -> Any:
        ft, camera = np.random.default_rng(0).spawn(2)
        return Plant(params, ft_rng=ft, camera_rng=camera)

    setpoints = [setpoint(k) for k in range(n)]
    knots: list[tuple[int, tuple[float, float, float]]] = []
    updates: list[tuple[Any, ...]] = []
    # the method the plant calls per cycle (a revision before update_trusted: update)
    ft_method = "update_trusted" if hasattr(FTSensorModel, "update_trusted") else "update"
    ft_update = getattr(FTSensorModel, ft_method)

    def recorded_update(self: Any, *a: Any) -> Any:
        updates.append(a)
        return ft_update(self, *a)

    setattr(FTSensorModel, ft_method, recorded_update)
    plant = make()
    for k in range(n):
        if k % 3 == 0:
            plant.set_setpoint(setpoints[k])
        plant.step_cycle()
        knots.append((plant.tick, plant.position))
    setattr(FTSensorModel, ft_method, ft_update)
    if not updates:
        raise SystemExit(f"bench_plant: the plant made no FTSensorModel.{ft_method} calls")

    def run_plant(p: Any) -> None:
        for k in range(n):
            if k % 3 == 0:
                p.set_setpoint(setpoints[k])
            p.step_cycle()

    def run_set_reference(p: Any) -> None:
        c = p.controller
        for k in range(0, n, 3):
            c.set_reference(setpoints[k])

    def run_controller(p: Any) -> None:
        c = p.controller
        for k in range(n):
            if k % 3 == 0:
                c.set_reference(setpoints[k])
            c.step_cycle()

    def run_contact(p: Any) -> None:
        m = p.contact
        fast = getattr(m, "advance_knot_tick", None)
        if fast is not None:
            for tick, position in knots:
                fast(tick, position)
            return
        for tick, position in knots:
            m.add_flange_knot_tick(tick, position)
            m.advance_to_tick(tick)
            m.loads()

    def run_ft(p: Any) -> None:
        f = getattr(p.ft, ft_method)
        for a in updates:
            f(*a)

    loads = [list(a[1]) for a in updates]

    def run_safety(p: Any) -> None:
        s = p.safety
        s.enabled = True
        for a, load_ in zip(updates, loads, strict=True):
            s.check(a[0], (0.0, 0.0, 0.0), load_)

    from latsim.plant.controller import ControllerParams, EgmControllerModel

    def demo_setpoint(t: float) -> tuple[float, float, float]:
        # the former test's path: descend 4 s, slide 8 s onto the seat, hold
        if t < 4.0:
            return (-0.10, 0.0, 0.08 - 0.084 * t / 4.0)
        if t < 12.0:
            return (-0.10 + 0.104 * (t - 4.0) / 8.0, 0.0, -0.004)
        return (0.004, 0.0, -0.004)

    def run_episode(p: Any) -> None:
        from latsim.plant.contact import ContactParams, TaskGeometry

        ctl = EgmControllerModel(ControllerParams.paper(), demo_setpoint(0.0))
        model = ContactModel(TaskGeometry(), ContactParams(), demo_setpoint(0.0))
        for j in range(round(15.0 / 0.004)):
            if j % 3 == 0:
                ctl.set_reference(demo_setpoint(ctl.time_s))
            ctl.step_cycle()
            model.add_flange_knot(ctl.time_s, ctl.position)
            model.advance_to(ctl.time_s)

    def run_feedback(p: Any) -> None:
        # per EGM sample (three cycles): advance, then what the cell's EGM loop reads
        read = (lambda: p.readout) if hasattr(p, "readout") else (lambda: p.snapshot)
        for k in range(0, n, 3):
            p.set_setpoint(setpoints[k])
            p.advance_to_tick((k + 3) * p.cycle_ticks)
            read()

    def run_frame(p: Any) -> None:
        # 60 Hz frames between the plant's cycles, each noted as the cell's frame loop does
        note = getattr(p, "film", p.shoot)
        for j in range(n * p.cycle_ticks // p.frame_ticks):
            if j % 2 == 0:
                p.set_setpoint(setpoints[j * p.frame_ticks // p.cycle_ticks])
            note(j * p.frame_ticks)

    def run_construction(p: Any) -> None:
        make()

    runs: dict[str, tuple[Callable[[Any], None], int]] = {
        "plant": (run_plant, n),
        "set_reference": (run_set_reference, n),
        "controller": (run_controller, n),
        "contact": (run_contact, n),
        "ft": (run_ft, n),
        "safety": (run_safety, n),
        "episode": (run_episode, 1),
        "feedback": (run_feedback, n // 3),
        "frame": (run_frame, n * 12 // 50),
        "construction": (run_construction, 1),
    }
    out: dict[str, float] = {}
    for name, (work, per) in runs.items():
        work(make())  # warm: caches, compiled kernels
        best = min(_cpu(work, make()) for _ in range(args.repeats))
        out[name] = best / per * (1e6 if per > 1 else 1e3)
    answer(out)


def _cpu(work: Callable[[Any], None], plant: Any) -> float:
    """CPU seconds of ``work(plant)`` (the plant built before the clock starts)."""
    t0 = time.process_time()
    work(plant)
    return time.process_time() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--cycles", type=int, default=3000, help="controller cycles timed")
    parser.add_argument("--baseline", metavar="REV", help="also measure this git revision")
    parser.add_argument("--no-report", action="store_true", help="print, do not write")
    args = parser.parse_args()
    results: dict[str, list[dict[str, float]]] = {}
    with ExitStack() as stack:
        sources: list[Source] = [tree_source()]
        if args.baseline:
            sources.insert(0, stack.enter_context(checkout(args.baseline)))
        for source in sources:
            results[source.label] = []
        for _ in range(args.repeats):
            for source in sources:  # alternating: base, tree, base, tree, ...
                results[source.label].append(
                    run_child(
                        source,
                        SCRIPT,
                        ["--cycles", str(args.cycles), "--repeats", "1"],
                    )
                )
    lines = report(args, sources, results)
    print("\n".join(lines))
    if not args.no_report:
        from _report import write_section

        write_section("plant", "\n".join(lines))


def report(
    args: argparse.Namespace, sources: list[Source], results: dict[str, list[dict[str, float]]]
) -> list[str]:
    from _report import machine

    baseline = f" --baseline {args.baseline}" if args.baseline else ""
    names = " and ".join(f"{s.label} ({s.revision})" for s in sources)
    lines = [
        "## Plant per cycle, part by part",
        "",
        f"Command: `.venv/bin/python benchmarks/bench_plant.py --repeats {args.repeats}"
        f"{baseline}`  ",
        f"Machine: {machine()}; the paper's plant over {args.cycles} controller cycles of a "
        "descend-land-slide setpoint path, each part replaying its recorded inputs alone; "
        f"CPU microseconds per 4 ms cycle (the episode: milliseconds), best of {args.repeats}, "
        f"for {names}" + (", alternating, in one run." if len(sources) > 1 else "."),
        "",
        "| part | " + " | ".join(s.label for s in sources) + " |",
        "|---|" + "---:|" * len(sources),
    ]
    for key, label in PARTS:
        cells = [f"{min(r[key] for r in results[s.label]):.2f}" for s in sources]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return lines


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == CHILD_FLAG:
        child(sys.argv[2:])
    else:
        main()
