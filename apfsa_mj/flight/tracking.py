"""Path tracking: turn a precomputed path into controller references (pure numpy).

This is the ``--mode track`` guidance: any planner's path, reactive or not, is flown
the same way. The tracker keeps a monotone progress ``s`` along the polyline, projects
the UAV onto the path near ``s`` and commands

* position ``p_r = P(s_p)``, the projection of the UAV onto the path, so the position
  loop corrects only the cross-track error (a reference ahead of the UAV would add a
  steady ``K_p / K_d`` times its lead to the speed);
* velocity ``v_r = v t(s_p)`` along the local tangent, where the speed ``v`` is the
  cruise speed limited by the braking distance to the next corner
  ``v <= sqrt(v_turn^2 + 2 a (s_corner - s_p))`` (``v_turn`` shrinks with the turn angle)
  and to the end of the path;
* yaw along the tangent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from apfsa_mj.config import require


@dataclass(frozen=True)
class TrackerConfig:
    """Settings of :class:`PathTracker`.

    Attributes:
        cruise_speed: Speed along straight segments [m/s].
        deceleration: Braking used to plan corner and end speeds [m/s^2].
        corner_speed_fraction: Speed at a 90 degree corner as a fraction of cruise.
        window: Segments searched ahead of the current one for the projection.
    """

    cruise_speed: float = 5.0
    deceleration: float = 2.0
    corner_speed_fraction: float = 0.3
    window: int = 8

    def __post_init__(self) -> None:
        require(self.cruise_speed > 0, f"tracker.cruise_speed: {self.cruise_speed} must be > 0")
        require(self.deceleration > 0, f"tracker.deceleration: {self.deceleration} must be > 0")
        require(
            0 < self.corner_speed_fraction <= 1,
            f"tracker.corner_speed_fraction: {self.corner_speed_fraction} must be in (0, 1]",
        )
        require(self.window >= 1, f"tracker.window: {self.window} must be >= 1")


@dataclass(frozen=True)
class TrackReference:
    """One tracking reference.

    Attributes:
        position: Desired position [m], shape (3,).
        velocity: Desired velocity [m/s], shape (3,).
        yaw: Desired heading [rad].
        progress: Arc length of the projection along the path [m].
        remaining: Path length left after the projection [m].
    """

    position: np.ndarray
    velocity: np.ndarray
    yaw: float
    progress: float
    remaining: float


class PathTracker:
    """Follows a polyline; see the module docstring for the law.

    Args:
        waypoints: Path, shape (M, 3) [m], M >= 1.
        config: Settings.
    """

    def __init__(self, waypoints: np.ndarray, config: TrackerConfig | None = None) -> None:
        w = np.asarray(waypoints, dtype=float).reshape(-1, 3)
        require(len(w) >= 1, "track: the path has no waypoints")
        # Drop repeated points so every segment has a direction.
        keep = np.concatenate([[True], np.linalg.norm(np.diff(w, axis=0), axis=1) > 1e-9])
        self.waypoints = w[keep]
        self.config = config or TrackerConfig()
        seg = np.diff(self.waypoints, axis=0)
        self._seg_len = np.linalg.norm(seg, axis=1)
        self._tangent = seg / np.where(self._seg_len > 0, self._seg_len, 1.0)[:, None]
        self._s0 = np.concatenate([[0.0], np.cumsum(self._seg_len)])
        self.length = float(self._s0[-1])
        self._corner_speed = self._corner_speeds()
        self._segment = 0
        self._heading = (
            math.atan2(self._tangent[0, 1], self._tangent[0, 0]) if len(self._tangent) else 0.0
        )

    def _corner_speeds(self) -> np.ndarray:
        """Allowed speed at each interior waypoint, from the turn angle there."""
        cfg = self.config
        n = len(self._tangent)
        speeds = np.full(len(self.waypoints), cfg.cruise_speed)
        speeds[-1] = 0.0
        for i in range(1, n):
            cos_turn = float(np.clip(self._tangent[i - 1] @ self._tangent[i], -1.0, 1.0))
            # 1 on a straight line, corner_speed_fraction at 90 degrees, lower beyond.
            factor = cfg.corner_speed_fraction + (1 - cfg.corner_speed_fraction) * max(
                cos_turn, 0.0
            )
            if cos_turn < 0:
                factor = cfg.corner_speed_fraction * (1 + cos_turn)
            speeds[i] = cfg.cruise_speed * max(factor, 0.05)
        return speeds

    def point_at(self, s: float) -> np.ndarray:
        """Path point at arc length ``s`` [m] (clamped to the path)."""
        if len(self._seg_len) == 0:
            return self.waypoints[0].copy()
        s = min(max(s, 0.0), self.length)
        i = int(np.clip(np.searchsorted(self._s0, s, side="right") - 1, 0, len(self._seg_len) - 1))
        return self.waypoints[i] + (s - self._s0[i]) * self._tangent[i]

    def _project(self, position: np.ndarray) -> tuple[int, float]:
        """Closest point on the segments from the current one over the window."""
        best = (self._segment, self._s0[self._segment])
        best_d = math.inf
        last = min(len(self._seg_len), self._segment + self.config.window)
        for i in range(self._segment, last):
            u = float(np.clip((position - self.waypoints[i]) @ self._tangent[i], 0.0,
                              self._seg_len[i]))
            d = float(np.linalg.norm(position - (self.waypoints[i] + u * self._tangent[i])))
            if d < best_d - 1e-12:
                best_d, best = d, (i, self._s0[i] + u)
        return best

    def speed_limit(self, s: float, segment: int) -> float:
        """Cruise speed limited by braking to the corners ahead and the end [m/s]."""
        cfg = self.config
        v = cfg.cruise_speed
        for j in range(segment + 1, len(self.waypoints)):
            distance = self._s0[j] - s
            if distance > cfg.cruise_speed**2 / (2 * cfg.deceleration):
                break
            v = min(v, math.sqrt(self._corner_speed[j] ** 2 + 2 * cfg.deceleration * distance))
        return v

    def reference(self, position: np.ndarray) -> TrackReference:
        """Reference for the UAV at ``position`` [m]."""
        p = np.asarray(position, dtype=float)
        if len(self._seg_len) == 0:
            return TrackReference(self.waypoints[0].copy(), np.zeros(3), self._heading, 0.0, 0.0)
        segment, s = self._project(p)
        self._segment = segment
        v = self.speed_limit(s, segment)
        tangent = self._tangent[segment]
        target = self.point_at(s)
        if self.length - s < 1e-6:
            v = 0.0
        self._heading = math.atan2(tangent[1], tangent[0]) if math.hypot(*tangent[:2]) > 0.1 \
            else self._heading
        return TrackReference(
            position=target,
            velocity=v * tangent,
            yaw=self._heading,
            progress=s,
            remaining=self.length - s,
        )
