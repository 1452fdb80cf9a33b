"""How a flight flew, as a real quadrotor would feel it (pure numpy).

What guidance asks of the vehicle and what the vehicle did, from the per-control-step
arrays of a :class:`~apfsa_mj.flight.log.FlightLog` (or the columns of
``trajectory.csv``, which hold the same numbers):

* commanded (reference) acceleration: ``|Delta v_r| / Delta t`` between two control
  steps, from the logged reference velocity [m/s^2];
* flown acceleration: ``|Delta v| / Delta t`` of the true velocity [m/s^2];
* jerk: ``|Delta a| / Delta t`` of each of the two [m/s^3];
* body rate: ``|omega|`` of the body angular velocity [rad/s];
* motor at a limit: the fraction of control steps with at least one motor command at
  its lower or upper limit;
* the lowest height above the ground (``z = 0``) of the UAV centre, and the lowest
  ground clearance (that height minus the UAV's bounding radius) [m].

Finite differences at the control rate are what a logger on the vehicle would see; a
reference that jumps between two steps shows as a large acceleration. The percentiles
are numpy's (linear interpolation). A flight of fewer than 2 (3 for jerk) steps has no
differences: those values are 0.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

# Tolerance [ctrl units] within which a motor command counts as at its limit.
_AT_LIMIT = 1e-6


@dataclass(frozen=True)
class FlightQuality:
    """Flight-quality figures of one flight (see the module docstring).

    Attributes:
        reference_accel_p99: 99th percentile of the commanded acceleration [m/s^2].
        reference_accel_max: Largest commanded acceleration [m/s^2].
        flown_accel_p99: 99th percentile of the flown acceleration [m/s^2].
        flown_accel_max: Largest flown acceleration [m/s^2].
        reference_jerk_p99: 99th percentile of the commanded jerk [m/s^3].
        flown_jerk_p99: 99th percentile of the flown jerk [m/s^3].
        body_rate_p99: 99th percentile of the body rate ``|omega|`` [rad/s].
        motor_limit_fraction: Fraction of control steps with a motor at a limit [0, 1].
        min_height_m: Lowest height of the UAV centre above the ground [m].
        min_ground_clearance_m: ``min_height_m`` minus the UAV's bounding radius [m].
    """

    reference_accel_p99: float
    reference_accel_max: float
    flown_accel_p99: float
    flown_accel_max: float
    reference_jerk_p99: float
    flown_jerk_p99: float
    body_rate_p99: float
    motor_limit_fraction: float
    min_height_m: float
    min_ground_clearance_m: float

    def to_dict(self) -> dict[str, Any]:
        """The figures as a JSON-ready dict (``metrics.json``'s ``flight_quality``)."""
        return asdict(self)


def _rates(t: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``|Delta values| / Delta t`` between consecutive rows (rows with ``Delta t > 0``)."""
    if len(t) < 2:
        return np.zeros((0, values.shape[1]))
    dt = np.diff(t)
    keep = dt > 0.0
    return np.diff(values, axis=0)[keep] / dt[keep, None]


def _p99(values: np.ndarray) -> float:
    return float(np.percentile(values, 99.0)) if len(values) else 0.0


def _max(values: np.ndarray) -> float:
    return float(values.max()) if len(values) else 0.0


def derivative_norms(t: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(|d/dt values|, |d2/dt2 values|)`` per step by finite differences.

    Args:
        t: Times [s], shape (N,).
        values: A vector per time, shape (N, 3) (a velocity gives acceleration and jerk).

    Returns:
        Shapes (N', ) and (N'', ) with ``N' <= N - 1`` and ``N'' <= N - 2``.
    """
    t = np.asarray(t, dtype=float)
    if len(t) < 2:  # no step to differentiate (a flight that ended before its first)
        return np.zeros(0), np.zeros(0)
    values = np.asarray(values, dtype=float).reshape(len(t), -1)
    first = _rates(t, values)
    if len(t) < 2:
        return np.zeros(0), np.zeros(0)
    dt = np.diff(t)
    mid = 0.5 * (t[:-1] + t[1:])[dt > 0.0]
    second = _rates(mid, first)
    return np.linalg.norm(first, axis=1), np.linalg.norm(second, axis=1)


def motor_limit_fraction(motor: np.ndarray, ctrl_min: np.ndarray, ctrl_max: np.ndarray) -> float:
    """Fraction of rows of ``motor`` (N, 4) with a command at ``ctrl_min`` or ``ctrl_max``."""
    motor = np.asarray(motor, dtype=float)
    if not len(motor):
        return 0.0
    low = motor <= np.asarray(ctrl_min, dtype=float) + _AT_LIMIT
    high = motor >= np.asarray(ctrl_max, dtype=float) - _AT_LIMIT
    return float(np.mean(np.any(low | high, axis=1)))


def flight_quality(
    t: np.ndarray,
    position: np.ndarray,
    velocity: np.ndarray,
    ref_velocity: np.ndarray,
    angular_velocity: np.ndarray,
    motor: np.ndarray,
    ctrl_min: np.ndarray,
    ctrl_max: np.ndarray,
    uav_radius: float,
) -> FlightQuality:
    """The figures of one flight from its per-control-step arrays.

    Args:
        t: Times [s], (N,).
        position: UAV centre [m], (N, 3).
        velocity: True velocity [m/s], (N, 3).
        ref_velocity: Reference velocity [m/s], (N, 3).
        angular_velocity: Body rates [rad/s], (N, 3).
        motor: Motor commands [ctrl units], (N, 4).
        ctrl_min: Lower limit of each motor command, (4,).
        ctrl_max: Upper limit of each motor command, (4,).
        uav_radius: The UAV's bounding radius [m].
    """
    ref_accel, ref_jerk = derivative_norms(t, ref_velocity)
    accel, jerk = derivative_norms(t, velocity)
    rates = np.linalg.norm(np.asarray(angular_velocity, dtype=float).reshape(-1, 3), axis=1)
    heights = np.asarray(position, dtype=float).reshape(-1, 3)[:, 2]
    low = float(heights.min()) if len(heights) else 0.0
    return FlightQuality(
        reference_accel_p99=_p99(ref_accel),
        reference_accel_max=_max(ref_accel),
        flown_accel_p99=_p99(accel),
        flown_accel_max=_max(accel),
        reference_jerk_p99=_p99(ref_jerk),
        flown_jerk_p99=_p99(jerk),
        body_rate_p99=_p99(rates),
        motor_limit_fraction=motor_limit_fraction(motor, ctrl_min, ctrl_max),
        min_height_m=low,
        min_ground_clearance_m=low - uav_radius,
    )
