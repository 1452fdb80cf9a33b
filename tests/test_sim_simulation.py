"""Simulation: reset, the state in both layouts, motor commands, movers, wind and stepping."""

from __future__ import annotations

import math
import warnings

import mujoco
import numpy as np
import pytest

from apfsa_mj import constants
from apfsa_mj.scene import MovingSphere, SinusoidMotion
from apfsa_mj.sim.divergence import captured_warnings
from apfsa_mj.sim.simulation import Simulation
from apfsa_mj.sim.world import World, WorldConfig, build_spec, uav_name
from controllers.vehicle import (
    FLAT_STATE_SIZE,
    STATE_BODY_RATES,
    STATE_POSITION,
    STATE_QUATERNION,
    STATE_VELOCITY,
)
from tests.flight import open_scene


@pytest.fixture(scope="module")
def sim() -> Simulation:
    return Simulation.from_scene(open_scene(start=(1.0, -2.0, 5.0)))


def test_reset_puts_the_uav_at_rest_at_the_position_with_the_heading(sim: Simulation) -> None:
    sim.set_motors(np.zeros(4))
    sim.step(50)
    sim.reset(position=(3.0, 4.0, 6.0), yaw=math.pi / 2)
    state = sim.state()
    np.testing.assert_array_equal(state.position, [3.0, 4.0, 6.0])
    np.testing.assert_allclose(state.quaternion, [math.sqrt(0.5), 0, 0, math.sqrt(0.5)])
    np.testing.assert_array_equal(state.velocity, 0.0)
    np.testing.assert_array_equal(state.angular_velocity, 0.0)
    assert sim.time == 0.0 and sim.counts().steps == 0
    key = sim.model.key(uav_name(constants.UAV_HOVER_KEY)).id
    np.testing.assert_array_equal(sim.motors, sim.model.key_ctrl[key])
    sim.reset()  # default: the scene's start, heading 0
    np.testing.assert_array_equal(sim.position, sim.scene.start)
    np.testing.assert_array_equal(sim.state().quaternion, [1.0, 0.0, 0.0, 0.0])


def test_the_flat_state_is_the_state_in_the_slices_of_controllers_vehicle(
    sim: Simulation,
) -> None:
    sim.reset(yaw=0.3)
    sim.set_motors(sim.motors * [1.2, 0.9, 1.0, 1.1])  # climb, roll, pitch and yaw
    sim.step(40)
    state = sim.state()
    flat = sim.state_flat()
    assert isinstance(flat, list) and len(flat) == FLAT_STATE_SIZE
    assert flat[STATE_POSITION] == state.position.tolist()
    assert flat[STATE_QUATERNION] == state.quaternion.tolist()
    assert flat[STATE_VELOCITY] == state.velocity.tolist()
    assert flat[STATE_BODY_RATES] == state.angular_velocity.tolist()
    assert np.abs(state.velocity).min() > 0.0 and np.abs(state.angular_velocity).min() > 0.0
    # Copies: changing what was returned leaves the simulation alone.
    state.position[0] = 1e3
    flat[0] = 1e3
    assert sim.position[0] != 1e3 and sim.state_flat()[0] != 1e3


def test_state_is_read_from_the_free_joint_wherever_it_is_in_qpos() -> None:
    """A hinged body ahead of the UAV moves its free joint to qpos[1:8], qvel[1:7]."""
    scene = open_scene()
    inner = build_spec(scene)
    inner.compile()  # settles the keyframe's names before the attachment
    outer = mujoco.MjSpec()
    outer.option.timestep = inner.option.timestep
    pendulum = outer.worldbody.add_body(name="pendulum", pos=[10.0, 10.0, 10.0])
    pendulum.add_joint(name="hinge", type=mujoco.mjtJoint.mjJNT_HINGE)
    pendulum.add_geom(size=[0.1, 0.0, 0.0], contype=0, conaffinity=0)
    with warnings.catch_warnings(), captured_warnings():
        # The empty prefix keeps the names; the outer spec's visual defaults win. MuJoCo
        # warns about both (and would log it to ./MUJOCO_LOG.TXT).
        warnings.simplefilter("ignore", UserWarning)
        outer.attach(inner, frame=outer.worldbody.add_frame(), prefix="")
        model = outer.compile()
    joint = model.joint(uav_name(constants.UAV_FREEJOINT))
    assert int(joint.qposadr[0]) == 1 and int(joint.dofadr[0]) == 1
    sim = Simulation(World(scene=scene, config=WorldConfig(), spec=outer, model=model))
    sim.reset(position=(1.0, 2.0, 3.0), yaw=0.5)
    sim.data.qvel[:] = np.arange(model.nv) + 1.0  # hinge 1, then the UAV's 2..7
    flat = sim.state_flat()
    assert flat[STATE_POSITION] == [1.0, 2.0, 3.0]
    assert flat[STATE_QUATERNION] == pytest.approx([math.cos(0.25), 0.0, 0.0, math.sin(0.25)])
    assert flat[STATE_VELOCITY] == [2.0, 3.0, 4.0]
    assert flat[STATE_BODY_RATES] == [5.0, 6.0, 7.0]
    np.testing.assert_array_equal(sim.state().velocity, [2.0, 3.0, 4.0])
    np.testing.assert_array_equal(sim.position, [1.0, 2.0, 3.0])
    assert sim.qpos()[0] == 0.0  # the hinge was left alone


def test_motor_commands_are_clipped_to_their_range_and_must_be_four_finite_numbers(
    sim: Simulation,
) -> None:
    lo = sim.model.actuator_ctrlrange[:, 0]
    hi = sim.model.actuator_ctrlrange[:, 1]
    sim.set_motors([-1.0, 0.5 * hi[1], 1e6, hi[3]])
    np.testing.assert_array_equal(sim.motors, [lo[0], 0.5 * hi[1], hi[2], hi[3]])
    np.testing.assert_array_equal(sim.data.ctrl, sim.motors)  # they are the actuators'
    for bad in ([1.0, 2.0, 3.0], [1.0, 2.0, 3.0, math.nan], [1.0, 2.0, math.inf, 4.0]):
        with pytest.raises(ValueError, match="4 finite numbers"):
            sim.set_motors(bad)


def test_step_runs_n_physics_steps_and_rejects_fewer_than_one(sim: Simulation) -> None:
    sim.reset()
    sim.step(7)
    assert sim.time == pytest.approx(7 * sim.timestep)
    assert sim.counts().steps == 7 == sim.monitor.counts().steps
    with pytest.raises(ValueError, match="must be >= 1"):
        sim.step(0)


def test_wind_force_goes_through_xfrc_applied_until_reset() -> None:
    sim = Simulation.from_scene(open_scene())
    sim.set_wind_force([1.325, 0.0, -0.6625])
    sim.step(1)
    assert sim.data.qacc[0] == pytest.approx(1.0, rel=1e-6)
    assert sim.data.qacc[2] == pytest.approx(-0.5, rel=1e-6)
    sim.reset()
    assert not sim.data.xfrc_applied.any()


@pytest.mark.parametrize("seconds", [0.0, 0.37, 1.0, 2.505])
def test_mover_mocap_position_follows_the_motion_law(seconds: float) -> None:
    movers = [
        MovingSphere((10.0, 10.0, 5.0), 1.0, SinusoidMotion((1.0, -1.0, 0.0), 8.0, 0.4)),
        MovingSphere((-10.0, 5.0, 6.0), 1.5, SinusoidMotion((0.0, 0.0, 1.0), 3.0, 0.6, 1.0)),
    ]
    scene = open_scene(movers=movers)
    sim = Simulation.from_scene(scene)
    steps = round(seconds / sim.timestep)
    if steps:
        sim.step(steps)
    assert sim.time == pytest.approx(steps * sim.timestep)
    expected = scene.mover_centers(sim.time)
    np.testing.assert_allclose(sim.mover_positions(), expected, atol=1e-12)
    for i in range(len(movers)):
        mocap = sim.model.body(f"{constants.MOVER_PREFIX}{i}").mocapid[0]
        assert sim.mover_mocap_ids[i] == mocap
        np.testing.assert_allclose(sim.data.mocap_pos[mocap], expected[i], atol=1e-12)
        np.testing.assert_allclose(expected[i], movers[i].center_at(sim.time), atol=1e-12)
    # What the physics saw during the last step was the law at the step's start time.
    if steps:
        mujoco.mj_forward(sim.model, sim.data)
        body = sim.model.body(f"{constants.MOVER_PREFIX}0").id
        np.testing.assert_allclose(sim.data.xpos[body], expected[0], atol=1e-12)


def test_reset_puts_the_movers_back_at_their_start() -> None:
    mover = MovingSphere((10.0, 10.0, 5.0), 1.0, SinusoidMotion((1.0, 0.0, 0.0), 8.0, 0.4))
    scene = open_scene(movers=[mover])
    sim = Simulation.from_scene(scene)
    sim.step(300)
    assert not np.allclose(sim.mover_positions(), scene.mover_centers(0.0))
    sim.reset()
    np.testing.assert_allclose(sim.mover_positions(), scene.mover_centers(0.0), atol=1e-12)
