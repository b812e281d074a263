"""PathPolicy: a hand-specified policy that follows a reference insertion path.

It has the :class:`latsim.policy.protocol.Policy` interface (``To = 1``, ``Tp = 16``,
``dt = 0.1 s`` by default), so every executor can run in the simulated cell without fitted
demonstrations. The path is a polyline of waypoints in the task frame
(:mod:`latsim.plant.contact`); :func:`insertion_path` builds the lap-joint one: above the notch
near its open end, down to a press depth below the floor, along ``+x`` to the seat (pressed
down, and a little past the seat so that friction cannot hold the stud short of the wall).

For an observation with pose ``x_obs`` (the anchor: position in its first 3 entries) the
policy finds the progress ``s`` (arc length) of the closest path point, searching only a
window ahead of the furthest progress reached so far and at most a small tolerance behind it,
and preferring the furthest-along point among equally close ones (at corners). It returns
``actions[i-1] = path(s + i dt v) - x_obs`` on the position entries for ``i = 1..Tp`` and
zero on all others (the rotation is held), with ``path`` clamped at the last waypoint: a chunk
near the end ends at the final point and stays there. Because the targets lie on the path,
a pose off the path gets actions that lead back onto it.

The policy is stateful (the furthest progress); :meth:`PathPolicy.reset` starts a new episode.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Final

import numpy as np
import numpy.typing as npt

from latsim.chunk import ActionChunk, FloatArray
from latsim.errors import ConfigError, DataError
from latsim.plant.contact import TaskGeometry
from latsim.policy.observation import Observation
from latsim.policy.protocol import latest_observation

TIE_TOLERANCE_M: Final[float] = 1e-9
"""Closest-point distances within this (m) count as equal; the furthest along wins."""


def insertion_path(
    geometry: TaskGeometry,
    *,
    landing_x_m: float = -0.080,
    approach_height_m: float = 0.030,
    press_depth_m: float = 0.0025,
    wall_press_m: float = 0.002,
    start: Sequence[float] | None = None,
) -> FloatArray:
    """Waypoints (n x 3, task frame, m) of the lap-joint insertion.

    ``[start,] (x_land, 0, h) -> (x_land, 0, -press) -> (wall_press, 0, -press)``: above the
    notch, down to a press depth below the floor surface, along ``+x`` to the seat (the
    origin) plus *wall_press_m*.

    :param geometry: the lap joint; the landing footprint must lie on the notch floor.
    :param landing_x_m: ``x`` of the descent (the operator's nominal landing, -80 mm).
    :param approach_height_m: height of the first point above the floor (30 mm: inside the
        slot's cheeks, which rise 47.5 mm, so the descent is straight down the slot).
    :param press_depth_m: depth of the path below the floor surface (2.5 mm, as the
        operator: the anti-collision unit then carries about 80 N).
    :param wall_press_m: how far past the seat the path ends along ``+x`` (2 mm, >= 0).
    :param start: an optional first waypoint (e.g. the start TCP), so the first chunk does
        not jump; it is dropped if it equals the first point.
    :raises ConfigError: when a value is out of range or the footprint misses the floor.
    """
    half = 0.5 * geometry.stud_size_x_m
    if not (math.isfinite(landing_x_m) and geometry.open_end_x_m + half <= landing_x_m < 0.0):
        raise ConfigError(
            f"insertion_path landing_x_m must be in [{geometry.open_end_x_m + half!r}, 0) m "
            f"(the stud's footprint on the notch floor, before the seat), got {landing_x_m!r}"
        )
    for name, value, positive in (
        ("approach_height_m", approach_height_m, True),
        ("press_depth_m", press_depth_m, False),
        ("wall_press_m", wall_press_m, False),
    ):
        if not (math.isfinite(value) and (value > 0.0 if positive else value >= 0.0)):
            want = "> 0" if positive else ">= 0"
            raise ConfigError(f"insertion_path {name} must be a finite {want} m, got {value!r}")
    points = [
        (landing_x_m, 0.0, approach_height_m),
        (landing_x_m, 0.0, -press_depth_m),
        (wall_press_m, 0.0, -press_depth_m),
    ]
    path = np.array(points, dtype=np.float64)
    if start is not None:
        first = np.array(_point(start, "insertion_path start"))
        if not np.array_equal(first, path[0]):
            path = np.vstack([first, path])
    return path


def _point(values: Sequence[float], what: str) -> tuple[float, float, float]:
    try:
        x, y, z = (float(v) for v in values)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{what} must be 3 numbers (x, y, z), got {values!r}") from exc
    if not math.isfinite(x + y + z):
        raise ConfigError(f"{what} must be finite, got {(x, y, z)!r}")
    return (x, y, z)


class PathPolicy:
    """Follows a polyline at a nominal speed; a :class:`~latsim.policy.protocol.Policy`.

    :param waypoints: ``n >= 2`` points (n x 3, task frame, m); consecutive points distinct.
    :param speed_m_per_s: nominal speed along the path (m/s), > 0.
    :param dt: period between actions (s), 0.1 (the paper's 10 Hz grid).
    :param pred_horizon: actions per chunk ``Tp``, 16 (paper, "Policy instantiation").
    :param window_m: how far ahead of the furthest progress the closest point is searched
        (m), 0.1: several chunks' worth at 10 mm/s, so a lagging robot is never lost and a
        far-away path part that comes close (a corner) is not jumped to.
    :param backtrack_tolerance_m: how far behind the furthest progress the closest point may
        lie (m), 1 mm: the robot may fall back a little (stick-slip) without the policy
        re-commanding a long stretch of path.
    :raises ConfigError: on bad waypoints or parameters.
    """

    def __init__(
        self,
        waypoints: npt.ArrayLike,
        speed_m_per_s: float,
        *,
        dt: float = 0.1,
        pred_horizon: int = 16,
        window_m: float = 0.1,
        backtrack_tolerance_m: float = 0.001,
    ) -> None:
        try:
            points = np.array(waypoints, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"PathPolicy waypoints must be numeric, got {waypoints!r}") from exc
        if points.ndim != 2 or points.shape[0] < 2 or points.shape[1] != 3:
            raise ConfigError(
                f"PathPolicy waypoints must have shape (n >= 2, 3), got {points.shape}"
            )
        if not np.all(np.isfinite(points)):
            raise ConfigError("PathPolicy waypoints must be finite, found NaN or inf")
        vectors = np.diff(points, axis=0)
        lengths = np.linalg.norm(vectors, axis=1)
        if np.any(lengths <= 0.0):
            k = int(np.argmin(lengths))
            raise ConfigError(
                f"PathPolicy waypoints {k} and {k + 1} coincide ({points[k].tolist()}); "
                "consecutive waypoints must differ"
            )
        for name, value in (
            ("speed_m_per_s", speed_m_per_s),
            ("dt", dt),
            ("window_m", window_m),
        ):
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"PathPolicy {name} must be a finite number > 0, got {value!r}")
        if not (math.isfinite(backtrack_tolerance_m) and backtrack_tolerance_m >= 0.0):
            raise ConfigError(
                "PathPolicy backtrack_tolerance_m must be a finite number >= 0, "
                f"got {backtrack_tolerance_m!r}"
            )
        if isinstance(pred_horizon, bool) or not isinstance(pred_horizon, int) or pred_horizon < 1:
            raise ConfigError(f"PathPolicy pred_horizon must be an int >= 1, got {pred_horizon!r}")
        points.setflags(write=False)
        self._points = points
        self._starts = points[:-1]
        self._units = vectors / lengths[:, None]
        self._lengths = lengths
        self._arc = np.concatenate([[0.0], np.cumsum(lengths)])
        self._speed = float(speed_m_per_s)
        self._dt = float(dt)
        self._horizon = pred_horizon
        self._window = float(window_m)
        self._backtrack = float(backtrack_tolerance_m)
        self._furthest = 0.0
        self._progress = 0.0

    @classmethod
    def insertion(
        cls,
        geometry: TaskGeometry,
        speed_m_per_s: float = 0.010,
        *,
        start: Sequence[float] | None = None,
        landing_x_m: float = -0.080,
        approach_height_m: float = 0.030,
        press_depth_m: float = 0.0025,
        wall_press_m: float = 0.002,
    ) -> PathPolicy:
        """The policy on :func:`insertion_path` at *speed_m_per_s* (10 mm/s: the operator's
        slide speed), other settings at their defaults."""
        path = insertion_path(
            geometry,
            landing_x_m=landing_x_m,
            approach_height_m=approach_height_m,
            press_depth_m=press_depth_m,
            wall_press_m=wall_press_m,
            start=start,
        )
        return cls(path, speed_m_per_s)

    # ------------------------------------------------------------------ Policy protocol

    @property
    def obs_horizon(self) -> int:
        """``To = 1``: only the newest observation is used."""
        return 1

    @property
    def pred_horizon(self) -> int:
        """``Tp``, actions per chunk."""
        return self._horizon

    @property
    def dt(self) -> float:
        """Period between actions (s)."""
        return self._dt

    def predict(self, history: Sequence[Observation]) -> ActionChunk:
        """The chunk along the path from the closest point to the newest observation's pose.

        :param history: exactly one observation; its anchor's first 3 entries are the
            position (task frame, m).
        :raises DataError: on a history of the wrong length or an anchor shorter than 3.
        """
        observation = latest_observation(history, self.obs_horizon)
        anchor = observation.anchor
        if anchor.shape[0] < 3:
            raise DataError(
                f"PathPolicy needs an anchor pose with the position in its first 3 entries, "
                f"got shape {anchor.shape}"
            )
        position = np.array(anchor[:3])
        s = self._closest_progress(position)
        self._progress = s
        self._furthest = max(self._furthest, s)
        steps = s + self._speed * self._dt * np.arange(1, self._horizon + 1, dtype=np.float64)
        actions = np.zeros((self._horizon, anchor.shape[0]))
        actions[:, :3] = self.points_at(steps) - position
        return ActionChunk(observation.t_obs, self._dt, anchor, actions)

    # ------------------------------------------------------------------ path

    @property
    def waypoints(self) -> FloatArray:
        """The path's waypoints (n x 3, read-only)."""
        return self._points

    @property
    def length_m(self) -> float:
        """Total arc length of the path (m)."""
        return float(self._arc[-1])

    @property
    def speed_m_per_s(self) -> float:
        """Nominal speed along the path (m/s)."""
        return self._speed

    @property
    def progress_m(self) -> float:
        """Arc length of the closest point found at the last :meth:`predict` (m)."""
        return self._progress

    @property
    def furthest_progress_m(self) -> float:
        """Furthest progress reached so far in this episode (m)."""
        return self._furthest

    def reset(self) -> None:
        """Forget the progress: a new episode starts at the beginning of the path."""
        self._furthest = 0.0
        self._progress = 0.0

    def point_at(self, s: float) -> FloatArray:
        """The path point at arc length *s* (m), clamped to the path's ends."""
        return np.array(self.points_at(np.array([s], dtype=np.float64))[0], dtype=np.float64)

    def points_at(self, s: npt.ArrayLike) -> FloatArray:
        """The path points (k x 3) at arc lengths *s* (k,), clamped to the path's ends."""
        arc = np.clip(np.asarray(s, dtype=np.float64), 0.0, self._arc[-1])
        k = np.clip(np.searchsorted(self._arc, arc, side="right") - 1, 0, len(self._lengths) - 1)
        u = arc - self._arc[k]
        return np.asarray(self._starts[k] + self._units[k] * u[:, None], dtype=np.float64)

    def _closest_progress(self, position: FloatArray) -> float:
        lo = max(0.0, self._furthest - self._backtrack)
        hi = min(self.length_m, self._furthest + self._window)
        best_s, best_d = lo, math.inf
        for k in range(len(self._lengths)):
            a0, a1 = float(self._arc[k]), float(self._arc[k + 1])
            if a1 < lo or a0 > hi:
                continue
            along = float(np.dot(position - self._starts[k], self._units[k]))
            u = min(max(along, lo - a0, 0.0), min(hi - a0, float(self._lengths[k])))
            d = float(np.linalg.norm(self._starts[k] + self._units[k] * u - position))
            s = a0 + u
            if d < best_d - TIE_TOLERANCE_M or (d <= best_d + TIE_TOLERANCE_M and s > best_s):
                best_s, best_d = s, min(d, best_d)
        return best_s
