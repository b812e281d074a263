"""Strict loading of scenario TOML files into trees of frozen dataclasses, and back.

Every problem is a :class:`~latsim.errors.ConfigError` whose lines read
``<file>: <dotted.key>: <what is allowed>, got <what was found>``; all problems of a file
are reported at once. A file may start with ``extends = "other.toml"`` (relative to the
file): the other file is read first and this file's keys win, tables merged key by key.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import json
import tomllib
from collections.abc import Mapping
from datetime import date, datetime, time
from pathlib import Path
from typing import Any, TypeVar

from latsim.config.schema import (
    CHECKS_METHOD,
    FieldSchema,
    ParamSpec,
    ValueType,
    fields_of,
    format_number,
    range_text,
    toml_literal,
)
from latsim.errors import ConfigError, LatsimError

T = TypeVar("T")
KeyPath = tuple[str, ...]

_PLURALS = {
    "bool": "booleans",
    "int": "integers",
    "float": "floats",
    "str": "strings",
    "choice": "values",
    "array": "arrays",
    "table": "tables",
}


class _Invalid(Exception):
    """Internal: the complete messages of one or more problems found below a key."""

    def __init__(self, messages: list[str]) -> None:
        super().__init__(messages)
        self.messages = messages


@dataclasses.dataclass(frozen=True, slots=True)
class _Context:
    """Which file each key came from, so a message names the file the user must edit."""

    origins: Mapping[KeyPath, str]
    default: str

    def source(self, path: KeyPath) -> str:
        """The file that set the key at *path*, or the nearest table above it."""
        for end in range(len(path), 0, -1):
            if path[:end] in self.origins:
                return self.origins[path[:end]]
        return self.default

    def fail(self, path: KeyPath, key: str, problem: str) -> _Invalid:
        source = self.source(path)
        return _Invalid([f"{source}: {key}: {problem}" if key else f"{source}: {problem}"])

    def fail_keys(self, path: KeyPath, key: str, names: tuple[str, ...], problem: str) -> str:
        """A problem of several keys; the file named is the one the user most likely edits:
        the overrides, else the file loaded, else the one that set the first key."""
        sources = [self.source((*path, *name.split("."))) for name in names]
        preferred = [s for s in ("overrides", self.default) if s in sources]
        shown = ", ".join(_join(key, name) for name in names)
        return f"{(preferred or sources)[0]}: {shown}: {problem}"


def _show(value: object) -> str:
    if isinstance(value, bool):
        return f"boolean {toml_literal(value)}"
    if isinstance(value, int):
        return f"integer {value}"
    if isinstance(value, float):
        return f"float {value!r}"
    if isinstance(value, str):
        return f"string {value!r}"
    if isinstance(value, Mapping):
        return f"table with keys {', '.join(map(repr, value)) or '(none)'}"
    if isinstance(value, (list, tuple)):
        text = toml_literal(value) if all(not isinstance(v, Mapping) for v in value) else "[...]"
        return f"array {text if len(text) <= 60 else text[:57] + '...'}"
    if isinstance(value, (datetime, date, time)):
        return f"{type(value).__name__} {value.isoformat()}"
    return f"{type(value).__name__} {value!r}"


def _expected(vtype: ValueType, spec: ParamSpec, plural: bool = False) -> str:
    unit = f" in {spec.unit}" if spec.unit and vtype.kind in ("int", "float") else ""
    if vtype.kind == "array" and vtype.element is not None:
        count = "" if vtype.length is None else f"{vtype.length} "
        return f"an array of {count}{_expected(vtype.element, spec, plural=True)}"
    if plural:
        return _PLURALS[vtype.kind] + unit
    names = {
        "bool": "a boolean (true or false)",
        "int": "an integer",
        "float": "a float",
        "str": "a string",
        "choice": "one of the allowed values",
        "table": "a table",
    }
    return names[vtype.kind] + unit


def _check_choice(value: object, choices: tuple[object, ...]) -> None:
    # compare types too: TOML's true must not pass for a choice of 1
    if not any(type(value) is type(choice) and value == choice for choice in choices):
        allowed = ", ".join(toml_literal(choice) for choice in choices)
        raise ValueError(
            f"expected one of the allowed values, got {_show(value)}; allowed: {allowed}"
        )


def _scalar(value: object, vtype: ValueType, spec: ParamSpec) -> object:
    """The converted value, or raise ValueError with the problem (no file or key)."""
    kind, number = vtype.kind, isinstance(value, (int, float)) and not isinstance(value, bool)
    ok = {
        "bool": isinstance(value, bool),
        "int": number and isinstance(value, int),
        "float": number,
        "str": isinstance(value, str),
    }
    if kind == "choice":
        _check_choice(value, vtype.choices)
        return value
    if not ok[kind]:
        raise ValueError(f"expected {_expected(vtype, spec)}, got {_show(value)}")
    if kind == "float":
        value = float(value)  # type: ignore[arg-type]
        if spec.finite and not abs(value) < float("inf"):
            raise ValueError(
                f"expected a finite float{' in ' + spec.unit if spec.unit else ''}, got {value!r}"
            )
    allowed = spec.allowed_choices()
    if allowed is not None:
        _check_choice(value, allowed)
    checks = {">=": float.__ge__, ">": float.__gt__, "<=": float.__le__, "<": float.__lt__}
    for op, bound in spec.bounds():
        if not checks[op](float(value), float(bound)):  # type: ignore[arg-type]
            raise ValueError(f"must be {range_text(spec)}, got {format_number(value)}")
    return value


def _value(
    value: object, vtype: ValueType, spec: ParamSpec, ctx: _Context, path: KeyPath, key: str
) -> object:
    if vtype.kind == "table" and vtype.table is not None:
        return _table(value, vtype.table, ctx, path, key)
    if vtype.kind != "array" or vtype.element is None:
        try:
            return _scalar(value, vtype, spec)
        except ValueError as exc:
            raise ctx.fail(path, key, str(exc)) from None
    if not isinstance(value, (list, tuple)):
        raise ctx.fail(path, key, f"expected {_expected(vtype, spec)}, got {_show(value)}")
    if vtype.length is not None and len(value) != vtype.length:
        raise ctx.fail(
            path,
            key,
            f"expected {_expected(vtype, spec)}, got {len(value)} elements: {_show(value)}",
        )
    if spec.min_length is not None and len(value) < spec.min_length:
        raise ctx.fail(
            path,
            key,
            f"expected {_expected(vtype, spec)} with at least "
            f"{spec.min_length} elements, got {len(value)}",
        )
    items, problems = [], []
    for index, item in enumerate(value):
        try:
            items.append(_value(item, vtype.element, spec, ctx, path, f"{key}[{index}]"))
        except _Invalid as exc:
            problems.extend(exc.messages)
    if problems:
        raise _Invalid(problems)
    return vtype.container(items)


def _field(value: object, f: FieldSchema, ctx: _Context, path: KeyPath, key: str) -> object:
    if value is None and f.optional:
        return None
    return _value(value, f.type, f.spec, ctx, path, key)


def _table(data: object, cls: type[T], ctx: _Context, path: KeyPath, key: str) -> T:
    schemas = {f.name: f for f in fields_of(cls)}
    if not isinstance(data, Mapping):
        raise ctx.fail(
            path, key, f"expected a table with keys {', '.join(schemas)}, got {_show(data)}"
        )
    problems: list[str] = []
    for name in data:
        if str(name) not in schemas:
            close = difflib.get_close_matches(str(name), list(schemas), n=3, cutoff=0.6)
            hint = f" (did you mean {' or '.join(map(repr, close))}?)" if close else ""
            where = f"'{key}'" if key else "the top level"
            problems.extend(
                ctx.fail(
                    (*path, str(name)),
                    _join(key, str(name)),
                    f"unknown key{hint}; allowed keys in {where}: " + ", ".join(schemas),
                ).messages
            )
    kwargs: dict[str, object] = {}
    for name, f in schemas.items():
        sub_key, sub_path = _join(key, name), (*path, name)
        if name not in data:
            if f.required:
                problems.extend(
                    ctx.fail(
                        path, sub_key, "missing required key, expected " + _expected(f.type, f.spec)
                    ).messages
                )
            continue
        try:
            kwargs[name] = _field(data[name], f, ctx, sub_path, sub_key)
        except _Invalid as exc:
            problems.extend(exc.messages)
    if problems:
        raise _Invalid(problems)
    try:
        instance = cls(**kwargs)
    except (LatsimError, ValueError) as exc:  # cross-key checks in __post_init__
        raise ctx.fail(path, key, str(exc)) from None
    checks = getattr(instance, CHECKS_METHOD, None)
    if callable(checks):
        for keys, problem in checks():
            names = (keys,) if isinstance(keys, str) else tuple(keys)
            problems.append(ctx.fail_keys(path, key, names, problem))
    if problems:
        raise _Invalid(problems)
    return instance


def _join(key: str, name: str) -> str:
    return f"{key}.{name}" if key else name


def _parse(data: object, schema_cls: type[T], ctx: _Context) -> T:
    fields_of(schema_cls)  # schema errors are the programmer's, raise them unwrapped
    try:
        return _table(data, schema_cls, ctx, (), "")
    except _Invalid as exc:
        if len(exc.messages) == 1:
            raise ConfigError(exc.messages[0]) from None
        lines = "\n".join("  " + message for message in exc.messages)
        raise ConfigError(f"{len(exc.messages)} problems in the scenario:\n{lines}") from None


def parse_mapping(
    data: Mapping[str, Any], schema_cls: type[T], source_name: str = "<mapping>"
) -> T:
    """Validate a mapping (e.g. parsed TOML) into an instance of ``schema_cls``.

    :param data: nested mapping of keys to values; tables are mappings, arrays lists.
    :param schema_cls: the frozen dataclass of the top-level table.
    :param source_name: what messages call the origin of ``data`` (usually a file name).
    :raises ConfigError: listing every unknown, missing, mistyped or out-of-range key.
    """
    return _parse(data, schema_cls, _Context({}, source_name))


def deep_merge(base: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    """A new mapping: ``base`` with ``override``'s keys winning; tables merge recursively.

    Arrays (including arrays of tables) are replaced, not concatenated.
    """
    merged = dict(base)
    for key, value in override.items():
        if isinstance(value, Mapping) and isinstance(merged.get(key), Mapping):
            merged[key] = deep_merge(merged[key], value)
        else:
            merged[key] = value
    return merged


def _record(
    data: Mapping[str, Any], prefix: KeyPath, source: str, origins: dict[KeyPath, str]
) -> None:
    for key, value in data.items():
        origins[(*prefix, key)] = source
        if isinstance(value, Mapping):
            _record(value, (*prefix, key), source, origins)


def _read(
    path: Path, name: str, chain: tuple[tuple[Path, str], ...]
) -> tuple[dict[str, Any], dict[KeyPath, str]]:
    try:
        with path.open("rb") as handle:
            data = tomllib.load(handle)
    except FileNotFoundError:
        raise ConfigError(f"{name}: scenario file not found") from None
    except OSError as exc:
        raise ConfigError(f"{name}: cannot read the scenario file: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{name}: invalid TOML: {exc}") from None
    parent = data.pop("extends", None)
    origins: dict[KeyPath, str] = {}
    if parent is not None:
        if not isinstance(parent, str):
            raise ConfigError(
                f"{name}: extends: expected a string, the path of another TOML "
                f"file relative to this one, got {_show(parent)}"
            )
        parent_path = path.parent / parent
        here = (*chain, (path.resolve(), name))
        if parent_path.resolve() in {resolved for resolved, _ in here}:
            cycle = " -> ".join([shown for _, shown in here] + [str(parent_path)])
            raise ConfigError(f"{name}: extends: cycle of extended files: {cycle}")
        if not parent_path.is_file():
            raise ConfigError(
                f"{name}: extends: file {parent!r} not found (looked for {parent_path})"
            )
        base, origins = _read(parent_path, str(parent_path), here)
        data = deep_merge(base, own := data)
    else:
        own = data
    _record(own, (), name, origins)  # recorded last: the child's keys are the child's
    return data, origins


def read_scenario(path: str | Path) -> dict[str, Any]:
    """The raw mapping of a scenario file with its ``extends`` chain merged in."""
    return _read(Path(path), str(path), ())[0]


def load_scenario(
    path: str | Path, schema_cls: type[T], overrides: Mapping[str, Any] | None = None
) -> T:
    """Read, merge (``extends``), validate and build a scenario.

    :param path: the TOML file; messages name it (or the extended file a bad key came from).
    :param schema_cls: the frozen dataclass of the top-level table.
    :param overrides: nested keys merged over the file last (e.g. a sweep's grid point);
        messages call their origin ``overrides``.
    :raises ConfigError: for an unreadable file, a TOML syntax error (with tomllib's line and
        column), a bad ``extends`` or cycle, and every invalid key.
    """
    data, origins = _read(Path(path), str(path), ())
    if overrides:
        data = deep_merge(data, overrides)
        _record(overrides, (), "overrides", origins)
    return _parse(data, schema_cls, _Context(origins, str(path)))


def _plain(value: object, vtype: ValueType) -> object:
    if vtype.kind == "table":
        return to_mapping(value)
    if vtype.kind == "array" and vtype.element is not None and isinstance(value, (list, tuple)):
        return [_plain(item, vtype.element) for item in value]
    if vtype.kind == "float" and isinstance(value, int) and not isinstance(value, bool):
        return float(value)  # an instance built in code with 20 hashes like a file's 20.0
    return value


def to_mapping(instance: object) -> dict[str, Any]:
    """The plain, TOML-writable mapping of a scenario instance (``None`` keys left out).

    ``parse_mapping(to_mapping(x), type(x)) == x`` for every valid ``x``.
    """
    if not dataclasses.is_dataclass(instance) or isinstance(instance, type):
        raise ConfigError(f"to_mapping: expected a scenario dataclass instance, got {instance!r}")
    mapping: dict[str, Any] = {}
    for f in fields_of(type(instance)):
        value = getattr(instance, f.name)
        if value is not None:
            mapping[f.name] = _plain(value, f.type)
    return mapping


def content_hash(instance: object) -> str:
    """The sha256 hex digest of the canonical JSON of :func:`to_mapping` (sorted keys).

    Equal scenarios hash equal whatever the key order of their files; any value change
    (including ``1.0`` to ``1.0000001``) changes the hash.
    """
    text = json.dumps(
        to_mapping(instance),
        sort_keys=True,
        separators=(",", ":"),
        ensure_ascii=True,
        allow_nan=True,
    )
    return hashlib.sha256(text.encode("ascii")).hexdigest()
