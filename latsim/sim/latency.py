"""Inference latency models: how long one simulated policy call takes, in seconds.

The paper inserts fixed delays of 100, 300 and 500 ms into the inference loop, and reports
for comparison Diffusion Policy at 49 +- 1 ms (10 DDIM steps) and 466 +- 9 ms (100 DDPM
steps) on its workstation (paper, "Experimental conditions"). The models here cover those
(:class:`FixedLatency`, :class:`NormalLatency`) and what real deployments add: a long
right tail (:class:`LognormalLatency`), measured timings (:class:`EmpiricalLatency`) and
occasional stalls such as garbage collection or a busy GPU (:class:`SpikeLatency`).

Every model is a frozen value with ``sample(rng) -> float`` and ``sample_many(rng, n)``;
samples are never negative. ``sample_many`` draws independent samples vectorised; it does
not consume the generator exactly as ``n`` calls of ``sample`` would, so a simulation must
use one of the two consistently to stay reproducible.

``add_compute_time``: a scenario may ask that the policy's measured compute time be added
to the sampled latency. That is done by the caller that runs the policy (only it can time
the call); these models know nothing of it, so with ``add_compute_time = false`` the
simulated latency is exactly ``model.sample(rng)``.

Each model class registers its ``kind`` with :func:`latency_kind`; :data:`LATENCY_KINDS` is
the one registry that the scenario's ``inference.kind`` choices, its validation and
:meth:`latsim.sim.scenario.InferenceParams.model` read. A model is also described by a
mapping (the dataclass fields of its kind, in seconds), read by
:func:`latency_model_from_mapping`::

    {kind = "fixed", value = 0.3}
    {kind = "normal", mean = 0.466, std = 0.009}            # floor = 0 by default
    {kind = "lognormal", median = 0.1, sigma = 0.25}
    {kind = "empirical", samples = [0.101, 0.097, 0.112]}
    {kind = "spikes", probability = 0.02,
     base = {kind = "fixed", value = 0.1}, extra = {kind = "lognormal", median = 0.2, sigma = 0.5}}
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, ClassVar, Final, Protocol, TypeVar, runtime_checkable

import numpy as np
from scipy.special import ndtr, ndtri

from latsim.chunk import FloatArray
from latsim.errors import ConfigError


def _seconds(kind: str, name: str, value: object, *, positive: bool = False) -> float:
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise ConfigError(
            f"{kind} latency: {name} must be a number of seconds, got {value!r}"
        ) from exc
    bound_ok = v > 0.0 if positive else v >= 0.0
    if not (math.isfinite(v) and bound_ok):
        bound = "> 0" if positive else ">= 0"
        raise ConfigError(f"{kind} latency: {name} must be finite and {bound} s, got {value!r}")
    return v


def _count(n: int) -> int:
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0:
        raise ConfigError(f"sample_many: n must be an integer >= 0, got {n!r}")
    return int(n)


@runtime_checkable
class LatencyModel(Protocol):
    """Any inference latency model: a frozen value drawing latencies in seconds."""

    kind: ClassVar[str]

    def sample(self, rng: np.random.Generator) -> float:
        """One latency in seconds."""
        ...

    def sample_many(self, rng: np.random.Generator, n: int) -> FloatArray:
        """*n* latencies in seconds, shape ``(n,)``."""
        ...

    def expected_value(self) -> float:
        """The mean latency in seconds."""
        ...

    def as_mapping(self) -> dict[str, Any]:
        """The mapping form; :func:`latency_model_from_mapping` reads it back."""
        ...


M = TypeVar("M", bound=type[Any])

MS_SUFFIX: Final[str] = "_ms"
"""An ``[inference]`` key ending in this holds milliseconds (divided by 1000 for a model)."""


@dataclass(frozen=True, slots=True, kw_only=True)
class LatencyKind:
    """One registered ``kind`` of latency model.

    :param kind: the name (``"fixed"``), the model class's ``kind``.
    :param model: the model class, a frozen dataclass whose fields are the mapping keys.
    :param required: mapping keys without a default (the dataclass fields in order).
    :param optional: mapping keys with a default.
    :param nested: keys holding a latency model (a table in the mapping form).
    :param scenario: model field -> the scenario's ``[inference]`` key it reads (keys
        ending in ``_ms`` are milliseconds), or ``None`` if the kind is not an
        ``inference.kind`` (``spikes``: the scenario adds spikes with ``spike_probability``).
    :param scenario_required: ``[inference]`` key -> what it holds, for keys that must not
        be empty for this kind.
    """

    kind: str
    model: type[LatencyModel]
    required: tuple[str, ...]
    optional: tuple[str, ...]
    nested: tuple[str, ...] = ()
    scenario: Mapping[str, str] | None = None
    scenario_required: Mapping[str, str] = field(default_factory=dict)

    def from_mapping(self, spec: Mapping[str, object], where: str) -> LatencyModel:
        """The model of a mapping whose keys are already known to be this kind's."""
        for name in self.nested:
            if name in spec and not isinstance(spec[name], Mapping):
                raise ConfigError(
                    f"{where}.{name} must be a latency table with a 'kind', got {spec[name]!r}"
                )
        args: dict[str, Any] = {}
        for name in (*self.required, *self.optional):
            if name in spec:
                value = spec[name]
                if name in self.nested:
                    value = latency_model_from_mapping(value, f"{where}.{name}")  # type: ignore[arg-type]
                args[name] = value
        return self.model(**args)

    def scenario_problems(self, values: object) -> list[tuple[str, str]]:
        """``(key, message)`` for each :attr:`scenario_required` key of *values* left empty."""
        return [
            (
                key,
                f"expected a non-empty {key} ({what}) for kind {self.kind!r}, got {key} = []",
            )
            for key, what in self.scenario_required.items()
            if not getattr(values, key)
        ]

    def from_scenario(self, values: object) -> LatencyModel:
        """The model the scenario's ``[inference]`` *values* describe (milliseconds to s).

        :raises ConfigError: the kind is not a scenario kind, or a required key is empty.
        """
        if self.scenario is None:
            raise ConfigError(f"latency kind {self.kind!r} is not an inference.kind")
        for key, message in self.scenario_problems(values):
            raise ConfigError(f"inference.{key}: {message}")
        args: dict[str, Any] = {}
        for name, key in self.scenario.items():
            value = getattr(values, key)
            if key.endswith(MS_SUFFIX):
                value = (
                    tuple(v / 1000.0 for v in value) if isinstance(value, tuple) else value / 1000.0
                )
            args[name] = value
        return self.model(**args)


_KINDS: dict[str, LatencyKind] = {}

LATENCY_KINDS: Final[Mapping[str, LatencyKind]] = MappingProxyType(_KINDS)
"""Kind name -> :class:`LatencyKind`, in registration order (read-only)."""


def latency_kind(
    *,
    nested: tuple[str, ...] = (),
    scenario: Mapping[str, str] | None = None,
    scenario_required: Mapping[str, str] | None = None,
) -> Callable[[M], M]:
    """Class decorator (above ``@dataclass``): register a latency model under its ``kind``.

    The mapping keys are the dataclass's fields; the keyword arguments are
    :class:`LatencyKind`'s.
    """

    def decorate(cls: M) -> M:
        kind = cls.kind
        if kind in _KINDS:
            raise ConfigError(f"latency kind {kind!r} is already registered")
        fields = [f for f in dataclasses.fields(cls) if f.init]
        names = {f.name for f in fields}
        unknown = [n for n in (*nested, *(scenario or {})) if n not in names]
        if unknown:
            raise ConfigError(f"latency kind {kind!r}: {unknown} are not fields of {cls.__name__}")
        _KINDS[kind] = LatencyKind(
            kind=kind,
            model=cls,
            required=tuple(f.name for f in fields if _no_default(f)),
            optional=tuple(f.name for f in fields if not _no_default(f)),
            nested=nested,
            scenario=None if scenario is None else MappingProxyType(dict(scenario)),
            scenario_required=MappingProxyType(dict(scenario_required or {})),
        )
        return cls

    return decorate


def _no_default(f: dataclasses.Field[Any]) -> bool:
    return f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING


def scenario_latency_kinds() -> tuple[str, ...]:
    """The kinds a scenario's ``inference.kind`` may name, in registration order."""
    return tuple(k for k, spec in _KINDS.items() if spec.scenario is not None)


def latency_kind_spec(kind: str) -> LatencyKind:
    """The registered *kind*.

    :raises ConfigError: an unknown kind; the message lists the registered ones.
    """
    try:
        return _KINDS[kind]
    except KeyError:
        raise ConfigError(f"unknown latency kind {kind!r}; allowed: {', '.join(_KINDS)}") from None


@latency_kind(scenario={"value": "latency_ms"})
@dataclass(frozen=True, slots=True)
class FixedLatency:
    """Always the same latency, as the paper's inserted delays.

    :param value: latency in seconds, >= 0.
    """

    value: float
    kind: ClassVar[str] = "fixed"

    def __post_init__(self) -> None:
        object.__setattr__(self, "value", _seconds(self.kind, "value", self.value))

    def sample(self, rng: np.random.Generator) -> float:
        """One latency in seconds (draws nothing)."""
        return self.value

    def sample_many(self, rng: np.random.Generator, n: int) -> FloatArray:
        """*n* latencies in seconds, shape ``(n,)``."""
        return np.full(_count(n), self.value, dtype=np.float64)

    def expected_value(self) -> float:
        """The mean latency in seconds."""
        return self.value

    def as_mapping(self) -> dict[str, Any]:
        """The scenario-file form; :func:`latency_model_from_mapping` reads it back."""
        return {"kind": self.kind, "value": self.value}


@latency_kind(scenario={"mean": "latency_ms", "std": "std_ms"})
@dataclass(frozen=True, slots=True)
class NormalLatency:
    """A normal distribution truncated below at *floor* (resampled, not clamped).

    :param mean: mean of the untruncated normal, seconds, >= floor.
    :param std: standard deviation, seconds, >= 0 (0 gives *mean* always).
    :param floor: truncation point, seconds, >= 0.
    """

    mean: float
    std: float
    floor: float = 0.0
    kind: ClassVar[str] = "normal"

    def __post_init__(self) -> None:
        object.__setattr__(self, "floor", _seconds(self.kind, "floor", self.floor))
        object.__setattr__(self, "std", _seconds(self.kind, "std", self.std))
        mean = _seconds(self.kind, "mean", self.mean)
        if mean < self.floor:
            raise ConfigError(
                f"normal latency: mean ({mean} s) must not be below floor ({self.floor} s)"
            )
        object.__setattr__(self, "mean", mean)

    def _from_uniform(self, u: FloatArray) -> FloatArray:
        if self.std == 0.0:
            return np.full(u.shape, self.mean, dtype=np.float64)
        # Inverse CDF of the part of N(mean, std) above floor, written with the upper tail
        # so that it stays accurate however far the floor is from the mean.
        tail = ndtr((self.mean - self.floor) / self.std)  # P(X >= floor)
        z = -ndtri(tail * (1.0 - u))
        return np.maximum(self.mean + self.std * np.asarray(z, dtype=np.float64), self.floor)

    def sample(self, rng: np.random.Generator) -> float:
        """One latency in seconds (one uniform draw)."""
        return float(self._from_uniform(np.array([rng.random()]))[0])

    def sample_many(self, rng: np.random.Generator, n: int) -> FloatArray:
        """*n* latencies in seconds, shape ``(n,)``."""
        return self._from_uniform(rng.random(_count(n)))

    def expected_value(self) -> float:
        """The mean of the truncated distribution, seconds."""
        if self.std == 0.0:
            return self.mean
        alpha = (self.floor - self.mean) / self.std
        pdf = math.exp(-0.5 * alpha * alpha) / math.sqrt(2.0 * math.pi)
        return self.mean + self.std * pdf / float(ndtr(-alpha))

    def as_mapping(self) -> dict[str, Any]:
        """The scenario-file form; :func:`latency_model_from_mapping` reads it back."""
        return {"kind": self.kind, "mean": self.mean, "std": self.std, "floor": self.floor}


@latency_kind(scenario={"median": "latency_ms", "sigma": "sigma"})
@dataclass(frozen=True, slots=True)
class LognormalLatency:
    """``median * exp(sigma * Z)``, ``Z ~ N(0, 1)``: positive with a long right tail.

    :param median: median latency, seconds, > 0.
    :param sigma: standard deviation of ``log(latency)``, >= 0.
    """

    median: float
    sigma: float
    kind: ClassVar[str] = "lognormal"

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "median", _seconds(self.kind, "median", self.median, positive=True)
        )
        try:
            sigma = float(self.sigma)
        except (TypeError, ValueError) as exc:
            raise ConfigError(
                f"lognormal latency: sigma must be a number, got {self.sigma!r}"
            ) from exc
        if not (math.isfinite(sigma) and sigma >= 0.0):
            raise ConfigError(f"lognormal latency: sigma must be finite and >= 0, got {sigma}")
        object.__setattr__(self, "sigma", sigma)

    def sample(self, rng: np.random.Generator) -> float:
        """One latency in seconds (one normal draw)."""
        return self.median * math.exp(self.sigma * float(rng.standard_normal()))

    def sample_many(self, rng: np.random.Generator, n: int) -> FloatArray:
        """*n* latencies in seconds, shape ``(n,)``."""
        z = rng.standard_normal(_count(n))
        return np.asarray(self.median * np.exp(self.sigma * z), dtype=np.float64)

    def expected_value(self) -> float:
        """The mean latency ``median * exp(sigma^2 / 2)``, seconds."""
        return self.median * math.exp(0.5 * self.sigma * self.sigma)

    def as_mapping(self) -> dict[str, Any]:
        """The scenario-file form; :func:`latency_model_from_mapping` reads it back."""
        return {"kind": self.kind, "median": self.median, "sigma": self.sigma}


@latency_kind(
    scenario={"samples": "samples_ms"},
    scenario_required={"samples_ms": "measured latencies in ms"},
)
@dataclass(frozen=True, slots=True)
class EmpiricalLatency:
    """Resampling with replacement from measured latencies (e.g. timed policy calls).

    :param samples: the measured latencies in seconds, at least one, each finite and >= 0
        (any sequence or array; stored as a tuple).
    """

    samples: Sequence[float]
    kind: ClassVar[str] = "empirical"

    def __post_init__(self) -> None:
        raw: object = self.samples
        if isinstance(raw, str | bytes) or not isinstance(raw, Sequence | np.ndarray):
            raise ConfigError(f"empirical latency: samples must be a list of seconds, got {raw!r}")
        values = tuple(_seconds(self.kind, f"samples[{i}]", v) for i, v in enumerate(raw))
        if not values:
            raise ConfigError("empirical latency: samples must hold at least one latency, got []")
        object.__setattr__(self, "samples", values)

    def sample(self, rng: np.random.Generator) -> float:
        """One of the samples, uniformly (one integer draw)."""
        return self.samples[int(rng.integers(len(self.samples)))]

    def sample_many(self, rng: np.random.Generator, n: int) -> FloatArray:
        """*n* latencies in seconds, shape ``(n,)``."""
        index = rng.integers(len(self.samples), size=_count(n))
        return np.asarray(np.array(self.samples, dtype=np.float64)[index], dtype=np.float64)

    def expected_value(self) -> float:
        """The mean of the samples, seconds."""
        return math.fsum(self.samples) / len(self.samples)

    def as_mapping(self) -> dict[str, Any]:
        """The scenario-file form; :func:`latency_model_from_mapping` reads it back."""
        return {"kind": self.kind, "samples": list(self.samples)}


@latency_kind(nested=("base", "extra"))
@dataclass(frozen=True, slots=True)
class SpikeLatency:
    """A base latency plus, with probability *probability* per call, an extra delay.

    :param base: the usual latency.
    :param probability: chance of a spike per inference, in [0, 1].
    :param extra: the extra delay a spike adds (its own model).
    """

    base: LatencyModel
    probability: float
    extra: LatencyModel
    kind: ClassVar[str] = "spikes"

    def __post_init__(self) -> None:
        models = tuple(k.model for k in _KINDS.values())
        for name in ("base", "extra"):
            if not isinstance(getattr(self, name), models):
                raise ConfigError(
                    f"spikes latency: {name} must be a latency model, got {getattr(self, name)!r}"
                )
        try:
            p = float(self.probability)
        except (TypeError, ValueError) as exc:
            raise ConfigError(
                f"spikes latency: probability must be a number in [0, 1], got {self.probability!r}"
            ) from exc
        if not 0.0 <= p <= 1.0:
            raise ConfigError(f"spikes latency: probability must be in [0, 1], got {p}")
        object.__setattr__(self, "probability", p)

    def sample(self, rng: np.random.Generator) -> float:
        """Base draw, one uniform draw, then an extra draw only if it spikes."""
        value = self.base.sample(rng)
        if rng.random() < self.probability:
            value += self.extra.sample(rng)
        return value

    def sample_many(self, rng: np.random.Generator, n: int) -> FloatArray:
        """*n* latencies in seconds, shape ``(n,)``."""
        values = self.base.sample_many(rng, _count(n))
        spikes = np.flatnonzero(rng.random(len(values)) < self.probability)
        values[spikes] += self.extra.sample_many(rng, len(spikes))
        return values

    def expected_value(self) -> float:
        """``E[base] + probability * E[extra]``, seconds."""
        return self.base.expected_value() + self.probability * self.extra.expected_value()

    def as_mapping(self) -> dict[str, Any]:
        """The scenario-file form; :func:`latency_model_from_mapping` reads it back."""
        return {
            "kind": self.kind,
            "base": self.base.as_mapping(),
            "probability": self.probability,
            "extra": self.extra.as_mapping(),
        }


def latency_model_from_mapping(
    spec: Mapping[str, object], where: str = "inference.latency"
) -> LatencyModel:
    """Build a model from its mapping form (``kind`` plus that kind's keys, in seconds).

    :param spec: e.g. ``{"kind": "normal", "mean": 0.466, "std": 0.009}``.
    :param where: where the mapping came from (file and key), used in error messages.
    :raises ConfigError: unknown kind, missing or unknown keys, or bad values.
    """
    if not isinstance(spec, Mapping):
        raise ConfigError(f"{where}: a latency model must be a table with a 'kind', got {spec!r}")
    kind = spec.get("kind")
    if not isinstance(kind, str) or kind not in _KINDS:
        raise ConfigError(f"{where}.kind must be one of {', '.join(_KINDS)}; got {kind!r}")
    registered = _KINDS[kind]
    required, optional = registered.required, registered.optional
    given = set(spec) - {"kind"}
    missing = [k for k in required if k not in given]
    unknown = sorted(given - set(required) - set(optional))
    if missing or unknown:
        problems = []
        if missing:
            problems.append(f"missing {missing}")
        if unknown:
            problems.append(f"unknown {unknown}")
        raise ConfigError(
            f"{where}: {' and '.join(problems)} keys for kind {kind!r}; "
            f"required {list(required)}, optional {list(optional)}"
        )
    try:
        return registered.from_mapping(spec, where)
    except ConfigError as exc:
        if str(exc).startswith(where):
            raise
        raise ConfigError(f"{where}: {exc}") from exc
