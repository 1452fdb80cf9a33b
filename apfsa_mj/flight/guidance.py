"""Guidance: from where the UAV is to what the PD controller should track (pure numpy).

Two guidance laws share one interface, :class:`Guidance`:

* :class:`FieldGuidance` (``mode="guide"``) runs a potential-field planner's online
  stepper (APF or APF-SA) from the UAV's measured position at each guidance tick. It
  sees the moving spheres where they are at that moment, so it reacts to them.
* :class:`TrackGuidance` (``mode="track"``) follows a precomputed path from any planner
  with :class:`~apfsa_mj.flight.tracking.PathTracker`.

Both command a reference ``(p_r, v_r, psi_r)`` at each tick: the velocity ``v_r`` along
the planned direction at the planned speed, the position ``p_r`` where the UAV is (field
guidance) or its projection on the path (tracking), and the heading of ``v_r``. Between
ticks the flight loop advances ``p_r`` by ``v_r`` so the position loop does not hold the UAV
back. Within ``final_approach_m`` of the goal both switch to holding the goal, which the
PD settles onto. Between guidance and the PD, the reference generator
(:mod:`apfsa_mj.flight.reference`) turns these targets into a jerk-limited reference.

Field guidance keeps the flight's floor (``min_agl_m``, when it has one): it caps a
descent so that the UAV could stop above the floor with ``safe_clearance_m`` to spare,
``v_z >= -v_brake(z - floor - d_safe)``, and climbs back at ``1/s`` times the depth when
below. With the jerk-limited generator, every stop-within-distance rule uses the
jerk-limited stopping distance (:func:`~apfsa_mj.flight.reference.braking_speed`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from apfsa_mj.config import require
from apfsa_mj.flight.reference import braking_speed, stopping_distance
from apfsa_mj.flight.tracking import PathTracker
from apfsa_mj.geometry import free_distance, static_clearance_within
from apfsa_mj.outcomes import REACHED
from apfsa_mj.planners.base import Stepper
from apfsa_mj.scene import Scene

_NO_FORCE = np.zeros(3)
_NO_FORCE.flags.writeable = False


def _zeros3() -> np.ndarray:
    """The force of a tick without fields: one read-only zero vector for every such tick.

    (A new array per tick cost as much as the rest of a velocity action's tick.)
    """
    return _NO_FORCE


@dataclass(frozen=True)
class GuidanceConfig:
    """Settings shared by the guidance laws.

    Attributes:
        final_approach_m: Within this distance of the goal, hold the goal [m].
        yaw_min_speed: Below this horizontal reference speed the heading is held [m/s].
        max_yaw_rate: The heading reference turns at most this fast [rad/s].
        braking_deceleration: Field guidance caps the planner's speed so that the UAV
            could stop within ``d``, the smaller of its clearance to the static
            obstacles (trees, no-fly zones: the field may turn it towards any of them)
            and the free distance straight ahead (which also sees the faces of the
            bounds): ``v <= sqrt(2 a (d - d_safe))`` with this ``a`` [m/s^2] ...
        safe_clearance_m: ... and this distance ``d_safe`` kept in reserve [m].
        min_speed: ... but the cap from the clearance never goes below this speed
            [m/s], so the UAV keeps moving past obstacles at its side (the cap from the
            free distance ahead has no floor: it never drives into what is ahead).
        reference_leash_m: Field guidance moves its reference position on with the
            reference velocity from tick to tick instead of resetting it to the measured
            position, keeping it within this distance [m] of the UAV. The PD's position
            term then corrects a steady drift that the velocity term alone would leave
            (an unmodelled payload or a weak motor sinking the UAV, a steady wind, a
            sensor bias). 0 resets the reference to the measured position every tick.
        position_filter_gain: Field guidance steps from a filtered position ``p_f``:
            each tick predicts ``p_f + v dt`` with the measured velocity and moves the
            prediction by this fraction ``k`` of its gap to the measured position
            (an alpha filter; in (0, 1], 1 uses the measured position as it is). With
            white position noise of standard deviation ``s`` the filtered position's
            is about ``s sqrt(k / (2 - k))``, so noise stops tripping the trap test.
    """

    final_approach_m: float = 2.0
    yaw_min_speed: float = 0.3
    max_yaw_rate: float = 1.5
    braking_deceleration: float = 2.0
    safe_clearance_m: float = 0.3
    min_speed: float = 0.5
    reference_leash_m: float = 0.5
    position_filter_gain: float = 0.5

    def __post_init__(self) -> None:
        require(
            self.final_approach_m > 0.0,
            f"guidance.final_approach_m: {self.final_approach_m} must be > 0",
        )
        require(self.yaw_min_speed >= 0.0, "guidance.yaw_min_speed must be >= 0")
        require(self.max_yaw_rate > 0.0, "guidance.max_yaw_rate must be > 0")
        require(self.braking_deceleration > 0.0, "guidance.braking_deceleration must be > 0")
        require(self.safe_clearance_m >= 0.0, "guidance.safe_clearance_m must be >= 0")
        require(self.min_speed >= 0.0, "guidance.min_speed must be >= 0")
        require(self.reference_leash_m >= 0.0, "guidance.reference_leash_m must be >= 0")
        require(
            0.0 < self.position_filter_gain <= 1.0,
            f"guidance.position_filter_gain: {self.position_filter_gain} must be in (0, 1]",
        )


@dataclass(frozen=True)
class GuidanceOutput:
    """One guidance tick.

    Attributes:
        position: Reference position ``p_r`` [m], shape (3,).
        velocity: Reference velocity ``v_r`` [m/s], shape (3,).
        yaw: Reference heading ``psi_r`` [rad].
        attractive: Attractive force at the UAV (zeros in track mode), shape (3,).
        repulsive: Repulsive force at the UAV (zeros in track mode), shape (3,).
        resultant: Resultant force at the UAV (zeros in track mode), shape (3,).
        temperature: SA temperature (0 without SA).
        escape: Whether this tick started an SA escape (not set while flying to it).
        status: A terminal reason from the planner (e.g. ``"stuck in local minimum"``),
            or None while it goes on. ``"reached goal"`` is not terminal here: the run
            ends when the UAV itself is at the goal.
        hold: Whether the target is a position to stop at (the goal) rather than a
            velocity to fly.
        stop_point: Field guidance: the farthest point [m] along the direction of flight
            at which the UAV can still stop short of what is ahead (the free distance
            less ``safe_clearance_m``, above the floor); the jerk-limited reference
            flies towards it and can always stop there. None from path tracking.
    """

    position: np.ndarray
    velocity: np.ndarray
    yaw: float
    attractive: np.ndarray = field(default_factory=_zeros3)
    repulsive: np.ndarray = field(default_factory=_zeros3)
    resultant: np.ndarray = field(default_factory=_zeros3)
    temperature: float = 0.0
    escape: bool = False
    status: str | None = None
    hold: bool = False
    stop_point: np.ndarray | None = None


class Guidance(Protocol):
    """Turns the measured state into a reference, once per guidance tick.

    Attributes:
        escapes: Simulated-annealing escapes the guidance started (0 without SA).
    """

    escapes: int

    def update(self, position: np.ndarray, velocity: np.ndarray, t: float) -> GuidanceOutput:
        """Reference for the UAV at ``position`` [m] moving at ``velocity`` [m/s] at ``t`` [s]."""
        ...


class HeadingFilter:
    """Heading reference along the horizontal velocity, turned at a bounded rate.

    ``psi_r`` follows ``atan2(v_y, v_x)`` while the horizontal reference speed exceeds
    ``min_speed``, moving towards it by at most ``max_rate * dt`` per update, so that a
    sudden change of direction does not ask for a fast yaw turn while the UAV also
    accelerates.

    Args:
        yaw: Initial heading [rad].
        min_speed: Below this horizontal speed the heading is held [m/s].
        max_rate: Largest yaw rate of the reference [rad/s].
    """

    def __init__(self, yaw: float, min_speed: float, max_rate: float) -> None:
        self.yaw = yaw
        self.min_speed = min_speed
        self.max_rate = max_rate
        self._t: float | None = None

    def update(self, velocity: np.ndarray, t: float) -> float:
        """Advance to time ``t`` [s] with reference ``velocity`` [m/s]; return the heading."""
        dt = 0.0 if self._t is None else max(t - self._t, 0.0)
        self._t = t
        vx, vy = float(velocity[0]), float(velocity[1])
        if math.hypot(vx, vy) > self.min_speed:
            error = math.remainder(math.atan2(vy, vx) - self.yaw, math.tau)
            step = self.max_rate * dt
            self.yaw = math.remainder(self.yaw + max(-step, min(step, error)), math.tau)
        return self.yaw


class FieldGuidance:
    """Online potential-field guidance (APF / APF-SA stepper from the measured position).

    Moving spheres are left to the planner's field (braking near one would only let it
    catch up); the speed cap uses the static obstacles and bounds of ``scene``.

    Args:
        stepper: ``planner.stepper(seed)`` of a reactive planner
            (:class:`~apfsa_mj.planners.base.ReactivePlanner`): its
            ``step(position, t)`` returns a step with ``waypoint``, ``direction``,
            ``speed``, the three forces, ``temperature``, ``escape`` and ``status``.
        scene: The scene the stepper plans in (for the static clearance).
        config: Settings.
        yaw: Initial heading [rad].
        floor: The flight's floor [m] (None: none), kept as the module docstring says.
        braking_jerk: The jerk [m/s^3] the reference brakes with in any direction (the
            jerk-limited generator's smallest axis limit); None brakes with no jerk
            limit (``v^2 / (2 a)``, the direct reference).
    """

    def __init__(
        self,
        stepper: Stepper,
        scene: Scene,
        config: GuidanceConfig | None = None,
        yaw: float = 0.0,
        *,
        floor: float | None = None,
        braking_jerk: float | None = None,
    ) -> None:
        self.stepper = stepper
        self.scene = scene
        self.goal = scene.goal_array
        self.config = cfg = config or GuidanceConfig()
        self.floor = floor
        self.braking_jerk = braking_jerk
        # Beyond this free distance the speed cap cannot bind.
        if braking_jerk is None:
            self._horizon = (
                scene.speed.max**2 / (2 * cfg.braking_deceleration) + cfg.safe_clearance_m
            )
        else:
            self._horizon = stopping_distance(
                scene.speed.max, cfg.braking_deceleration, braking_jerk
            ) + cfg.safe_clearance_m
        self._heading = HeadingFilter(yaw, cfg.yaw_min_speed, cfg.max_yaw_rate)
        self._holding = False
        self.escapes = 0
        self._ref: np.ndarray | None = None  # reference position of the last tick [m]
        self._ref_v = np.zeros(3)  # and its velocity [m/s]
        self._ref_t = 0.0  # and its time [s]
        self._estimate: tuple[np.ndarray, float] | None = None  # filtered position, time

    @property
    def holding(self) -> bool:
        """Whether the guidance holds the goal now (within ``final_approach_m`` of it)."""
        return self._holding

    def filtered_position(self, position: np.ndarray, velocity: np.ndarray, t: float) -> np.ndarray:
        """The alpha filter's position [m] after the measurement ``position`` at ``t``."""
        k = self.config.position_filter_gain
        p = np.asarray(position, dtype=float)
        if k < 1.0 and self._estimate is not None:
            last, t_last = self._estimate
            predicted = last + np.asarray(velocity, dtype=float) * max(t - t_last, 0.0)
            p = predicted + k * (p - predicted)
        self._estimate = (p, t)
        return p

    def _reference(self, p: np.ndarray, t: float) -> np.ndarray:
        """Last tick's reference moved on with its velocity, within the leash of ``p``."""
        leash = self.config.reference_leash_m
        if self._ref is None or leash <= 0.0:
            return p
        ref = self._ref + self._ref_v * max(t - self._ref_t, 0.0)
        gap = ref - p
        distance = float(np.linalg.norm(gap))
        if distance > leash:
            ref = p + gap * (leash / distance)
        return ref

    def update(self, position: np.ndarray, velocity: np.ndarray, t: float) -> GuidanceOutput:
        """Run one stepper step from ``position`` and turn it into a reference."""
        cfg = self.config
        p = self.filtered_position(position, velocity, t)
        hold = False
        stop_point = None
        before = self.stepper.escapes
        step = self.stepper.step(p, t)
        status = step.status
        # ``step.escape`` stays set while an escape target is flown to; count new ones.
        escape = self.stepper.escapes > before and not self._holding
        near_goal = float(np.linalg.norm(self.goal - p)) < cfg.final_approach_m
        if near_goal or status == REACHED:
            self._holding = True
        if self._holding:
            position, v_ref, status, escape = self.goal.copy(), np.zeros(3), None, False
            hold = True
        elif status is not None:
            position, v_ref, escape = p, np.zeros(3), False
        else:
            # Capped a metre past the braking horizon, where the cap cannot bind.
            near = static_clearance_within(self.scene, p, self._horizon + 1.0)
            ahead = free_distance(self.scene, p, step.direction, self._horizon)
            v_ref = step.direction * min(self.speed_limit(step.speed, near),
                                         self.speed_limit(step.speed, ahead, floor=0.0))
            stop_point = p + step.direction * max(ahead - cfg.safe_clearance_m, 0.0)
            if self.braking_jerk is not None and near < cfg.safe_clearance_m and (
                float(np.linalg.norm(v_ref)) < cfg.min_speed
            ):
                # The smooth reference stops the UAV dead where guidance says stop; facing
                # an obstacle within the reserve, that would be for good. Back off.
                away = self.away_from_obstacles(p)
                v_ref = v_ref + cfg.min_speed * away
                stop_point = p + away * (cfg.safe_clearance_m - near)
            if self.floor is not None:
                v_ref[2] = max(float(v_ref[2]), self.lowest_vertical_speed(float(p[2])))
                stop_point[2] = max(float(stop_point[2]), self.floor + cfg.safe_clearance_m)
            position = self._reference(p, t)
        if self._holding or status is not None:
            self._ref = None
        else:
            self._ref, self._ref_v, self._ref_t = position, v_ref, t
        self.escapes += int(escape)
        return GuidanceOutput(
            position=position,
            velocity=v_ref,
            yaw=self._heading.update(v_ref, t),
            attractive=step.attractive,
            repulsive=step.repulsive,
            resultant=step.resultant,
            temperature=step.temperature,
            escape=escape,
            status=status,
            hold=hold,
            stop_point=stop_point,
        )

    def speed_limit(self, speed: float, free: float, floor: float | None = None) -> float:
        """The planner's ``speed`` [m/s] capped by stopping within ``free`` metres.

        The stop is jerk-limited with ``braking_jerk`` (see
        :func:`~apfsa_mj.flight.reference.braking_speed`). The cap does not go below
        ``floor`` (default ``min_speed``).
        """
        cfg = self.config
        room = max(free - cfg.safe_clearance_m, 0.0)
        low = cfg.min_speed if floor is None else floor
        if self.braking_jerk is None:
            return min(speed, max(math.sqrt(2.0 * cfg.braking_deceleration * room), low))
        cap = braking_speed(room, cfg.braking_deceleration, self.braking_jerk)
        return min(speed, max(cap, low))

    def away_from_obstacles(
        self, p: np.ndarray, step: float = 0.01, horizon: float = 50.0
    ) -> np.ndarray:
        """The unit gradient of the static clearance at ``p`` (central differences).

        The clearances come from the obstacles within ``horizon`` [m] (exact below it,
        whatever the forest's size); farther from every obstacle the gradient is zero.
        """
        offsets = np.vstack([np.eye(3), -np.eye(3)]) * step
        values = np.array(
            [static_clearance_within(self.scene, q, horizon) for q in p + offsets]
        )
        gradient = values[:3] - values[3:]
        norm = float(np.linalg.norm(gradient))
        return gradient / norm if norm > 0.0 else np.zeros(3)

    def lowest_vertical_speed(self, z: float) -> float:
        """The lowest vertical reference speed [m/s] at height ``z`` [m] that keeps the floor.

        Above the floor plus ``safe_clearance_m`` it is minus the speed that can still
        stop above that reserve; below it, a climb at ``1/s`` times the depth.
        """
        if self.floor is None:
            return -math.inf
        cfg = self.config
        room = z - self.floor - cfg.safe_clearance_m
        if room < 0.0:
            return -room
        return -braking_speed(room, cfg.braking_deceleration, self.braking_jerk)


class TrackGuidance:
    """Follow a precomputed path (``--mode track``).

    A path planned below the flight's floor (a plan made without it, as the bench's
    are) is flown at the floor: the reference is raised to ``floor + safe_clearance_m``
    and does not descend there.

    Args:
        tracker: The path tracker (its path should end at the goal).
        goal: Goal position [m].
        config: Settings.
        floor: The flight's floor [m] (None: none).
    """

    def __init__(
        self, tracker: PathTracker, goal: np.ndarray, config: GuidanceConfig | None = None,
        *, floor: float | None = None,
    ) -> None:
        self.tracker = tracker
        self.goal = np.asarray(goal, dtype=float)
        self.config = config or GuidanceConfig()
        self.floor = floor
        self.escapes = 0  # a tracked path has no SA escapes

    def update(self, position: np.ndarray, velocity: np.ndarray, t: float) -> GuidanceOutput:
        """Tracking reference for the UAV at ``position``."""
        ref = self.tracker.reference(np.asarray(position, dtype=float))
        if ref.remaining < self.config.final_approach_m:
            end = self.tracker.waypoints[-1]
            return GuidanceOutput(end.copy(), np.zeros(3), ref.yaw, hold=True)
        if self.floor is not None:
            lowest = self.floor + self.config.safe_clearance_m
            if ref.position[2] < lowest:
                p, v = ref.position.copy(), ref.velocity.copy()
                p[2], v[2] = lowest, max(float(v[2]), 0.0)
                return GuidanceOutput(p, v, ref.yaw)
        return GuidanceOutput(ref.position, ref.velocity, ref.yaw)
