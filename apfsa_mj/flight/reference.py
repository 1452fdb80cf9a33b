"""The reference the PD tracks, between guidance and the controller (pure numpy + Ruckig).

Guidance commands a target at 25 Hz (:class:`~apfsa_mj.flight.guidance.GuidanceOutput`:
a position, a velocity, and whether to hold the position); the PD runs at 100 Hz. A
reference generator turns the targets into what the PD tracks at each control step,
``(p_r, v_r, a_r)``. Two modes (:attr:`ReferenceConfig.mode`):

* ``"jerk"`` (default), :class:`JerkLimitedReference`: a motion that is continuous in
  acceleration and bounded in velocity, acceleration and jerk, computed by Ruckig
  (Berscheid and Kroeger, "Jerk-limited Real-time Trajectory Generation with Arbitrary
  Target States", RSS 2021), the time-optimal jerk-limited motion from the reference's
  current state to the target. A moving target is a velocity target (Ruckig's velocity
  interface): ``v_target = v_g + k_p (p_g - p)`` with the guidance's velocity ``v_g``,
  its position ``p_g`` and the measured position ``p``, so a path is still converged
  onto; a hold is a position target with zero velocity (the position interface), which
  the reference reaches and stops at. The acceleration ``a_r`` is fed forward to the
  PD. The reference position stays within ``leash_m`` of the measured position (the
  position alone is pulled in; velocity and acceleration stay continuous).
* ``"direct"``, :class:`DirectReference`: the guidance's target as it is, the position
  moved on with the velocity between ticks and no acceleration; the reference velocity
  jumps at every guidance tick. This was the only mode before the generator.

**Limits.** Ruckig bounds each axis. The two horizontal axes share the horizontal
limits so that the horizontal *norm* stays within them: each horizontal axis gets the
acceleration and jerk limits over ``sqrt(2)``, so ``|a_xy| <= max_accel_xy`` and
``|j_xy| <= max_jerk_xy`` always hold. The horizontal speed is bounded per axis by
``max_speed_xy``, and the target velocity's horizontal norm is scaled to at most
``max_speed_xy`` (direction kept); the reference passes from one target velocity to the
next along the straight line between them where Ruckig can synchronise the axes' phases
(its ``Synchronization.Phase``), so its speed norm stays within the larger of the two.
The vertical axis has its own limits.

**Stopping distance.** From speed ``v`` at zero acceleration, the jerk-limited stop at
deceleration ``a`` and jerk ``j`` takes ``d = v^2 / (2 a) + v a / (2 j)`` when the
deceleration reaches ``a`` (``v >= a^2 / j``), and ``v sqrt(v / j) <= d`` below; guidance
keeps this ``d`` within the free distance ahead (:func:`braking_speed` inverts it).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar, Protocol

import numpy as np
from ruckig import (
    ControlInterface,
    InputParameter,
    Result,
    Ruckig,
    RuckigError,
    Synchronization,
    Trajectory,
)

from apfsa_mj.config import require
from controllers.cascaded_pd import as_floats

MODES = ("jerk", "direct")
# Speed [m/s] an axis may still creep at towards a stop point (Ruckig needs a limit > 0).
_CREEP = 0.05
GRAVITY = 9.81  # [m/s^2], for the documented defaults ("0.5 g")


@dataclass(frozen=True)
class ReferenceConfig:
    """Settings of the reference generator; defaults for an X2-class quadrotor (1.3 kg).

    The horizontal defaults, 5 m/s, 0.5 g and 20 m/s^3, are gentle for a vehicle of
    this class (its PD allows 8 m/s^2 and 40 degrees of tilt): half a g tilts it by
    27 degrees, and 20 m/s^3 takes a quarter of a second to reach it (a tilt rate of
    about 2 rad/s). Vertically, 2 m/s, 3 m/s^2 and 20 m/s^3 keep the thrust within about
    a third of hover's either way and change it by at most 27 N/s. With 10 m/s^3 the
    default flight (``demo``) took 85 s instead of 48 s (measured with
    ``benchmarks/flight_quality.py``): the reference could not slow down and speed up
    again between the trees fast enough.

    Attributes:
        mode: ``"jerk"`` (the jerk-limited generator) or ``"direct"`` (the guidance's
            target as it is, as before the generator; for comparison).
        max_speed_xy: Largest horizontal reference speed [m/s] (per axis, and the
            target velocity's norm).
        max_speed_z: Largest vertical reference speed [m/s].
        max_accel_xy: Largest horizontal reference acceleration, as a norm [m/s^2].
        max_accel_z: Largest vertical reference acceleration [m/s^2].
        max_jerk_xy: Largest horizontal reference jerk, as a norm [m/s^3].
        max_jerk_z: Largest vertical reference jerk [m/s^3].
        position_gain: ``k_p`` [1/s] of the velocity target ``v_g + k_p (p_g - p)``
            (0: the guidance's velocity alone).
        leash_m: The reference position is kept within this distance of the measured
            position [m] (> 0).
        feedforward: Feed the reference acceleration forward to the PD.
        max_yaw_rate: Largest heading rate of the reference [rad/s]; above guidance's
            heading filter (1.5 rad/s) so that the reference can keep up with it.
        max_yaw_accel: Largest heading acceleration [rad/s^2]. An X2-class vehicle
            turns on the rotors' drag torque alone (0.26 N m at hover with no roll or
            pitch left over); 1.5 rad/s^2 asks 0.053 N m of it, leaving the rest to the
            feedback while the vehicle banks (with 3 rad/s^2 and 50 ms of motor lag a
            motor was at its limit on 1.2 % of forest:6's steps, 0 % with 1.5).
        max_yaw_jerk: Largest heading jerk [rad/s^3].
        yaw_gain: ``k_psi`` [1/s] of a turning heading's rate target
            ``r_g + k_psi (psi_g - psi)``.
    """

    #: Accepted range of each limit: what a quadrotor can fly and Ruckig can plan (a
    #: jerk of 1e-300 m/s^3 would take longer than any flight to reach a speed).
    RANGES: ClassVar[tuple[tuple[str, float, float], ...]] = (
        ("max_speed_xy", 0.01, 100.0), ("max_speed_z", 0.01, 100.0),
        ("max_accel_xy", 0.01, 100.0), ("max_accel_z", 0.01, 100.0),
        ("max_jerk_xy", 0.01, 10_000.0), ("max_jerk_z", 0.01, 10_000.0),
        ("leash_m", 0.01, 1000.0),
        ("max_yaw_rate", 0.01, 100.0), ("max_yaw_accel", 0.01, 1000.0),
        ("max_yaw_jerk", 0.01, 100_000.0),
    )

    mode: str = "jerk"
    max_speed_xy: float = 5.0
    max_speed_z: float = 2.0
    max_accel_xy: float = 0.5 * GRAVITY
    max_accel_z: float = 3.0
    max_jerk_xy: float = 20.0
    max_jerk_z: float = 20.0
    position_gain: float = 0.5
    leash_m: float = 1.0
    feedforward: bool = True
    max_yaw_rate: float = 2.0
    max_yaw_accel: float = 1.5
    max_yaw_jerk: float = 20.0
    yaw_gain: float = 2.0

    def __post_init__(self) -> None:
        require(self.mode in MODES, f"reference.mode: {self.mode!r} must be one of "
                f"{', '.join(MODES)}")
        for name, low, high in self.RANGES:
            value = getattr(self, name)
            require(math.isfinite(value) and low <= value <= high,
                    f"reference.{name}: {value} must be a finite number in [{low:g}, {high:g}]")
        require(math.isfinite(self.position_gain) and 0.0 <= self.position_gain <= 100.0,
                f"reference.position_gain: {self.position_gain} must be in [0, 100]")
        require(math.isfinite(self.yaw_gain) and 0.0 <= self.yaw_gain <= 100.0,
                f"reference.yaw_gain: {self.yaw_gain} must be in [0, 100]")

    @property
    def axis_speed(self) -> tuple[float, float, float]:
        """Per-axis speed limits [m/s]."""
        return (self.max_speed_xy, self.max_speed_xy, self.max_speed_z)

    @property
    def axis_accel(self) -> tuple[float, float, float]:
        """Per-axis acceleration limits [m/s^2] (horizontal ones over sqrt 2)."""
        xy = self.max_accel_xy / math.sqrt(2.0)
        return (xy, xy, self.max_accel_z)

    @property
    def axis_jerk(self) -> tuple[float, float, float]:
        """Per-axis jerk limits [m/s^3] (horizontal ones over sqrt 2)."""
        xy = self.max_jerk_xy / math.sqrt(2.0)
        return (xy, xy, self.max_jerk_z)


def stopping_distance(speed: float, accel: float, jerk: float | None = None) -> float:
    """Distance [m] to stop from ``speed`` [m/s] at zero acceleration.

    At deceleration ``accel`` [m/s^2] with no jerk limit (``jerk`` None): ``v^2 / (2 a)``;
    with a jerk limit ``j`` [m/s^3]: ``v^2 / (2 a) + v a / (2 j)``, exact once the
    deceleration reaches ``a`` and an upper bound below that.
    """
    v = max(speed, 0.0)
    d = v * v / (2.0 * accel)
    return d if jerk is None else d + v * accel / (2.0 * jerk)


def braking_speed(room: float, accel: float, jerk: float | None = None) -> float:
    """The largest speed [m/s] whose :func:`stopping_distance` fits within ``room`` [m]."""
    room = max(room, 0.0)
    if jerk is None:
        return math.sqrt(2.0 * accel * room)
    b = accel * accel / jerk  # v^2 + b v - 2 a room = 0
    return 0.5 * (-b + math.sqrt(b * b + 8.0 * accel * room))


class Target(Protocol):
    """What a guidance tick asks of the reference.

    A :class:`~apfsa_mj.flight.guidance.GuidanceOutput` is one.
    """

    @property
    def position(self) -> np.ndarray:
        """Target position [m], shape (3,)."""
        ...

    @property
    def velocity(self) -> np.ndarray:
        """Target velocity [m/s], shape (3,)."""
        ...

    @property
    def hold(self) -> bool:
        """Whether ``position`` is a point to stop at."""
        ...

    @property
    def stop_point(self) -> np.ndarray | None:
        """The farthest point [m] ahead at which the UAV can still stop, or None."""
        ...


class Reference(Protocol):
    """The reference generator the flight loop drives (both modes)."""

    def retarget(self, t: float, target: Target, measured: Sequence[float]) -> None:
        """A guidance tick at ``t`` [s]: the new target, and where the UAV is measured."""
        ...

    def sample(self, t: float) -> tuple[list[float], list[float], list[float] | None]:
        """``(p_r, v_r, a_r)`` at ``t`` [s]; ``a_r`` None when nothing is fed forward."""
        ...

    def retarget_yaw(self, t: float, yaw: float) -> None:
        """A guidance tick at ``t`` [s] asks for heading ``yaw`` [rad]."""
        ...

    def sample_yaw(self, t: float) -> tuple[float, float, float]:
        """``(psi_r, dpsi_r/dt, d2psi_r/dt2)`` at ``t`` [s] in rad, rad/s, rad/s^2."""
        ...


class DirectReference:
    """The guidance's target as it is (``mode="direct"``, see the module docstring).

    Args:
        position: Initial reference position [m].
        yaw: Initial heading [rad].
    """

    def __init__(self, position: Sequence[float], yaw: float = 0.0) -> None:
        self._tick = [float(v) for v in position]
        self._velocity = [0.0, 0.0, 0.0]
        self._t_tick = 0.0
        self._yaw = float(yaw)

    def retarget_yaw(self, t: float, yaw: float) -> None:
        """Take ``yaw`` [rad] as the heading from ``t`` on."""
        del t
        self._yaw = float(yaw)

    def sample_yaw(self, t: float) -> tuple[float, float, float]:
        """The last heading asked for, with no rate or acceleration."""
        del t
        return self._yaw, 0.0, 0.0

    def retarget(self, t: float, target: Target, measured: Sequence[float]) -> None:
        """Take the target as the reference from ``t`` on."""
        del measured
        self._tick = target.position.tolist()
        self._velocity = target.velocity.tolist()
        self._t_tick = t

    def sample(self, t: float) -> tuple[list[float], list[float], None]:
        """The target's position moved on with its velocity since the tick."""
        v = self._velocity
        if t == self._t_tick:
            return self._tick, v, None
        lag = t - self._t_tick
        tick = self._tick
        return [tick[0] + v[0] * lag, tick[1] + v[1] * lag, tick[2] + v[2] * lag], v, None


class JerkLimitedReference:
    """Jerk-limited reference by Ruckig (``mode="jerk"``, see the module docstring).

    It starts at rest at ``position`` with heading ``yaw``.

    Args:
        config: Limits and gains.
        position: Initial position [m].
        yaw: Initial heading [rad].
    """

    def __init__(
        self, config: ReferenceConfig, position: Sequence[float], yaw: float = 0.0
    ) -> None:
        self.config = config
        self.heading = HeadingReference(config, yaw)
        self._otg = Ruckig(3)
        self._input = inp = InputParameter(3)
        inp.max_velocity = list(config.axis_speed)
        inp.max_acceleration = list(config.axis_accel)
        inp.max_jerk = list(config.axis_jerk)
        inp.synchronization = Synchronization.Phase
        self._trajectory = Trajectory(3)
        self._t0 = 0.0
        self._rest = [float(v) for v in position]
        self._moving = False  # whether a trajectory has been computed
        self._target: tuple[str, tuple[float, ...]] | None = None
        self.recalculations = 0
        self.failures = 0  # Ruckig calculations that failed (the reference then stops)

    def state(self, t: float) -> tuple[list[float], list[float], list[float]]:
        """``(p, v, a)`` of the reference at ``t`` [s]."""
        if not self._moving:
            return list(self._rest), [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        p, v, a = self._trajectory.at_time(max(t - self._t0, 0.0))
        return list(p), list(v), list(a)

    def velocity_target(
        self, position: np.ndarray, velocity: np.ndarray, measured: Sequence[float]
    ) -> list[float]:
        """``v_g + k_p (p_g - p)``, scaled (direction kept) into the speed limits [m/s].

        In Python floats: the same operations, component by component, as numpy's on
        the three-vectors, at a fraction of the cost (this runs at every guidance tick
        of a velocity target).
        """
        cfg = self.config
        k = cfg.position_gain
        px, py, pz = as_floats(position)
        vx, vy, vz = as_floats(velocity)
        mx, my, mz = as_floats(measured)
        tx, ty, tz = vx + k * (px - mx), vy + k * (py - my), vz + k * (pz - mz)
        horizontal = math.hypot(tx, ty)
        scale = 1.0
        if horizontal > cfg.max_speed_xy:
            scale = cfg.max_speed_xy / horizontal
        if abs(tz) * scale > cfg.max_speed_z:
            scale = cfg.max_speed_z / abs(tz)
        return [tx * scale, ty * scale, tz * scale]

    def retarget(self, t: float, target: Target, measured: Sequence[float]) -> None:
        """Plan the jerk-limited motion from the reference's state at ``t`` to ``target``.

        A hold is a position target at rest. A target with a ``stop_point`` is a
        position target at rest there, flown at no more than the target's speed per
        axis (so the reference can always stop short of what guidance saw ahead, its
        own acceleration included); a new tick moves the stop point on. Any other
        target is a velocity target, ``v_g + k_p (p_g - p)``.
        """
        p, v, a = self.state(t)
        leashed = self._leash(p, measured)
        cfg = self.config
        if target.hold:
            key: tuple[str, tuple[float, ...]] = ("hold", tuple(target.position.tolist()))
        elif target.stop_point is not None:
            key = ("stop", (*target.stop_point.tolist(), *np.abs(target.velocity).tolist()))
        else:
            key = ("velocity", tuple(self.velocity_target(
                target.position, target.velocity, measured)))
        if key == self._target and not leashed and self._moving:
            return  # the motion under way already goes there
        inp = self._input
        inp.current_position, inp.current_velocity, inp.current_acceleration = p, v, a
        inp.target_velocity = [0.0, 0.0, 0.0]
        inp.target_acceleration = [0.0, 0.0, 0.0]
        inp.max_velocity = list(cfg.axis_speed)
        if key[0] == "velocity":
            inp.control_interface = ControlInterface.Velocity
            inp.target_velocity = list(key[1])
        else:
            inp.control_interface = ControlInterface.Position
            inp.target_position = list(key[1][:3])
            if key[0] == "stop":
                inp.max_velocity = [
                    min(max(speed, _CREEP), limit)
                    for speed, limit in zip(key[1][3:], cfg.axis_speed, strict=True)
                ]
        result = self._calculate()
        if result not in (Result.Working, Result.Finished):
            # Should not happen for a state within the limits; stop rather than jump.
            self.failures += 1
            inp.control_interface = ControlInterface.Velocity
            inp.target_velocity = [0.0, 0.0, 0.0]
            inp.max_velocity = list(cfg.axis_speed)
            result = self._calculate()
            key = ("velocity", (0.0, 0.0, 0.0))
            if result not in (Result.Working, Result.Finished):
                # Nothing Ruckig can plan from here (a state blown far out of its
                # limits by a diverging flight): the reference holds where it is, and
                # the flight's own checks end it.
                self._rest = p
                self._moving = False
                self._target = None
                return
        self.recalculations += 1
        self._t0 = t
        self._target = key
        self._moving = True

    def _calculate(self) -> Result | None:
        """Ruckig's result for the input as set; None for an input it rejects outright.

        Ruckig's Python binding raises ``ValueError`` for result codes it has no name
        for (e.g. -101, an input it cannot read, such as values beyond its range), and
        ``RuckigError`` (not a ``RuntimeError``) where its first step finds no profile,
        as for a vertical stop at creep speed begun while decelerating harder than
        allowed (met on forest:2).
        """
        try:
            return self._otg.calculate(self._input, self._trajectory)
        except (ValueError, RuntimeError, RuckigError):
            return None

    def _leash(self, p: list[float], measured: Sequence[float]) -> bool:
        """Pull ``p`` (in place) within ``leash_m`` of ``measured``; whether it moved."""
        gap = [p[0] - measured[0], p[1] - measured[1], p[2] - measured[2]]
        distance = math.sqrt(gap[0] ** 2 + gap[1] ** 2 + gap[2] ** 2)
        leash = self.config.leash_m
        if distance <= leash:
            return False
        for i in range(3):
            p[i] = measured[i] + gap[i] * (leash / distance)
        return True

    def sample(self, t: float) -> tuple[list[float], list[float], list[float] | None]:
        """``(p_r, v_r, a_r)`` at ``t`` [s] (``a_r`` None without feed-forward)."""
        p, v, a = self.state(t)
        return p, v, (a if self.config.feedforward else None)

    def retarget_yaw(self, t: float, yaw: float) -> None:
        """Turn the heading towards ``yaw`` [rad] (:class:`HeadingReference`)."""
        self.heading.retarget(t, yaw)

    def sample_yaw(self, t: float) -> tuple[float, float, float]:
        """``(psi_r, dpsi_r/dt, d2psi_r/dt2)`` at ``t`` [s] (no rates without feed-forward)."""
        psi, rate, accel = self.heading.state(t)
        return (psi, rate, accel) if self.config.feedforward else (psi, 0.0, 0.0)


class HeadingReference:
    """A jerk-limited heading reference by Ruckig (one axis), with its rate and acceleration.

    Guidance asks for a heading at each tick (its heading filter turns it at a bounded
    rate). The reference turns to it along the time-optimal motion within
    ``max_yaw_rate``, ``max_yaw_accel`` and ``max_yaw_jerk``: a position target
    ``psi_g`` at rest when the target holds still (reached exactly), and while the
    targets move at ``r_g = (psi_g - psi_g,prev) / (t - t_prev)`` a rate target
    ``r_g + k_psi (psi_g - psi)`` (bounded by ``max_yaw_rate``), so a steady turn is
    followed at its rate, not stopped at every tick. Angles are unwrapped: the target is
    taken the short way round from the reference's heading, and :meth:`state` wraps the
    heading into ``[-pi, pi]``.

    Args:
        config: The limits.
        yaw: Initial heading [rad], at rest.
    """

    def __init__(self, config: ReferenceConfig, yaw: float) -> None:
        self.config = config
        self._otg = Ruckig(1)
        self._input = inp = InputParameter(1)
        inp.max_velocity = [config.max_yaw_rate]
        inp.max_acceleration = [config.max_yaw_accel]
        inp.max_jerk = [config.max_yaw_jerk]
        inp.control_interface = ControlInterface.Position
        self._trajectory = Trajectory(1)
        self._t0 = 0.0
        self._rest = float(yaw)  # unwrapped heading at rest
        self._moving = False
        # (t, unwrapped target, heading asked) of the last tick.
        self._last: tuple[float, float, float] | None = None
        self.failures = 0

    def _unwrapped_state(self, t: float) -> tuple[float, float, float]:
        if not self._moving:
            return self._rest, 0.0, 0.0
        p, v, a = self._trajectory.at_time(max(t - self._t0, 0.0))
        return float(p[0]), float(v[0]), float(a[0])

    def state(self, t: float) -> tuple[float, float, float]:
        """``(psi, dpsi/dt, d2psi/dt2)`` at ``t`` [s]; ``psi`` in ``[-pi, pi]`` [rad]."""
        psi, rate, accel = self._unwrapped_state(t)
        return math.remainder(psi, math.tau), rate, accel

    def retarget(self, t: float, yaw: float) -> None:
        """Turn towards heading ``yaw`` [rad] from ``t`` [s] on."""
        psi, rate, accel = self._unwrapped_state(t)
        yaw = float(yaw)
        if self._last is not None and yaw == self._last[2]:
            # The same heading asked again: the same unwrapped goal. Unwrapped anew from a
            # heading that has moved, it would differ in its last bits, and that rounding
            # read as a moving target would keep the reference from ever settling.
            goal = self._last[1]
        else:
            goal = psi + math.remainder(yaw - psi, math.tau)
        target_rate = 0.0
        if self._last is not None and t > self._last[0]:
            last_t, last_goal, _ = self._last
            moved = math.remainder(goal - last_goal, math.tau)
            limit = self.config.max_yaw_rate
            target_rate = min(max(moved / (t - last_t), -limit), limit)
        self._last = (t, goal, yaw)
        if not self._moving and goal == psi and target_rate == 0.0:
            return  # at rest on the heading asked for
        inp = self._input
        inp.current_position, inp.current_velocity, inp.current_acceleration = (
            [psi], [rate], [accel]
        )
        inp.target_acceleration = [0.0]
        if target_rate == 0.0:  # a held heading: reached exactly, at rest
            inp.control_interface = ControlInterface.Position
            inp.target_position, inp.target_velocity = [goal], [0.0]
        else:  # a turning heading: its rate, corrected towards it
            limit = self.config.max_yaw_rate
            turn_rate = target_rate + self.config.yaw_gain * (goal - psi)
            inp.control_interface = ControlInterface.Velocity
            inp.target_velocity = [min(max(turn_rate, -limit), limit)]
        result = self._calculate()
        if result not in (Result.Working, Result.Finished):
            # A state beyond the limits (a diverging flight): hold the heading reached.
            self.failures += 1
            self._rest, self._moving = psi, False
            return
        self._t0 = t
        self._moving = True

    def _calculate(self) -> Result | None:
        """Ruckig's result for the input as set; None for an input it rejects outright."""
        try:
            return self._otg.calculate(self._input, self._trajectory)
        except (ValueError, RuntimeError, RuckigError):
            return None


def make_reference(
    config: ReferenceConfig, position: Sequence[float], yaw: float = 0.0
) -> Reference:
    """The generator of ``config.mode``, at rest at ``position`` [m] with heading ``yaw`` [rad]."""
    if config.mode == "direct":
        return DirectReference(position, yaw)
    return JerkLimitedReference(config, position, yaw)
