"""The error hierarchy: Interrupted survives being rebuilt from its args (SimPy, pickle)."""

from __future__ import annotations

import pickle
import signal

from latsim.errors import Interrupted, LatsimError


def test_interrupted_rebuilt_from_its_args_keeps_signal_and_message() -> None:
    original = Interrupted(signal.SIGTERM, "interrupted by SIGTERM; nothing written")
    # SimPy re-raises an exception from a process as type(exc)(*exc.args)
    for copy in (type(original)(*original.args), pickle.loads(pickle.dumps(original))):
        assert isinstance(copy, LatsimError)
        assert copy.signal_number == signal.SIGTERM
        assert copy.exit_code == 143
        assert str(copy) == "interrupted by SIGTERM; nothing written"


def test_interrupted_has_a_default_message() -> None:
    assert str(Interrupted(signal.SIGINT)) == f"interrupted by signal {int(signal.SIGINT)}"
    assert Interrupted(signal.SIGINT).exit_code == 130
