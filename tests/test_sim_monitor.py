"""Collision flags come from the world's sensors: trees, ground, movers, no-fly zones, bounds.

The monitor itself is tested on a tiny hand-written model, placed pose by pose; the
Simulation's flags in closed-loop flights through small scenes.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from apfsa_mj import constants
from apfsa_mj.scene import Cylinder, MovingSphere, Scene, SinusoidMotion, Sphere
from apfsa_mj.sim.monitor import ContactMonitor, StepStatus, sensor_span, step_status
from apfsa_mj.sim.simulation import Simulation
from apfsa_mj.sim.world import WorldConfig, build_spec, build_world, compile_spec
from controllers.cascaded_pd import CascadedPD, Reference
from tests.flight import STEPS_PER_CONTROL, fly, open_scene

# --- the monitor on a hand-written model ------------------------------------------------

UAV = constants.UAV_PREFIX + constants.UAV_BODY
CONTACT = 'data="found" reduce="none" num="1"'
# A 0.2 m ball "UAV" on a free joint, trees at (5, 0) and (0, 5), a no-fly sphere at
# (-5, 0, 2) and a mover at (0, -5, 2); its sensors are named and ordered as the world's.
TINY = f"""
<mujoco>
  <worldbody>
    <geom name="{constants.GROUND_GEOM}" type="plane" size="10 10 0.1"/>
    <geom name="{constants.TREE_PREFIX}0" type="cylinder" pos="5 0 2" size="0.5 2"/>
    <geom name="{constants.TREE_PREFIX}1" type="cylinder" pos="0 5 2" size="0.5 2"/>
    <geom name="{constants.NO_FLY_PREFIX}0" type="sphere" pos="-5 0 2" size="1"
          contype="0" conaffinity="0"/>
    <body name="{constants.MOVER_PREFIX}0" mocap="true" pos="0 -5 2">
      <geom name="{constants.MOVER_PREFIX}0" type="sphere" size="0.5"/>
    </body>
    <body name="{UAV}" pos="0 0 2">
      <freejoint/>
      <geom type="sphere" size="0.2"/>
    </body>
  </worldbody>
  <sensor>
    <contact name="{constants.TREE_CONTACT_PREFIX}0" subtree1="{UAV}"
             geom2="{constants.TREE_PREFIX}0" {CONTACT}/>
    <contact name="{constants.TREE_CONTACT_PREFIX}1" subtree1="{UAV}"
             geom2="{constants.TREE_PREFIX}1" {CONTACT}/>
    <contact name="{constants.GROUND_CONTACT_SENSOR}" subtree1="{UAV}"
             geom2="{constants.GROUND_GEOM}" {CONTACT}/>
    <contact name="{constants.MOVER_CONTACT_PREFIX}0" subtree1="{UAV}"
             body2="{constants.MOVER_PREFIX}0" {CONTACT}/>
    <distance name="{constants.NO_FLY_DISTANCE_PREFIX}0" body1="{UAV}"
              geom2="{constants.NO_FLY_PREFIX}0" cutoff="10"/>
  </sensor>
</mujoco>
"""
# Where the ball touches what (its surface 0.1 m into it), or nothing.
FREE = (0.0, 0.0, 2.0)
ON_GROUND = (0.0, 0.0, 0.1)
AT_TREE_1 = (0.0, 4.4, 2.0)
IN_NO_FLY = (-5.0, 0.0, 2.0)
AT_MOVER = (0.0, -4.4, 2.0)
OUTSIDE = (60.0, 0.0, 2.0)  # beyond the bounds (x <= 50), touching nothing


def tiny_scene() -> Scene:
    """The scene the tiny model stands for (the monitor takes counts and bounds from it)."""
    return open_scene(
        cylinders=[Cylinder((5.0, 0.0), 0.5, 4.0), Cylinder((0.0, 5.0), 0.5, 4.0)],
        spheres=[Sphere((-5.0, 0.0, 2.0), 1.0)],
        movers=[MovingSphere((0.0, -5.0, 2.0), 0.5, SinusoidMotion((1.0, 0.0, 0.0), 1.0, 1.0))],
    )


class Tiny:
    """The tiny model, its data and a monitor; ``at(position)`` is one observed step."""

    def __init__(self) -> None:
        self.model = mujoco.MjModel.from_xml_string(TINY)
        self.data = mujoco.MjData(self.model)
        self.monitor = ContactMonitor(self.model, self.data, tiny_scene(), slice(0, 3))

    def at(self, position: tuple[float, float, float]) -> StepStatus:
        self.data.qpos[0:3] = position
        mujoco.mj_forward(self.model, self.data)  # contacts and sensors of this pose
        return step_status(self.monitor.observe(), diverged=False)


def test_a_contact_sets_the_flag_and_counts_one_event_over_several_steps() -> None:
    tiny = Tiny()
    assert tiny.at(FREE) == StepStatus()
    flags = [tiny.at(ON_GROUND) for _ in range(3)]
    assert all(f == StepStatus(ground_contact=True) for f in flags)
    counts = tiny.monitor.counts()
    assert counts.ground_steps == 3 and counts.ground_events == 1 and counts.steps == 4
    assert counts.collision_events == 1
    # A step without any contact ends it: the next touch-down is a second event.
    tiny.at(FREE)
    tiny.at(ON_GROUND)
    counts = tiny.monitor.counts()
    assert counts.ground_steps == 4 and counts.ground_events == 2 and counts.steps == 6


@pytest.mark.parametrize(
    ("position", "flag", "steps", "events"),
    [
        (AT_TREE_1, "tree_contact", "tree_steps", "tree_events"),
        (AT_MOVER, "mover_contact", "mover_steps", "mover_events"),
        (IN_NO_FLY, "no_fly", "no_fly_steps", "no_fly_events"),
        (OUTSIDE, "out_of_bounds", "out_of_bounds_steps", "out_of_bounds_events"),
    ],
)
def test_every_kind_of_violation_counts_steps_and_onsets(
    position: tuple[float, float, float], flag: str, steps: str, events: str
) -> None:
    tiny = Tiny()
    for where in (position, position, position, FREE, position, position):
        status = tiny.at(where)
        assert getattr(status, flag) == (where == position)
        assert status.violation == (where == position)
    counts = tiny.monitor.counts()
    assert np.sum(getattr(counts, steps)) == 5
    assert np.sum(getattr(counts, events)) == 2


def test_each_obstacle_has_its_own_flag_and_counts() -> None:
    tiny = Tiny()
    assert tiny.at(AT_TREE_1) == StepStatus(tree_contact=True)
    assert tiny.monitor.tree_contacts().tolist() == [0.0, 1.0]
    assert tiny.at(IN_NO_FLY) == StepStatus(no_fly=True)
    assert tiny.monitor.no_fly_distances()[0] == pytest.approx(-1.2)  # 1 + 0.2 inside
    assert tiny.at(AT_MOVER) == StepStatus(mover_contact=True)
    assert tiny.monitor.mover_contacts().tolist() == [1.0]
    assert tiny.at(OUTSIDE) == StepStatus(out_of_bounds=True)
    assert tiny.monitor.out_of_bounds()
    counts = tiny.monitor.counts()
    assert counts.tree_steps.tolist() == [0, 1] and counts.tree_events.tolist() == [0, 1]
    assert counts.no_fly_steps.tolist() == [1] and counts.no_fly_events.tolist() == [1]
    assert counts.mover_steps.tolist() == [1] and counts.mover_events.tolist() == [1]
    assert counts.out_of_bounds_steps == 1 and counts.out_of_bounds_events == 1
    assert counts.ground_steps == 0 and counts.collision_events == 2
    assert tiny.monitor.sensor(constants.GROUND_CONTACT_SENSOR).tolist() == [0.0]


def test_no_fly_and_bounds_events_are_onsets_too() -> None:
    tiny = Tiny()
    for position in (IN_NO_FLY, IN_NO_FLY, FREE, IN_NO_FLY, OUTSIDE, OUTSIDE, FREE, OUTSIDE):
        tiny.at(position)
    counts = tiny.monitor.counts()
    assert counts.no_fly_steps.tolist() == [3] and counts.no_fly_events.tolist() == [2]
    assert counts.out_of_bounds_steps == 3 and counts.out_of_bounds_events == 2


def test_a_non_finite_position_is_not_out_of_bounds() -> None:
    tiny = Tiny()
    tiny.data.qpos[0] = np.nan
    assert not tiny.monitor.observe()  # divergence, which the monitor does not report
    assert tiny.monitor.counts().out_of_bounds_steps == 0


def test_the_flags_of_several_steps_are_ored_into_one_status() -> None:
    tiny = Tiny()
    bits = 0
    for position in (AT_TREE_1, FREE, IN_NO_FLY):
        tiny.data.qpos[0:3] = position
        mujoco.mj_forward(tiny.model, tiny.data)
        bits |= tiny.monitor.observe()
    assert step_status(bits, diverged=False) == StepStatus(tree_contact=True, no_fly=True)
    assert step_status(bits, diverged=True).diverged
    assert step_status(0, diverged=False) == StepStatus()
    assert step_status(0, diverged=True) == StepStatus(diverged=True)


def test_reset_zeros_the_counts_and_an_ongoing_contact_is_a_new_event() -> None:
    for position, events in (
        (ON_GROUND, "ground_events"),
        (AT_TREE_1, "tree_events"),
        (AT_MOVER, "mover_events"),
        (IN_NO_FLY, "no_fly_events"),
        (OUTSIDE, "out_of_bounds_events"),
    ):
        tiny = Tiny()
        tiny.at(position)
        tiny.at(position)
        tiny.monitor.reset()
        counts = tiny.monitor.counts()
        assert counts.steps == 0 and np.sum(getattr(counts, events)) == 0
        tiny.at(position)  # still there, but counted afresh
        assert np.sum(getattr(tiny.monitor.counts(), events)) == 1, position


def test_counts_are_snapshots() -> None:
    tiny = Tiny()
    tiny.at(AT_TREE_1)
    before = tiny.monitor.counts()
    before.tree_steps[:] = 99
    tiny.at(AT_TREE_1)
    assert tiny.monitor.counts().tree_steps.tolist() == [0, 2]


def test_sensor_spans_must_be_one_dimensional_and_consecutive() -> None:
    model = mujoco.MjModel.from_xml_string(TINY)
    first = model.sensor(f"{constants.TREE_CONTACT_PREFIX}0").adr[0]
    tree_sensors = [f"{constants.TREE_CONTACT_PREFIX}{i}" for i in range(2)]
    assert sensor_span(model, tree_sensors) == slice(first, first + 2)
    assert sensor_span(model, []) == slice(0, 0)
    with pytest.raises(ValueError, match="not consecutive"):
        sensor_span(model, tree_sensors[::-1])
    with pytest.raises(ValueError, match="no sensor 'nosuch'"):
        sensor_span(model, ["nosuch"])
    quad = mujoco.MjModel.from_xml_path(str(constants.QUADROTOR_XML))
    with pytest.raises(ValueError, match="dimension 3, expected 1"):
        sensor_span(quad, [constants.UAV_GYRO])


# --- the simulation's flags in closed-loop flights ---------------------------------------

TREES = [Cylinder((30.0, 30.0), 0.6, 12.0), Cylinder((4.0, 0.0), 0.5, 10.0)]
START = (0.0, 0.0, 3.0)


FULL = WorldConfig(obstacle_pool=False)
CULLED = WorldConfig()
WORLDS = pytest.mark.parametrize("config", [FULL, CULLED], ids=["full", "culled"])


def tree_scene(config: WorldConfig = CULLED) -> Simulation:
    return Simulation.from_scene(open_scene(start=START, cylinders=TREES), config)


def tree_sensor(sim: Simulation, tree: int) -> str:
    """The contact sensor watching ``tree`` now: its own, or its pool slot's."""
    if sim.pool is None:
        return f"{constants.TREE_CONTACT_PREFIX}{tree}"
    slot = int(np.flatnonzero(sim.pool.tree_of_slot == tree)[0])
    return f"{constants.TREE_SLOT_CONTACT_PREFIX}{slot}"


def nofly_sensor(sim: Simulation, sphere: int) -> str:
    """The distance sensor watching no-fly ``sphere`` now: its own, or its pool slot's."""
    if sim.pool is None:
        return f"{constants.NO_FLY_DISTANCE_PREFIX}{sphere}"
    slot = int(np.flatnonzero(sim.pool.nofly_of_slot == sphere)[0])
    return f"{constants.NO_FLY_SLOT_DISTANCE_PREFIX}{slot}"


@WORLDS
def test_tree_contact_fires_when_flown_into_a_tree_and_only_for_that_tree(
    config: WorldConfig,
) -> None:
    sim = tree_scene(config)
    target = Reference.hold((8.0, 0.0, 3.0))
    ctl = CascadedPD(sim.vehicle)
    sensor_values = []
    first_contact = None
    for _ in range(300):
        sim.set_motors(ctl.update(sim.state(), target))
        status = sim.step(STEPS_PER_CONTROL)
        if sim.pool is None or 1 in sim.pool.tree_of_slot:
            sensor_values.append(sim.monitor.sensor(tree_sensor(sim, 1))[0])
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
    ("sensor", "config"),
    [
        (f"{constants.TREE_CONTACT_PREFIX}1", FULL),
        (constants.GROUND_CONTACT_SENSOR, FULL),
        (f"{constants.MOVER_CONTACT_PREFIX}0", FULL),
        (f"{constants.NO_FLY_DISTANCE_PREFIX}0", FULL),
        (f"{constants.TREE_SLOT_CONTACT_PREFIX}0", CULLED),
        (f"{constants.NO_FLY_SLOT_DISTANCE_PREFIX}0", CULLED),
        (constants.GROUND_CONTACT_SENSOR, CULLED),
    ],
)
def test_a_missing_sensor_is_reported_by_name(sensor: str, config: WorldConfig) -> None:
    scene = open_scene(
        start=START,
        cylinders=TREES,
        spheres=[Sphere((-10.0, 0.0, 5.0), 2.0)],
        movers=[MovingSphere((0.0, 10.0, 5.0), 1.0, SinusoidMotion((1, 0, 0), 2.0, 1.0))],
    )
    spec = build_spec(scene, config)
    Simulation(compile_spec(scene, spec, config))  # complete: fine
    spec.delete(spec.sensor(sensor))
    with pytest.raises(ValueError, match=sensor):
        Simulation(compile_spec(scene, spec, config))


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


def nofly_sim(config: WorldConfig = CULLED) -> Simulation:
    return Simulation.from_scene(
        open_scene(start=(0.0, 0.0, 5.0), spheres=[Sphere((6.0, 0.0, 5.0), 2.0)]), config
    )


def test_no_fly_flag_fires_inside_the_sphere_and_not_outside() -> None:
    sim = nofly_sim(FULL)  # the full world measures the sphere from afar too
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
    assert sim.monitor.sensor(nofly_sensor(sim, 0))[0] < 0.0
    counts = sim.counts()
    assert counts.no_fly_events[0] == 1 and counts.no_fly_steps[0] == counts.steps
    assert not any(s.collision for s in record.status)  # it does not push the UAV
    assert np.linalg.norm(sim.position - hold_inside.position) < 0.02


@WORLDS
def test_flying_through_a_no_fly_zone_counts_one_event(config: WorldConfig) -> None:
    sim = nofly_sim(config)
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


def test_in_the_culled_world_a_sphere_out_of_the_pool_reads_the_cutoff() -> None:
    sim = nofly_sim(CULLED)
    assert sim.monitor.no_fly_distances()[0] == sim.world.config.no_fly_cutoff
    sim.reset(position=(6.0, 0.0, 5.0))  # now it is in the pool, and the UAV inside it
    assert sim.monitor.no_fly_distances()[0] < 0.0
