"""The six metrics of one run (rollout or demonstration), computed from its trace.

Streams used (``docs/traces.md``): ``feedback`` (``t``, ``x``, ``y``, ``z``: the TCP from EGM
feedback, 12 ms) for duration, idle ratio and jerk; ``wrench`` (``t`` = capture time,
``fx``, ``fy``, ``fz``: the gravity-compensated F/T measurement, 60 Hz) for the three force
metrics, as the paper uses the measured force.

Two facts only a simulation knows come from ``feedback``'s true contact columns
(``normal_force``, ``contact_fx/fy/fz``): the contact-force metric counts an F/T sample
only while the stud is in contact (``normal_force > 0`` at the latest feedback at or before
the sample's capture time; a sample out of contact counts as 0 N), so the payload's inertia
``m a`` that the sensor reads in free space is not contact force; and
``peak_contact_force_n`` is the true peak ``|contact force|`` over the feedback rows of the
task interval, beside the measured ``peak_force_n`` (which the F/T clips at its range). The
metadata gives kind, strategy, inference latency, seed, success, ``reason``, ``onset_s``,
``completion_s`` and ``end_s``.

Task interval: ``[onset, completion]`` for a successful run. A failed run (timeout,
protective stop, or a demo the operator ended unseated) is kept with ``success = False``
and measured over ``[onset, end]``, so its task duration is ``end - onset``: a lower
bound, censored where the run stopped. Onset is the metadata's ``onset_s``, else the
first time the TCP is 1 mm from its first feedback position, else (the TCP never moved)
the first feedback time. The force metrics use the task interval intersected with the span
of the ``wrench`` samples (the 60 Hz stream may end up to one period before ``end_s``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any, Final, Literal

import numpy as np
import numpy.typing as npt
import pandas as pd

from latsim.chunk import FloatArray
from latsim.errors import ConfigError, DataError
from latsim.metrics.signals import (
    CONTACT_FORCE_N,
    IDLE_SPEED_M_PER_S,
    JERK_WINDOW,
    JerkMethod,
    contact_force_rms,
    force_magnitude,
    force_smoothness,
    idle_ratio,
    inertia_contact,
    motion_onset,
    motion_smoothness,
    peak_force,
    task_duration,
)

if TYPE_CHECKING:
    from latsim.trace import Trace

METRIC_COLUMNS: Final[tuple[str, ...]] = (
    "task_duration_s",
    "idle_ratio",
    "contact_force_rms_n",
    "peak_force_n",
    "force_smoothness_n_per_s",
    "motion_smoothness_m_per_s3",
)
"""The six metric columns of ``summary.csv``, in the paper's Table 1 order."""
NUMBER_COLUMNS: Final[tuple[str, ...]] = (*METRIC_COLUMNS, "peak_contact_force_n")
"""The numeric columns of ``summary.csv``: the six metrics and the true peak contact force."""
SUMMARY_COLUMNS: Final[tuple[str, ...]] = (
    "kind",
    "strategy",
    "inference_latency_ms",
    "seed",
    "success",
    *METRIC_COLUMNS,
    "peak_contact_force_n",
    "reason",
)
"""Every column of ``summary.csv``, in order (columns added later go at the end, so a script
reading columns by name keeps working)."""
KINDS: Final[tuple[str, ...]] = ("demo", "rollout")
REASONS: Final[tuple[str, ...]] = (
    "seated",
    "operator-done",
    "timeout",
    "protective-stop",
    "error",
)
"""How a run can end (trace metadata ``reason``): seated (success), the operator let go
(a demo; success if seated), the timeout or a protective stop (always failures); in a
sweep's summary also ``error``: the run raised (no trace, no metrics; its metrics JSON holds
the error)."""
FAILURE_REASONS: Final[tuple[str, ...]] = ("protective-stop", "timeout", "error")
"""Reasons that are failures whatever the stud's position."""


@dataclass(frozen=True, slots=True)
class RunMetrics:
    """The evaluation metrics of one run and the facts that identify it.

    ``inference_latency_ms`` is None for demonstrations. ``contact_force_rms_n`` is NaN for a
    run whose force never exceeded the contact threshold. ``peak_contact_force_n`` is the
    true peak (the contact model's force, not the F/T reading), NaN for a trace without it;
    ``reason`` how the run ended (:data:`REASONS`).
    """

    kind: str
    strategy: str
    inference_latency_ms: float | None
    seed: int
    success: bool
    task_duration_s: float
    idle_ratio: float
    contact_force_rms_n: float
    peak_force_n: float
    force_smoothness_n_per_s: float
    motion_smoothness_m_per_s3: float
    peak_contact_force_n: float
    reason: str


def _require(metadata: dict[str, Any], key: str) -> Any:
    if key not in metadata:
        raise DataError(f"trace metadata: missing key {key!r} (have {sorted(metadata)})")
    return metadata[key]


def stream_mask(trace: Trace, stream: str) -> npt.NDArray[np.bool_]:
    """Which rows of the union table belong to *stream* (all False without a stream
    column)."""
    table = trace.table
    if "stream" not in table.columns:
        return np.zeros(len(table), dtype=np.bool_)
    names = table["stream"].to_numpy(dtype=object, na_value=None)
    return np.asarray(names == stream, dtype=np.bool_)


def stream_arrays(
    trace: Trace, mask: npt.NDArray[np.bool_], names: Sequence[str]
) -> tuple[dict[str, FloatArray], list[str]]:
    """Columns *names* of the rows in *mask* as float64 arrays, and the names the stream
    lacks: those not in the table or empty (all NaN) on every row of the stream, as
    :meth:`Trace.stream` drops them. Reads only the columns asked for (the trace's
    ``stream()`` copies every column)."""
    table = trace.table
    arrays: dict[str, FloatArray] = {}
    missing: list[str] = []
    for name in names:
        if name not in table.columns:
            missing.append(name)
            continue
        column = table[name].to_numpy(dtype=np.float64, na_value=np.nan)[mask]
        if column.size == 0 or bool(np.isnan(column).all()):
            missing.append(name)
            continue
        arrays[name] = column
    return arrays, missing


def _columns(
    trace: Trace, stream: str, names: tuple[str, ...]
) -> tuple[FloatArray, FloatArray, npt.NDArray[np.bool_]]:
    mask = stream_mask(trace, stream)
    if not mask.any():
        raise DataError(f"trace: expected a {stream!r} stream, found none")
    arrays, missing = stream_arrays(trace, mask, ("t", *names))
    if missing:
        present = [
            c
            for c in trace.table.columns
            if c != "stream" and not trace.table.loc[mask, c].isna().all()
        ]
        raise DataError(f"trace stream {stream!r}: missing columns {missing} (have {present})")
    rows = int(mask.sum())
    if rows < 2:
        raise DataError(f"trace stream {stream!r}: expected at least 2 rows, got {rows}")
    values = np.column_stack([arrays[n] for n in names])
    return arrays["t"], values, mask


def _optional_time(metadata: dict[str, Any], key: str) -> float | None:
    value = metadata.get(key)
    if value is None:
        return None
    number = float(value)
    if not math.isfinite(number):
        return None
    return number


ContactRule = Literal["auto", "flag", "inertia", "threshold"]
"""Which force samples the contact-force metric counts (beyond ``|F| > 5 N``):

- ``"flag"``: only those taken while the contact model says the stud touches something
  (a simulated trace's ``feedback.normal_force > 0``);
- ``"inertia"``: only those whose inertia-compensated force
  (:func:`~latsim.metrics.signals.inertia_compensated_force`) exceeds the threshold: works
  on a real trace, needs the payload mass;
- ``"threshold"``: every sample (the paper's literal rule; counts the payload's inertia);
- ``"auto"``: ``"flag"`` when the trace has the contact columns, else ``"inertia"`` when
  the payload mass is known (argument or metadata ``payload_mass_kg``), else
  ``"threshold"``.
"""
CONTACT_RULES: Final[tuple[str, ...]] = ("auto", "flag", "inertia", "threshold")


@dataclass(frozen=True, slots=True, eq=False)
class RunSignals:
    """What the metrics of one run are computed from: its facts, its task interval and the
    sampled signals (see the module docstring).

    :param feedback_t: feedback times (s), increasing; *tcp* the ``(n, 3)`` TCP positions.
    :param wrench_t: F/T capture times (s); *forces* the ``(m, 3)`` gravity-compensated
        forces in the sensor frame.
    :param in_contact: per feedback sample, the contact model's flag (``normal_force >
        0``), None for a trace without it.
    :param peak_contact_force_n: the true peak ``|contact force|`` over the task interval
        (NaN without the contact columns).
    :param payload_mass_kg: the mass below the F/T sensor, None if unknown.
    """

    kind: str
    strategy: str
    inference_latency_ms: float | None
    seed: int
    success: bool
    reason: str
    onset_s: float
    stop_s: float
    feedback_t: FloatArray
    tcp: FloatArray
    wrench_t: FloatArray
    forces: FloatArray
    in_contact: npt.NDArray[np.bool_] | None
    peak_contact_force_n: float
    payload_mass_kg: float | None


def run_signals(trace: Trace, *, payload_mass_kg: float | None = None) -> RunSignals:
    """The checked facts, task interval and signals of a trace (module docstring).

    :param payload_mass_kg: the mass below the F/T sensor; None takes the metadata's
        ``payload_mass_kg`` if there is one.
    :raises DataError: for missing metadata keys or streams, or inconsistent times.
    """
    metadata = dict(trace.metadata)
    kind = str(_require(metadata, "kind"))
    if kind not in KINDS:
        raise DataError(f"trace metadata 'kind': expected one of {list(KINDS)}, got {kind!r}")
    success = _require(metadata, "success")
    if not isinstance(success, bool):
        raise DataError(f"trace metadata 'success': expected true or false, got {success!r}")
    seed = int(_require(metadata, "seed"))
    end = float(_require(metadata, "end_s"))
    strategy = str(metadata.get("strategy", "demo" if kind == "demo" else ""))
    if not strategy:
        raise DataError("trace metadata: missing key 'strategy' for a rollout")
    latency = _optional_time(metadata, "inference_latency_ms")
    reason = str(metadata.get("reason", "seated" if success else "timeout"))
    if reason not in REASONS:
        raise DataError(f"trace metadata 'reason': expected one of {list(REASONS)}, got {reason!r}")
    if success and reason in FAILURE_REASONS:
        raise DataError(
            f"trace metadata: 'success' is true but 'reason' is {reason!r}; a run that ended "
            f"at a {reason} is a failure"
        )
    mass = payload_mass_kg
    if mass is None:
        mass = _optional_time(metadata, "payload_mass_kg")

    fb_t, tcp, feedback = _columns(trace, "feedback", ("x", "y", "z"))
    ft_t, forces, _ = _columns(trace, "wrench", ("fx", "fy", "fz"))
    onset = _optional_time(metadata, "onset_s")
    if onset is None:
        onset = motion_onset(fb_t, tcp)
    if onset is None:
        onset = float(fb_t[0])
    completion = _optional_time(metadata, "completion_s")
    if success:
        if completion is None:
            raise DataError("trace metadata: a successful run needs 'completion_s', got null")
        stop = completion
    else:
        stop = end
    in_contact, peak_contact = _true_contact(trace, feedback, onset, stop)
    return RunSignals(
        kind=kind,
        strategy=strategy,
        inference_latency_ms=latency,
        seed=seed,
        success=success,
        reason=reason,
        onset_s=onset,
        stop_s=stop,
        feedback_t=fb_t,
        tcp=tcp,
        wrench_t=ft_t,
        forces=forces,
        in_contact=in_contact,
        peak_contact_force_n=peak_contact,
        payload_mass_kg=mass,
    )


def resolve_contact_rule(signals: RunSignals, rule: ContactRule) -> str:
    """The rule *rule* stands for on *signals* (``"auto"`` resolved, see :data:`ContactRule`).

    :raises ConfigError: for an unknown rule; :raises DataError: for ``"flag"`` on a trace
        without the contact columns or ``"inertia"`` without a payload mass.
    """
    if rule not in CONTACT_RULES:
        raise ConfigError(f"contact rule: expected one of {list(CONTACT_RULES)}, got {rule!r}")
    if rule == "auto":
        if signals.in_contact is not None:
            return "flag"
        return "inertia" if signals.payload_mass_kg is not None else "threshold"
    if rule == "flag" and signals.in_contact is None:
        raise DataError(
            "contact rule 'flag' needs the feedback stream's contact columns "
            f"{list(_CONTACT_COLUMNS)} (a simulated trace); this trace has none"
        )
    if rule == "inertia" and signals.payload_mass_kg is None:
        raise DataError(
            "contact rule 'inertia' needs the payload mass: pass payload_mass_kg or record "
            "'payload_mass_kg' in the trace metadata"
        )
    return str(rule)


def contact_samples(
    signals: RunSignals,
    rule: ContactRule = "auto",
    *,
    threshold_n: float = CONTACT_FORCE_N,
) -> npt.NDArray[np.bool_] | None:
    """Per F/T sample, whether the contact-force metric may count it under *rule*
    (None: every sample may, the ``"threshold"`` rule). ``"flag"``: the flag of the latest
    feedback at or before the sample's capture time; ``"inertia"``: the
    inertia-compensated force magnitude exceeds *threshold_n*."""
    resolved = resolve_contact_rule(signals, rule)
    if resolved == "flag":
        assert signals.in_contact is not None
        latest = np.searchsorted(signals.feedback_t, signals.wrench_t, side="right") - 1
        flags = signals.in_contact[np.maximum(latest, 0)]
        return np.asarray(np.where(latest >= 0, flags, False), dtype=np.bool_)
    if resolved == "inertia":
        assert signals.payload_mass_kg is not None
        return inertia_contact(
            signals.wrench_t,
            signals.forces,
            signals.feedback_t,
            signals.tcp,
            signals.payload_mass_kg,
            threshold_n=threshold_n,
        )
    return None


def _force_interval(signals: RunSignals) -> tuple[float, float]:
    """The task interval within the F/T samples' span: the F/T stream ends at its last
    60 Hz sample, up to one period before ``end_s``."""
    ft_t = signals.wrench_t
    return max(signals.onset_s, float(ft_t[0])), min(signals.stop_s, float(ft_t[-1]))


def _contact_force(
    signals: RunSignals, magnitude: FloatArray, threshold_n: float, rule: ContactRule
) -> float:
    in_contact = contact_samples(signals, rule, threshold_n=threshold_n)
    f_start, f_stop = _force_interval(signals)
    return contact_force_rms(
        signals.wrench_t, magnitude, f_start, f_stop, threshold_n=threshold_n, in_contact=in_contact
    )


def contact_force_metric(
    signals: RunSignals,
    *,
    contact_threshold_n: float = CONTACT_FORCE_N,
    contact_rule: ContactRule = "auto",
) -> float:
    """The contact-force metric alone, as :func:`metrics_from_signals` computes it (for
    the variants that differ from another only in the contact rule)."""
    return _contact_force(
        signals, force_magnitude(signals.forces), contact_threshold_n, contact_rule
    )


def metrics_from_signals(
    signals: RunSignals,
    *,
    jerk_window: int = JERK_WINDOW,
    jerk_method: JerkMethod = "savgol",
    idle_speed_m_per_s: float = IDLE_SPEED_M_PER_S,
    contact_threshold_n: float = CONTACT_FORCE_N,
    contact_rule: ContactRule = "auto",
) -> RunMetrics:
    """The six metrics of *signals* over its task interval (see the module docstring)."""
    onset, stop = signals.onset_s, signals.stop_s
    fb_t, tcp, ft_t = signals.feedback_t, signals.tcp, signals.wrench_t
    magnitude = force_magnitude(signals.forces)
    f_start, f_stop = _force_interval(signals)
    return RunMetrics(
        kind=signals.kind,
        strategy=signals.strategy,
        inference_latency_ms=signals.inference_latency_ms,
        seed=signals.seed,
        success=signals.success,
        task_duration_s=task_duration(onset, stop),
        idle_ratio=idle_ratio(fb_t, tcp, onset, stop, speed_threshold_m_per_s=idle_speed_m_per_s),
        contact_force_rms_n=_contact_force(signals, magnitude, contact_threshold_n, contact_rule),
        peak_force_n=peak_force(ft_t, magnitude, f_start, f_stop),
        force_smoothness_n_per_s=force_smoothness(ft_t, magnitude, f_start, f_stop),
        motion_smoothness_m_per_s3=motion_smoothness(
            fb_t, tcp, onset, stop, window_samples=jerk_window, method=jerk_method
        ),
        peak_contact_force_n=signals.peak_contact_force_n,
        reason=signals.reason,
    )


def metrics_from_trace(
    trace: Trace,
    *,
    jerk_window: int = JERK_WINDOW,
    idle_speed_m_per_s: float = IDLE_SPEED_M_PER_S,
    contact_threshold_n: float = CONTACT_FORCE_N,
    contact_rule: ContactRule = "auto",
    payload_mass_kg: float | None = None,
) -> RunMetrics:
    """The six metrics of one run over its task interval (see the module docstring).

    :param trace: a trace from :func:`latsim.trace.read_trace` (or any object with its
        ``stream(name)`` and ``metadata``).
    :param jerk_window: Savitzky-Golay window (samples) of the jerk filter.
    :param contact_rule: which force samples count as contact (:data:`ContactRule`).
    :param payload_mass_kg: mass below the F/T sensor for the ``"inertia"`` rule (default:
        the metadata's ``payload_mass_kg``).
    :raises DataError: for missing metadata keys or streams, or inconsistent times.
    """
    return metrics_from_signals(
        run_signals(trace, payload_mass_kg=payload_mass_kg),
        jerk_window=jerk_window,
        idle_speed_m_per_s=idle_speed_m_per_s,
        contact_threshold_n=contact_threshold_n,
        contact_rule=contact_rule,
    )


_CONTACT_COLUMNS: Final[tuple[str, ...]] = (
    "normal_force",
    "contact_fx",
    "contact_fy",
    "contact_fz",
)


def _true_contact(
    trace: Trace, feedback: npt.NDArray[np.bool_], start: float, stop: float
) -> tuple[npt.NDArray[np.bool_] | None, float]:
    """From the ``feedback`` stream's (rows *feedback*) true contact columns (the contact
    model's, which the real cell cannot measure): per feedback row, whether the stud was in
    contact (``normal_force > 0``), and the peak ``|contact force|`` over the feedback rows
    in ``[start, stop]``. ``(None, nan)`` for a trace without the columns."""
    arrays, missing = stream_arrays(trace, feedback, ("t", *_CONTACT_COLUMNS))
    if missing:
        return None, math.nan
    fb_t = arrays["t"]
    in_contact = np.asarray(arrays["normal_force"] > 0.0)
    inside = (fb_t >= start) & (fb_t <= stop)
    if not inside.any():
        return in_contact, math.nan
    force = np.column_stack([arrays[c][inside] for c in ("contact_fx", "contact_fy", "contact_fz")])
    return in_contact, float(np.max(np.linalg.norm(force, axis=1)))


def metrics_row(metrics: RunMetrics) -> dict[str, Any]:
    """One ``summary.csv`` row: exactly :data:`SUMMARY_COLUMNS`, in that order."""
    values = asdict(metrics)
    return {name: values[name] for name in SUMMARY_COLUMNS}


def metrics_frame(runs: list[RunMetrics]) -> pd.DataFrame:
    """Rows of :func:`metrics_row` as a table with :data:`SUMMARY_COLUMNS` (also when empty)."""
    return pd.DataFrame([metrics_row(m) for m in runs], columns=list(SUMMARY_COLUMNS))
