"""The interruptible process pool, with cheap tasks: results, errors, signals, parent death."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from latsim.atomic import TEMP_PREFIX, write_file_atomic
from latsim.errors import ConfigError, Interrupted
from latsim.sweep.pool import InterruptiblePool, WorkerDied, guard_parent

linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")


# -- tasks (module level, so that they pickle by reference) ---------------------------------


def square(x: int) -> int:
    return x * x


def nap(seconds: float, value: int) -> int:
    time.sleep(seconds)
    return value


def fail_on(x: int, bad: int) -> int:
    if x == bad:
        raise ConfigError(f"task {x} is bad")
    return x


def unpicklable(x: int) -> object:
    return lambda: x


def die(code: int) -> int:
    os._exit(code)


def interrupt_myself(x: int) -> int:
    os.kill(os.getpid(), signal.SIGINT)  # as a Ctrl-C reaching the whole process group
    time.sleep(0.1)
    return os.getpid()


def spin(seconds: float, value: int) -> int:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        pass
    return value


def write_slowly(path: str) -> None:
    def write(temporary: Path) -> None:
        temporary.write_bytes(b"half of it")
        time.sleep(30)
        temporary.write_bytes(b"all of it")

    write_file_atomic(path, write)


# -- helpers ----------------------------------------------------------------------------------


def gone(pid: int) -> bool:
    """True once *pid* has exited (a zombie nobody reaps counts as gone)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return True
    return state in ("Z", "X")


def wait_until(condition: Callable[[], bool], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.05)
    return condition()


@pytest.fixture
def sigint_raises() -> Iterator[None]:
    """SIGINT raises KeyboardInterrupt here even if pytest was started with it ignored."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


def signal_later(signal_number: int, when: Callable[[], bool]) -> threading.Thread:
    """Send *signal_number* to this process as soon as *when* holds (checked every 20 ms)."""

    def watch() -> None:
        if wait_until(when, 30.0):
            os.kill(os.getpid(), signal_number)

    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    return thread


# -- results and errors -----------------------------------------------------------------------


@pytest.mark.parametrize("workers", [0, 1, 3])
def test_every_result_is_delivered_once(workers: int) -> None:
    with InterruptiblePool(workers) as pool:
        results = dict(pool.imap_unordered(square, [(i,) for i in range(10)]))
        assert len(pool.pids) == min(workers, 10)
    assert results == {i: i * i for i in range(10)}
    assert pool.pids == []


@linux_only
def test_a_task_error_is_raised_with_its_remote_traceback_and_the_workers_stop() -> None:
    pids: list[int] = []

    def run() -> None:
        with InterruptiblePool(2) as pool:
            for _ in pool.imap_unordered(fail_on, [(i, 3) for i in range(6)]):
                pids[:] = pool.pids

    with pytest.raises(ConfigError, match="task 3 is bad") as info:
        run()
    assert "fail_on" in str(info.value.__cause__)
    assert pids
    assert all(gone(pid) for pid in pids)


def test_a_result_that_does_not_pickle_is_an_error_not_a_hang() -> None:
    with pytest.raises(RuntimeError, match="cannot be sent back"), InterruptiblePool(2) as pool:
        list(pool.imap_unordered(unpicklable, [(1,), (2,)]))


def test_a_worker_that_dies_is_reported_with_the_task_it_was_running() -> None:
    died = r"exit status 3\) while running the-bad-one"
    with pytest.raises(WorkerDied, match=died), InterruptiblePool(2) as pool:
        list(pool.imap_unordered(die, [(3,), (3,)], names=["the-bad-one", "the-bad-one"]))


def test_workers_ignore_sigint(sigint_raises: None) -> None:
    with InterruptiblePool(2) as pool:
        pids = dict(pool.imap_unordered(interrupt_myself, [(i,) for i in range(4)]))
    assert len(pids) == 4


def test_the_sigterm_handler_is_restored_after_the_pool() -> None:
    def mine(signal_number: int, frame: object) -> None:
        pass

    previous = signal.signal(signal.SIGTERM, mine)
    try:
        with InterruptiblePool(1) as pool:
            assert signal.getsignal(signal.SIGTERM) not in (mine, signal.SIG_DFL)
            list(pool.imap_unordered(square, [(1,), (2,)]))
        assert signal.getsignal(signal.SIGTERM) is mine
    finally:
        signal.signal(signal.SIGTERM, previous)


# -- interruption -------------------------------------------------------------------------------


@pytest.mark.wallclock
@linux_only
@pytest.mark.parametrize("signal_number", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_stops_the_pool_within_seconds_and_keeps_what_finished(
    signal_number: int, sigint_raises: None
) -> None:
    tasks = [(0.0, 0), *[(30.0, i) for i in range(1, 8)]]  # one quick task, the rest slow
    delivered: list[int] = []
    pids: list[int] = []

    def run() -> None:
        with InterruptiblePool(2) as pool:
            for index, _ in pool.imap_unordered(nap, tasks):
                delivered.append(index)
                wait_until(lambda: len(pool.pids) == 2, 5.0)
                pids[:] = pool.pids
                os.kill(os.getpid(), signal_number)  # acted on when the loop asks for more

    started = time.monotonic()
    with pytest.raises(Interrupted) as info:
        run()
    assert time.monotonic() - started < 4.0
    assert info.value.signal_number == signal_number
    assert info.value.exit_code == 128 + signal_number
    assert delivered == [0]
    assert len(pids) == 2
    assert all(gone(pid) for pid in pids)


class SignalOnDeletion:
    """Raises a signal in ``__del__``, where Python would ignore an exception raised by the
    handler (as it does in at-fork hooks: a signal while a worker starts)."""

    def __init__(self, signal_number: int) -> None:
        self.signal_number = signal_number

    def __del__(self) -> None:
        signal.raise_signal(self.signal_number)


@pytest.mark.wallclock
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
@pytest.mark.parametrize("signal_number", [signal.SIGINT, signal.SIGTERM])
@pytest.mark.parametrize("workers", [0, 2])
def test_a_signal_whose_exception_python_swallowed_still_stops_the_pool(
    workers: int, signal_number: int, sigint_raises: None
) -> None:
    def run() -> None:
        with InterruptiblePool(workers) as pool:
            for _ in pool.imap_unordered(nap, [(0.0, 0), *[(30.0, i) for i in range(1, 4)]]):
                SignalOnDeletion(signal_number)  # deleted at once

    started = time.monotonic()
    with pytest.raises(Interrupted) as info:
        run()
    assert time.monotonic() - started < 4.0
    assert info.value.signal_number == signal_number


@pytest.mark.wallclock
@linux_only
def test_a_signal_while_the_parent_waits_stops_the_running_tasks() -> None:
    pids: list[int] = []

    def run() -> None:
        with InterruptiblePool(2) as pool:

            def both_started() -> bool:
                pids[:] = pool.pids
                return len(pids) == 2

            signal_later(signal.SIGTERM, both_started)
            list(pool.imap_unordered(nap, [(30.0, i) for i in range(4)]))

    started = time.monotonic()
    with pytest.raises(Interrupted, match="SIGTERM"):
        run()
    assert time.monotonic() - started < 4.0
    assert len(pids) == 2
    assert all(gone(pid) for pid in pids)


@pytest.mark.wallclock
def test_a_signal_stops_a_task_running_in_process() -> None:
    def run() -> None:
        with InterruptiblePool(0) as pool:
            signal_later(signal.SIGTERM, lambda: time.monotonic() - started > 0.2)
            list(pool.imap_unordered(spin, [(30.0, 1), (30.0, 2)]))

    started = time.monotonic()
    with pytest.raises(Interrupted, match="SIGTERM"):
        run()
    assert time.monotonic() - started < 4.0


@pytest.mark.wallclock
@linux_only
def test_a_worker_stopped_mid_write_leaves_neither_a_partial_nor_a_temporary_file(
    tmp_path: Path,
) -> None:
    target = tmp_path / "result.bin"

    def writing() -> bool:
        return any(p.name.startswith(TEMP_PREFIX) for p in tmp_path.iterdir())

    def run() -> None:
        with InterruptiblePool(2) as pool:
            signal_later(signal.SIGTERM, writing)
            list(pool.imap_unordered(write_slowly, [(str(target),), (str(tmp_path / "other"),)]))

    with pytest.raises(Interrupted):
        run()
    assert list(tmp_path.iterdir()) == []


# -- parent death -------------------------------------------------------------------------------

PARENT = """
import time
from latsim.sweep.pool import InterruptiblePool
def nap(seconds, value):
    time.sleep(seconds)
    return value
with InterruptiblePool(2) as pool:
    for index, _ in pool.imap_unordered(nap, [(0.0, 0), (60.0, 1), (60.0, 2)]):
        print(" ".join(map(str, pool.pids)), flush=True)
        time.sleep(60)
"""

GUARDED_CHILD = """
import os, time
from latsim.sweep.pool import guard_parent
parent = os.getpid()
child = os.fork()
if child == 0:
    guard_parent(parent, poll_s=0.1, death_signal=False)
    time.sleep(60)
    os._exit(0)
print(child, flush=True)
time.sleep(60)
"""


def run_parent(script: str) -> tuple[subprocess.Popen[str], list[int]]:
    process = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(script)], stdout=subprocess.PIPE, text=True
    )
    assert process.stdout is not None
    line = process.stdout.readline()
    return process, [int(pid) for pid in line.split()]


@pytest.mark.wallclock
@linux_only
@pytest.mark.parametrize("script", [PARENT, GUARDED_CHILD], ids=["pool", "polling-fallback"])
def test_workers_die_within_seconds_when_the_parent_is_killed(script: str) -> None:
    parent, pids = run_parent(script)
    try:
        assert pids
        assert not any(gone(pid) for pid in pids)
        parent.kill()
        parent.wait()
        assert wait_until(lambda: all(gone(pid) for pid in pids), 3.0)
    finally:
        parent.kill()
        for pid in pids:
            if not gone(pid):
                os.kill(pid, signal.SIGKILL)


def test_a_worker_whose_parent_is_already_gone_exits_at_once() -> None:
    child = os.fork()
    if child == 0:  # pragma: no cover - runs in the child
        try:
            guard_parent(os.getppid() + 1, death_signal=False)  # not the parent: "gone"
        finally:
            os._exit(0)
    _, status = os.waitpid(child, 0)
    assert os.waitstatus_to_exitcode(status) == 70
