"""Shared by the benchmarks: percentiles and a section writer for reports/benchmarks.md.

Each benchmark owns one section between ``<!-- bench:NAME -->`` and ``<!-- /bench:NAME -->``
and rewrites only that, so benchmarks can run in any order.
"""

from __future__ import annotations

import gc
import os
import platform
import re
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from latsim.atomic import write_text_atomic

REPORT = Path(__file__).resolve().parent.parent / "reports" / "benchmarks.md"
HEADER = (
    "# Benchmarks\n\n"
    "Speed figures written by the scripts in `benchmarks/` (not tests). Each section names the\n"
    "command that produced it; rerun that command to refresh it.\n"
)


def machine() -> str:
    """One line naming the machine a figure was measured on."""
    cpu = platform.processor() or platform.machine()
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}"


def steal_seconds() -> float | None:
    """CPU time the hypervisor has taken from this VM's vCPUs since boot, all vCPUs
    summed (``steal`` of ``/proc/stat``, in s); ``None`` where the kernel does not say."""
    try:
        with open("/proc/stat", encoding="ascii") as stat:
            fields = stat.readline().split()
    except OSError:
        return None
    if len(fields) < 9 or fields[0] != "cpu":
        return None
    return int(fields[8]) / os.sysconf("SC_CLK_TCK")


def python_loop_seconds() -> float:
    """Seconds for a 10-million-step pure-Python integer loop: a yardstick for the machine
    (this VM's host changes speed by up to 2x within minutes, so figures name it)."""
    t0 = time.perf_counter()
    total = 0
    for i in range(10_000_000):
        total += i
    return time.perf_counter() - t0


def time_calls_ns(calls: int, work: Callable[[int], object], *, warmup: int = 50) -> np.ndarray:
    """Nanoseconds of each of *calls* calls ``work(i)`` (``i`` = 0, 1, ...), timed one by one
    with the garbage collector off, after *warmup* untimed calls ``work(0..warmup-1)``."""
    for i in range(warmup):
        work(i)
    samples = np.empty(calls, dtype=np.int64)
    gc.disable()
    try:
        for i in range(calls):
            t0 = time.perf_counter_ns()
            work(i)
            samples[i] = time.perf_counter_ns() - t0
    finally:
        gc.enable()
    return samples


def percentiles_us(samples_ns: np.ndarray) -> dict[str, float]:
    """p50, p90, p99 and max of nanosecond samples, in microseconds."""
    p50, p90, p99 = np.percentile(samples_ns, [50, 90, 99]) / 1e3
    return {
        "p50": float(p50),
        "p90": float(p90),
        "p99": float(p99),
        "max": float(samples_ns.max() / 1e3),
    }


def percentile_table_ms(rows: list[tuple[str, dict[str, float]]]) -> list[str]:
    """Markdown table lines: one row per (label, :func:`percentiles_us` figures), in ms."""
    lines = [
        "| operation | p50 (ms) | p90 (ms) | p99 (ms) | max (ms) |",
        "|---|---:|---:|---:|---:|",
    ]
    for label, f in rows:
        lines.append(
            f"| {label} | {f['p50'] / 1e3:.3f} | {f['p90'] / 1e3:.3f} | {f['p99'] / 1e3:.3f} "
            f"| {f['max'] / 1e3:.2f} |"
        )
    return lines


def write_section(name: str, body: str, report: Path = REPORT) -> None:
    """Replace (or append) the section *name* of the report with *body*, atomically."""
    start, end = f"<!-- bench:{name} -->", f"<!-- /bench:{name} -->"
    block = f"{start}\n{body.rstrip()}\n{end}"
    text = report.read_text() if report.exists() else HEADER
    pattern = re.compile(re.escape(start) + r".*?" + re.escape(end), re.DOTALL)
    text = (
        pattern.sub(lambda _: block, text)
        if pattern.search(text)
        else text.rstrip() + "\n\n" + block + "\n"
    )
    report.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(report, text)
