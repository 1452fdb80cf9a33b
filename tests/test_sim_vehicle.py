"""The vehicle read from the compiled model (what the controller is given) and the faults
built into the simulated one (what the physics flies)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from apfsa_mj import constants
from apfsa_mj.exceptions import ConfigError
from apfsa_mj.scene import Cylinder
from apfsa_mj.scene.disturbances import Disturbances, MotorFault
from apfsa_mj.sim.simulation import Simulation
from apfsa_mj.sim.vehicle import subtree_bodies, uav_mass, vehicle_params, with_faults
from apfsa_mj.sim.world import WorldConfig, build_world, uav_name
from tests.flight import open_scene


def hover_acceleration(disturbances: Disturbances) -> tuple[Simulation, np.ndarray]:
    """Linear and angular acceleration at the hover keyframe's commands (world frame)."""
    sim = Simulation.from_scene(open_scene(), disturbances=disturbances)
    mujoco.mj_forward(sim.model, sim.data)
    return sim, sim.data.qacc[:6].copy()


def test_vehicle_parameters_come_from_the_compiled_model() -> None:
    model = build_world(open_scene()).model
    params = vehicle_params(model)
    uav = model.body(uav_name(constants.UAV_BODY)).id
    assert params.mass == pytest.approx(model.body_subtreemass[uav])
    assert params.mass == pytest.approx(1.325)
    np.testing.assert_allclose(np.diag(params.inertia), model.body_inertia[uav])
    np.testing.assert_allclose(params.gravity, model.opt.gravity)
    np.testing.assert_allclose(params.thrust_min, 0.0)
    np.testing.assert_allclose(params.thrust_max, model.actuator_ctrlrange[:, 1])
    np.testing.assert_allclose(params.rotor_axes, np.tile([0.0, 0.0, 1.0], (4, 1)))
    # X configuration: one rotor in each quadrant, yaw reactions alternate around the ring.
    quadrants = {(bool(x > 0), bool(y > 0)) for x, y, _ in params.rotor_positions}
    assert len(quadrants) == 4
    np.testing.assert_allclose(np.abs(params.yaw_coefficients), 0.0201)
    assert params.yaw_coefficients.sum() == pytest.approx(0.0)
    by_name = dict(zip(constants.UAV_MOTORS, params.yaw_coefficients, strict=True))
    assert by_name["motor_fl"] == by_name["motor_rr"] == -by_name["motor_fr"]
    # The hover keyframe of the XML is consistent with the mass: ctrl = m g / 4.
    key = model.key(uav_name(constants.UAV_HOVER_KEY)).id
    np.testing.assert_allclose(model.key_ctrl[key], params.hover_thrust, rtol=1e-9)
    assert model.opt.timestep <= 0.005


def test_a_subtree_is_the_body_and_all_its_descendants() -> None:
    model = mujoco.MjModel.from_xml_string(
        """<mujoco><worldbody>
             <body name="a"><geom size="0.1"/>
               <body name="b"><geom size="0.1"/><body name="c"><geom size="0.1"/></body></body>
             </body>
             <body name="d"><geom size="0.1"/></body>
           </worldbody></mujoco>"""
    )
    ids = {name: model.body(name).id for name in "abcd"}
    assert subtree_bodies(model, ids["a"]) == [ids["a"], ids["b"], ids["c"]]
    assert subtree_bodies(model, ids["b"]) == [ids["b"], ids["c"]]
    assert subtree_bodies(model, ids["d"]) == [ids["d"]]
    assert subtree_bodies(model, 0) == list(range(model.nbody))


def test_the_uav_mass_is_the_subtree_mass_of_its_body() -> None:
    model = build_world(open_scene()).model
    uav = model.body(uav_name(constants.UAV_BODY)).id
    bodies = subtree_bodies(model, uav)
    assert bodies == [b for b in range(model.nbody) if model.body_rootid[b] == uav]
    assert uav_mass(model) == pytest.approx(sum(model.body_mass[b] for b in bodies))
    assert uav_mass(model) == pytest.approx(1.325)


def test_a_model_without_the_quadrotor_is_rejected_by_name() -> None:
    model = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body><freejoint/><geom size='0.1'/></body></worldbody></mujoco>"
    )
    with pytest.raises(ValueError, match="lacks a quadrotor element"):
        vehicle_params(model)


def test_without_faults_the_physics_flies_the_world_model_itself() -> None:
    world = build_world(open_scene(), WorldConfig(obstacle_pool=False))
    assert with_faults(world.model, Disturbances.none()) is world.model
    # A fault of scale 1 and a zero payload error change nothing either.
    unchanged = Disturbances(motor_faults=(MotorFault(2, 1.0),), payload_mass_error=0.0)
    assert with_faults(world.model, unchanged) is world.model
    assert Simulation(world).model is world.model
    # A culled world's simulation owns a copy: its pool writes the slots' geoms.
    culled = build_world(open_scene(cylinders=[Cylinder((3.0, 0.0), 0.5, 8.0)]))
    own = Simulation(culled).model
    assert own is not culled.model and own.ngeom == culled.model.ngeom


def test_faults_go_into_a_copy_and_scale_the_gear_the_mass_and_the_inertia() -> None:
    model = build_world(open_scene()).model
    gear, mass, inertia = (
        model.actuator_gear.copy(),
        model.body_mass.copy(),
        model.body_inertia.copy(),
    )
    faulty = with_faults(
        model, Disturbances(motor_faults=(MotorFault(3, 0.5),), payload_mass_error=-0.25)
    )
    assert faulty is not model
    weak = model.actuator(uav_name(constants.UAV_MOTORS[3])).id
    np.testing.assert_array_equal(faulty.actuator_gear[weak], 0.5 * gear[weak])
    others = [a for a in range(model.nu) if a != weak]
    np.testing.assert_array_equal(faulty.actuator_gear[others], gear[others])
    uav = subtree_bodies(model, model.body(uav_name(constants.UAV_BODY)).id)
    np.testing.assert_allclose(faulty.body_mass[uav], 0.75 * mass[uav])
    np.testing.assert_allclose(faulty.body_inertia[uav], 0.75 * inertia[uav])
    assert uav_mass(faulty) == pytest.approx(0.75 * uav_mass(model))  # recomputed
    # The nominal model is as it was.
    np.testing.assert_array_equal(model.actuator_gear, gear)
    np.testing.assert_array_equal(model.body_mass, mass)
    np.testing.assert_array_equal(model.body_inertia, inertia)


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


def test_a_fault_on_a_motor_the_vehicle_lacks_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="motor 4 does not exist"):
        Simulation.from_scene(
            open_scene(), disturbances=Disturbances(motor_faults=(MotorFault(4, 0.5),))
        )


# --- motor lag: first-order actuator dynamics the controller does not know about ----------


def test_without_a_motor_lag_the_thrust_follows_the_command_at_once() -> None:
    sim = Simulation.from_scene(open_scene())
    assert sim.model.na == 0
    spec_motor = sim.model.actuator(uav_name(constants.UAV_MOTORS[0]))
    assert int(spec_motor.dyntype[0]) == int(mujoco.mjtDyn.mjDYN_NONE)


@pytest.mark.parametrize("tau", [0.02, 0.05, 0.08])
def test_a_thrust_step_follows_the_first_order_law_within_one_percent(tau: float) -> None:
    """The UAV hovers; all four commands step up by 2 N. The thrust, measured as the
    vertical specific force on the IMU times the mass, follows
    T(t) = T_c + (T_0 - T_c) exp(-t / tau) to 1 % of the step."""
    sim = Simulation.from_scene(open_scene(), disturbances=Disturbances(motor_lag=tau))
    model, data = sim.model, sim.data
    assert model.na == 4  # one thrust state per rotor
    accel = model.sensor(uav_name("accelerometer"))
    adr = int(accel.adr[0])
    mass = sim.vehicle.mass
    hover = sim.motors.copy()
    mujoco.mj_forward(model, data)
    assert data.sensordata[adr + 2] * mass == pytest.approx(hover.sum(), rel=1e-6)  # steady
    step = 2.0
    sim.set_motors(hover + step)
    dt = sim.timestep
    worst = 0.0
    for k in range(1, round(4 * tau / dt) + 1):
        sim.step(1)
        mujoco.mj_forward(model, data)  # the sensors at the state after the step
        t = k * dt
        law = 4 * (hover[0] + step - step * np.exp(-t / tau))
        worst = max(worst, abs(data.sensordata[adr + 2] * mass - law) / (4 * step))
        if k == round(tau / dt):
            reached = (data.sensordata[adr + 2] * mass - hover.sum()) / (4 * step)
    assert worst < 0.01
    assert reached == pytest.approx(1 - np.exp(-1.0), abs=0.01)  # 63 % after one tau
    # The controller is given the nominal vehicle: the same parameters as without lag.
    nominal = Simulation.from_scene(open_scene()).vehicle
    assert np.array_equal(sim.vehicle.thrust_max, nominal.thrust_max)
    assert sim.vehicle.mass == nominal.mass


def test_lagging_motors_start_at_the_hover_thrust_and_hover() -> None:
    sim = Simulation.from_scene(open_scene(), disturbances=Disturbances(motor_lag=0.05))
    assert np.array_equal(sim.data.act, sim.motors)
    start = sim.position
    sim.step(200)  # one second at the keyframe's commands
    assert np.linalg.norm(sim.position - start) < 1e-6


def test_a_motor_lag_goes_into_the_spec_before_it_is_compiled() -> None:
    from apfsa_mj.sim.vehicle import with_motor_lag
    from apfsa_mj.sim.world import build_spec

    spec = with_motor_lag(build_spec(open_scene()), 0.03)
    motor = spec.actuator(uav_name(constants.UAV_MOTORS[2]))
    assert motor.dyntype == mujoco.mjtDyn.mjDYN_FILTEREXACT and motor.dynprm[0] == 0.03
    assert with_motor_lag(build_spec(open_scene()), 0.0).compile().na == 0
    with pytest.raises(ConfigError, match="motor_lag"):
        with_motor_lag(build_spec(open_scene()), float("nan"))
