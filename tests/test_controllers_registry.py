"""The contract every registered controller keeps (controllers.registry, controllers.base).

Parameterised over :data:`controllers.CONTROLLERS`, so a new controller is held to the
same rules as the cascaded PD: it holds a hover, never commands outside the actuators'
range, gives the same commands on its fast path as on its typed path, and forgets its
state on reset.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers import CONTROLLERS, Controller, PDGains, Reference, make_controller
from controllers.vehicle import FLAT_STATE_SIZE, VehicleState
from tests.vehicles import x_quad

NAMES = list(CONTROLLERS)


def build(name: str) -> Controller:
    return make_controller(name, x_quad(), period_s=0.01)


def random_state(rng: np.random.Generator) -> VehicleState:
    q = rng.normal(size=4)
    return VehicleState(
        position=rng.uniform(-20, 20, 3),
        velocity=rng.uniform(-8, 8, 3),
        quaternion=q / np.linalg.norm(q),
        angular_velocity=rng.uniform(-5, 5, 3),
    )


def flat(state: VehicleState) -> list[float]:
    out = [*state.position, *state.quaternion, *state.velocity, *state.angular_velocity]
    assert len(out) == FLAT_STATE_SIZE
    return [float(v) for v in out]


@pytest.mark.parametrize("name", NAMES)
def test_it_implements_the_controller_interface(name: str) -> None:
    ctl = build(name)
    assert isinstance(ctl, Controller)
    assert ctl.period_s == 0.01
    assert ctl.vehicle.mass == pytest.approx(x_quad().mass)


@pytest.mark.parametrize("name", NAMES)
def test_at_the_reference_and_at_rest_it_commands_the_weight(name: str) -> None:
    vehicle = x_quad()
    ctl = build(name)
    state = VehicleState.at_rest([1.0, 2.0, 5.0], yaw=0.3)
    u = ctl.update(state, Reference.hold([1.0, 2.0, 5.0], yaw=0.3))
    thrust = np.asarray(u) * vehicle.thrust_per_ctrl
    assert thrust.sum() == pytest.approx(vehicle.weight, rel=1e-9)
    assert np.allclose(thrust, vehicle.hover_thrust, rtol=1e-9)  # no torque asked


@pytest.mark.parametrize("name", NAMES)
def test_commands_are_finite_and_within_the_actuator_range(name: str) -> None:
    vehicle = x_quad()
    ctl = build(name)
    rng = np.random.default_rng(7)
    for _ in range(300):
        state = random_state(rng)
        ref = Reference(
            position=rng.uniform(-50, 50, 3),
            velocity=rng.uniform(-10, 10, 3),
            yaw=float(rng.uniform(-math.pi, math.pi)),
        )
        u = np.asarray(ctl.update(state, ref))
        assert u.shape == (vehicle.rotor_count,)
        assert np.all(np.isfinite(u))
        assert np.all(u >= vehicle.ctrl_min - 1e-12) and np.all(u <= vehicle.ctrl_max + 1e-12)


@pytest.mark.parametrize("name", NAMES)
def test_the_flat_path_equals_the_typed_path(name: str) -> None:
    typed, fast = build(name), build(name)
    rng = np.random.default_rng(3)
    for _ in range(50):
        state = random_state(rng)
        ref = Reference(
            position=rng.uniform(-5, 5, 3),
            velocity=rng.uniform(-2, 2, 3),
            yaw=float(rng.uniform(-1, 1)),
        )
        a = np.asarray(typed.update(state, ref))
        b = np.asarray(
            fast.update_flat(
                flat(state), ref.position.tolist(), ref.velocity.tolist(), float(ref.yaw)
            )
        )
        assert np.array_equal(a, b)


@pytest.mark.parametrize("name", NAMES)
def test_reset_forgets_the_state_of_a_flight(name: str) -> None:
    ctl = build(name)
    below = VehicleState.at_rest([0.0, 0.0, 4.8])  # inside the integral's zone
    ref = Reference.hold([0.0, 0.0, 5.0])
    first = [np.asarray(ctl.update(below, ref)) for _ in range(20)]
    ctl.reset()
    again = [np.asarray(ctl.update(below, ref)) for _ in range(20)]
    assert all(np.array_equal(a, b) for a, b in zip(first, again, strict=True))


def test_the_registry_rejects_unknown_names_and_foreign_gains() -> None:
    with pytest.raises(KeyError, match="unknown controller 'lqr' \\(known: cascaded_pd\\)"):
        make_controller("lqr", x_quad(), period_s=0.01)
    with pytest.raises(TypeError, match="gains must be PDGains"):
        make_controller("cascaded_pd", x_quad(), period_s=0.01, gains=object())
    custom = make_controller("cascaded_pd", x_quad(), period_s=0.01, gains=PDGains(kp_xy=3.0))
    assert custom.gains.kp_xy == 3.0  # type: ignore[attr-defined]
