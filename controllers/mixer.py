r"""Motor mixing: body wrench ``(T, tau)`` -> rotor thrusts, with thrust-first saturation.

For a quadrotor the allocation matrix ``A`` of
:meth:`~controllers.vehicle.VehicleParams.wrench_matrix` is square and invertible (X or +
configuration with alternating yaw coefficients), so the unsaturated thrusts are

.. math::

    f = A^{-1} (T, \tau_x, \tau_y, \tau_z)^T
      = T c + f_{xy} + f_z,

with ``c = A^{-1} e_1`` (collective part), ``f_xy`` the roll/pitch part and ``f_z`` the
yaw part. When ``f`` leaves ``[f_min, f_max]`` the demand is reduced in order of
importance:

1. ``T`` is clipped to the range where ``T c`` alone is feasible;
2. the roll/pitch part is scaled by the largest ``s_xy`` in ``[0, 1]`` that keeps
   ``T c + s_xy f_xy`` feasible;
3. the yaw part is scaled by the largest ``s_z`` in ``[0, 1]`` that keeps
   ``T c + s_xy f_xy + s_z f_z`` feasible;
4. the result is clipped to ``[f_min, f_max]`` (a no-op up to rounding).

So collective thrust is kept first, then roll and pitch, and yaw gives way first. The
arithmetic is plain Python on floats, which is faster than numpy for four numbers.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from controllers.vehicle import VehicleParams

__all__ = ["MixResult", "Mixer"]


@dataclass(frozen=True)
class MixResult:
    """Rotor thrusts for one wrench demand.

    Attributes:
        thrusts: Thrust of each rotor [N], inside ``[thrust_min, thrust_max]``.
        collective: The collective thrust that was kept [N].
        roll_pitch_scale: ``s_xy`` in ``[0, 1]`` (1: roll/pitch demand met).
        yaw_scale: ``s_z`` in ``[0, 1]`` (1: yaw demand met).

    """

    thrusts: tuple[float, ...]
    collective: float
    roll_pitch_scale: float
    yaw_scale: float

    @property
    def saturated(self) -> bool:
        """Whether any part of the demand had to be reduced."""
        return self.roll_pitch_scale < 1.0 or self.yaw_scale < 1.0


def _largest_scale(base: list[float], part: list[float], lo: list[float], hi: list[float]) -> float:
    """Largest ``s`` in ``[0, 1]`` with ``lo <= base + s part <= hi`` (``base`` feasible)."""
    scale = 1.0
    for b, p, low, high in zip(base, part, lo, hi, strict=True):
        if p > 0.0:
            room = (high - b) / p
        elif p < 0.0:
            room = (low - b) / p
        else:
            continue
        if room < scale:
            scale = room
    return max(scale, 0.0)


class Mixer:
    """Allocation-matrix inverse with thrust-first saturation (see the module docstring).

    Args:
        vehicle: Rotor geometry and thrust limits; must have four rotors whose allocation
            matrix is invertible and whose collective column ``c`` is positive.

    Raises:
        ValueError: When the allocation matrix cannot be inverted.

    """

    def __init__(self, vehicle: VehicleParams) -> None:
        matrix = vehicle.wrench_matrix()
        if matrix.shape != (4, 4):
            raise ValueError(f"the mixer needs 4 rotors, got {vehicle.rotor_count}")
        if abs(np.linalg.det(matrix)) < 1e-12:
            raise ValueError("the allocation matrix is singular")
        inverse = np.linalg.inv(matrix)
        if np.any(inverse[:, 0] <= 0.0):
            raise ValueError("collective thrust must raise every rotor's thrust")
        self.matrix = matrix
        self.inverse = inverse
        self._c = inverse[:, 0].tolist()
        self._rp = inverse[:, 1:3].tolist()
        self._yaw = inverse[:, 3].tolist()
        self._lo = vehicle.thrust_min.tolist()
        self._hi = vehicle.thrust_max.tolist()
        self._t_min = max(lo / c for lo, c in zip(self._lo, self._c, strict=True))
        self._t_max = min(hi / c for hi, c in zip(self._hi, self._c, strict=True))
        self._per_ctrl = vehicle.thrust_per_ctrl.tolist()

    @property
    def collective_range(self) -> tuple[float, float]:
        """Range of collective thrust ``T`` [N] that the rotors can give with no torque."""
        return self._t_min, self._t_max

    def mix(self, collective: float, torque: Sequence[float]) -> MixResult:
        """Rotor thrusts for collective thrust ``T`` [N] and body torque ``tau`` [N m].

        Args:
            collective: ``T`` along the body ``z`` axis [N].
            torque: ``(tau_x, tau_y, tau_z)`` about the centre of mass [N m].

        Returns:
            The thrusts and how much of the demand was met.

        """
        thrusts, kept, s_rp, s_yaw = self.mix_flat(
            float(collective), float(torque[0]), float(torque[1]), float(torque[2])
        )
        return MixResult(tuple(thrusts), kept, s_rp, s_yaw)

    def mix_flat(
        self, collective: float, tx: float, ty: float, tz: float
    ) -> tuple[list[float], float, float, float]:
        """:meth:`mix` on floats; returns ``(thrusts, T, s_xy, s_z)`` without objects."""
        t = min(max(collective, self._t_min), self._t_max)
        base = [t * c for c in self._c]
        rp = [row[0] * tx + row[1] * ty for row in self._rp]
        s_rp = _largest_scale(base, rp, self._lo, self._hi)
        base = [b + s_rp * p for b, p in zip(base, rp, strict=True)]
        yaw = [k * tz for k in self._yaw]
        s_yaw = _largest_scale(base, yaw, self._lo, self._hi)
        thrusts = [
            min(max(b + s_yaw * y, lo), hi)
            for b, y, lo, hi in zip(base, yaw, self._lo, self._hi, strict=True)
        ]
        return thrusts, t, s_rp, s_yaw

    def thrusts_to_ctrl(self, thrusts: Sequence[float]) -> list[float]:
        """Actuator commands [ctrl units] for rotor thrusts [N]."""
        return [f / k for f, k in zip(thrusts, self._per_ctrl, strict=True)]

    def wrench(self, thrusts: Sequence[float]) -> np.ndarray:
        """Return ``A f``, the ``(T, tau_x, tau_y, tau_z)`` the thrusts produce [N, N m]."""
        return self.matrix @ np.asarray(thrusts, dtype=float)
