"""Import rules that keep the core sans-IO and latsim free of the adapter.

import-linter enforces the same (``make contracts``); this checks the source directly, so
``pytest`` alone catches a violation too.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

EGM = Path(__file__).resolve().parents[1]
LATSIM = EGM.parents[1] / "latsim"
SANS_IO = ["latsim_egm/codec.py", "latsim_egm/session.py", "latsim_egm/proto/__init__.py"]
FORBIDDEN = {"socket", "select", "selectors", "time", "threading", "asyncio", "multiprocessing"}
FORBIDDEN |= {"concurrent", "simpy", "latsim.clock"}


def imported_modules(path: Path) -> set[str]:
    """Every module ``path`` imports, at any depth of the file (absolute names)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names.add(node.module)
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
    return names


def _hits(names: set[str], forbidden: set[str]) -> set[str]:
    return {n for n in names if any(n == f or n.startswith(f + ".") for f in forbidden)}


def test_nothing_in_latsim_imports_the_adapter() -> None:
    sources = sorted(LATSIM.rglob("*.py"))
    assert len(sources) > 10
    offenders = {
        str(p.relative_to(LATSIM.parent)): _hits(imported_modules(p), {"latsim_egm"})
        for p in sources
    }
    assert {k: v for k, v in offenders.items() if v} == {}


@pytest.mark.parametrize("relative", SANS_IO)
def test_sans_io_core_touches_no_socket_clock_or_thread(relative: str) -> None:
    assert _hits(imported_modules(EGM / relative), FORBIDDEN) == set()


def test_the_check_sees_imports_anywhere_in_a_file(tmp_path: Path) -> None:
    source = tmp_path / "m.py"
    source.write_text("def f():\n    import time\n    from latsim_egm import codec\n")
    assert _hits(imported_modules(source), FORBIDDEN) == {"time"}
    assert _hits(imported_modules(source), {"latsim_egm"}) == {"latsim_egm", "latsim_egm.codec"}
