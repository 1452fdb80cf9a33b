"""Flight-quality figures (``apfsa_mj.flight.quality``) from the arrays of a flight log."""

from __future__ import annotations

import numpy as np
import pytest

from apfsa_mj.flight.quality import derivative_norms, flight_quality, motor_limit_fraction

DT = 0.01


def test_a_velocity_jump_shows_as_a_large_acceleration_and_a_ramp_as_its_slope() -> None:
    t = np.arange(200) * DT
    ramp = np.zeros((200, 3))
    ramp[:, 0] = 2.0 * t  # 2 m/s^2 along x
    accel, jerk = derivative_norms(t, ramp)
    assert accel == pytest.approx(np.full(199, 2.0))
    assert jerk == pytest.approx(np.zeros(198), abs=1e-9)
    step = np.zeros((200, 3))
    step[100:, 1] = 3.0  # 3 m/s in one 10 ms step
    accel, jerk = derivative_norms(t, step)
    assert accel.max() == pytest.approx(300.0) and np.count_nonzero(accel) == 1
    assert jerk.max() == pytest.approx(30000.0)


def test_flight_quality_sums_a_log_up() -> None:
    n = 1000
    t = np.arange(n) * DT
    position = np.column_stack([t, np.zeros(n), 5.0 - 4.0 * np.sin(np.pi * t / t[-1])])
    velocity = np.zeros((n, 3))
    velocity[:, 0] = 1.5 * t  # flown: 1.5 m/s^2
    ref = np.zeros((n, 3))
    ref[500:, 0] = 1.0  # commanded: one jump of 1 m/s
    rates = np.zeros((n, 3))
    rates[:, 2] = np.linspace(0.0, 1.0, n)
    motor = np.full((n, 4), 4.0)
    motor[:30, 1] = 13.0  # 3 % of the steps with motor 2 at its upper limit
    motor[30:40, 3] = 0.0  # and 1 % with motor 4 at its lower one
    q = flight_quality(t, position, velocity, ref, rates, motor, np.zeros(4), np.full(4, 13.0),
                       uav_radius=0.3)
    assert q.reference_accel_max == pytest.approx(100.0)
    assert q.reference_accel_p99 < 1e-9  # one step in a thousand is above the 99th percentile
    assert q.flown_accel_p99 == pytest.approx(1.5) and q.flown_accel_max == pytest.approx(1.5)
    assert q.flown_jerk_p99 == pytest.approx(0.0, abs=1e-6)
    assert q.body_rate_p99 == pytest.approx(0.99, abs=2e-3)
    assert q.motor_limit_fraction == pytest.approx(0.04)
    assert q.min_height_m == pytest.approx(1.0, abs=1e-4)
    assert q.min_ground_clearance_m == pytest.approx(q.min_height_m - 0.3)
    assert set(q.to_dict()) == {
        "reference_accel_p99", "reference_accel_max", "flown_accel_p99", "flown_accel_max",
        "reference_jerk_p99", "flown_jerk_p99", "body_rate_p99", "motor_limit_fraction",
        "min_height_m", "min_ground_clearance_m",
    }  # fmt: skip


def test_short_logs_have_zero_rates() -> None:
    one = np.zeros((1, 3))
    q = flight_quality(np.zeros(1), one, one, one, one, np.zeros((1, 4)), np.zeros(4),
                       np.ones(4), uav_radius=0.3)
    assert (q.reference_accel_max, q.flown_jerk_p99, q.body_rate_p99) == (0.0, 0.0, 0.0)
    assert motor_limit_fraction(np.zeros((0, 4)), np.zeros(4), np.ones(4)) == 0.0
