"""Vehicle faults in the MuJoCo simulation that the controller does not know: a weak motor,
a payload, the wind's force, and the integral that removes a payload's offset.

The flight-level effects of disturbances (the noisy state the guidance and the PD see,
divergence, determinism) are tested in test_flight_loop.py and test_run_fly.py.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
import pytest

from apfsa_mj.exceptions import ConfigError
from apfsa_mj.scene import Cylinder, Scene, validated
from apfsa_mj.scene.disturbances import Disturbances, MotorFault
from apfsa_mj.sim.simulation import Simulation
from controllers import CascadedPD, Reference


def corridor(**fields: Any) -> Scene:
    """A 60 m corridor from (5, 10, 3) to (55, 10, 3) with a tree near the line."""
    base: dict[str, Any] = {
        "name": "corridor",
        "bounds": ((0.0, 0.0, 0.0), (60.0, 20.0, 10.0)),
        "uav_radius": 0.3,
        "start": (5.0, 10.0, 3.0),
        "goal": (55.0, 10.0, 3.0),
        "cylinders": (Cylinder(center=(30.0, 10.5), radius=1.5, height=10.0),),
    }
    return validated(Scene(**{**base, **fields}))


def hover_acceleration(disturbances: Disturbances) -> tuple[Simulation, np.ndarray]:
    """Linear and angular acceleration at the hover keyframe's commands (world frame)."""
    sim = Simulation.from_scene(corridor(), disturbances=disturbances)
    mujoco.mj_forward(sim.model, sim.data)
    return sim, sim.data.qacc[:6].copy()


# --- faults inside the simulation, unknown to the controller ---------------------------


def test_a_weak_motor_loses_thrust_the_controller_does_not_know_about() -> None:
    nominal, acc0 = hover_acceleration(Disturbances.none())
    faulty, acc = hover_acceleration(Disturbances(motor_faults=(MotorFault(0, 0.7),)))
    assert np.abs(acc0).max() < 1e-6  # the keyframe hovers
    hover = nominal.vehicle.hover_thrust
    m = nominal.vehicle.mass
    # Motor 0 (front-left, at x = y = +0.13 m) gives 30 % less: the UAV sinks and rolls
    # to the left, pitches nose down, and yaws from the missing reaction moment.
    assert acc[2] == pytest.approx(-0.3 * hover / m, rel=1e-6)
    deficit = 0.3 * hover
    inertia = np.diag(nominal.vehicle.inertia)
    torque = np.array([-0.13 * deficit, 0.13 * deficit, -0.0201 * deficit])
    assert acc[3:6] == pytest.approx(torque / inertia, rel=1e-6)
    # The controller's vehicle is the nominal one: same mass, same thrust range.
    assert faulty.vehicle.mass == nominal.vehicle.mass
    assert np.array_equal(faulty.vehicle.thrust_max, nominal.vehicle.thrust_max)
    assert np.array_equal(faulty.vehicle.thrust_per_ctrl, nominal.vehicle.thrust_per_ctrl)
    # ... and the world's model is untouched (the fault lives in the simulation's copy).
    assert faulty.world.model.actuator_gear[0, 2] == 1.0
    assert faulty.model.actuator_gear[0, 2] == pytest.approx(0.7)


def test_a_payload_makes_the_vehicle_heavier_than_the_controller_believes() -> None:
    sim, acc = hover_acceleration(Disturbances(payload_mass_error=0.2))
    assert sim.vehicle.mass == pytest.approx(1.325)  # what the controller uses
    assert sim.true_mass == pytest.approx(1.2 * 1.325)
    body = sim.model.body("uav/uav").id
    assert sim.model.body_inertia[body] == pytest.approx(1.2 * sim.world.model.body_inertia[body])
    # Nominal hover thrust holds 1/1.2 of the weight: it sinks at g (1 - 1/1.2).
    assert acc[2] == pytest.approx(-9.81 * (1 - 1 / 1.2), rel=1e-3)
    assert np.abs(acc[3:]).max() < 1e-9


def test_the_vertical_integral_removes_the_offset_a_payload_leaves_a_pure_pd() -> None:
    """+20 % unknown payload: a pure PD settles ``0.2 g / K_p`` low; the integral of the
    default gains brings the UAV back to its reference."""
    from controllers import PDGains
    from tests.flight import STEPS_PER_CONTROL
    from tests.flight import fly as fly_controller

    hold = (5.0, 10.0, 3.0)
    settled = {}
    for ki_z in (0.0, PDGains().ki_z):
        sim = Simulation.from_scene(corridor(), disturbances=Disturbances(payload_mass_error=0.2))
        sim.reset(list(hold), yaw=0.0)
        gains = PDGains(ki_z=ki_z)
        ctl = CascadedPD(sim.vehicle, gains, period_s=STEPS_PER_CONTROL * sim.timestep)
        record = fly_controller(sim, lambda t: Reference.hold(hold), 12.0, ctl)
        settled[ki_z] = float(np.mean(record.position[record.t > 10.0, 2]))
        assert not any(st.violation or st.diverged for st in record.status)
    assert 3.0 - settled[0.0] == pytest.approx(0.2 * 9.81 / PDGains().kp_z, rel=0.05)
    assert abs(3.0 - settled[PDGains().ki_z]) < 0.01


def test_wind_force_goes_through_xfrc_applied_until_reset() -> None:
    sim = Simulation.from_scene(corridor())
    sim.set_wind_force([1.325, 0.0, -0.6625])
    sim.step(1)
    assert sim.data.qacc[0] == pytest.approx(1.0, rel=1e-6)
    assert sim.data.qacc[2] == pytest.approx(-0.5, rel=1e-6)
    sim.reset()
    assert not sim.data.xfrc_applied.any()


def test_a_fault_on_a_motor_the_vehicle_lacks_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="motor 4 does not exist"):
        Simulation.from_scene(corridor(), disturbances=Disturbances(
            motor_faults=(MotorFault(4, 0.5),)))
