"""Safety on every EGM command, sans-IO: a target and the controller's state in, a safe pose out.

:class:`SafetyFilter.check` runs once per reply, after the executor and before the
session, and returns what to send and why:

- **motors off / RAPID stopped / MCI not running** (``Feedback.motion_allowed`` false): hold
  the *fed-back* pose, never the executor's target; the limits below then ramp from where the
  robot stopped when motion is allowed again;
- **force limit**: ``|F|`` of ``measuredForce`` above ``force_limit_n`` latches a fault: stop
  (hold the fed-back pose) for the rest of the run;
- **latched faults** (:meth:`SafetyFilter.latch`, e.g. the runner's inference worker
  failed): hold the fed-back pose for the rest of the run, with the fault's reason;
- **NaN guard**: a non-finite target holds the last command;
- **workspace box**: the target is clipped into it;
- **speed and step limits**: the step from the last command is at most ``max_step_m`` and
  ``max_speed_m_per_s`` times the time since it (at least one ``min_dt_s``);
- **after a fault or at session start**: the first command holds the fed-back pose.

The watchdog on controller silence lives in the runner (it needs the absence of messages);
it calls :meth:`SafetyFilter.resync` when messages resume. No socket, no clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from latsim.errors import ConfigError

from latsim_egm.session import CartesianPose, Feedback

Vec3 = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class SafetyLimits:
    """The limits (SI units). ``workspace_*``: the box (task frame, m)."""

    workspace_lower_m: Vec3 = (-0.40, -0.20, -0.03)
    workspace_upper_m: Vec3 = (0.20, 0.20, 0.50)
    max_speed_m_per_s: float = 0.25
    max_step_m: float = 0.005
    force_limit_n: float = 300.0
    min_dt_s: float = 0.004

    def __post_init__(self) -> None:
        for name in ("max_speed_m_per_s", "max_step_m", "force_limit_n", "min_dt_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"safety {name}: expected a finite value > 0, got {value!r}")
        if not all(
            lo < hi for lo, hi in zip(self.workspace_lower_m, self.workspace_upper_m, strict=True)
        ):
            raise ConfigError(
                f"safety workspace: expected lower < upper on x, y, z, got "
                f"{self.workspace_lower_m} and {self.workspace_upper_m}"
            )


@dataclass(frozen=True, slots=True)
class Decision:
    """What to send: ``pose`` (``None``: let the session hold its last command) and why
    (``reason`` empty when the target passed unchanged; else a ``+``-joined list)."""

    pose: CartesianPose | None
    reason: str
    hold: bool


class SafetyFilter:
    """The per-command safety state of one run (one thread owns it)."""

    def __init__(self, limits: SafetyLimits) -> None:
        self.limits = limits
        self.force_fault: str | None = None
        """Why the force limit latched, or ``None``."""
        self._last: Vec3 | None = None
        self._last_t: float | None = None
        self._resync = True
        self._latched: str | None = None
        self.counts: dict[str, int] = {}
        """How often each reason applied."""

    def resync(self) -> None:
        """The next command holds the fed-back pose (after a silence, at a session start)."""
        self._resync = True

    def latch(self, reason: str) -> None:
        """Hold the fed-back pose for the rest of the run, reported as *reason* (the first
        latched reason stays)."""
        if self._latched is None:
            self._latched = reason

    def _count(self, reason: str) -> None:
        self.counts[reason] = self.counts.get(reason, 0) + 1

    def check(self, now: float, feedback: Feedback, target: CartesianPose | None) -> Decision:
        """The safe command answering *feedback* at *now* for the executor's *target*."""
        fed_back = feedback.pose
        if feedback.session_start is not None:
            self._resync = True
        force = feedback.measured_force
        if self.force_fault is None and force is not None and len(force) >= 3:
            magnitude = math.sqrt(force[0] ** 2 + force[1] ** 2 + force[2] ** 2)
            if not math.isfinite(magnitude) or magnitude > self.limits.force_limit_n:
                self.force_fault = (
                    f"|F| = {magnitude:.1f} N above the force limit "
                    f"{self.limits.force_limit_n:g} N at t = {now:.3f} s"
                )
        reason: str | None = None
        if not feedback.motion_allowed:
            reason = "motion-not-allowed"
        elif self.force_fault is not None:
            reason = "force-limit"
        elif self._latched is not None:
            reason = self._latched
        elif self._resync:
            reason = "resync"
        if reason is not None:
            self._count(reason)
            if fed_back is None:
                return Decision(None, reason, True)
            if reason == "resync":
                self._resync = False
            self._remember(fed_back.position, now)
            return Decision(fed_back, reason, True)
        if target is None:
            return Decision(None, "no-target", True)
        if not target.is_valid():
            self._count("nan-guard")
            return Decision(None, "nan-guard", True)
        reasons: list[str] = []
        limits = self.limits
        tx, ty, tz = target.position
        lo, hi = limits.workspace_lower_m, limits.workspace_upper_m
        x = min(max(tx, lo[0]), hi[0])
        y = min(max(ty, lo[1]), hi[1])
        z = min(max(tz, lo[2]), hi[2])
        if x != tx or y != ty or z != tz:  # finite here (is_valid): as a tuple comparison
            reasons.append("workspace")
        position = (x, y, z)
        last, last_t = self._last, self._last_t
        if last is not None and last_t is not None:
            dt = max(now - last_t, limits.min_dt_s)
            allowed = min(limits.max_step_m, limits.max_speed_m_per_s * dt)
            step = math.dist(position, last)
            if step > allowed:
                scale = allowed / step
                position = (
                    last[0] + (position[0] - last[0]) * scale,
                    last[1] + (position[1] - last[1]) * scale,
                    last[2] + (position[2] - last[2]) * scale,
                )
                reasons.append("step-limit")
        for r in reasons:
            self._count(r)
        self._remember(position, now)
        return Decision(CartesianPose(position, target.orientation), "+".join(reasons), False)

    def _remember(self, position: Vec3, now: float) -> None:
        self._last = position
        self._last_t = now


__all__ = ["Decision", "SafetyFilter", "SafetyLimits"]
