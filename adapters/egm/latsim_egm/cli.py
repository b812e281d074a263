"""The ``latsim-egm`` command line.

For now only ``--version`` and ``--help``; the ``run``, ``virtual-controller`` and
``calibrate`` subcommands are added as they are built, each as a subparser with a
``handler``. Every user error is one line on stderr (``latsim-egm: error: ...``) and exit 2,
like ``latsim``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from importlib import metadata
from typing import NoReturn

from latsim.errors import LatsimError

from latsim_egm import __version__


class UsageError(Exception):
    """A command line argparse rejects; the message is one line naming the flag."""


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (no usage block)."""

    def error(self, message: str) -> NoReturn:
        raise UsageError(f"{self.prog}: error: {message} (see {self.prog} --help)")


def _version_text() -> str:
    def version_of(distribution: str) -> str:
        try:
            return metadata.version(distribution)
        except metadata.PackageNotFoundError:
            return "not installed"

    return (
        f"latsim-egm {__version__} (latsim {version_of('latsim')}, "
        f"protobuf {version_of('protobuf')})"
    )


def build_parser() -> argparse.ArgumentParser:
    """The argument parser; subcommands register a ``handler(args) -> int`` default."""
    parser = _Parser(
        prog="latsim-egm",
        description=(
            "ABB Externally Guided Motion (EGM) adapter for latsim: runs latsim's executors "
            "against an IRC5 / OmniCore controller or a virtual one."
        ),
    )
    parser.add_argument("--version", action="version", version=_version_text())
    parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the process exit code (0, or 2 on error)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except UsageError as exc:
        print(exc, file=sys.stderr)
        return 2
    handler: Callable[[argparse.Namespace], int] | None = getattr(args, "handler", None)
    if handler is None:
        print(parser.format_usage().rstrip(), file=sys.stderr)
        print("latsim-egm: error: expected a COMMAND (none is available yet)", file=sys.stderr)
        return 2
    try:
        return handler(args)
    except LatsimError as exc:
        print(f"latsim-egm: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
