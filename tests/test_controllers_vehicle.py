"""Vehicle parameters and state (controllers.vehicle)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.vehicles import ARM, F_MAX, MASS, G, x_quad


def test_vehicle_params_derived_quantities() -> None:
    v = x_quad()
    assert v.hover_thrust == pytest.approx(MASS * G / 4)
    assert v.arm_length == pytest.approx(ARM * math.sqrt(2))
    np.testing.assert_allclose(v.ctrl_max, F_MAX)
    with pytest.raises(ValueError):
        v.inertia[0, 0] = 1.0  # frozen arrays
