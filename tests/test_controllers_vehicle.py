"""Vehicle parameters and state (controllers.vehicle)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.vehicles import ARM, F_MAX, MASS, G, K, x_quad


def hand_inverse(t: float, tx: float, ty: float, tz: float) -> list[float]:
    """Thrusts of the X layout, solved by hand from T = sum f, tau = (a dy, -a dx, k dz)."""
    r, p, y = tx / (4 * ARM), ty / (4 * ARM), tz / (4 * K)
    q = t / 4
    return [q + r - p + y, q - r - p - y, q + r + p - y, q - r + p + y]


def rot_z(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_vehicle_params_derived_quantities() -> None:
    v = x_quad()
    assert v.hover_thrust == pytest.approx(MASS * G / 4)
    assert v.arm_length == pytest.approx(ARM * math.sqrt(2))
    np.testing.assert_allclose(v.ctrl_max, F_MAX)
    with pytest.raises(ValueError):
        v.inertia[0, 0] = 1.0  # frozen arrays
