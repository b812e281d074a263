"""The latsim error hierarchy: one root, a few kinds that also subclass builtins.

::

    LatsimError
    ├── ConfigError(ValueError)        bad scenario, parameter or file contents
    ├── InvalidChunkError(ValueError)  an action chunk that cannot be executed
    ├── TimeWentBackwards(ValueError)  a clock or executor asked to move back in time
    ├── DataError(ValueError)          a dataset, episode or trace that is malformed
    └── Interrupted                    SIGINT / SIGTERM stopped a long command cleanly

Every message says what was expected and what was found.
"""

from __future__ import annotations


class LatsimError(Exception):
    """Root of every error latsim raises on purpose."""


class ConfigError(LatsimError, ValueError):
    """A parameter, scenario key or file holds a value that is not allowed."""


class InvalidChunkError(LatsimError, ValueError):
    """An action chunk is malformed (shape, finiteness, period) or cannot be accepted now."""


class TimeWentBackwards(LatsimError, ValueError):
    """A time given to a clock or an executor is earlier than one it has already seen."""


class DataError(LatsimError, ValueError):
    """A dataset, episode or trace on disk is missing, incomplete or malformed."""


class Interrupted(LatsimError):
    """A signal (SIGINT or SIGTERM) stopped a command after it cleaned up.

    :param signal_number: the signal that arrived.
    :param message: one line for the user, e.g. how to resume.
    """

    def __init__(self, signal_number: int, message: str = "") -> None:
        text = message or f"interrupted by signal {signal_number}"
        # both in args: SimPy re-raises a process's error as type(e)(*e.args), pickle too
        super().__init__(signal_number, text)
        self.signal_number = signal_number
        self.message = text

    def __str__(self) -> str:
        return self.message

    @property
    def exit_code(self) -> int:
        """The shell convention: 128 + the signal number (130 for SIGINT, 143 for SIGTERM)."""
        return 128 + self.signal_number
