"""The cascaded PD controller (controllers.cascaded_pd), against hand-derived numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from apfsa_mj.config import apply_overrides
from apfsa_mj.exceptions import ConfigError
from controllers.cascaded_pd import CascadedPD, PDGains, Reference
from controllers.vehicle import VehicleState
from tests.vehicles import F_MAX, MASS, G, x_quad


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


def test_hover_at_the_reference_commands_m_g_over_four_and_no_torque() -> None:
    ctl = CascadedPD(x_quad())
    out = ctl.compute(VehicleState.at_rest((1.0, 2.0, 3.0)), Reference.hold((1.0, 2.0, 3.0)))
    np.testing.assert_allclose(out.ctrl, MASS * G / 4, rtol=1e-12)
    np.testing.assert_allclose(out.torque, 0.0, atol=1e-12)
    np.testing.assert_allclose(out.attitude_error, 0.0, atol=1e-12)
    np.testing.assert_allclose(
        ctl.update(VehicleState.at_rest((1, 2, 3)), Reference.hold((1, 2, 3))), out.ctrl
    )


def test_yaw_hold_at_any_heading_has_no_error() -> None:
    ctl = CascadedPD(x_quad())
    out = ctl.compute(VehicleState.at_rest((0, 0, 5), yaw=2.0), Reference.hold((0, 0, 5), 2.0))
    np.testing.assert_allclose(out.attitude_error, 0.0, atol=1e-12)
    np.testing.assert_allclose(out.desired_rotation, rot_z(2.0), atol=1e-12)


@pytest.mark.parametrize("seed", range(6))
def test_attitude_law_matches_a_numpy_reference(seed: int) -> None:
    rng = np.random.default_rng(seed)
    gains = PDGains()
    vehicle = x_quad(inertia=np.array([[0.02, 0.001, 0.0], [0.001, 0.018, 0.0], [0.0, 0.0, 0.03]]))
    ctl = CascadedPD(vehicle, gains)
    q = rng.normal(size=4)
    q[0] = abs(q[0]) + 2.0  # within about 60 degrees of level
    state = VehicleState(
        position=rng.uniform(-0.25, 0.25, 3),
        velocity=rng.uniform(-0.25, 0.25, 3),
        quaternion=q / np.linalg.norm(q),
        angular_velocity=rng.uniform(-2, 2, 3),
    )
    ref = Reference(position=rng.uniform(-0.25, 0.25, 3), yaw=rng.uniform(-3, 3))
    out = ctl.compute(state, ref)

    # Position PD (no limit is active for errors this small), plus the first step of the
    # vertical integral (the error is inside its zone).
    a = -np.array([gains.kp_xy, gains.kp_xy, gains.kp_z]) * (state.position - ref.position) - (
        np.array([gains.kd_xy, gains.kd_xy, gains.kd_z]) * state.velocity
    )
    a[2] += gains.ki_z * (ref.position[2] - state.position[2]) * ctl.period_s
    np.testing.assert_allclose(out.acceleration, a, rtol=1e-12)
    force = MASS * (a - vehicle.gravity)
    np.testing.assert_allclose(out.thrust_vector, force, rtol=1e-12)
    # Desired rotation (Lee et al.): b3 along F, b2 = b3 x b1c normalised, b1 = b2 x b3.
    b3 = force / np.linalg.norm(force)
    b1c = np.array([math.cos(ref.yaw), math.sin(ref.yaw), 0.0])
    b2 = np.cross(b3, b1c)
    b2 /= np.linalg.norm(b2)
    rd = np.column_stack([np.cross(b2, b3), b2, b3])
    np.testing.assert_allclose(out.desired_rotation, rd, atol=1e-12)
    r = quat_to_matrix(state.quaternion)
    e = rd.T @ r - r.T @ rd
    e_r = 0.5 * np.array([e[2, 1], e[0, 2], e[1, 0]])
    np.testing.assert_allclose(out.attitude_error, e_r, atol=1e-12)
    assert out.collective == pytest.approx(force @ r[:, 2], rel=1e-12)
    w = state.angular_velocity
    j = vehicle.inertia
    k_r = np.array([gains.k_attitude, gains.k_attitude, gains.k_attitude_yaw])
    k_w = np.array([gains.k_rate, gains.k_rate, gains.k_rate_yaw])
    torque = j @ (-k_r * e_r - k_w * w) + np.cross(w, j @ w)
    np.testing.assert_allclose(out.torque, torque, atol=1e-12)


def test_forward_error_tilts_nose_down_and_respects_the_tilt_limit() -> None:
    gains = PDGains()
    ctl = CascadedPD(x_quad(), gains)
    out = ctl.compute(VehicleState.at_rest((0, 0, 5)), Reference.hold((100.0, 0.0, 5.0)))
    fx, fy, fz = out.thrust_vector
    assert fx > 0 and fy == 0
    assert math.atan2(math.hypot(fx, fy), fz) <= gains.max_tilt + 1e-12
    assert math.hypot(*out.acceleration[:2]) == pytest.approx(gains.max_accel_xy)
    assert out.torque[1] > 0  # positive pitch torque turns the thrust towards +x
    assert min(out.ctrl) >= 0.0 and max(out.ctrl) <= F_MAX


def test_tilt_limit_binds_when_it_is_tighter_than_the_acceleration_limit() -> None:
    gains = PDGains(max_tilt=math.radians(10.0), max_accel_xy=20.0)
    out = CascadedPD(x_quad(), gains).compute(
        VehicleState.at_rest((0, 0, 5)), Reference.hold((0.0, -100.0, 5.0))
    )
    fx, fy, fz = out.thrust_vector
    assert math.atan2(math.hypot(fx, fy), fz) == pytest.approx(math.radians(10.0))


def test_vertical_acceleration_is_limited_both_ways() -> None:
    gains = PDGains()
    ctl = CascadedPD(x_quad(), gains)
    up = ctl.compute(VehicleState.at_rest((0, 0, 5)), Reference.hold((0, 0, 50)))
    down = ctl.compute(VehicleState.at_rest((0, 0, 50)), Reference.hold((0, 0, 5)))
    assert up.acceleration[2] == pytest.approx(gains.max_accel_up)
    assert down.acceleration[2] == pytest.approx(-gains.max_accel_down)
    assert down.thrust_vector[2] > 0.0


def test_feed_forward_acceleration_adds_to_the_demand() -> None:
    ctl = CascadedPD(x_quad())
    state = VehicleState.at_rest((0, 0, 5))
    ref = Reference(
        position=np.array([0.0, 0.0, 5.0]),
        velocity=np.zeros(3),
        acceleration=np.array([1.0, -0.5, 0.25]),
    )
    np.testing.assert_allclose(ctl.compute(state, ref).acceleration, [1.0, -0.5, 0.25])


def test_yaw_error_gives_a_pure_yaw_torque_of_the_right_sign() -> None:
    out = CascadedPD(x_quad()).compute(
        VehicleState.at_rest((0, 0, 5)), Reference.hold((0, 0, 5), yaw=0.3)
    )
    assert out.torque[2] > 0.0
    assert out.torque[0] == pytest.approx(0.0, abs=1e-12)
    assert out.torque[1] == pytest.approx(0.0, abs=1e-12)


def test_flat_fast_path_equals_the_array_path() -> None:
    ctl = CascadedPD(x_quad())
    state = VehicleState(
        position=np.array([0.3, -0.2, 4.0]),
        velocity=np.array([1.0, 0.5, -0.1]),
        quaternion=np.array([0.99, 0.05, -0.03, 0.1]) / np.linalg.norm([0.99, 0.05, -0.03, 0.1]),
        angular_velocity=np.array([0.1, -0.2, 0.3]),
    )
    ref = Reference(position=np.array([1.0, 1.0, 5.0]), velocity=np.array([2.0, 0, 0]), yaw=0.4)
    flat = [*state.position, *state.quaternion, *state.velocity, *state.angular_velocity]
    twin = CascadedPD(x_quad())  # the integral is state: one controller per path
    for _ in range(3):
        np.testing.assert_allclose(
            ctl.update_flat(flat, ref.position.tolist(), ref.velocity.tolist(), 0.4),
            twin.update(state, ref),
            rtol=1e-15,
        )


def test_vertical_integral_accumulates_within_its_zone_and_is_bounded() -> None:
    gains = PDGains(ki_z=3.0, max_integral_accel=0.5, integral_zone_m=0.4)
    ctl = CascadedPD(x_quad(), gains, period_s=0.02)
    low = VehicleState.at_rest((0, 0, 4.8))  # 0.2 m below the reference: inside the zone
    ref = Reference.hold((0, 0, 5.0))
    pd = -gains.kp_z * (4.8 - 5.0)
    for k in range(1, 4):
        out = ctl.compute(low, ref)
        assert ctl.integral_accel_z == pytest.approx(k * 3.0 * 0.2 * 0.02, rel=1e-12)
        assert out.acceleration[2] == pytest.approx(pd + ctl.integral_accel_z, rel=1e-12)
    for _ in range(200):
        ctl.compute(low, ref)
    assert ctl.integral_accel_z == pytest.approx(0.5)  # anti-windup bound
    before = ctl.integral_accel_z
    ctl.compute(VehicleState.at_rest((0, 0, 4.0)), ref)  # 1 m off: outside the zone
    assert ctl.integral_accel_z == before
    ctl.reset()
    assert ctl.integral_accel_z == 0.0
    # A pure PD keeps no state.
    pure = CascadedPD(x_quad(), PDGains(ki_z=0.0))
    first = pure.compute(low, ref).acceleration
    assert pure.compute(low, ref).acceleration == first and pure.integral_accel_z == 0.0


def test_gains_and_params_are_checked() -> None:
    with pytest.raises(ValueError, match="kp_xy"):
        PDGains(kp_xy=-1.0)
    with pytest.raises(ValueError, match="max_tilt"):
        PDGains(max_tilt=2.0)
    with pytest.raises(ValueError, match="ki_z"):
        PDGains(ki_z=-1.0)
    with pytest.raises(ValueError, match="integral_zone_m"):
        PDGains(integral_zone_m=0.0)
    with pytest.raises(ValueError, match="period_s"):
        CascadedPD(x_quad(), period_s=0.0)
    with pytest.raises(ConfigError, match="k_rate"):
        apply_overrides(PDGains(), {"k_rate": 0.0})
    assert apply_overrides(PDGains(), {"kp_z": "3"}).kp_z == 3.0
    with pytest.raises(ValueError, match="inertia"):
        x_quad(inertia=np.eye(2))
    with pytest.raises(ValueError, match="mass"):
        x_quad(mass=0.0)
    with pytest.raises(ValueError, match="thrust"):
        x_quad(thrust_max=np.zeros(4))
