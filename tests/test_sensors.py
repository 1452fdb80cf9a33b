"""Collision flags come from the world's sensors: trees, ground, movers, no-fly zones, bounds."""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from apfsa_mj import constants
from apfsa_mj.exceptions import SimulationError
from apfsa_mj.scene import Cylinder, MovingSphere, SinusoidMotion, Sphere
from apfsa_mj.sim.simulation import Simulation
from apfsa_mj.sim.world import build_spec, build_world, compile_spec
from controllers.cascaded_pd import CascadedPD, Reference
from tests.flight import STEPS_PER_CONTROL, fly, open_scene

TREES = [Cylinder((30.0, 30.0), 0.6, 12.0), Cylinder((4.0, 0.0), 0.5, 10.0)]
START = (0.0, 0.0, 3.0)


def tree_scene() -> Simulation:
    return Simulation.from_scene(open_scene(start=START, cylinders=TREES))


def test_tree_contact_fires_when_flown_into_a_tree_and_only_for_that_tree() -> None:
    sim = tree_scene()
    target = Reference.hold((8.0, 0.0, 3.0))
    ctl = CascadedPD(sim.vehicle)
    sensor_values = []
    first_contact = None
    for _ in range(300):
        sim.set_motors(ctl.update(sim.state(), target))
        status = sim.step(STEPS_PER_CONTROL)
        sensor_values.append(sim.monitor.sensor(f"{constants.TREE_CONTACT_PREFIX}1")[0])
        if status.tree_contact and first_contact is None:
            first_contact = sim.time
            # The flag is what the named sensor of tree 1 reads.
            assert sim.monitor.tree_contacts()[1] > 0
            assert sim.monitor.tree_contacts()[0] == 0
    assert first_contact is not None
    # It touched the trunk: the UAV's 0.29 m reach meets the 0.5 m trunk at x ~ 3.2 m.
    assert sim.position[0] < 4.0 - 0.5
    counts = sim.counts()
    assert counts.tree_events[0] == 0 and counts.tree_steps[0] == 0
    assert counts.tree_events[1] >= 1 and counts.tree_steps[1] > 0
    assert counts.ground_steps == 0
    assert max(sensor_values) > 0


def test_no_tree_flag_in_free_flight_near_trees() -> None:
    sim = tree_scene()
    # Fly 3 m to the side of the near tree; the closest approach is 2.5 m from its surface.
    target = Reference.hold((8.0, 3.0, 3.0))
    record = fly(sim, lambda t: target, 5.0)
    assert not any(s.collision for s in record.status)
    assert sim.position[0] > 7.5  # it did fly past the tree
    counts = sim.counts()
    assert counts.tree_steps.sum() == 0 and counts.collision_events == 0
    np.testing.assert_array_equal(sim.monitor.tree_contacts(), 0.0)


def test_tree_flag_is_computed_from_sensordata() -> None:
    """With sensors disabled MuJoCo still finds the contact, but no flag is raised."""
    scene = open_scene(start=START, cylinders=TREES)
    world = build_world(scene)
    world.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
    sim = Simulation(world)
    target = Reference.hold((8.0, 0.0, 3.0))
    ctl = CascadedPD(sim.vehicle)
    contacts_seen = 0
    for _ in range(300):
        sim.set_motors(ctl.update(sim.state(), target))
        status = sim.step(STEPS_PER_CONTROL)
        contacts_seen += sim.data.ncon
        assert not status.tree_contact
    assert contacts_seen > 0
    assert sim.counts().tree_steps.sum() == 0


@pytest.mark.parametrize(
    "sensor",
    [
        f"{constants.TREE_CONTACT_PREFIX}1",
        constants.GROUND_CONTACT_SENSOR,
        f"{constants.MOVER_CONTACT_PREFIX}0",
        f"{constants.NO_FLY_DISTANCE_PREFIX}0",
    ],
)
def test_a_missing_sensor_is_reported_by_name(sensor: str) -> None:
    scene = open_scene(
        start=START,
        cylinders=TREES,
        spheres=[Sphere((-10.0, 0.0, 5.0), 2.0)],
        movers=[MovingSphere((0.0, 10.0, 5.0), 1.0, SinusoidMotion((1, 0, 0), 2.0, 1.0))],
    )
    spec = build_spec(scene)
    Simulation(compile_spec(scene, spec))  # complete: fine
    spec.delete(spec.sensor(sensor))
    with pytest.raises(ValueError, match=sensor):
        Simulation(compile_spec(scene, spec))


def mover_sim() -> Simulation:
    mover = MovingSphere(
        center=(0.0, -6.0, 5.0),
        radius=1.0,
        motion=SinusoidMotion(direction=(0.0, 1.0, 0.0), amplitude=6.0, omega=1.0),
    )
    return Simulation.from_scene(open_scene(start=(0.0, 0.0, 5.0), movers=[mover]))


def test_mover_flag_fires_when_a_mover_sweeps_through_a_hovering_uav() -> None:
    sim = mover_sim()
    target = Reference.hold((0.0, 0.0, 5.0))
    record = fly(sim, lambda t: target, 3.0)
    flagged = np.array([s.mover_contact for s in record.status])
    assert flagged.any()
    # The sphere's surface (r = 1) reaches the UAV's 0.29 m reach when
    # 6 - 6 sin t = 1.29, i.e. t = 0.9 s; there is no contact before.
    first = record.t[np.argmax(flagged)]
    assert 0.8 < first < 1.1
    counts = sim.counts()
    assert counts.mover_events[0] >= 1 and counts.mover_steps[0] > 0
    assert counts.tree_steps.sum() == 0
    # The mover pushed the UAV: it is a physical collision, not a pass-through.
    assert np.linalg.norm(record.position - target.position, axis=1).max() > 0.3


def test_mover_flag_is_read_from_its_named_sensor() -> None:
    sim = mover_sim()
    target = Reference.hold((0.0, 0.0, 5.0))
    ctl = CascadedPD(sim.vehicle)
    for _ in range(150):
        sim.set_motors(ctl.update(sim.state(), target))
        if sim.step(STEPS_PER_CONTROL).mover_contact:
            assert sim.monitor.sensor(f"{constants.MOVER_CONTACT_PREFIX}0")[0] > 0
            assert sim.monitor.mover_contacts()[0] > 0
            return
    pytest.fail("the mover never touched the UAV")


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


def nofly_sim() -> Simulation:
    return Simulation.from_scene(
        open_scene(start=(0.0, 0.0, 5.0), spheres=[Sphere((6.0, 0.0, 5.0), 2.0)])
    )


def test_no_fly_flag_fires_inside_the_sphere_and_not_outside() -> None:
    sim = nofly_sim()
    hold_outside = Reference.hold((0.0, 0.0, 5.0))
    record = fly(sim, lambda t: hold_outside, 1.0)
    assert not any(s.no_fly for s in record.status)
    # The sensor measures the UAV's geometry: its reach along +x is the rotor guards'
    # 0.13 + 0.10 m, so the gap to the sphere's surface at x = 4 is 3.77 m.
    assert sim.monitor.no_fly_distances()[0] == pytest.approx(4.0 - 0.23, abs=0.01)

    sim.reset(position=(6.0, 0.0, 5.0))
    assert sim.monitor.no_fly_distances()[0] < 0.0
    hold_inside = Reference.hold((6.0, 0.0, 5.0))
    record = fly(sim, lambda t: hold_inside, 0.5)
    assert all(s.no_fly for s in record.status)
    assert sim.monitor.sensor(f"{constants.NO_FLY_DISTANCE_PREFIX}0")[0] < 0.0
    counts = sim.counts()
    assert counts.no_fly_events[0] == 1 and counts.no_fly_steps[0] == counts.steps
    assert not any(s.collision for s in record.status)  # it does not push the UAV
    assert np.linalg.norm(sim.position - hold_inside.position) < 0.02


def test_flying_through_a_no_fly_zone_counts_one_event() -> None:
    sim = nofly_sim()
    target = Reference.hold((12.0, 0.0, 5.0))
    record = fly(sim, lambda t: target, 6.0)
    inside = np.array([s.no_fly for s in record.status])
    assert inside.any() and not inside[0] and not inside[-1]
    assert sim.counts().no_fly_events[0] == 1
    assert sim.position[0] > 11.5


def test_out_of_bounds_is_its_own_violation() -> None:
    sim = Simulation.from_scene(open_scene(start=(0.0, 0.0, 19.0)))
    target = Reference.hold((0.0, 0.0, 22.0))
    record = fly(sim, lambda t: target, 3.0)
    out = np.array([s.out_of_bounds for s in record.status])
    assert out.any() and not out[0]
    assert not any(s.collision or s.no_fly for s in record.status)
    assert sim.monitor.out_of_bounds()
    counts = sim.counts()
    assert counts.out_of_bounds_events == 1 and counts.out_of_bounds_steps > 0


def test_ground_contact_fires_when_the_motors_stop() -> None:
    sim = Simulation.from_scene(open_scene(start=(0.0, 0.0, 1.0)))
    sim.set_motors(np.zeros(4))
    status = sim.step(1)
    assert not status.ground_contact
    landed = [sim.step(10).ground_contact for _ in range(30)]
    assert any(landed)
    assert sim.monitor.ground_contacts() > 0
    assert sim.counts().ground_events >= 1


def test_divergence_is_reported_and_the_state_is_kept(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)  # MuJoCo logs its warning to ./MUJOCO_LOG.TXT
    sim = Simulation.from_scene(open_scene())
    sim.step(20)
    sim.data.qvel[0] = math.nan
    status = sim.step(4)
    assert status.diverged and sim.diverged
    assert "QVEL" in sim.divergence or "non-finite" in sim.divergence
    time = sim.time
    assert time > 0.09  # not reset to the initial state
    assert sim.step(10).diverged and sim.time == time  # nothing more is stepped
    with pytest.raises(SimulationError):
        sim.raise_if_diverged()
    sim.reset()
    assert not sim.diverged and not sim.step(1).diverged
