"""Names, units and colours the report uses for metrics and strategies.

A strategy's label, colour and order come from its registration
(:data:`latsim.execution.STRATEGIES`); only the demonstrations' reference is defined here.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

from latsim.execution import STRATEGIES, strategy_names


@dataclass(frozen=True, slots=True)
class MetricSpec:
    """How one ``summary.csv`` metric column is shown.

    :param column: the ``summary.csv`` column.
    :param title: the metric's name (figure panel titles).
    :param unit: the unit shown, after scaling.
    :param scale: factor from the column's unit to the shown unit (idle ratio: 100, to %).
    """

    column: str
    title: str
    unit: str
    scale: float

    @property
    def label(self) -> str:
        """``"Task duration [s]"``: the Table 1 row name."""
        return f"{self.title} [{self.unit}]"


METRICS: Final[tuple[MetricSpec, ...]] = (
    MetricSpec("task_duration_s", "Task duration", "s", 1.0),
    MetricSpec("idle_ratio", "Idle ratio", "%", 100.0),
    MetricSpec("contact_force_rms_n", "Contact force", "N", 1.0),
    MetricSpec("peak_force_n", "Peak force", "N", 1.0),
    MetricSpec("force_smoothness_n_per_s", "Force smoothness", "N/s", 1.0),
    MetricSpec("motion_smoothness_m_per_s3", "Motion smoothness", "m/s^3", 1.0),
)
"""The six metrics in the paper's Table 1 order."""

PAPER_STRATEGY_ORDER: Final[tuple[str, ...]] = strategy_names(paper=True)
"""The paper's three strategies (BE, NAE, LAE) in registry order."""
REFERENCE: Final[str] = "lae"
"""The strategy every significance test compares against the baselines."""
BASELINES: Final[tuple[str, ...]] = tuple(s for s in PAPER_STRATEGY_ORDER if s != REFERENCE)
"""The paper's baselines: its other strategies."""

DEMO: Final[str] = "demo"
"""The ``strategy`` of the demonstrations' rows, shown as the reference."""
_DEMO_NAME: Final[str] = "Ref."
_DEMO_COLOUR: Final[str] = "#7f7f7f"
_SPARE_COLOURS: Final[tuple[str, ...]] = ("#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22")


def strategy_name(strategy: str) -> str:
    """Display name: the registered label (``"BE"``, ``"NAE-paced"``), ``"Ref."`` for demos,
    else upper case."""
    if strategy == DEMO:
        return _DEMO_NAME
    spec = STRATEGIES.get(strategy)
    return spec.label if spec is not None else strategy.upper()


def strategy_colour(strategy: str, others: Sequence[str] = ()) -> str:
    """The registered colour (grey for demos); unknown ones take spare colours in *others*
    order."""
    if strategy == DEMO:
        return _DEMO_COLOUR
    spec = STRATEGIES.get(strategy)
    if spec is not None:
        return spec.colour
    unknown = [s for s in others if s != DEMO and s not in STRATEGIES]
    index = unknown.index(strategy) if strategy in unknown else 0
    return _SPARE_COLOURS[index % len(_SPARE_COLOURS)]


def order_strategies(present: Sequence[str]) -> tuple[str, ...]:
    """The registered strategies present, in registry order, then any others by name."""
    known = [s for s in STRATEGIES if s in present]
    extra = sorted({s for s in present if s not in STRATEGIES and s != DEMO})
    return (*known, *extra)


def latency_label(latency_ms: float) -> str:
    """``300.0 -> "300"``, ``250.5 -> "250.5"``: latencies in names and headers."""
    return f"{latency_ms:g}"
