"""The UDP side of the EGM channel: the workstation is the server, the controller the client.

:class:`EgmServer` binds one UDP socket and, per call of :meth:`EgmServer.poll`, waits (up to
a timeout) for the first datagram and then drains the socket without waiting, so no stale
datagram is ever read later. Every datagram is fed to the :class:`~latsim_egm.session.EgmSession`
(so every one is counted: accepted, duplicate, reordered, malformed); the poll returns the
newest :class:`~latsim_egm.session.Feedback` of the batch and the address it came from.
:meth:`EgmServer.reply` sends one EgmSensor to that address: call it once per poll that
returned feedback. While the sensor keeps up (one EgmRobot per drain, the normal case) this
answers every EgmRobot exactly once. Older feedback drained in the same batch is
*superseded*: counted, never answered. The controller reads ONE message from its queue per
cycle (reference/egm.md §2), so answering each EgmRobot of a backlog would put several
EgmSensor into that queue in one cycle, and the controller would then read a stale command
every cycle until one passes without a reply. The invariants are: at most one reply per
EgmRobot, exactly one per poll with new feedback, to the newest, at its sender's address;
``replies + superseded == accepted``.

On Linux the socket asks the kernel to stamp each datagram's arrival (``SO_TIMESTAMPNS``),
so a poll also says how long its datagrams waited in the socket before ``recvfrom``
(:attr:`Poll.waited_s`): a long wait means the runner was descheduled or busy, not that the
controller sent late.

Real sockets, no threads. The session stays sans-IO; this module owns the socket and reads
the time from an injected :class:`~latsim.clock.Clock` (one reading per datagram).
"""

from __future__ import annotations

import errno
import math
import select
import socket
import struct
import sys
import time
from dataclasses import dataclass
from typing import Any

from latsim.clock import Clock
from latsim.errors import ConfigError

from latsim_egm.session import EgmSession, Feedback, Malformed, Reply, Stale

Address = tuple[str, int]

# Linux's SO_TIMESTAMPNS / SCM_TIMESTAMPNS (the socket module does not export them)
_SO_TIMESTAMPNS = 35
_TIMESPEC = struct.Struct("@qq")
_CMSG_SPACE = socket.CMSG_SPACE(16)

MAX_DATAGRAM = 65535


def enable_arrival_stamps(sock: socket.socket) -> bool:
    """Ask the kernel to stamp each datagram's arrival on *sock* (Linux ``SO_TIMESTAMPNS``);
    whether it will (elsewhere, or if refused, arrival is the read time)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
    except OSError:
        return False
    return True


def recv_stamped(sock: socket.socket) -> tuple[bytes, Any, float | None]:
    """One datagram from a socket with :func:`enable_arrival_stamps` on: its bytes, its
    sender and its age (wall seconds since the kernel stamped its arrival; ``None`` without
    a stamp)."""
    data, ancillary, _, addr = sock.recvmsg(MAX_DATAGRAM, _CMSG_SPACE)
    for level, kind, payload in ancillary:
        if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and len(payload) >= 16:
            sec, nsec = _TIMESPEC.unpack_from(payload)
            return data, addr, time.time() - (sec + nsec * 1e-9)
    return data, addr, None


"""Receive buffer per datagram: a full RW7 EgmRobot with 40 RAPID dnums is about 1 kB
(abb_libegm's 1024-byte buffer would truncate it)."""


def parse_address(text: str, flag: str) -> Address:
    """``HOST:PORT`` as ``(host, port)``; port 0 lets the OS choose (listening only).

    :raises ConfigError: naming *flag* when the text is not ``HOST:PORT`` with a port in
        0..65535.
    """
    host, sep, port_text = text.rpartition(":")
    if not sep or not host or not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
        raise ConfigError(f"{flag} {text!r}: expected HOST:PORT with a port in 0..65535")
    return host.strip("[]"), int(port_text)


@dataclass(frozen=True, slots=True)
class Poll:
    """What one :meth:`EgmServer.poll` received.

    :param feedback: the newest new feedback of the batch (``None``: nothing to answer).
    :param sender: where it came from (reply there).
    :param datagrams: datagrams read in this poll.
    :param superseded: new feedback messages of this batch older than ``feedback``.
    :param received_at: clock time of the first datagram (``None`` if none arrived).
    :param read_perf: ``time.perf_counter()`` just after ``recvfrom`` returned the newest
        feedback, before it was decoded (0.0 if none): the start of the datagram-to-reply
        time.
    :param waited_s: the longest any datagram of this poll waited in the socket, from the
        kernel's arrival stamp to its ``recvfrom`` (wall s; NaN without kernel stamps).
    """

    feedback: Feedback | None
    sender: Address | None
    datagrams: int
    superseded: int
    received_at: float | None
    read_perf: float = 0.0
    waited_s: float = math.nan


class EgmServer:
    """One EGM channel's UDP server socket and its session.

    :param session: the protocol state (owned by the thread that polls).
    :param listen: ``(host, port)`` to bind; port 0 picks a free one (see :attr:`address`).
    :param clock: stamps each datagram as it is read.
    """

    def __init__(self, session: EgmSession, listen: Address, clock: Clock) -> None:
        self.session = session
        self._clock = clock
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind(listen)
        except OSError as exc:
            self._sock.close()
            raise ConfigError(f"--listen {listen[0]}:{listen[1]}: cannot bind: {exc}") from exc
        self._sock.setblocking(False)
        self.stamped = enable_arrival_stamps(self._sock)
        """The kernel stamps arrivals (Linux): :attr:`Poll.waited_s` is measured."""
        self.superseded = 0
        """New feedback messages drained behind a newer one and not answered."""
        self.send_errors = 0
        """Replies the OS refused to send."""
        self.replies = 0
        """Replies sent."""
        self.last_feedback_bytes: bytes | None = None
        """The datagram of the newest feedback received so far (``None`` before the first):
        what a warm-up decodes again (:class:`~latsim_egm.reply_path.ReplyPathWarmUp`)."""

    @property
    def address(self) -> Address:
        """The bound ``(host, port)``."""
        host, port = self._sock.getsockname()[:2]
        return str(host), int(port)

    def fileno(self) -> int:
        """The socket's file descriptor (for a caller's own ``select``)."""
        return self._sock.fileno()

    def poll(self, timeout_s: float) -> Poll:
        """Wait up to *timeout_s* wall seconds for a datagram, then drain the socket.

        Never raises for what arrives; a socket error other than "nothing to read" ends the
        drain (counted by the session as nothing received).
        """
        sock = self._sock
        ready, _, _ = select.select([sock], [], [], max(0.0, timeout_s))
        if not ready:
            return Poll(None, None, 0, 0, None)
        session, clock = self.session, self._clock
        newest: Feedback | None = None
        sender: Address | None = None
        count = superseded = 0
        first: float | None = None
        read_perf = 0.0
        waited = math.nan
        stamped = self.stamped
        while True:
            try:
                if stamped:
                    data, addr, age = recv_stamped(sock)
                    if age is not None and not age <= waited:
                        waited = age
                else:
                    data, addr = sock.recvfrom(MAX_DATAGRAM)
            except BlockingIOError:
                break
            except OSError as exc:
                # ICMP port unreachable from an earlier reply surfaces here on Linux
                if exc.errno in (errno.ECONNREFUSED, errno.ECONNRESET):
                    continue
                break
            read = time.perf_counter()
            now = clock.now()
            if first is None:
                first = now
            count += 1
            event: Feedback | Stale | Malformed = session.receive(data, now)
            if isinstance(event, Feedback):
                if newest is not None:
                    superseded += 1
                newest, sender = event, (str(addr[0]), int(addr[1]))
                read_perf = read  # before decoding: the decode is part of the service time
                self.last_feedback_bytes = data
        self.superseded += superseded
        return Poll(
            newest,
            sender,
            count,
            superseded,
            first,
            read_perf,
            waited if math.isnan(waited) else max(0.0, waited),
        )

    def retime(self, clock: Clock) -> None:
        """Stamp datagrams with *clock* from now on (the runner's run-relative clock)."""
        self._clock = clock

    def reply(self, reply: Reply, sender: Address) -> bool:
        """Send *reply* to *sender*; ``False`` (counted) if the OS refused."""
        try:
            self._sock.sendto(reply.data, sender)
        except OSError:
            self.send_errors += 1
            return False
        self.replies += 1
        return True

    def close(self) -> None:
        """Close the socket (idempotent)."""
        self._sock.close()

    def __enter__(self) -> EgmServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = ["MAX_DATAGRAM", "Address", "EgmServer", "Poll", "parse_address"]
