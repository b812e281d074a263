"""Scenario configuration: strict TOML loading into frozen dataclasses with sourced defaults.

Declare each section as a frozen dataclass whose fields use :func:`param` (a value with
unit, range, choices and source) or :func:`section` (a nested table); then
:func:`load_scenario` reads a file (following ``extends``), :func:`to_mapping` and
:func:`content_hash` serialise and fingerprint the result, and :func:`describe` renders
the documentation table. A section's optional ``checks`` method returns the
:data:`Problem` pairs of constraints between its keys.
"""

from __future__ import annotations

from latsim.config.loader import (
    content_hash,
    deep_merge,
    load_scenario,
    parse_mapping,
    read_scenario,
    to_mapping,
)
from latsim.config.schema import (
    FieldSchema,
    ParamSpec,
    Problem,
    describe,
    fields_of,
    param,
    section,
)

__all__ = [
    "FieldSchema",
    "ParamSpec",
    "Problem",
    "content_hash",
    "deep_merge",
    "describe",
    "fields_of",
    "load_scenario",
    "param",
    "parse_mapping",
    "read_scenario",
    "section",
    "to_mapping",
]
