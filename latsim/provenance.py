"""Content hashes that say exactly what produced a derived artefact.

Every artefact latsim derives (a demo episode, a dataset, a fitted policy, a run's trace and
metrics, a sweep summary, a report) records a *key*: the SHA-256 of the canonical JSON of
everything that produced it. Two artefacts with equal keys came from equal inputs; an
artefact whose key differs from the one its inputs give now is stale and is recomputed,
never reused.

A key is built from three kinds of ingredient:

- the *parameters* that matter to the artefact (a part of the scenario, as plain values);
- the *keys of its inputs* (a policy's key names its dataset's key, a run's names the
  policy's);
- the *code version*: the installed latsim version and a digest of the package's own
  source files, so that a changed model, metric or executor makes old results stale too.

This module knows nothing of scenarios; :mod:`latsim.sim.keys` says which parameters each
artefact depends on.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from functools import cache
from pathlib import Path
from typing import Any

import latsim

KEY_LENGTH = 16
"""Hex digits of a key as written into file and directory names (64 bits)."""


def canonical_json(value: Any) -> str:
    """*value* as JSON with sorted keys and no spaces: equal values give equal text.

    :raises TypeError: *value* holds something JSON cannot represent.
    """
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=True)


def digest(value: Any) -> str:
    """The full SHA-256 hex digest of :func:`canonical_json` of *value*."""
    return hashlib.sha256(canonical_json(value).encode("ascii")).hexdigest()


def short_key(value: Any) -> str:
    """The first :data:`KEY_LENGTH` hex digits of :func:`digest` (for names on disk)."""
    return digest(value)[:KEY_LENGTH]


@cache
def source_digest() -> str:
    """SHA-256 over the relative path and bytes of every ``.py`` file of the package.

    Computed once per process (about a millisecond); a changed source file changes it.
    """
    root = Path(latsim.__file__).resolve().parent
    hasher = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        hasher.update(path.relative_to(root).as_posix().encode())
        hasher.update(b"\0")
        hasher.update(path.read_bytes())
        hasher.update(b"\0")
    return hasher.hexdigest()


def code_version() -> str:
    """``<latsim version>+src.<12 hex digits of the source digest>``."""
    return f"{latsim.__version__}+src.{source_digest()[:12]}"


def files_digest(paths: list[Path]) -> str:
    """SHA-256 over the names and bytes of *paths*, in the order given.

    :raises OSError: a file cannot be read.
    """
    hasher = hashlib.sha256()
    for path in paths:
        hasher.update(path.name.encode())
        hasher.update(b"\0")
        hasher.update(path.read_bytes())
        hasher.update(b"\0")
    return hasher.hexdigest()


def differences(
    recorded: Mapping[str, Any], current: Mapping[str, Any], *, prefix: str = "", limit: int = 5
) -> list[str]:
    """Dotted keys whose values differ between two nested mappings, as readable lines.

    ``["camera.width_px: 320 -> 160", "policy.k: (absent) -> 1"]``; at most *limit* lines,
    the last one saying how many more there are.
    """
    lines: list[str] = []
    _collect(recorded, current, prefix, lines)
    if len(lines) > limit:
        return [*lines[: limit - 1], f"... and {len(lines) - limit + 1} more"]
    return lines


def _collect(a: Mapping[str, Any], b: Mapping[str, Any], prefix: str, out: list[str]) -> None:
    for key in sorted(set(a) | set(b)):
        name = f"{prefix}{key}"
        left, right = a.get(key, _ABSENT), b.get(key, _ABSENT)
        if isinstance(left, Mapping) and isinstance(right, Mapping):
            _collect(left, right, f"{name}.", out)
        elif canonical_json(_plain(left)) != canonical_json(_plain(right)):
            out.append(f"{name}: {_show(left)} -> {_show(right)}")


class _Absent:
    def __repr__(self) -> str:
        return "(absent)"


_ABSENT = _Absent()


def _plain(value: Any) -> Any:
    if value is _ABSENT:
        return "\0absent"
    if isinstance(value, tuple):
        return list(value)
    return value


def _show(value: Any) -> str:
    if value is _ABSENT:
        return "(absent)"
    return canonical_json(_plain(value))
