"""Declaring scenario parameters: constraints on dataclass fields and their analysis.

A scenario section is a frozen dataclass whose fields carry a :class:`ParamSpec` in their
metadata, made with :func:`param` (a value) or :func:`section` (a nested table)::

    @dataclass(frozen=True, slots=True, kw_only=True)  # kw_only: required keys in any order
    class ControllerConfig:
        kp_per_s: float = param(20.0, unit="1/s", minimum=0.0, source="EGM manual")
        filter: Literal["none", "lowpass"] = param("lowpass", doc="speed filter")

Supported annotations: ``bool``, ``int``, ``float``, ``str``, ``Literal[...]``,
``tuple[X, ...]``, ``tuple[X, X, X]`` (fixed length), ``list[X]``, a nested frozen dataclass,
and ``X | None`` (omitted in the file means ``None``), where ``X`` may itself be a dataclass
(an array of tables). :func:`fields_of` turns a class into :class:`FieldSchema` rows that
the loader and :func:`describe` share.

Constraints between keys go in an optional ``checks`` method of the section (or of the
top-level class) returning :data:`Problem` pairs; the loader calls it once the table's own
keys are valid and reports each pair like any other problem, all of a file at once::

    def checks(self) -> Iterator[Problem]:
        if not self.seat_dwell_s < self.timeout_s:
            yield ("seat_dwell_s", "timeout_s"), f"expected seat_dwell_s < timeout_s, got ..."
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

from latsim.errors import ConfigError

METADATA_KEY = "latsim.config"
CHECKS_METHOD = "checks"
"""Name of a section's optional cross-key validation method (see the module docstring)."""

Problem = tuple[str | tuple[str, ...], str]
"""A cross-key problem: ``(keys, message)``. *keys*, relative to the table and possibly dotted
(``"execution.n_exec"``), is the key at fault or a tuple of every key involved; the message
reads ``<what is allowed>, got <what was found>``. With ``extends``, the file named is the
one loaded if it set any of the keys (that is the file the user edits), else the file that
set the first."""

Kind = Literal["bool", "int", "float", "str", "choice", "array", "table"]

_SCALARS: dict[object, Kind] = {bool: "bool", int: "int", float: "float", str: "str"}


@dataclass(frozen=True, slots=True)
class ParamSpec:
    """Constraints and documentation of one scenario key.

    :param unit: physical unit shown in messages and docs (``"s"``, ``"N/mm"``), or ``""``.
    :param minimum: inclusive lower bound (numbers, or each element of a numeric array).
    :param maximum: inclusive upper bound.
    :param exclusive_minimum: strict lower bound.
    :param exclusive_maximum: strict upper bound.
    :param choices: the only values allowed (for ``int``, ``float``, ``str``), or a
        callable returning them when a value is checked (a registry that may grow after
        the schema is declared, e.g. ``latsim.execution.strategy_names``).
    :param length: exact number of elements of an array.
    :param min_length: least number of elements of an array.
    :param finite: reject ``nan`` and ``inf`` for floats (TOML can spell both).
    :param doc: one line saying what the key means.
    :param source: where the value comes from (paper section, datasheet, measurement).
    """

    unit: str = ""
    minimum: float | None = None
    maximum: float | None = None
    exclusive_minimum: float | None = None
    exclusive_maximum: float | None = None
    choices: tuple[object, ...] | Callable[[], Sequence[object]] | None = None
    length: int | None = None
    min_length: int | None = None
    finite: bool = True
    doc: str = ""
    source: str = ""

    def allowed_choices(self) -> tuple[object, ...] | None:
        """The values :attr:`choices` allows now (a callable is called), or ``None``."""
        if self.choices is None:
            return None
        if callable(self.choices):
            return tuple(self.choices())
        return self.choices

    def bounds(self) -> tuple[tuple[str, float], ...]:
        """The declared bounds as ``(operator, value)`` pairs, e.g. ``((">=", 0.0),)``."""
        pairs = (
            (">=", self.minimum),
            (">", self.exclusive_minimum),
            ("<=", self.maximum),
            ("<", self.exclusive_maximum),
        )
        return tuple((op, bound) for op, bound in pairs if bound is not None)


@dataclass(frozen=True, slots=True)
class ValueType:
    """The shape of a value: a scalar kind, a choice, an array of a type, or a table."""

    kind: Kind
    choices: tuple[object, ...] = ()
    element: ValueType | None = None
    container: type = tuple
    length: int | None = None
    table: type | None = None


@dataclass(frozen=True, slots=True)
class FieldSchema:
    """One key of a section: its name, type, constraints and default."""

    name: str
    type: ValueType
    optional: bool
    spec: ParamSpec
    has_default: bool
    default: object

    @property
    def required(self) -> bool:
        """Whether the key must appear in the file."""
        return not self.has_default


def param(default: Any = dataclasses.MISSING, **constraints: Any) -> Any:
    """A dataclass field for a scenario value; keyword arguments are :class:`ParamSpec`'s.

    :param default: the value used when the key is omitted; leave out for a required key.
        A list default is copied per instance.
    :returns: a :func:`dataclasses.field` carrying the spec in its metadata.
    """
    spec = ParamSpec(**constraints)
    if spec.choices is not None and not callable(spec.choices):
        spec = dataclasses.replace(spec, choices=tuple(spec.choices))
    metadata = {METADATA_KEY: spec}
    if isinstance(default, list):
        frozen_default = list(default)
        return dataclasses.field(default_factory=lambda: list(frozen_default), metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


def section(cls: type, *, doc: str = "", source: str = "") -> Any:
    """A dataclass field for a nested table whose omitted keys take ``cls``'s defaults.

    :param cls: the frozen dataclass of the table; it must be constructible without arguments.
    """
    spec = ParamSpec(doc=doc, source=source)
    return dataclasses.field(default_factory=cls, metadata={METADATA_KEY: spec})


def _schema_error(cls: type, name: str, problem: str) -> ConfigError:
    return ConfigError(f"schema {cls.__qualname__}.{name}: {problem}")


def _value_type(annotation: object, cls: type, name: str) -> ValueType:
    if annotation in _SCALARS:
        return ValueType(_SCALARS[annotation])
    if isinstance(annotation, type) and dataclasses.is_dataclass(annotation):
        fields_of(annotation)  # now, so a mistake deep in the tree surfaces before any data
        return ValueType("table", table=annotation)
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is Literal:
        return ValueType("choice", choices=args)
    if origin is list and len(args) == 1:
        return ValueType("array", element=_value_type(args[0], cls, name), container=list)
    if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
        return ValueType("array", element=_value_type(args[0], cls, name))
    if origin is tuple and args and all(arg == args[0] for arg in args):
        element = _value_type(args[0], cls, name)
        return ValueType("array", element=element, length=len(args))
    raise _schema_error(cls, name, f"unsupported annotation {annotation!r}")


def _check_spec(cls: type, name: str, vtype: ValueType, spec: ParamSpec) -> ValueType:
    base = vtype.element if vtype.element is not None else vtype
    if spec.bounds() and base.kind not in ("int", "float"):
        raise _schema_error(cls, name, "bounds apply only to numbers or arrays of numbers")
    if spec.choices is not None and base.kind not in ("int", "float", "str"):
        raise _schema_error(cls, name, "choices apply only to int, float or str values")
    if (spec.length is not None or spec.min_length is not None) and vtype.kind != "array":
        raise _schema_error(cls, name, "length and min_length apply only to arrays")
    if spec.length is not None:
        if vtype.length is not None and vtype.length != spec.length:
            raise _schema_error(cls, name, f"length={spec.length} contradicts the annotation")
        return dataclasses.replace(vtype, length=spec.length)
    return vtype


_ANALYSED: dict[type, tuple[FieldSchema, ...]] = {}


def fields_of(cls: type) -> tuple[FieldSchema, ...]:
    """Analyse a frozen dataclass, and the tables below it, into the keys of its TOML table.

    Results are cached per class. Schemas are trees: a table must not contain itself.

    :raises ConfigError: if the class is not a frozen dataclass, a field has an unsupported
        annotation, a constraint does not fit its type, or an optional field has a default
        other than ``None`` (it could not be written back to TOML).
    """
    if cls in _ANALYSED:
        return _ANALYSED[cls]
    if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)):
        raise ConfigError(f"schema {cls!r}: expected a dataclass type")
    if not cls.__dataclass_params__.frozen:  # type: ignore[attr-defined]
        raise ConfigError(f"schema {cls.__qualname__}: the dataclass must be frozen")
    hints = typing.get_type_hints(cls)
    rows: list[FieldSchema] = []
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        annotation, optional = hints[f.name], False
        args = typing.get_args(annotation)
        if typing.get_origin(annotation) in (typing.Union, types.UnionType):
            rest = [arg for arg in args if arg is not type(None)]
            if len(rest) != 1 or len(args) != 2:
                problem = f"only 'X | None' unions are supported, got {annotation!r}"
                raise _schema_error(cls, f.name, problem)
            annotation, optional = rest[0], True
        spec = f.metadata.get(METADATA_KEY, ParamSpec())
        vtype = _check_spec(cls, f.name, _value_type(annotation, cls, f.name), spec)
        if f.default is not dataclasses.MISSING:
            has_default, default = True, f.default
        elif f.default_factory is not dataclasses.MISSING:
            has_default, default = True, f.default_factory()
        else:
            has_default, default = optional, None
        if optional and default is not None:
            problem = f"an optional key must default to None, not {default!r}"
            raise _schema_error(cls, f.name, problem)
        rows.append(FieldSchema(f.name, vtype, optional, spec, has_default, default))
    _ANALYSED[cls] = tuple(rows)
    return _ANALYSED[cls]


def format_number(value: object) -> str:
    """A number as a person would write it: ``0`` for ``0.0``, ``0.1`` for ``0.1``."""
    if isinstance(value, float) and value.is_integer() and abs(value) < 1e15:
        return str(int(value))
    return repr(value)


def range_text(spec: ParamSpec) -> str:
    """The bounds as text with the unit, e.g. ``">= 0 s and < 1 s"``, or ``""``."""
    unit = f" {spec.unit}" if spec.unit else ""
    return " and ".join(f"{op} {format_number(bound)}{unit}" for op, bound in spec.bounds())


def toml_literal(value: object) -> str:
    """A Python value spelled as in a TOML file (``true``, ``'a'``, ``[1, 2]``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_literal(item) for item in value) + "]"
    if dataclasses.is_dataclass(value):
        return "{...}"
    return repr(value)


def type_name(vtype: ValueType) -> str:
    """A short type name for docs: ``float``, ``float[3]``, ``str[]``, ``table``."""
    if vtype.kind == "choice":
        return "str" if all(isinstance(c, str) for c in vtype.choices) else "choice"
    if vtype.kind == "array" and vtype.element is not None:
        count = "" if vtype.length is None else str(vtype.length)
        return f"{type_name(vtype.element)}[{count}]"
    return vtype.kind


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _rows(cls: type, prefix: str, instance: object) -> list[list[str]]:
    rows: list[list[str]] = []
    for f in fields_of(cls):
        key = prefix + f.name
        if instance is not None:
            has_default, default = True, getattr(instance, f.name)
        else:
            has_default, default = f.has_default, f.default
        element = f.type.element
        if f.type.kind == "table" and f.type.table is not None:
            rows.extend(_rows(f.type.table, key + ".", default if has_default else None))
            continue
        if f.type.kind == "array" and element is not None and element.table is not None:
            rows.extend(_rows(element.table, key + "[].", None))
            continue
        choices = f.type.choices or (element.choices if element is not None else ())
        allowed = [range_text(f.spec)]
        allowed.append(", ".join(toml_literal(c) for c in (f.spec.allowed_choices() or choices)))
        if f.spec.min_length is not None:
            allowed.append(f"length >= {f.spec.min_length}")
        type_text = type_name(f.type) + (" (optional)" if f.optional else "")
        if not has_default:
            default_text = "required"
        else:
            default_text = "omitted" if default is None else f"`{toml_literal(default)}`"
        cells = [
            f"`{key}`",
            type_text,
            default_text,
            f.spec.unit,
            "; ".join(a for a in allowed if a),
            f.spec.source,
            f.spec.doc,
        ]
        rows.append([_cell(c) for c in cells])
    return rows


def describe(schema_cls: type) -> str:
    """A markdown table of every key of a schema, nested tables flattened to dotted keys.

    Columns: key, type, default, unit, allowed (range, choices, length), source, meaning.
    Keys of arrays of tables appear as ``name[].key``.
    """
    header = ["key", "type", "default", "unit", "allowed", "source", "meaning"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in _rows(schema_cls, "", None)]
    return "\n".join(lines) + "\n"
