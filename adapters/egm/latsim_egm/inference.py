"""The runner's inference workers: the policy off the EGM reply path.

Both workers take :class:`~latsim.runtime.InferenceRequest` objects from the EGM loop and
hand back ``(request, result)`` pairs in order; the loop selects on :meth:`fileno` and calls
:meth:`take` between cycles, never on the reply path.

- :class:`ProcessWorker` (the default, ``--inference-worker process``): the policy lives in
  a child process started with the ``spawn`` method (never a fork of a process that has
  threads). Observations go in and chunks come out over one pipe, whose end is the fd the
  loop selects on. The child's Python (HOG, the k-NN's glue, the benchmark's numpy work)
  then cannot hold the GIL the reply path needs, which a thread worker does for up to the
  interpreter's switch interval at a time. The child runs at a lower priority
  (:data:`CHILD_NICE`) so the reply path wins the cores, ignores SIGINT (the runner stops
  it, also on Ctrl-C) and exits when its pipe closes, so it never outlives the runner.
- :class:`ThreadWorker` (``--inference-worker thread``): the policy in a thread of the
  runner's process; no start-up cost, any policy object, for tests and debugging.

A policy that fails to load, raises, or a child that dies surfaces as
:class:`InferenceFailed` (a :class:`~latsim.errors.LatsimError`) naming the directory or the
exit code, never as a hang.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import pickle
import queue
import signal
import socket
import threading
import time
from collections import deque
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import TYPE_CHECKING, Any, Literal, Protocol

from latsim.chunk import ActionChunk
from latsim.clock import Clock
from latsim.errors import LatsimError
from latsim.policy import Observation, Policy
from threadpoolctl import threadpool_limits  # type: ignore[import-untyped]

if TYPE_CHECKING:
    # not at run time: the inference process imports this module, and latsim.runtime
    # pulls in the execution layer and pandas, which only the runner needs
    from latsim.runtime import InferenceRequest, InferenceResult

WorkerKind = Literal["process", "thread"]
WORKER_KINDS: tuple[WorkerKind, ...] = ("process", "thread")
"""The ``--inference-worker`` choices; the first is the default."""

CHILD_NICE = 10
"""How much the inference process lowers its priority (``os.nice``): on a loaded machine
the scheduler then gives the EGM loop the core when both are runnable."""

CHILD_THREADS = 1
"""The inference process's cap on BLAS / OpenMP threads (threadpoolctl, for its whole life).
A policy whose products spread over every core (OpenBLAS does for a 256 x 256 matmul, and
its threads spin between calls) keeps all of them busy; on a virtual machine the host then
takes a vCPU back for a whole host tick (measured here: the EGM loop, under ``SCHED_FIFO``,
woke up to 4.7 ms late with two BLAS threads beside it, never with one). One thread leaves
a core to the reply path, as the k-NN (single-threaded by design) would."""

START_TIMEOUT_S = 120.0
"""Longest wait (wall s) for the child to import latsim and load the policy."""

STOP_TIMEOUT_S = 1.0
"""Longest wait (wall s) for the worker to finish its inference and exit when stopped; a
child still busy then is terminated (then killed): it holds no state worth waiting for."""


class InferenceFailed(LatsimError):
    """The inference worker cannot go on: the policy failed to load or raised, or the
    inference process died."""


@dataclass(frozen=True, slots=True)
class PolicyDirectory:
    """A fitted policy directory (``latsim fit --out DIR``), loaded where inference runs.

    :param path: the directory :meth:`latsim.policy.KNNPolicy.load` reads.
    """

    path: str

    def load(self) -> Policy:
        """The policy, or :class:`InferenceFailed` naming the directory."""
        from latsim.policy import KNNPolicy

        try:
            return KNNPolicy.load(self.path)
        except (LatsimError, OSError) as exc:
            raise InferenceFailed(
                f"--policy {self.path}: the policy failed to load: {exc}"
            ) from exc


PolicySource = Policy | PolicyDirectory
"""What a worker runs: a policy object (sent to the child by pickle) or a directory (loaded
in the child)."""


def load_policy(source: PolicySource) -> Policy:
    """The policy *source* stands for (loads a :class:`PolicyDirectory`)."""
    return source.load() if isinstance(source, PolicyDirectory) else source


def describe(source: PolicySource) -> str:
    """*source* for messages: the directory, or the policy's class."""
    if isinstance(source, PolicyDirectory):
        return source.path
    return type(source).__name__


class InferenceWorker(Protocol):
    """What the EGM loop needs of a worker."""

    kind: WorkerKind

    def start(self) -> float:
        """Start and wait until the policy is ready; returns the wall seconds it took.

        :raises InferenceFailed: the policy failed to load or the worker died.
        """
        ...

    def submit(self, request: InferenceRequest) -> None:
        """Queue *request* (returns at once)."""
        ...

    def fileno(self) -> int:
        """Readable when :meth:`take` has something (a result, or a failure to report)."""
        ...

    def take(self) -> list[tuple[InferenceRequest, InferenceResult]]:
        """Every finished ``(request, result)``, oldest first (may be empty).

        :raises InferenceFailed: the policy raised or the worker died.
        """
        ...

    def close(self) -> None:
        """Stop the worker (a running inference finishes first, within a timeout)."""
        ...


def _infer(
    policy: Policy, clock: Clock, observation: Observation, extra_s: float, stop: Any
) -> tuple[ActionChunk, float]:
    """*policy* on *observation*: the chunk and its compute time on *clock*, returned
    *extra_s* (clock seconds) after the compute ended. *stop*: an object with
    ``wait(timeout) -> bool`` that ends the wait early when true."""
    start = clock.now()
    chunk = policy.predict([observation])
    compute_s = clock.now() - start
    if extra_s > 0.0:
        deadline = start + compute_s + extra_s
        while True:
            wait = clock.seconds_until(deadline)
            if wait <= 0.0 or stop.wait(min(wait, 0.05)):
                break
    return chunk, compute_s


class ThreadWorker:
    """The policy in one thread of the runner's process.

    :param source: the policy (a directory is loaded in :meth:`start`, in this process).
    :param clock: times the compute and the extra latency.
    :param extra_latency_s: simulated latency added after the compute, before hand-over.
    """

    kind: WorkerKind = "thread"

    def __init__(self, source: PolicySource, clock: Clock, extra_latency_s: float = 0.0) -> None:
        from latsim.runtime import InferenceResult

        self._result = InferenceResult
        self._source = source
        self._clock = clock
        self._extra = extra_latency_s
        self._requests: queue.Queue[InferenceRequest | None] = queue.Queue()
        self._results: queue.Queue[tuple[InferenceRequest, InferenceResult]] = queue.Queue()
        # one byte per result wakes the EGM loop's select
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._stop = threading.Event()
        self._error: BaseException | None = None
        self._thread: threading.Thread | None = None

    def start(self) -> float:
        started = time.perf_counter()
        policy = load_policy(self._source)
        self._thread = threading.Thread(
            target=self._run, args=(policy,), name="latsim-egm-inference", daemon=True
        )
        self._thread.start()
        return time.perf_counter() - started

    def submit(self, request: InferenceRequest) -> None:
        self._requests.put(request)

    def _run(self, policy: Policy) -> None:
        while True:
            request = self._requests.get()
            if request is None:
                return
            try:
                chunk, compute_s = _infer(
                    policy, self._clock, request.observation, self._extra, self._stop
                )
            except BaseException as exc:  # reported by the EGM loop through take()
                self._error = exc
                self._wake()
                return
            self._results.put((request, self._result(chunk, compute_s)))
            self._wake()

    def fileno(self) -> int:
        return self._wake_r.fileno()

    def take(self) -> list[tuple[InferenceRequest, InferenceResult]]:
        with contextlib.suppress(OSError):  # BlockingIOError: drained
            while self._wake_r.recv(4096):
                pass
        taken: list[tuple[InferenceRequest, InferenceResult]] = []
        while True:
            try:
                taken.append(self._results.get_nowait())
            except queue.Empty:
                break
        if not taken and self._error is not None:
            error = self._error
            raise InferenceFailed(
                f"the policy raised in the inference thread: {type(error).__name__}: {error}"
            ) from error
        return taken

    def _wake(self) -> None:
        with contextlib.suppress(OSError):  # full of wake-ups already: one is enough
            self._wake_w.send(b"\0")

    def close(self) -> None:
        self._stop.set()
        self._requests.put(None)
        if self._thread is not None:
            self._thread.join(STOP_TIMEOUT_S)
        self._wake_r.close()
        self._wake_w.close()


class ProcessWorker:
    """The policy in a child process (``spawn``), over one pipe.

    :param source: the policy: a :class:`PolicyDirectory` is loaded in the child, a policy
        object is pickled to it (its class must be importable there).
    :param clock: times the compute and the extra latency in the child (pickled: a wall
        clock reads the same monotonic time in both processes).
    :param extra_latency_s: simulated latency added after the compute, before hand-over.
    :param nice: the child's ``os.nice`` increment.
    :param threads: the child's BLAS / OpenMP thread cap (:data:`CHILD_THREADS`).
    :param start_method: ``spawn`` or ``forkserver``.
    """

    kind: WorkerKind = "process"

    def __init__(
        self,
        source: PolicySource,
        clock: Clock,
        extra_latency_s: float = 0.0,
        *,
        nice: int = CHILD_NICE,
        threads: int = CHILD_THREADS,
        start_method: Literal["spawn", "forkserver"] = "spawn",
    ) -> None:
        from latsim.runtime import InferenceResult

        self._result = InferenceResult
        self._source = source
        self._clock = clock
        self._extra = extra_latency_s
        self._nice = nice
        self._threads = threads
        self._context: Any = multiprocessing.get_context(start_method)
        self._conn: Connection | None = None
        self._process: Any = None
        self._pending: deque[InferenceRequest] = deque()
        self._failed: InferenceFailed | None = None

    @property
    def pid(self) -> int | None:
        """The child's process id (``None`` before :meth:`start`)."""
        return None if self._process is None else int(self._process.pid)

    def start(self) -> float:
        started = time.perf_counter()
        # the policy goes over our pipe once the child is up, not in the spawn payload:
        # multiprocessing writes that payload while still holding the read end, so a child
        # that dies before reading a large one (a policy's arrays) would hang the runner
        try:
            payload = pickle.dumps(self._source, protocol=pickle.HIGHEST_PROTOCOL)
        except Exception as exc:
            raise InferenceFailed(
                f"could not send the policy {describe(self._source)} to the inference process "
                f"({type(exc).__name__}: {exc}); a policy object must be picklable and its "
                f"class importable, or pass --inference-worker thread"
            ) from exc
        parent, child = self._context.Pipe(duplex=True)
        process = self._context.Process(
            target=_child_main,
            args=(child, self._clock, self._extra, self._nice, self._threads),
            name="latsim-egm-inference",
            daemon=True,
        )
        try:
            with _sigint_ignored():  # inherited through exec: Ctrl-C is the runner's
                process.start()
        except Exception as exc:  # the OS refusing a process
            parent.close()
            child.close()
            raise InferenceFailed(
                f"could not start the inference process ({type(exc).__name__}: {exc})"
            ) from exc
        child.close()  # ours closed, the pipe reports EOF when the child dies
        self._conn, self._process = parent, process
        try:
            self._expect("hello", "start")
            with contextlib.suppress(OSError):  # it died: the next message says how
                parent.send_bytes(payload)
            self._expect("ready", f"load {describe(self._source)}")
        except InferenceFailed:
            self.close()
            raise
        return time.perf_counter() - started

    def _expect(self, kind: str, doing: str) -> None:
        """Wait (bounded) for the child's *kind* message; else raise why it did not come."""
        assert self._conn is not None
        deadline = time.monotonic() + START_TIMEOUT_S
        while not self._conn.poll(0.05):
            if time.monotonic() > deadline:
                raise InferenceFailed(
                    f"the inference process (pid {self.pid}) did not {doing} within "
                    f"{START_TIMEOUT_S:g} s"
                )
        message = self._receive()
        if message[0] != kind:
            raise self._failure(message)

    def submit(self, request: InferenceRequest) -> None:
        if self._conn is None or self._failed is not None:
            return
        observation = request.observation
        self._pending.append(request)
        with contextlib.suppress(OSError):  # the child is gone: take() reports how
            self._conn.send((observation.t_obs, observation.vector, observation.anchor))

    def fileno(self) -> int:
        if self._conn is None:
            raise InferenceFailed("the inference process has not been started")
        return self._conn.fileno()

    def take(self) -> list[tuple[InferenceRequest, InferenceResult]]:
        if self._failed is not None:
            raise self._failed
        conn = self._conn
        taken: list[tuple[InferenceRequest, InferenceResult]] = []
        if conn is None:
            return taken
        while conn.poll():
            message = self._receive()
            if message[0] != "result":
                raise self._failure(message)
            _, t_obs, dt, anchor, actions, compute_s = message
            request = self._pending.popleft()
            chunk = ActionChunk(t_obs, dt, anchor, actions)
            taken.append((request, self._result(chunk, compute_s)))
        return taken

    def _receive(self) -> tuple[Any, ...]:
        """The child's next message; ``("died",)`` when its end closed."""
        assert self._conn is not None
        try:
            message: tuple[Any, ...] = self._conn.recv()
        except (EOFError, OSError):
            return ("died",)
        return message

    def _failure(self, message: tuple[Any, ...]) -> InferenceFailed:
        if message[0] == "error":
            failed = InferenceFailed(str(message[1]))
        else:
            process = self._process
            if process is not None:
                process.join(1.0)
            code = None if process is None else process.exitcode
            failed = InferenceFailed(
                f"the inference process (pid {self.pid}) for {describe(self._source)} died "
                f"({_exit_status(code)})"
            )
        self._failed = failed
        return failed

    def close(self) -> None:
        conn, process = self._conn, self._process
        if conn is not None:
            with contextlib.suppress(OSError):
                conn.send(None)
        if process is not None:
            process.join(STOP_TIMEOUT_S)
            if process.is_alive():
                process.terminate()
                process.join(1.0)
            if process.is_alive():
                process.kill()
                process.join(1.0)
            if not process.is_alive():
                process.close()
        if conn is not None:
            conn.close()
        self._conn = None
        self._process = None


def _exit_status(code: int | None) -> str:
    if code is None:
        return "still running"
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        return f"exit code {code}: killed by {name}"
    return f"exit code {code}"


@contextlib.contextmanager
def _sigint_ignored() -> Any:
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


class _NoStop:
    """The child's wait never ends early (the runner stops it by closing the pipe)."""

    @staticmethod
    def wait(timeout: float) -> bool:
        time.sleep(timeout)
        return False


def _child_main(conn: Connection, clock: Clock, extra_s: float, nice: int, threads: int) -> None:
    """The inference process: receive and load the policy, then observations in, chunks out."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if nice:
        with contextlib.suppress(OSError):
            os.nice(nice)
    where = "the policy"
    try:
        conn.send(("hello",))
        source: PolicySource = pickle.loads(conn.recv_bytes())
        where = f"the policy {describe(source)}"
        policy = load_policy(source)
        # after the load, when the policy's libraries are in; the cap stays for the
        # process's life
        threadpool_limits(limits=threads)
    except BaseException as exc:  # the runner raises it
        message = (
            str(exc)
            if isinstance(exc, InferenceFailed)
            else f"{where} failed to load in the inference process: {type(exc).__name__}: {exc}"
        )
        with contextlib.suppress(OSError):
            conn.send(("error", message))
        return
    conn.send(("ready",))
    stop = _NoStop()
    while True:
        try:
            request = conn.recv()
        except (EOFError, OSError):  # the runner is gone
            return
        if request is None:
            return
        try:
            t_obs, vector, anchor = request
            observation = Observation(t_obs, vector, anchor)
            chunk, compute_s = _infer(policy, clock, observation, extra_s, stop)
        except BaseException as exc:
            with contextlib.suppress(OSError):
                conn.send(
                    (
                        "error",
                        f"{where} raised in the inference process: {type(exc).__name__}: {exc}",
                    )
                )
            return
        try:
            conn.send(("result", chunk.t_obs, chunk.dt, chunk.anchor, chunk.actions, compute_s))
        except OSError:
            return


def make_worker(
    kind: WorkerKind,
    source: PolicySource,
    clock: Clock,
    extra_latency_s: float = 0.0,
    *,
    nice: int = CHILD_NICE,
    threads: int = CHILD_THREADS,
) -> InferenceWorker:
    """The worker for ``--inference-worker`` *kind* (*nice*, *threads*: the process's, see
    :class:`ProcessWorker`; a thread worker leaves the runner's process as it is)."""
    if kind == "process":
        return ProcessWorker(source, clock, extra_latency_s, nice=nice, threads=threads)
    if kind == "thread":
        return ThreadWorker(source, clock, extra_latency_s)
    raise LatsimError(
        f"inference worker {kind!r} is not one of {', '.join(map(repr, WORKER_KINDS))}"
    )


__all__ = [
    "CHILD_NICE",
    "CHILD_THREADS",
    "WORKER_KINDS",
    "InferenceFailed",
    "InferenceWorker",
    "PolicyDirectory",
    "PolicySource",
    "ProcessWorker",
    "ThreadWorker",
    "WorkerKind",
    "load_policy",
    "make_worker",
]
