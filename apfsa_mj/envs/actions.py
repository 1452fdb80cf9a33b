"""The two action modes, as the flight loop's own interfaces (pure numpy).

An action enters the flight where a planner's guidance or the cascaded PD would, so the
physics, the controller, the disturbances and the end reasons stay those of
:class:`~apfsa_mj.flight.loop.Flight`:

* ``action="velocity"``: :class:`VelocityCommand` is the flight's
  :class:`~apfsa_mj.flight.guidance.Guidance`. At each guidance tick it turns the latest
  action, a reference velocity ``v_r`` [m/s] and a yaw rate ``r`` [rad/s], into the
  reference ``(p_r, v_r, psi_r)`` the cascaded PD tracks, the way online APF-SA
  guidance does (:class:`~apfsa_mj.flight.guidance.FieldGuidance`): ``p_r`` is the last
  tick's reference moved on with its velocity, kept within ``reference_leash_m`` of the
  measured position (the measured position itself at the first tick, or with a leash of
  0), and ``psi_r`` turns by ``r T`` per guidance period ``T``. ``v_r`` is limited to
  the scene's top speed. With ``action="velocity_stop"`` the action also gives a stop
  point (an offset from the measured position): the tick's target then carries it as
  ``stop_point``, the point the jerk-limited reference flies to at no more than the
  action's speed per axis and can always stop at, as for ``fly``'s field guidance.
* ``action="motors"``: :class:`MotorCommand` is the flight's
  :class:`~controllers.base.Controller`: it ignores the reference and gives the four
  rotor commands of the action, mapped from [-1, 1] onto each motor's
  ``[ctrl_min, ctrl_max]``; :class:`HoldGuidance` fills in the logged reference.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from apfsa_mj.flight.guidance import GuidanceOutput
from controllers.cascaded_pd import Reference
from controllers.vehicle import VehicleParams, VehicleState

__all__ = ["HoldGuidance", "MotorCommand", "VelocityCommand", "normalised_to_ctrl"]


class VelocityCommand:
    """A :class:`~apfsa_mj.flight.guidance.Guidance` that flies the latest velocity action.

    Args:
        yaw: Initial heading reference [rad].
        period_s: Guidance period ``T`` [s] (the yaw rate acts over it).
        leash_m: ``reference_leash_m`` of the flight's guidance settings [m].
        max_speed: Largest reference speed [m/s] (the scene's ``speed.max``).

    Attributes:
        escapes: Always 0 (counted by a planner's guidance, not here).
        yaw: The heading reference of the last tick [rad].
    """

    def __init__(self, yaw: float, period_s: float, leash_m: float, max_speed: float) -> None:
        self.escapes = 0
        self.yaw = yaw
        self.period_s = period_s
        self.leash_m = leash_m
        self.max_speed = max_speed
        self._velocity = [0.0, 0.0, 0.0]
        self._yaw_rate = 0.0
        self._stop_offset: list[float] | None = None
        self._ref: list[float] | None = None
        self._ref_v = [0.0, 0.0, 0.0]
        self._ref_t = 0.0

    def command(
        self,
        velocity: Sequence[float] | np.ndarray,
        yaw_rate: float,
        stop_offset: Sequence[float] | np.ndarray | None = None,
    ) -> None:
        """Fly ``velocity`` [m/s] (capped at ``max_speed``) and ``yaw_rate`` [rad/s] from now on.

        ``stop_offset`` [m]: the stop point, relative to the position measured at the
        next tick (None: no stop point, a velocity target).
        """
        self._stop_offset = None if stop_offset is None else [float(v) for v in stop_offset]
        vx, vy, vz = float(velocity[0]), float(velocity[1]), float(velocity[2])
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        if speed > self.max_speed:
            scale = self.max_speed / speed
            vx, vy, vz = vx * scale, vy * scale, vz * scale
        self._velocity = [vx, vy, vz]
        self._yaw_rate = float(yaw_rate)

    def update(self, position: np.ndarray, velocity: np.ndarray, t: float) -> GuidanceOutput:
        """The reference at the guidance tick ``t`` [s] of the UAV measured at ``position``."""
        del velocity  # the reference follows the action, not the measured velocity
        px, py, pz = np.asarray(position, dtype=float).tolist()
        last = self._ref
        if last is None or self.leash_m <= 0.0:
            ref = [px, py, pz]
        else:
            lag = max(t - self._ref_t, 0.0)
            v0 = self._ref_v
            ref = [last[0] + v0[0] * lag, last[1] + v0[1] * lag, last[2] + v0[2] * lag]
            gx, gy, gz = ref[0] - px, ref[1] - py, ref[2] - pz
            distance = math.sqrt(gx * gx + gy * gy + gz * gz)
            if distance > self.leash_m:
                k = self.leash_m / distance
                ref = [px + gx * k, py + gy * k, pz + gz * k]
        v = self._velocity
        self.yaw = math.remainder(self.yaw + self._yaw_rate * self.period_s, math.tau)
        self._ref, self._ref_v, self._ref_t = ref, v, t
        offset = self._stop_offset
        stop = None if offset is None else np.array(
            [px + offset[0], py + offset[1], pz + offset[2]])
        return GuidanceOutput(
            position=np.array(ref), velocity=np.array(v), yaw=self.yaw, stop_point=stop
        )


class HoldGuidance:
    """A :class:`~apfsa_mj.flight.guidance.Guidance` for the motor actions: a reference to log.

    It reports the measured position, zero velocity and the initial heading; the
    :class:`MotorCommand` controller ignores it.
    """

    def __init__(self, yaw: float) -> None:
        self.escapes = 0
        self.yaw = yaw

    def update(self, position: np.ndarray, velocity: np.ndarray, t: float) -> GuidanceOutput:
        """Hold where the UAV is."""
        del velocity, t
        return GuidanceOutput(
            position=np.array(position, dtype=float), velocity=np.zeros(3), yaw=self.yaw
        )


def normalised_to_ctrl(action: np.ndarray, vehicle: VehicleParams) -> list[float]:
    """Rotor commands [ctrl units] of ``action`` in [-1, 1]: -1 is ``ctrl_min``, 1 ``ctrl_max``."""
    a = np.clip(np.asarray(action, dtype=float).reshape(-1), -1.0, 1.0)
    lo, hi = vehicle.ctrl_min, vehicle.ctrl_max
    out: list[float] = (lo + 0.5 * (a + 1.0) * (hi - lo)).tolist()
    return out


class MotorCommand:
    """A :class:`~controllers.base.Controller` that gives the rotors the latest motor action.

    Args:
        vehicle: The vehicle (its actuator ranges map the normalised action).
        period_s: Control period [s].
    """

    def __init__(self, vehicle: VehicleParams, period_s: float) -> None:
        self.vehicle = vehicle
        self.period_s = period_s
        self._ctrl = normalised_to_ctrl(np.full(len(vehicle.ctrl_min), -1.0), vehicle)

    def command(self, action: Sequence[float] | np.ndarray) -> None:
        """Give the rotors ``action`` (normalised, clipped to [-1, 1]) from now on."""
        self._ctrl = normalised_to_ctrl(np.asarray(action, dtype=float), self.vehicle)

    def reset(self) -> None:
        """Nothing to forget but the command: the rotors get their minimum."""
        self._ctrl = normalised_to_ctrl(np.full(len(self.vehicle.ctrl_min), -1.0), self.vehicle)

    def update(self, state: VehicleState, reference: Reference) -> np.ndarray:
        """The commanded rotor commands [ctrl units] (state and reference are ignored)."""
        del state, reference
        return np.array(self._ctrl)

    def update_flat(
        self,
        state: Sequence[float],
        ref_position: Sequence[float],
        ref_velocity: Sequence[float],
        ref_yaw: float,
        ref_acceleration: Sequence[float] | None = None,
        ref_yaw_rate: float = 0.0,
        ref_yaw_accel: float = 0.0,
    ) -> list[float]:
        """The commanded rotor commands [ctrl units] (the flight loop's call)."""
        del state, ref_position, ref_velocity, ref_yaw, ref_acceleration
        del ref_yaw_rate, ref_yaw_accel
        return list(self._ctrl)
