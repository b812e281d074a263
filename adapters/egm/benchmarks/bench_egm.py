"""EGM reply-path benchmark: datagram received -> reply sent, and missed cycles.

Runs ``latsim-egm virtual-controller`` in a subprocess (the controller is another machine on
a real cell) and the runner in this process at real time, LAE with the path policy inferring
back to back in its worker thread, which burns ``--policy-work-ms`` of numpy work per
inference (a stand-in for the k-NN's BLAS). For each sample rate it prints the p50 / p99 / max
of the runner's datagram-to-reply time (``reply.service_s``: from just after ``recvfrom`` of
the newest EgmRobot to just after ``sendto``), and the missed cycles: EgmRobot the runner did
not answer (superseded in a drain) plus controller samples that found no reply.

Target (issue 12): p99 under 0.5 ms and no missed cycle at 4 ms, on a quiet machine.

    python adapters/egm/benchmarks/bench_egm.py --duration-s 60
"""

from __future__ import annotations

import argparse
import re
import socket
import subprocess
import sys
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
from latsim_egm.runner import EgmRunner, RunnerConfig
from latsim_egm.session import EgmSession
from latsim_egm.transport import EgmServer

ROOT = Path(__file__).resolve().parents[3]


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


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def bench(rate_ms: float, duration_s: float, work_ms: float, scenario_path: Path) -> str:
    scenario = load(scenario_path)
    port = free_port()
    clock = WallClock()
    server = EgmServer(EgmSession(RobotWare.RW7), ("127.0.0.1", port), clock)
    policy = BusyPolicy(
        PathPolicy.insertion(scenario.task, 0.02, start=tuple(scenario.setup.start_tcp_m)),
        work_ms / 1000.0,
    )
    config = RunnerConfig("lae", duration_s=duration_s, stop_when_seated=False)
    runner = EgmRunner(server, scenario, policy, config, clock)
    controller = subprocess.Popen(
        [
            sys.executable, "-m", "latsim_egm", "virtual-controller",
            "--sensor", f"127.0.0.1:{port}", "--sample-rate-ms", f"{rate_ms:g}",
            "--duration-s", f"{duration_s + 0.5:g}", "--scenario", str(scenario_path),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )  # fmt: skip
    try:
        result = runner.run()
        out, _ = controller.communicate(timeout=duration_s + 30.0)
    finally:
        controller.kill()
        server.close()
    table = result.table
    service = table[table["stream"] == "reply"]["service_s"].to_numpy(dtype=float) * 1e3
    meta = result.metadata
    no_reply = re.search(r"samples_without_reply=(\d+)", out or "")
    without = int(no_reply.group(1)) if no_reply else -1
    p50, p99, worst = np.nanpercentile(service, [50, 99, 100])
    return (
        f"| {rate_ms:g} ms | {duration_s:g} s | {len(service)} | {p50:.3f} | {p99:.3f} | "
        f"{worst:.3f} | {meta['superseded']} | {without} | {meta['inferences']} |"
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration-s", type=float, default=60.0)
    parser.add_argument("--rates-ms", type=float, nargs="+", default=[4.0, 12.0])
    parser.add_argument("--policy-work-ms", type=float, default=20.0)
    parser.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "paper.toml")
    args = parser.parse_args(argv)
    print(
        "| sample rate | duration | replies | p50 ms | p99 ms | max ms | superseded | "
        "samples without reply | inferences |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for rate in args.rates_ms:
        print(bench(rate, args.duration_s, args.policy_work_ms, args.scenario), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
