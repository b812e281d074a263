"""Optional real-time scheduling (``SCHED_FIFO``) for the EGM reply loop and the virtual controller.

A real IRC5 sends on a hardware clock; on a shared workstation the reply loop (and, in a bench,
the virtual controller standing in for the IRC5) can be descheduled for longer than a 4 ms
cycle. Linux's ``SCHED_FIFO`` keeps them ahead of ordinary processes. It needs
``CAP_SYS_NICE`` or an ``rtprio`` limit; where it is refused the caller goes on at normal
priority and says why.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

__all__ = ["FifoScheduling", "enter_fifo"]


@dataclass(frozen=True)
class FifoScheduling:
    """The outcome of :func:`enter_fifo`: the policy to restore, or why nothing changed."""

    restore: tuple[int, os.sched_param] | None
    warning: str | None

    def leave(self) -> None:
        """Put the calling thread back under the policy it had before (no-op if unchanged)."""
        if self.restore is not None:
            os.sched_setscheduler(0, *self.restore)


def enter_fifo(priority: int | None) -> FifoScheduling:
    """Put the calling thread under ``SCHED_FIFO`` at *priority* (``None``: leave it alone)."""
    if priority is None:
        return FifoScheduling(None, None)
    setter = getattr(os, "sched_setscheduler", None)
    if setter is None:
        return FifoScheduling(None, f"realtime priority {priority}: no SCHED_FIFO on this platform")
    before = (os.sched_getscheduler(0), os.sched_getparam(0))
    try:
        setter(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, ValueError) as exc:
        return FifoScheduling(None, f"realtime priority {priority}: refused ({exc})")
    return FifoScheduling(before, None)
