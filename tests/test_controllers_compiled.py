"""The compiled cascaded PD: the reference's motor commands, bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.cascaded_pd import CascadedPD, PDGains
from controllers.compiled import cpython_hypot, pd_kernel
from tests.vehicles import x_quad


def test_the_hypot_port_is_cpython_s_to_the_last_bit() -> None:
    rng = np.random.default_rng(1)
    scale = rng.choice([1e-300, 1e-8, 1e-3, 1.0, 7.0, 300.0, 1e12, 1e300], size=(200_000, 1))
    pairs = (rng.normal(size=(200_000, 2)) * scale).tolist()
    pairs += [(0.0, 0.0), (-0.0, 3.0), (3.0, 4.0), (5e-324, 5e-324), (1e-310, -3e-309),
              (math.inf, math.nan), (math.nan, 1.0), (-math.inf, 2.0), (1e308, 1e308)]
    for x, y in pairs:
        expect, got = math.hypot(x, y), cpython_hypot(x, y)
        assert got == expect or (math.isnan(got) and math.isnan(expect)), (x, y)


def random_calls(n: int, seed: int) -> list[tuple[list[float], list[float], list[float], float,
                                                  list[float] | None, float, float]]:
    """States far from hover (so every limit and the integral's zone are crossed)."""
    rng = np.random.default_rng(seed)
    calls = []
    for _ in range(n):
        q = rng.normal(size=4)
        if rng.random() < 0.5:
            q = np.array([1.0, 0.0, 0.0, 0.0]) + 0.1 * q
        state = [*rng.normal(size=3) * 3, *q, *rng.normal(size=3) * 4, *rng.normal(size=3) * 3]
        ref = (np.asarray(state[:3]) + rng.normal(size=3) * rng.choice([0.1, 2.0])).tolist()
        acc = (rng.normal(size=3) * 2).tolist() if rng.random() < 0.3 else None
        yaw_rate, yaw_accel = ((float(rng.normal()), float(rng.normal() * 3))
                               if rng.random() < 0.5 else (0.0, 0.0))
        calls.append((state, ref, (rng.normal(size=3) * 5).tolist(), float(rng.normal() * 4), acc,
                      yaw_rate, yaw_accel))
    return calls


@pytest.mark.skipif(pd_kernel() is None, reason="numba is not installed")
@pytest.mark.parametrize("gains", [PDGains(), PDGains(ki_z=0.0), PDGains(max_tilt=0.2, kp_xy=20.0)])
def test_the_compiled_controller_gives_the_reference_s_commands(gains: PDGains) -> None:
    vehicle = x_quad()
    reference = CascadedPD(vehicle, gains, period_s=0.01, compiled=False)
    fast = CascadedPD(vehicle, gains, period_s=0.01)
    assert fast.compiled and not reference.compiled
    for state, ref, velocity, yaw, acc, yaw_rate, yaw_accel in random_calls(5000, 2):
        expect = reference.update_flat(state, ref, velocity, yaw, acc, yaw_rate, yaw_accel)
        got = fast.update_flat(state, ref, velocity, yaw, acc, yaw_rate, yaw_accel)
        assert got == expect
        assert fast.integral_accel_z == reference.integral_accel_z
        assert fast.integral_angular_accel == reference.integral_angular_accel


def test_the_reference_is_kept_when_the_kernel_is_switched_off(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setenv("APFSA_MJ_JIT", "0")
    assert pd_kernel() is None
    assert not CascadedPD(x_quad()).compiled
