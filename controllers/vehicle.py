r"""Physical parameters and state of a multirotor, as the controllers consume them.

The numbers are not written here: :mod:`apfsa_mj.sim.vehicle` reads them from the compiled
MuJoCo model (``models/quadrotor.xml`` is their single source) and fills a
:class:`VehicleParams`. Tests may build one by hand.

Frames: the world frame has ``z`` up; the body frame is the UAV body's frame, ``x``
forward. Rotor ``i`` sits at ``r_i`` (body frame, relative to the centre of mass) and
pushes with thrust ``f_i >= 0`` [N] along the unit axis ``a_i``; its drag produces the
reaction moment ``k_i f_i a_i`` [N m]. The body wrench of the rotors is therefore

.. math::

    F = \sum_i f_i a_i, \qquad
    \tau = \sum_i f_i (r_i \times a_i + k_i a_i).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "FLAT_STATE_SIZE",
    "STATE_BODY_RATES",
    "STATE_POSITION",
    "STATE_QUATERNION",
    "STATE_VELOCITY",
    "VehicleParams",
    "VehicleState",
]

# The flat state: 13 floats ``[p (3), q (4), v (3), w (3)]``, the layout of
# ``Simulation.state_flat()``, ``CascadedPD.update_flat`` and the sensor-noise model.
# Position ``p`` [m] and velocity ``v`` [m/s] in the world frame, orientation ``q``
# ``(w, x, y, z)``, body rates ``w`` [rad/s] in the body frame. Slice a flat state with
# these names, never with literal indices.
FLAT_STATE_SIZE = 13
STATE_POSITION = slice(0, 3)
STATE_QUATERNION = slice(3, 7)
STATE_VELOCITY = slice(7, 10)
STATE_BODY_RATES = slice(10, 13)


def _frozen_array(value: object, shape: tuple[int, ...], name: str) -> np.ndarray:
    array = np.array(value, dtype=float)
    if array.shape != shape:
        raise ValueError(f"{name}: shape {array.shape} must be {shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name}: must be finite")
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class VehicleParams:
    """Rigid-body and actuator parameters of a multirotor with ``n`` rotors.

    Attributes:
        mass: Total mass ``m`` [kg] (every body of the vehicle).
        inertia: Inertia tensor ``J`` about the centre of mass, body frame [kg m^2],
            shape (3, 3).
        gravity: Gravitational acceleration ``g`` in the world frame [m/s^2], shape (3,),
            e.g. ``(0, 0, -9.81)``.
        rotor_positions: ``r_i`` relative to the centre of mass, body frame [m], (n, 3).
        rotor_axes: Unit thrust directions ``a_i``, body frame, shape (n, 3).
        yaw_coefficients: Reaction moment per thrust ``k_i`` [N m / N], shape (n,).
        thrust_min: Smallest thrust of each rotor [N], shape (n,).
        thrust_max: Largest thrust of each rotor [N], shape (n,).
        thrust_per_ctrl: Thrust per unit of actuator command [N / ctrl unit], shape (n,);
            the command of rotor ``i`` is ``f_i / thrust_per_ctrl[i]``.
        com: Centre of mass in the body frame [m], shape (3,); the state's position is
            the body origin, which is ``com`` away from it.

    """

    mass: float
    inertia: np.ndarray
    gravity: np.ndarray
    rotor_positions: np.ndarray
    rotor_axes: np.ndarray
    yaw_coefficients: np.ndarray
    thrust_min: np.ndarray
    thrust_max: np.ndarray
    thrust_per_ctrl: np.ndarray
    com: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        if not (math.isfinite(self.mass) and self.mass > 0.0):
            raise ValueError(f"mass: {self.mass} must be a finite number > 0")
        n = len(np.atleast_1d(np.asarray(self.yaw_coefficients)))
        set_ = object.__setattr__
        set_(self, "mass", float(self.mass))
        set_(self, "inertia", _frozen_array(self.inertia, (3, 3), "inertia"))
        set_(self, "gravity", _frozen_array(self.gravity, (3,), "gravity"))
        set_(
            self, "rotor_positions", _frozen_array(self.rotor_positions, (n, 3), "rotor_positions")
        )
        set_(self, "rotor_axes", _frozen_array(self.rotor_axes, (n, 3), "rotor_axes"))
        set_(
            self, "yaw_coefficients", _frozen_array(self.yaw_coefficients, (n,), "yaw_coefficients")
        )
        set_(self, "thrust_min", _frozen_array(self.thrust_min, (n,), "thrust_min"))
        set_(self, "thrust_max", _frozen_array(self.thrust_max, (n,), "thrust_max"))
        set_(self, "thrust_per_ctrl", _frozen_array(self.thrust_per_ctrl, (n,), "thrust_per_ctrl"))
        set_(self, "com", _frozen_array(self.com, (3,), "com"))
        if not np.allclose(self.inertia, self.inertia.T):
            raise ValueError("inertia: must be symmetric")
        if np.any(np.linalg.eigvalsh(self.inertia) <= 0.0):
            raise ValueError("inertia: must be positive definite")
        if not np.allclose(np.linalg.norm(self.rotor_axes, axis=1), 1.0):
            raise ValueError("rotor_axes: every axis must have unit length")
        if np.any(self.thrust_min < 0.0) or np.any(self.thrust_max <= self.thrust_min):
            raise ValueError("thrust range: need 0 <= thrust_min < thrust_max")
        if np.any(self.thrust_per_ctrl <= 0.0):
            raise ValueError("thrust_per_ctrl: must be > 0")

    @property
    def rotor_count(self) -> int:
        """Number of rotors ``n``."""
        return len(self.yaw_coefficients)

    @property
    def gravity_magnitude(self) -> float:
        """``|g|`` [m/s^2]."""
        return float(np.linalg.norm(self.gravity))

    @property
    def weight(self) -> float:
        """``m |g|`` [N]."""
        return self.mass * self.gravity_magnitude

    @property
    def hover_thrust(self) -> float:
        """Thrust per rotor that balances the weight when all share it, ``m |g| / n`` [N]."""
        return self.weight / self.rotor_count

    @property
    def arm_length(self) -> float:
        """Mean distance of the rotors from the centre of mass in the body x-y plane [m]."""
        return float(np.mean(np.hypot(self.rotor_positions[:, 0], self.rotor_positions[:, 1])))

    @property
    def ctrl_min(self) -> np.ndarray:
        """Smallest actuator command of each rotor [ctrl units]."""
        return self.thrust_min / self.thrust_per_ctrl

    @property
    def ctrl_max(self) -> np.ndarray:
        """Largest actuator command of each rotor [ctrl units]."""
        return self.thrust_max / self.thrust_per_ctrl

    def wrench_matrix(self) -> np.ndarray:
        r"""Allocation matrix ``A`` mapping rotor thrusts ``f`` [N] to ``(T, tau)``.

        ``T`` is the thrust along the body ``z`` axis [N] and ``tau`` the body torque
        about the centre of mass [N m]:

        .. math::

            A_{0i} = a_i \cdot e_3, \qquad
            A_{1:4,i} = r_i \times a_i + k_i a_i.

        Returns:
            Shape (4, n).

        """
        torque = np.cross(self.rotor_positions, self.rotor_axes) + (
            self.yaw_coefficients[:, None] * self.rotor_axes
        )
        return np.vstack([self.rotor_axes[:, 2], torque.T])


@dataclass(frozen=True, eq=False)
class VehicleState:
    """Kinematic state of the vehicle.

    Attributes:
        position: Body origin in the world frame [m], shape (3,).
        velocity: Linear velocity of the body origin, world frame [m/s], shape (3,).
        quaternion: Orientation ``(w, x, y, z)`` of the body in the world, shape (4,).
        angular_velocity: Angular velocity in the body frame [rad/s], shape (3,).

    """

    position: np.ndarray
    velocity: np.ndarray
    quaternion: np.ndarray
    angular_velocity: np.ndarray

    @classmethod
    def at_rest(cls, position: object, yaw: float = 0.0) -> VehicleState:
        """Return a level state at ``position`` [m], heading ``yaw`` [rad], at rest."""
        half = 0.5 * yaw
        return cls(
            position=np.array(position, dtype=float),
            velocity=np.zeros(3),
            quaternion=np.array([math.cos(half), 0.0, 0.0, math.sin(half)]),
            angular_velocity=np.zeros(3),
        )
