"""A hand-built X quadrotor for controller tests (no MuJoCo model needed)."""

from __future__ import annotations

import numpy as np

from controllers.vehicle import VehicleParams

ARM = 0.13  # rotor x and y offset [m]
K = 0.0201  # yaw moment per thrust [N m / N]
F_MAX = 13.0
MASS = 1.325
G = 9.81


def x_quad(**changes: object) -> VehicleParams:
    """A hand-built X quadrotor: fl, fr, rl, rr at (+-ARM, +-ARM, 0.02)."""
    values: dict[str, object] = {
        "mass": MASS,
        "inertia": np.diag([0.0175, 0.0175, 0.035]),
        "gravity": np.array([0.0, 0.0, -G]),
        "rotor_positions": np.array(
            [[ARM, ARM, 0.02], [ARM, -ARM, 0.02], [-ARM, ARM, 0.02], [-ARM, -ARM, 0.02]]
        ),
        "rotor_axes": np.tile([0.0, 0.0, 1.0], (4, 1)),
        "yaw_coefficients": np.array([K, -K, -K, K]),
        "thrust_min": np.zeros(4),
        "thrust_max": np.full(4, F_MAX),
        "thrust_per_ctrl": np.ones(4),
    }
    values.update(changes)
    return VehicleParams(**values)  # type: ignore[arg-type]
