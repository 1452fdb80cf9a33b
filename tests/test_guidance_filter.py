"""The field guidance's position filter: exact on clean motion, quieter than the noise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from apfsa_mj.exceptions import ConfigError
from apfsa_mj.flight.guidance import FieldGuidance, GuidanceConfig
from apfsa_mj.planners import make_planner
from apfsa_mj.scenarios import get_scene


def guidance(gain: float) -> FieldGuidance:
    scene = get_scene("forest:0")
    stepper = make_planner("apfsa", scene).stepper(0)  # type: ignore[attr-defined]
    return FieldGuidance(stepper, scene, GuidanceConfig(position_filter_gain=gain))


def test_gain_one_passes_the_measurement_through() -> None:
    g = guidance(1.0)
    rng = np.random.default_rng(0)
    for k in range(20):
        p = rng.uniform(0.0, 100.0, 3)
        np.testing.assert_array_equal(g.filtered_position(p, rng.normal(size=3), 0.04 * k), p)


def test_clean_constant_velocity_motion_is_tracked_exactly() -> None:
    g = guidance(0.3)
    v = np.array([3.0, -1.0, 0.5])
    for k in range(50):
        t = 0.04 * k
        p = np.array([10.0, 20.0, 5.0]) + v * t
        np.testing.assert_allclose(g.filtered_position(p, v, t), p, atol=1e-12)


@pytest.mark.parametrize("gain", [0.15, 0.3, 0.6])
def test_white_position_noise_shrinks_by_sqrt_k_over_2_minus_k(gain: float) -> None:
    g = guidance(gain)
    rng = np.random.default_rng(1)
    sigma, v = 0.2, np.array([2.0, 1.0, 0.0])
    errors = []
    for k in range(20000):
        t = 0.04 * k
        truth = v * t
        estimate = g.filtered_position(truth + rng.normal(0.0, sigma, 3), v, t)
        if k > 100:
            errors.append(estimate - truth)
    std = float(np.std(np.array(errors)))
    assert std == pytest.approx(sigma * math.sqrt(gain / (2.0 - gain)), rel=0.05)


@pytest.mark.parametrize("gain", [0.0, -0.1, 1.5, math.nan])
def test_gain_outside_0_1_is_rejected(gain: float) -> None:
    with pytest.raises(ConfigError, match="position_filter_gain"):
        GuidanceConfig(position_filter_gain=gain)
