"""EGM reply-path benchmark: datagram received -> reply sent, and missed cycles.

Runs ``latsim-egm virtual-controller`` in a subprocess (the controller is another machine on
a real cell) and the runner in this process at real time, LAE with the path policy inferring
back to back in its worker (``--inference-worker``: a child process by default, as
``latsim-egm run``), which burns ``--policy-work-ms`` of numpy work per inference (a
stand-in for the k-NN's BLAS). The worker is started, and its start-up timed, before the
controller sends. For each sample rate it prints the p50 / p99 / max
of the runner's datagram-to-reply time (``reply.service_s``: from just after ``recvfrom`` of
the newest EgmRobot to just after ``sendto``), and the missed cycles: EgmRobot the runner did
not answer (superseded in a drain) plus controller samples that found no reply, and those
misses by cause (:mod:`latsim_egm.misses`, from the kernel's arrival stamps): *runner* (no
reply within one period of the EgmRobot's send: what a real IRC5's hardware clock would
count) and *controller* (the reply was in time, but the virtual controller, a sleeping
Python process, sent late and read the next sample before it arrived). The virtual
controller's own jitter is reported beside them (EgmRobot sent > 1 ms late, samples skipped
after oversleeping a whole period, the worst send lateness), and the runner's side
(replies whose EgmRobot waited > 1 ms in the runner's socket: the runner was descheduled or
busy; the longest wait).

Target (issue 12): p99 under 0.5 ms and no missed cycle at 4 ms, on a quiet machine.

A second section measures the execution lag the calibration ramp sees on the virtual
controller (``latsim-egm calibrate execution``, real time) with and without ``speedRef``
feed-forward, for the paper's cell and its factory-gain variant.

Both sections of reports/benchmarks.md (``egm``, ``egm-feedforward``) are rewritten unless
``--no-report``; ``--skip-feedforward`` / ``--skip-reply`` run one of them.

    python adapters/egm/benchmarks/bench_egm.py --duration-s 60
"""

from __future__ import annotations

import argparse
import json
import os
import re
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from latsim.chunk import ActionChunk
from latsim.clock import WallClock
from latsim.policy import Observation
from latsim.sim.path_policy import PathPolicy
from latsim.sim.scenario import load

from latsim_egm.codec import RobotWare
from latsim_egm.inference import CHILD_NICE, CHILD_THREADS, WORKER_KINDS, WorkerKind
from latsim_egm.runner import EgmRunner, RunnerConfig
from latsim_egm.session import EgmSession
from latsim_egm.transport import EgmServer

ROOT = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT / "benchmarks"))
from _report import machine, python_loop_seconds, steal_seconds, write_section  # noqa: E402


class BusyPolicy:
    """The path policy plus *work_s* of numpy matrix products per prediction."""

    def __init__(self, inner: PathPolicy, work_s: float) -> None:
        self._inner = inner
        self._work_s = work_s
        self._a = np.random.default_rng(0).random((256, 256))
        self.obs_horizon = inner.obs_horizon
        self.pred_horizon = inner.pred_horizon
        self.dt = inner.dt

    def predict(self, history: Sequence[Observation]) -> ActionChunk:
        end = time.perf_counter() + self._work_s
        while time.perf_counter() < end:
            self._a = np.tanh(self._a @ self._a.T * 1e-3)
        return self._inner.predict(history)


CONTROLLER_START_BUDGET_S = 60.0
"""How long the virtual controller's interpreter may take to send its first sample."""


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def bench(
    rate_ms: float,
    duration_s: float,
    work_ms: float,
    scenario_path: Path,
    worker: WorkerKind,
    *,
    gc_between_cycles: bool = True,
    nice: int = CHILD_NICE,
    threads: int = CHILD_THREADS,
    warm_up: bool = True,
    realtime_priority: int | None = None,
    controller_priority: int | None = None,
) -> tuple[str, float]:
    """One table row, and the worker's start-up (s)."""
    scenario = load(scenario_path)
    port = free_port()
    clock = WallClock()
    server = EgmServer(EgmSession(RobotWare.RW7), ("127.0.0.1", port), clock)
    policy = BusyPolicy(
        PathPolicy.insertion(scenario.task, 0.02, start=tuple(scenario.setup.start_tcp_m)),
        work_ms / 1000.0,
    )
    # the runner serves the controller's whole life: it enters its loop before the
    # controller's first sample and stops only after the controller has sent its last, so
    # every sample the controller classifies fell inside the runner's serving window (a
    # runner that starts after the first sample, or stops while the controller still sends,
    # would be charged with misses that are the bench's own)
    config = RunnerConfig(
        "lae",
        duration_s=duration_s + CONTROLLER_START_BUDGET_S,
        stop_when_seated=False,
        inference_worker=worker,
        gc_between_cycles=gc_between_cycles,
        inference_nice=nice,
        inference_threads=threads,
        warm_up=warm_up,
        realtime_priority=realtime_priority,
    )
    runner = EgmRunner(server, scenario, policy, config, clock)
    startup = runner.prepare()
    controller = subprocess.Popen(
        [
            sys.executable, "-m", "latsim_egm", "virtual-controller",
            "--sensor", f"127.0.0.1:{port}", "--sample-rate-ms", f"{rate_ms:g}",
            "--duration-s", f"{duration_s:g}", "--scenario", str(scenario_path),
            *(
                ["--realtime-priority", str(controller_priority)]
                if controller_priority is not None
                else []
            ),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )  # fmt: skip
    collected: dict[str, str] = {}

    def stop_with_the_controller() -> None:
        # the controller ends by itself after duration_s of samples and prints its counters
        collected["out"], _ = controller.communicate()
        time.sleep(0.1)  # its last reply is in flight
        runner.stop.set()

    watcher = threading.Thread(target=stop_with_the_controller, daemon=True)
    watcher.start()
    try:
        stolen_before = steal_seconds()
        result = runner.run()
        stolen_after = steal_seconds()
        for warning in runner.warnings:
            print(f"warning: {warning}", file=sys.stderr)
        if result.metadata["reason"] != "stopped":
            raise RuntimeError(
                f"the runner ended ({result.metadata['reason']}) before the virtual "
                f"controller finished: did it start within {CONTROLLER_START_BUDGET_S:g} s?"
            )
        watcher.join(timeout=30.0)
        out = collected.get("out", "")
    finally:
        controller.kill()
        runner.close()
        server.close()
    table = result.table
    service = table[table["stream"] == "reply"]["service_s"].to_numpy(dtype=float) * 1e3
    meta = result.metadata
    vc = controller_stats(out or "")
    p50, p99, worst = np.nanpercentile(service, [50, 99, 100])
    waited = table[table["stream"] == "reply"]["waited_s"].to_numpy(dtype=float) * 1e3
    stamped = bool(np.isfinite(waited).any())
    queued = int(np.sum(waited > 1.0)) if stamped else -1
    longest = f"{np.nanmax(waited):.2f}" if stamped else "n/a"
    stolen = (
        f"{(stolen_after - stolen_before) * 1e3:.0f}"
        if stolen_before is not None and stolen_after is not None
        else "n/a"
    )
    # from the kernel's arrival stamp: adds the wake-up (select to recvfrom) to the service
    arrival = (
        " | ".join(f"{v:.3f}" for v in np.nanpercentile(waited + service, [50, 99]))
        if stamped
        else "n/a | n/a"
    )
    return (
        f"| {rate_ms:g} ms | {duration_s:g} s | {len(service)} | {p50:.3f} | {p99:.3f} | "
        f"{worst:.3f} | {meta['superseded']} | {vc['samples_without_reply']} | "
        f"{vc['runner_misses']} | {vc['controller_misses']} | {vc['late_sends']} | "
        f"{vc['skipped_samples']} | {vc['max_send_lateness_s'] * 1e3:.2f} | {queued} | "
        f"{longest} | {meta['inferences']} | {arrival} | {stolen} |",
        startup,
    )


CONTROLLER_STATS = (
    "samples_without_reply",
    "runner_misses",
    "controller_misses",
    "late_sends",
    "skipped_samples",
    "max_send_lateness_s",
)


def controller_stats(out: str) -> dict[str, float]:
    """The counters the virtual controller printed (``VirtualControllerStats`` repr); -1
    for any missing."""
    found: dict[str, float] = {}
    for name in CONTROLLER_STATS:
        match = re.search(rf"\b{name}=([-+0-9.e]+)", out)
        found[name] = float(match.group(1)) if match else -1.0
        if name != "max_send_lateness_s":
            found[name] = int(found[name])
    return found


def feedforward_lag(scenario_path: Path, feedforward: bool) -> dict[str, object]:
    """``latsim-egm calibrate execution`` against a virtual controller, both at real time."""
    port = free_port()
    egm = [sys.executable, "-m", "latsim_egm"]
    calibrate = subprocess.Popen(
        [*egm, "calibrate", "execution", "--listen", f"127.0.0.1:{port}",
         "--scenario", str(scenario_path), "--watchdog-ms", "1000",
         *(["--speed-feedforward"] if feedforward else [])],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    time.sleep(0.5)  # let it bind before the controller sends
    controller = subprocess.Popen(
        [*egm, "virtual-controller", "--sensor", f"127.0.0.1:{port}",
         "--scenario", str(scenario_path), "--duration-s", "120"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        out, err = calibrate.communicate(timeout=180.0)
    finally:
        controller.kill()
        calibrate.kill()
    if calibrate.returncode != 0:
        raise RuntimeError(f"calibrate execution failed: {err.strip().splitlines()[-1:]}")
    report: dict[str, object] = json.loads(out.strip().splitlines()[-1])
    return report


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration-s", type=float, default=60.0)
    parser.add_argument("--rates-ms", type=float, nargs="+", default=[4.0, 12.0])
    parser.add_argument("--policy-work-ms", type=float, default=20.0)
    parser.add_argument(
        "--inference-worker",
        choices=list(WORKER_KINDS),
        default=WORKER_KINDS[0],
        help="where the policy runs (default process, as `latsim-egm run`)",
    )
    parser.add_argument(
        "--inference-nice",
        type=int,
        choices=range(20),
        metavar="N",
        default=CHILD_NICE,
        help=f"os.nice of the inference process (default {CHILD_NICE}, as `latsim-egm run`)",
    )
    parser.add_argument(
        "--inference-threads",
        type=int,
        choices=range(1, (os.cpu_count() or 1) + 1),
        metavar="N",
        default=CHILD_THREADS,
        help=f"BLAS / OpenMP threads of the inference process (default {CHILD_THREADS}, as "
        "`latsim-egm run`)",
    )
    parser.add_argument(
        "--realtime-priority",
        type=int,
        choices=range(1, 100),
        metavar="N",
        default=None,
        help="run the runner's EGM loop under SCHED_FIFO at this priority (default: normal "
        "scheduling, as `latsim-egm run`)",
    )
    parser.add_argument(
        "--controller-realtime-priority",
        type=int,
        choices=range(1, 100),
        metavar="N",
        default=None,
        help="run the virtual controller under SCHED_FIFO at this priority, closer to an "
        "IRC5's hardware clock (default: normal scheduling)",
    )
    parser.add_argument(
        "--no-warm-up",
        action="store_true",
        help="do not warm the reply path before each sample (default: warm, as the runner)",
    )
    parser.add_argument(
        "--automatic-gc",
        action="store_true",
        help="leave Python's garbage collector automatic (default: between cycles, as the "
        "runner does)",
    )
    parser.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "paper.toml")
    parser.add_argument("--no-report", action="store_true", help="do not touch the report")
    parser.add_argument("--skip-reply", action="store_true", help="no reply-path section")
    parser.add_argument("--skip-feedforward", action="store_true", help="no lag section")
    args = parser.parse_args(argv)
    command = (
        "`.venv/bin/python adapters/egm/benchmarks/bench_egm.py "
        + " ".join(argv if argv is not None else sys.argv[1:]).strip()
    )
    command = command.rstrip() + "`"
    load_at_start = os.getloadavg()[0]
    load = f"load average {load_at_start:.2f} when it started"
    if not args.skip_reply:
        lines = [
            "| sample rate | duration | replies | p50 ms | p99 ms | max ms | superseded | "
            "samples without reply | runner misses | controller misses | VC late sends | "
            "VC skipped | VC max lateness ms | runner waits > 1 ms | runner max wait ms | "
            "inferences | arrival to reply p50 ms | arrival to reply p99 ms | host steal ms |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        # the label only: the kind itself goes to the runner (a label passed as the kind was
        # how session 5's figures ran on the thread worker while saying "process")
        worker = args.inference_worker
        collector = "automatic" if args.automatic_gc else "between cycles"
        if args.no_warm_up:
            collector += "; no warm-up"
        if worker == "process":
            worker += f", nice {args.inference_nice}, {args.inference_threads} BLAS thread(s)"
        if args.realtime_priority is not None:
            collector += f"; runner SCHED_FIFO {args.realtime_priority}"
        if args.controller_realtime_priority is not None:
            collector += f"; virtual controller SCHED_FIFO {args.controller_realtime_priority}"
        print(f"inference worker: {worker}; garbage collector: {collector}")
        yardsticks = [python_loop_seconds()]
        print("\n".join(lines))
        startups: list[float] = []
        for rate in args.rates_ms:
            row, startup = bench(
                rate,
                args.duration_s,
                args.policy_work_ms,
                args.scenario,
                args.inference_worker,
                gc_between_cycles=not args.automatic_gc,
                nice=args.inference_nice,
                threads=args.inference_threads,
                warm_up=not args.no_warm_up,
                realtime_priority=args.realtime_priority,
                controller_priority=args.controller_realtime_priority,
            )
            startups.append(startup)
            print(row, flush=True)
            lines.append(row)
        started = ", ".join(f"{s:.2f}" for s in startups)
        print(f"worker start-up (s, per row): {started}")
        yardsticks.append(python_loop_seconds())
        yardstick = (
            "a 10-million-step pure-Python loop took "
            + " s before and ".join(f"{y:.2f}" for y in yardsticks)
            + " s after the rows (0.34-0.38 s when this host is fast)"
        )
        print(yardstick)
        if not args.no_report:
            write_section(
                "egm",
                "## EGM reply path (`adapters/egm/benchmarks/bench_egm.py`)\n\n"
                f"Command: {command}  \n"
                f"Machine: {machine()}; {load}; {yardstick}  \n"
                "Runner (LAE, path policy plus "
                f"{args.policy_work_ms:g} ms of numpy work per inference, back to back in its "
                f"**{worker} worker** (`--inference-worker {args.inference_worker}`; start-up "
                f"{started} s, "
                f"not in the run); garbage collector {collector}) in this process at real "
                "time; the virtual controller in a "
                "subprocess on loopback, sending for the row's duration; the runner is in "
                "its loop before the controller's first sample and stops after its last, so "
                "every sample falls in the runner's serving window. Times: just after "
                "`recvfrom` of the newest EgmRobot to just after `sendto` of its reply. "
                "Missed cycles: EgmRobot superseded in a drain (not answered) and controller "
                "samples that found no reply; by cause: "
                "*runner* (no reply within one period of the EgmRobot's send, what a "
                "hardware-clocked IRC5 would count) and *controller* (the reply was in time "
                "but the virtual controller sent late and read the next sample first). VC: "
                "EgmRobot sent > 1 ms late, samples skipped after oversleeping a period, "
                "worst send lateness. Runner waits: EgmRobot that waited > 1 ms in the "
                "runner's socket (kernel stamp to `recvfrom`), and the longest. Arrival to "
                "reply: from the kernel's arrival stamp to just after `sendto`, so it adds "
                "the runner's wake-up from `select` (on this VM mostly the host's latency in "
                "resuming a halted vCPU) to the service time. Host steal: CPU time the "
                "hypervisor took from this VM's two vCPUs during the row (``/proc/stat``; "
                "10 ms ticks), the host's share in the tail.  \n"
                "Target (issue 12): p99 under 0.5 ms and no missed cycle at 4 ms."
                + (
                    "  \n**Smoke run** (shorter than the issue's 60 s, and the load average "
                    "above says how quiet the machine was): not the benchmark's figure.\n\n"
                    if args.duration_s < 60.0 or load_at_start > 1.5
                    else "\n\n"
                )
                + "\n".join(lines),
            )
    if not args.skip_feedforward:
        rows = ["| scenario | speedRef | execution lag (ms) | stderr (ms) | "
                "cross-correlation (ms) |", "|---|---|---:|---:|---:|"]  # fmt: skip
        for name in ("paper", "paper-factory-gain"):
            path = ROOT / "scenarios" / f"{name}.toml"
            for ff in (False, True):
                r = feedforward_lag(path, ff)
                xc = r["cross_correlation_s"]
                rows.append(
                    f"| {name} | {'on' if ff else 'off'} | "
                    f"{float(r['execution_latency_s']) * 1e3:.1f} | "  # type: ignore[arg-type]
                    f"{float(r['stderr_s']) * 1e3:.2f} | "  # type: ignore[arg-type]
                    + ("n/a" if xc is None else f"{float(xc) * 1e3:.1f}")  # type: ignore[arg-type]
                    + " |"
                )
                print(rows[-1], flush=True)
        if not args.no_report:
            write_section(
                "egm-feedforward",
                "## EGM execution lag with and without speedRef feed-forward\n\n"
                f"Command: {command}  \n"
                f"Machine: {machine()}; {load}  \n"
                "Each row: `latsim-egm calibrate execution --listen 127.0.0.1:PORT --scenario "
                "S [--speed-feedforward]` against `latsim-egm virtual-controller --scenario S` "
                "(both real time, loopback): a 50 mm/s, 6 s ramp along +x. speedRef is the "
                "ramp's slope; it removes the P loop's ramp error v/k, so the lag drops by "
                "about 1/k (paper: k = 6 /s, 167 ms; factory gain: k = 5 /s, 200 ms) and what "
                "is left is the pipeline delay, the servo stage's lag and half a sample of "
                "hold. With "
                "`latsim-egm run --speed-feedforward`, LAE's delta must be this lower value.\n\n"
                + "\n".join(rows),
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
