"""An interruptible process pool: stops promptly on SIGINT / SIGTERM and leaves no orphans.

:class:`InterruptiblePool` runs picklable tasks in worker processes (or, with
``workers=0``, one after the other in the calling process) and hands each result back as
soon as it is ready::

    with InterruptiblePool(workers=4) as pool:
        for index, result in pool.imap_unordered(function, [(a, b), (c, d)]):
            ...                               # results that finished are delivered here

The contract:

- **Signals.** While the ``with`` block runs, SIGINT and SIGTERM stop the pool: nothing
  more is started, the tasks not yet started are dropped, the running workers get SIGTERM,
  then SIGKILL after ``grace_s``, and the block raises :class:`latsim.errors.Interrupted`
  with the signal's number (exit code 130 / 143). Results handed out before the signal stay
  handed out, so the caller can record what finished: it catches ``Interrupted``, does so,
  and re-raises. The pool installs its handlers on entry and restores the previous ones on
  exit, from the main thread only, for SIGTERM unless it is ignored and for SIGINT only
  where it would raise ``KeyboardInterrupt`` (an ignored or custom handler is left alone).
  With workers, a handler only notes the signal; the pool acts on it within a tenth of a
  second while it waits for results, or when the caller's loop body asks for the next one
  (so no exception is raised at a random point: Python would swallow and print one raised
  in an at-fork hook, i.e. while a worker starts). With ``workers=0`` the handler raises,
  interrupting the running task (a ``KeyboardInterrupt`` or a private ``BaseException``
  that no ``except Exception`` catches). A second signal while the workers are being
  stopped only hurries them to SIGKILL.
- **Workers.** A worker ignores SIGINT (a Ctrl-C reaches the whole process group; the
  parent coordinates, so the workers print no tracebacks of their own). On SIGTERM it
  raises ``SystemExit`` inside the running task, so cleanup handlers run (the atomic
  writers of :mod:`latsim.atomic` remove their temporary files) and a file is either
  complete under its final name or absent.
- **No orphans.** Workers die with their parent, however it dies (even ``kill -9``): on
  Linux through ``prctl(PR_SET_PDEATHSIG, SIGKILL)``, checked against the expected parent
  pid right after it is set (the parent may have died before); everywhere through a
  daemon thread that polls ``os.getppid()`` every ``parent_poll_s`` and exits the worker
  when the parent is gone. ``PR_SET_PDEATHSIG`` fires when the *thread* that started the
  worker ends, so use a pool only from the thread that entered it.
- **Errors.** An exception raised by a task is re-raised in the parent (its remote
  traceback as ``__cause__``) after the other workers are stopped. A worker that dies
  without an answer raises :class:`WorkerDied`.

Workers are forked on Linux (fast to start; they inherit the parent's imported modules and
module globals, so a task must not rely on module state the parent may have set for
something else) and started the platform's default way elsewhere; they live as long as
the pool and run one task at a time, so tasks not yet started are only in the parent.
"""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing
import multiprocessing.connection
import multiprocessing.process
import os
import signal
import sys
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from types import FrameType, TracebackType
from typing import Any, TypeVar

from latsim.errors import Interrupted, LatsimError

__all__ = ["InterruptiblePool", "WorkerDied", "guard_parent"]

R = TypeVar("R")

_PR_SET_PDEATHSIG = 1
"""From <linux/prctl.h>."""

_PARENT_GONE_EXIT = 70
"""Exit status of a worker that found its parent gone (sysexits' EX_SOFTWARE)."""

_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)

_WAKE_S = 0.1
"""Longest wait for results before the parent looks at signals again."""


def default_workers(jobs: int | None) -> int:
    """The worker processes of a sweep or a report: *jobs*, default the CPU count."""
    return jobs if jobs is not None else max(1, os.cpu_count() or 1)


def install_stop_handlers(handler: Callable[[int, FrameType | None], None]) -> dict[int, Any]:
    """Install *handler* for SIGTERM unless it is ignored, and for SIGINT only where it
    would raise ``KeyboardInterrupt`` (an ignored or custom handler is left alone); call
    from the main thread. Returns the handlers replaced, for :func:`restore_handlers`."""
    previous: dict[int, Any] = {}
    for number in _STOP_SIGNALS:
        current = signal.getsignal(number)
        if current is signal.default_int_handler or (
            number == signal.SIGTERM and current is not signal.SIG_IGN
        ):
            previous[number] = current
            signal.signal(number, handler)
    return previous


def restore_handlers(previous: dict[int, Any]) -> None:
    """Put back the handlers :func:`install_stop_handlers` replaced (and forget them)."""
    for number, handler in previous.items():
        signal.signal(number, signal.SIG_DFL if handler is None else handler)
    previous.clear()


class WorkerDied(LatsimError, RuntimeError):
    """A worker process ended without answering (killed, out of memory, ``os._exit``).

    :param pid: the worker's process id.
    :param task: what it was running, or None if it was idle.
    :param exitcode: its exit status (negative: the signal that killed it).
    """

    def __init__(self, pid: int, task: str | None, exitcode: int | None) -> None:
        if exitcode is not None and exitcode < 0:
            how = f"killed by signal {-exitcode} ({_signal_name(-exitcode)})"
        else:
            how = f"exit status {exitcode}"
        doing = f"while running {task}" if task is not None else "while idle"
        super().__init__(
            f"worker process {pid} died ({how}) {doing}; rerun the same command to resume"
        )
        self.pid = pid
        self.task = task
        self.exitcode = exitcode


class _RemoteTraceback(Exception):
    """The formatted traceback of an exception raised in a worker (set as its cause)."""

    def __init__(self, text: str) -> None:
        super().__init__(text)
        self.text = text

    def __str__(self) -> str:
        return f'\n"""\n{self.text}"""'


class _SignalReceived(BaseException):
    """Raised by the pool's SIGTERM handler; a BaseException so that no ``except
    Exception`` in a task swallows it. The pool turns it into :class:`Interrupted`."""

    def __init__(self, signal_number: int) -> None:
        super().__init__(signal_number)
        self.signal_number = signal_number


def _signal_name(number: int) -> str:
    try:
        return signal.Signals(number).name
    except ValueError:
        return f"signal {number}"


def _signal_of(exc: BaseException | None) -> int | None:
    """The signal an exception stands for (KeyboardInterrupt is SIGINT), or None."""
    if isinstance(exc, KeyboardInterrupt):
        return int(signal.SIGINT)
    if isinstance(exc, _SignalReceived):
        return exc.signal_number
    return None


# -- in the worker ---------------------------------------------------------------------------


def _set_parent_death_signal() -> None:
    """Ask Linux to SIGKILL this process when its parent (thread) ends; no-op elsewhere."""
    if not sys.platform.startswith("linux"):
        return
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return
    prctl.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong]
    prctl.restype = ctypes.c_int
    prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)


def _watch_parent(parent_pid: int, poll_s: float) -> None:
    """Exit this process as soon as its parent is no longer *parent_pid* (it died and the
    process was re-parented). Runs in a daemon thread."""
    while True:
        time.sleep(poll_s)
        if os.getppid() != parent_pid:
            os._exit(_PARENT_GONE_EXIT)


def guard_parent(parent_pid: int, *, poll_s: float = 0.5, death_signal: bool = True) -> None:
    """Make the calling process die when its parent *parent_pid* dies.

    Sets the Linux parent-death signal (if *death_signal*), then exits at once if the
    parent is already gone (it may have died before the signal was set), then starts a
    daemon thread that polls ``os.getppid()`` every *poll_s* seconds, the portable fallback.
    Called first thing in every worker; public so that tests can exercise it alone.
    """
    if death_signal:
        _set_parent_death_signal()
    if os.getppid() != parent_pid:
        os._exit(_PARENT_GONE_EXIT)
    threading.Thread(
        target=_watch_parent, args=(parent_pid, poll_s), name="latsim-parent-watch", daemon=True
    ).start()


def _exit_on_signal(signal_number: int, frame: FrameType | None) -> None:
    raise SystemExit(128 + signal_number)


def _worker_main(
    conn: multiprocessing.connection.Connection, parent_pid: int, parent_poll_s: float
) -> None:
    """A worker: run the tasks the parent sends, one at a time, until it sends None."""
    guard_parent(parent_pid, poll_s=parent_poll_s)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _exit_on_signal)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOP_SIGNALS)  # blocked around the start
    while True:
        try:
            message = conn.recv()
        except EOFError:
            return
        if message is None:
            return
        index, function, args = message
        try:
            reply: tuple[int, bool, Any, str | None] = (index, True, function(*args), None)
        except Exception as exc:
            reply = (index, False, exc, traceback.format_exc())
        try:
            conn.send(reply)
        except Exception as exc:  # the result or the exception does not pickle
            substitute = RuntimeError(
                f"the task's {'result' if reply[1] else 'exception'} "
                f"cannot be sent back: {exc!r}; was {reply[2]!r}"
            )
            conn.send((index, False, substitute, reply[3] or traceback.format_exc()))


# -- in the parent ---------------------------------------------------------------------------


@dataclass(slots=True)
class _Worker:
    process: multiprocessing.process.BaseProcess
    conn: multiprocessing.connection.Connection
    task: int | None = None

    @property
    def pid(self) -> int:
        assert self.process.pid is not None
        return self.process.pid


class InterruptiblePool:
    """A process pool that a signal stops within seconds; see the module docstring.

    :param workers: worker processes (started as tasks need them); 0 runs the tasks in the
        calling process, one after the other, with the same signal handling.
    :param grace_s: how long stopped workers get to clean up after SIGTERM before SIGKILL.
    :param parent_poll_s: how often a worker checks that its parent is alive (the fallback
        where the Linux parent-death signal is not available).
    """

    def __init__(self, workers: int, *, grace_s: float = 2.0, parent_poll_s: float = 0.5) -> None:
        if workers < 0:
            raise ValueError(f"workers must be >= 0, got {workers}")
        self.workers = workers
        self.grace_s = grace_s
        self.parent_poll_s = parent_poll_s
        self._context = multiprocessing.get_context(
            "fork" if sys.platform.startswith("linux") else None
        )
        self._pool: list[_Worker] = []
        self._entered = False
        self._handles_signals = False
        self._previous: dict[int, Any] = {}  # handlers replaced while the pool runs
        self._pending: int | None = None  # the first stop signal that arrived
        self._stopping = False  # in __exit__: a signal is noted, not raised
        self._hurry = False  # a signal arrived while stopping: SIGKILL, no grace

    # -- lifetime ---------------------------------------------------------------------------

    def __enter__(self) -> InterruptiblePool:
        self._entered = True
        self._pending = None
        self._stopping = False
        self._hurry = False
        self._handles_signals = threading.current_thread() is threading.main_thread()
        if self._handles_signals:
            self._previous = install_stop_handlers(self._on_signal)
        return self

    def _on_signal(self, signal_number: int, frame: FrameType | None) -> None:
        """Note the signal; raise it only when the tasks run here (see the module doc)."""
        if self._pending is None:
            self._pending = signal_number
        if self._stopping:
            self._hurry = True
            return
        if self.workers > 0:
            return  # acted on by _check_signals
        if signal_number == signal.SIGINT:
            raise KeyboardInterrupt
        raise _SignalReceived(signal_number)

    def _check_signals(self) -> None:
        if self._pending is not None:
            raise _SignalReceived(self._pending)

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._stopping = True  # from here on a signal is only noted and hurries the stop
        try:
            if exc is None and self._pending is None:
                self._close()
            self._terminate()
        finally:
            self._entered = False
            restore_handlers(self._previous)
        if isinstance(exc, Interrupted):  # from a nested pool: it goes on as it is
            return
        signal_number = _signal_of(exc)
        if exc is None:
            signal_number = self._pending  # noted, its exception swallowed, or while closing
        if signal_number is not None:
            raise Interrupted(
                signal_number, f"interrupted by {_signal_name(signal_number)}"
            ) from None

    @property
    def pids(self) -> list[int]:
        """The process ids of the workers started so far and not yet stopped."""
        return [worker.pid for worker in self._pool]

    # -- running tasks ----------------------------------------------------------------------

    def imap_unordered(
        self,
        function: Callable[..., R],
        tasks: Sequence[tuple[Any, ...]],
        *,
        names: Sequence[str] | None = None,
    ) -> Iterator[tuple[int, R]]:
        """Run ``function(*tasks[i])`` for every i; yield ``(i, result)`` as each finishes.

        :param function: a picklable (module-level) function.
        :param tasks: the argument tuples, picklable.
        :param names: what each task is, for messages (default ``task <i>``).
        :raises Exception: the first exception a task raised.
        :raises WorkerDied: if a worker ended without answering.
        """
        if not self._entered:
            raise RuntimeError("use InterruptiblePool in a with block")
        label = (lambda i: names[i]) if names is not None else (lambda i: f"task {i}")
        if self.workers == 0:
            for index, args in enumerate(tasks):
                self._check_signals()
                yield index, function(*args)
            return
        queue = deque(enumerate(tasks))
        busy: dict[int, _Worker] = {}  # task index -> worker
        while queue or busy:
            while queue:
                worker = self._idle_worker()
                if worker is None:
                    break
                index, args = queue.popleft()
                worker.task = index
                busy[index] = worker
                try:
                    worker.conn.send((index, function, args))
                except OSError:  # it died since it last answered
                    raise self._died(worker, label) from None
            # a timeout, so that a signal delivered to another thread of this process is
            # handled (by the main thread, between two waits) within a fraction of a second
            ready = multiprocessing.connection.wait(
                [w.conn for w in busy.values()] + [w.process.sentinel for w in self._pool],
                timeout=_WAKE_S,
            )
            self._check_signals()
            for worker in list(self._pool):
                died = worker.process.sentinel in ready
                if worker.task is None:
                    if died:  # an idle worker has no reason to end
                        raise self._died(worker, label)
                    continue
                if not died and worker.conn not in ready:
                    continue
                try:
                    if not worker.conn.poll():  # ended without a word
                        raise EOFError
                    # a complete answer, or EOF if it died while sending one
                    index, ok, payload, remote = worker.conn.recv()
                except (EOFError, OSError):
                    raise self._died(worker, label) from None
                del busy[index]
                worker.task = None
                if not ok:
                    if remote is not None and isinstance(payload, BaseException):
                        payload.__cause__ = _RemoteTraceback(remote)
                    raise payload
                yield index, payload

    def _idle_worker(self) -> _Worker | None:
        for worker in self._pool:
            if worker.task is None:
                return worker
        if len(self._pool) >= self.workers:
            return None
        return self._start_worker()

    def _start_worker(self) -> _Worker:
        parent_conn, child_conn = self._context.Pipe(duplex=True)
        process = self._context.Process(
            target=_worker_main,
            args=(child_conn, os.getpid(), self.parent_poll_s),
            name=f"latsim-worker-{len(self._pool)}",
            daemon=True,
        )
        # the child inherits the mask: no signal reaches it before its own handlers are set
        masked = hasattr(signal, "pthread_sigmask")
        if masked:
            signal.pthread_sigmask(signal.SIG_BLOCK, _STOP_SIGNALS)
        worker = _Worker(process, parent_conn)
        try:
            process.start()
        finally:
            if process.pid is not None:  # started: stopped with the others whatever happens
                self._pool.append(worker)
            if masked:
                signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOP_SIGNALS)
            child_conn.close()
        return worker

    def _died(self, worker: _Worker, label: Callable[[int], str]) -> WorkerDied:
        worker.process.join(1.0)
        task = None if worker.task is None else label(worker.task)
        return WorkerDied(worker.pid, task, worker.process.exitcode)

    # -- stopping ---------------------------------------------------------------------------

    def _close(self) -> None:
        """Normal end: ask idle workers to exit and give them a moment to do so."""
        for worker in self._pool:
            if worker.task is None and worker.process.is_alive():
                with contextlib.suppress(OSError):
                    worker.conn.send(None)
        deadline = time.monotonic() + self.grace_s
        for worker in self._pool:
            while worker.process.exitcode is None and not self._hurry:
                if time.monotonic() >= deadline:
                    return
                worker.process.join(0.05)

    def _terminate(self) -> None:
        """Stop every worker still alive: SIGTERM, then SIGKILL after the grace period.

        A signal meanwhile only cuts the grace period short (see :meth:`_on_signal`)."""
        alive = [w for w in self._pool if w.process.is_alive()]
        for worker in alive:
            worker.process.terminate()
        deadline = time.monotonic() + self.grace_s
        while alive and not self._hurry and time.monotonic() < deadline:
            alive[0].process.join(0.05)
            alive = [w for w in alive if w.process.is_alive()]
        for worker in alive:
            worker.process.kill()
        for worker in alive:
            worker.process.join(5.0)
        for worker in self._pool:
            worker.conn.close()
            if worker.process.exitcode is not None:
                worker.process.close()
        self._pool.clear()
