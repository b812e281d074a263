"""The strategy registry: every execution strategy's metadata, in one place.

An executor class registers itself with :func:`register_strategy`; everything else that
names strategies reads :data:`STRATEGIES` (the ``--strategy`` choices of the CLI, the
scenario's ``experiment.strategies`` check, the sweep's summary order, the report's labels,
colours and order, and :func:`latsim.sim.runs.make_rollout_executor`). Adding a strategy
is writing its class with the decorator::

    @register_strategy(
        label="LAE", colour="#2ca02c", order=30, paper=True,
        settings={"execution_latency": "execution_latency_s"},
        summary="latency-aware: chunks stamped t_obs + i*dt, sampled at now + delta",
    )
    class LatencyAwareExecutor(ExecutorBase):
        strategy = "lae"

and importing its module from :mod:`latsim.execution`.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Final, TypeVar

from latsim.errors import ConfigError
from latsim.execution.base import ExecutorBase, TargetProjection
from latsim.execution.command import Workspace

E = TypeVar("E", bound=type[ExecutorBase])

_NAME: Final[re.Pattern[str]] = re.compile(r"[a-z][a-z0-9]*(-[a-z0-9]+)*")
_COLOUR: Final[re.Pattern[str]] = re.compile(r"#[0-9a-f]{6}")


@dataclass(frozen=True, slots=True, kw_only=True)
class StrategySpec:
    """One execution strategy: its executor and how the rest of latsim shows and builds it.

    :param name: the strategy name in scenarios, on the command line and in traces
        (the executor class's ``strategy``), lower case with ``-``.
    :param executor: the executor class.
    :param label: display name in tables and figures (``"NAE-paced"``).
    :param colour: ``#rrggbb`` in every figure.
    :param order: position in summaries, tables and figures (smaller first); unique.
    :param paper: one of the paper's three strategies (BE, NAE, LAE): the default
        ``experiment.strategies`` and the paper table's columns.
    :param settings: executor keyword argument -> the scenario's ``[execution]`` key it
        takes its value from (e.g. ``{"n_exec": "n_exec"}``).
    :param summary: one line saying what the strategy does (``latsim rollout --help``).
    """

    name: str
    executor: type[ExecutorBase]
    label: str
    colour: str
    order: int
    paper: bool = False
    settings: Mapping[str, str] = field(default_factory=dict)
    summary: str = ""

    def __post_init__(self) -> None:
        if _NAME.fullmatch(self.name) is None:
            raise ConfigError(
                f"strategy {self.name!r} of {self.executor.__qualname__}: expected a name of "
                f"lower-case letters and digits joined by '-'"
            )
        if _COLOUR.fullmatch(self.colour) is None:
            raise ConfigError(
                f"strategy {self.name!r}: colour expected as '#rrggbb' (lower case), "
                f"got {self.colour!r}"
            )
        object.__setattr__(self, "settings", MappingProxyType(dict(self.settings)))

    def build(
        self,
        settings: object,
        *,
        workspace: Workspace | None = None,
        project: TargetProjection | None = None,
    ) -> ExecutorBase:
        """The executor, its :attr:`settings` read from *settings* (the scenario's
        ``[execution]`` section, or anything with those attributes)."""
        kwargs: dict[str, Any] = {arg: getattr(settings, key) for arg, key in self.settings.items()}
        return self.executor(**kwargs, workspace=workspace, project=project)


_REGISTRY: dict[str, StrategySpec] = {}

STRATEGIES: Final[Mapping[str, StrategySpec]] = MappingProxyType(_REGISTRY)
"""Strategy name -> :class:`StrategySpec`, in :attr:`StrategySpec.order` (read-only, live)."""


def register(spec: StrategySpec) -> None:
    """Add *spec* to :data:`STRATEGIES`.

    :raises ConfigError: its name, label, colour or order is already taken.
    """
    for other in _REGISTRY.values():
        for attribute in ("name", "label", "colour", "order"):
            if getattr(other, attribute) == getattr(spec, attribute):
                raise ConfigError(
                    f"strategy {spec.name!r}: {attribute} {getattr(spec, attribute)!r} is "
                    f"already registered by strategy {other.name!r}"
                )
    specs = sorted([*_REGISTRY.values(), spec], key=lambda s: s.order)
    _REGISTRY.clear()
    _REGISTRY.update((s.name, s) for s in specs)


def register_strategy(
    *,
    label: str,
    colour: str,
    order: int,
    paper: bool = False,
    settings: Mapping[str, str] | None = None,
    summary: str = "",
) -> Callable[[E], E]:
    """Class decorator: register the executor class under its ``strategy`` name.

    The keyword arguments are :class:`StrategySpec`'s.
    """

    def decorate(cls: E) -> E:
        register(
            StrategySpec(
                name=cls.strategy,
                executor=cls,
                label=label,
                colour=colour,
                order=order,
                paper=paper,
                settings=settings or {},
                summary=summary,
            )
        )
        return cls

    return decorate


def strategy_names(*, paper: bool | None = None) -> tuple[str, ...]:
    """The registered names in order; ``paper=True`` only the paper's, ``False`` the others."""
    return tuple(s.name for s in _REGISTRY.values() if paper is None or s.paper == paper)


def strategy_spec(name: str, where: str = "strategy") -> StrategySpec:
    """The spec of *name*.

    :param where: what the message calls the value (a flag or key).
    :raises ConfigError: an unknown name; the message lists the allowed ones.
    """
    try:
        return _REGISTRY[name]
    except KeyError:
        allowed = ", ".join(_REGISTRY)
        raise ConfigError(f"unknown {where} {name!r}; allowed: {allowed}") from None
