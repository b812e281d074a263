"""Timing diagram of one rollout per strategy: what happened when, and where the robot went.

Per strategy two stacked panels sharing the time axis (simulation time, s):

- events: the capture time of each inference's observation (``inference.t_obs``), each
  inference as a bar from its start ``t`` to ``t_arrival`` (bars alternate in shade so
  back-to-back inferences stay apart), and each chunk arrival (``chunk.t``);
- position: the commanded x (``command.x``, held between sent setpoints), the actual TCP
  x (``feedback.x``) and each chunk's first target x (``chunk.a1_x``) at its arrival.

The window starts at 0 and ends :data:`WINDOW_AFTER_ONSET_S` after motion onset (or at
the end of the run), the same for every strategy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import matplotlib as mpl
import numpy as np
import pandas as pd
from matplotlib.axes import Axes

from latsim.errors import DataError
from latsim.report.figure_io import new_figure, report_style, save_png
from latsim.report.labels import latency_label, strategy_colour, strategy_name
from latsim.report.sweep_data import RunProgress
from latsim.trace import Trace, read_trace

WINDOW_AFTER_ONSET_S: Final[float] = 4.5
_LANES: Final[dict[str, float]] = {"observation": 2.0, "inference": 1.0, "chunk": 0.0}


@dataclass(frozen=True, slots=True)
class TimingRun:
    """The rollout drawn for one strategy."""

    strategy: str
    seed: int
    path: Path


def pick_timing_runs(
    runs: Sequence[RunProgress], latency_ms: float, strategies: Sequence[str]
) -> tuple[TimingRun, ...]:
    """Per strategy (in *strategies* order), the successful rollout at *latency_ms* with the
    lowest seed, else the failed one with the lowest seed; strategies without a rollout
    trace there are left out."""
    chosen: list[TimingRun] = []
    for strategy in strategies:
        mine = [
            r
            for r in runs
            if r.kind == "rollout"
            and r.strategy == strategy
            and r.latency_ms is not None
            and math.isclose(r.latency_ms, latency_ms)
        ]
        if not mine:
            continue
        best = min(mine, key=lambda r: (not r.success, r.seed, r.path.name))
        chosen.append(TimingRun(strategy, best.seed, best.path))
    return tuple(chosen)


def _stream(trace: Trace, name: str, columns: Sequence[str], path: Path) -> pd.DataFrame:
    frame = trace.stream(name)
    missing = [c for c in columns if c not in frame.columns]
    if missing:
        raise DataError(f"{path}: stream {name!r} is missing columns {missing}")
    return frame


def _window_end(trace: Trace) -> float:
    metadata = trace.metadata
    end = float(metadata.get("end_s") or trace.table["t"].max())
    onset = metadata.get("onset_s")
    if onset is None:
        return end
    return min(end, float(onset) + WINDOW_AFTER_ONSET_S)


def _events(ax: Axes, inference: pd.DataFrame, chunks: pd.DataFrame, colour: str) -> None:
    starts = inference["t"].to_numpy(dtype=np.float64)
    arrivals = inference["t_arrival"].to_numpy(dtype=np.float64)
    shades = [mpl.colors.to_rgba(colour, a) for a in (0.85, 0.45)]
    ax.broken_barh(
        list(zip(starts.tolist(), (arrivals - starts).tolist(), strict=True)),
        (_LANES["inference"] - 0.3, 0.6),
        facecolors=[shades[i % 2] for i in range(starts.size)],
        edgecolor="white",
        linewidth=0.6,
    )
    ax.scatter(
        inference["t_obs"],
        np.full(len(inference), _LANES["observation"]),
        marker="|",
        s=70,
        color="black",
        linewidths=1.0,
    )
    ax.scatter(
        chunks["t"],
        np.full(len(chunks), _LANES["chunk"]),
        marker="v",
        s=18,
        color=colour,
        edgecolors="black",
        linewidths=0.4,
        zorder=3,
    )
    ax.set_yticks(
        list(_LANES.values()), ["observation t_obs", "inference t..t_arrival", "chunk arrival"]
    )
    ax.set_ylim(-0.6, 2.6)
    ax.grid(axis="y", visible=False)


def _positions(
    ax: Axes,
    commands: pd.DataFrame,
    feedback: pd.DataFrame,
    chunks: pd.DataFrame,
    colour: str,
    right: float,
) -> None:
    commanded = commands["x"].astype("float64").ffill()
    ax.step(
        commands["t"], commanded, where="post", color=colour, linewidth=1.2, label="commanded x"
    )
    ax.plot(feedback["t"], feedback["x"], color="black", linewidth=1.0, label="actual x (TCP)")
    if "a1_x" in chunks.columns:
        ax.scatter(
            chunks["t"],
            chunks["a1_x"],
            marker="o",
            s=12,
            facecolors="none",
            edgecolors=colour,
            linewidths=0.8,
            label="chunk a1 x at arrival",
            zorder=3,
        )
    # autoscaling would use the whole run; fit the shown window instead
    shown = [
        commanded[commands["t"] <= right].to_numpy(dtype=np.float64),
        feedback.loc[feedback["t"] <= right, "x"].to_numpy(dtype=np.float64),
    ]
    if "a1_x" in chunks.columns:
        shown.append(chunks.loc[chunks["t"] <= right, "a1_x"].to_numpy(dtype=np.float64))
    values = np.concatenate(shown)
    values = values[np.isfinite(values)]
    if values.size:
        low, high = float(values.min()), float(values.max())
        pad = max(0.08 * (high - low), 1e-3)
        ax.set_ylim(low - pad, high + pad)
    ax.set_ylabel("x [m]")
    ax.legend(loc="lower right", ncols=3)


def timing_figure(chosen: Sequence[TimingRun], latency_ms: float, path: str | Path) -> Path:
    """Draw the timing diagram of the *chosen* rollouts at *latency_ms* to *path*.

    :raises DataError: if *chosen* is empty or a trace lacks a needed stream column.
    """
    if not chosen:
        raise DataError(
            f"timing diagram at {latency_label(latency_ms)} ms: expected at least one "
            "rollout trace, found none"
        )
    traces = [(run, read_trace(run.path)) for run in chosen]
    right = max(_window_end(trace) for _, trace in traces)
    strategies = [run.strategy for run in chosen]
    with report_style():
        figure = new_figure(11.0, 2.9 * len(traces) + 0.5)
        grid = figure.add_gridspec(2 * len(traces), 1, height_ratios=[1.0, 1.7] * len(traces))
        first: Axes | None = None
        for index, (run, trace) in enumerate(traces):
            inference = _stream(trace, "inference", ("t", "t_obs", "t_arrival"), run.path)
            chunks = _stream(trace, "chunk", ("t",), run.path)
            commands = _stream(trace, "command", ("t", "x"), run.path)
            feedback = _stream(trace, "feedback", ("t", "x"), run.path)
            colour = strategy_colour(run.strategy, strategies)
            events = figure.add_subplot(grid[2 * index], sharex=first)
            first = events if first is None else first
            motion = figure.add_subplot(grid[2 * index + 1], sharex=first)
            _events(events, inference, chunks, colour)
            _positions(motion, commands, feedback, chunks, colour, right)
            onset = trace.metadata.get("onset_s")
            for ax in (events, motion):
                if onset is not None:
                    ax.axvline(float(onset), color="0.5", linewidth=0.7, linestyle="--")
            events.tick_params(labelbottom=False)
            events.set_title(
                f"{strategy_name(run.strategy)} (seed {run.seed}): "
                f"{len(inference)} inferences in the run; dashed line: motion onset",
                loc="left",
            )
            motion.set_xlim(0.0, right)
            if index == len(traces) - 1:
                motion.set_xlabel("Simulation time [s]")
            else:
                motion.tick_params(labelbottom=False)
        figure.suptitle(
            f"Timing at {latency_label(latency_ms)} ms inference latency: observation, "
            "inference, chunk arrival, commanded and actual x",
            fontsize=11,
        )
        return save_png(figure, path)
