"""The culled world's obstacle pool: it holds what can touch the UAV, and misses no contact."""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from apfsa_mj import constants, outcomes
from apfsa_mj.flight.config import FlightConfig
from apfsa_mj.flight.loop import Flight
from apfsa_mj.planners.base import PlanResult
from apfsa_mj.scenarios import get_scene
from apfsa_mj.scenarios.forest import ForestConfig, make_forest
from apfsa_mj.scene import Scene
from apfsa_mj.sim.pool import PARK_DEPTH
from apfsa_mj.sim.simulation import Simulation
from apfsa_mj.sim.world import WorldConfig, build_world

FULL = WorldConfig(obstacle_pool=False)
CULLED = WorldConfig()


def small_forest() -> Scene:
    cfg = ForestConfig(
        size=(60.0, 60.0, 20.0), start=(3.0, 3.0, 4.0), goal=(57.0, 57.0, 6.0), trees=60,
        tree_gap=1.0, no_fly=3, no_fly_radius=(2.0, 3.0), no_fly_altitude=(4.0, 6.0),
        endpoint_clearance=2.0,
    )
    return make_forest(11, cfg, name="small")


def test_the_culled_world_has_a_few_hidden_slots_with_a_sensor_each() -> None:
    scene = get_scene("forest:0")
    world = build_world(scene, CULLED)
    pool = world.pool
    assert pool is not None and 0 < pool.trees < len(scene.cylinders)
    model = world.model
    for k in range(pool.trees):
        geom = model.geom(f"{constants.TREE_SLOT_PREFIX}{k}")
        body = model.body(f"{constants.TREE_SLOT_PREFIX}{k}")
        assert geom.bodyid[0] == body.id and body.mocapid[0] >= 0
        assert geom.type[0] == mujoco.mjtGeom.mjGEOM_CYLINDER
        assert geom.group[0] == constants.TREE_SLOT_GROUP >= 3  # hidden by default
        assert geom.contype[0] == constants.COLLISION_STATIC_BIT
        sensor = model.sensor(f"{constants.TREE_SLOT_CONTACT_PREFIX}{k}")
        assert sensor.refid[0] == geom.id
    for k in range(pool.no_fly):
        geom = model.geom(f"{constants.NO_FLY_SLOT_PREFIX}{k}")
        assert geom.contype[0] == 0 and geom.conaffinity[0] == 0 and geom.bodyid[0] == 0
        assert geom.group[0] == constants.NO_FLY_SLOT_GROUP >= 3
        assert model.sensor(f"{constants.NO_FLY_SLOT_DISTANCE_PREFIX}{k}").refid[0] == geom.id
    with pytest.raises(KeyError):
        model.geom(f"{constants.TREE_PREFIX}0")
    full = build_world(scene, FULL).model
    assert model.nsensor < full.nsensor and model.ngeom < full.ngeom
    assert model.nq == full.nq and model.nv == full.nv  # the UAV's state is the same


def test_the_pool_holds_every_tree_and_sphere_within_reach_wherever_the_uav_goes() -> None:
    scene = small_forest()
    sim = Simulation.from_scene(scene, CULLED)
    pool = sim.pool
    assert pool is not None
    rng = np.random.default_rng(3)
    reach = CULLED.uav_reach
    model, data = sim.model, sim.data
    centers, radii = scene.cylinder_centers, scene.cylinder_radii
    halves = 0.5 * scene.cylinder_heights
    for _ in range(300):
        x, y = rng.uniform(-5.0, 65.0, 2)
        pool.ensure(float(x), float(y))
        gap = np.hypot(centers[:, 0] - x, centers[:, 1] - y) - radii
        near = set(np.flatnonzero(gap <= reach).tolist())
        held = pool.tree_of_slot
        assert near <= set(held[held >= 0].tolist())
        for k, tree in enumerate(held.tolist()):
            geom = model.geom(f"{constants.TREE_SLOT_PREFIX}{k}")
            mocap = model.body(f"{constants.TREE_SLOT_PREFIX}{k}").mocapid[0]
            if tree < 0:
                assert data.mocap_pos[mocap][2] <= -PARK_DEPTH + 1.0
                continue
            np.testing.assert_array_equal(data.mocap_pos[mocap], [*centers[tree], halves[tree]])
            np.testing.assert_array_equal(geom.size[:2], [radii[tree], halves[tree]])
            assert geom.rbound[0] == pytest.approx(math.hypot(radii[tree], halves[tree]))
        sc, sr = scene.sphere_centers, scene.sphere_radii
        near_s = set(np.flatnonzero(np.hypot(sc[:, 0] - x, sc[:, 1] - y) - sr <= reach).tolist())
        held_s = pool.nofly_of_slot
        assert near_s <= set(held_s[held_s >= 0].tolist())


def test_a_world_for_a_range_sensor_holds_what_it_sees_in_a_sight_world_never_stepped() -> None:
    """``sensed_range``: the obstacles the beams can reach are in the sight world (the
    rays' model), beyond the UAV's reach in sight slots; the stepped model is the plain
    culled world's (no geom, body or sensor more); the sight world mirrors every slot of
    the pool, each obstacle is in one slot, and its geoms are where the fill put them."""
    scene = small_forest()
    sensed = WorldConfig(sensed_range=15.0)
    sim = Simulation.from_scene(scene, sensed)
    plain = build_world(scene, CULLED)
    pool = sim.pool
    assert pool is not None and plain.pool is not None and plain.sight_model is None
    size = pool.size
    assert size.sight_trees > size.trees and size.sight_no_fly >= 1
    assert (size.trees, size.no_fly) == (plain.pool.trees, plain.pool.no_fly)
    model = sim.model
    for count in ("ngeom", "nbody", "nsensor", "nmocap"):  # the physics pays for no sight slot
        assert getattr(model, count) == getattr(plain.model, count), count
    sight, seen_data = pool.sight_model, pool.sight_data
    assert sight is not None and seen_data is not None
    assert sight.nbody == 1 and sight.nsensor == 0 and sight.nu == 0  # world geoms only
    colliding = np.flatnonzero(sight.geom_contype | sight.geom_conaffinity)
    assert colliding.tolist() == [sight.geom(constants.GROUND_GEOM).id]
    assert sight.body_bvhadr[0] >= 0  # so that mj_multiRay culls far geoms and by angle
    for prefix, count in ((constants.TREE_SIGHT_PREFIX, size.sight_trees),
                          (constants.NO_FLY_SIGHT_PREFIX, size.sight_no_fly),
                          (constants.TREE_SLOT_PREFIX, size.trees),
                          (constants.NO_FLY_SLOT_PREFIX, size.no_fly)):  # fmt: skip
        for k in range(count):
            assert sight.geom(f"{prefix}{k}").group[0] >= 3  # hidden, like the slots
    rng = np.random.default_rng(4)
    centers, radii = scene.cylinder_centers, scene.cylinder_radii
    sc, sr = scene.sphere_centers, scene.sphere_radii
    halves = 0.5 * scene.cylinder_heights
    seen_any = 0
    for _ in range(200):
        x, y = rng.uniform(-5.0, 65.0, 2)
        pool.fill(float(x), float(y))
        gap = np.hypot(centers[:, 0] - x, centers[:, 1] - y) - radii
        contact = set(pool.tree_of_slot[pool.tree_of_slot >= 0].tolist())
        in_sight = set(pool.tree_of_sight[pool.tree_of_sight >= 0].tolist())
        assert not contact & in_sight  # each obstacle in one slot
        assert set(np.flatnonzero(gap <= size.radius).tolist()) == contact
        assert set(np.flatnonzero(gap <= size.sight_radius).tolist()) == contact | in_sight
        seen_any += len(in_sight)
        for k, tree in enumerate(pool.tree_of_sight.tolist()):
            geom = sight.geom(f"{constants.TREE_SIGHT_PREFIX}{k}")
            np.testing.assert_array_equal(seen_data.geom_xpos[geom.id], geom.pos)  # placed
            if tree >= 0:
                np.testing.assert_array_equal(geom.pos, [*centers[tree], halves[tree]])
                np.testing.assert_array_equal(geom.size[:2], [radii[tree], halves[tree]])
            else:
                assert geom.pos[2] <= -PARK_DEPTH + 1.0
        for k in range(size.trees):  # a tree slot's mirror holds what the slot holds
            slot = model.body(f"{constants.TREE_SLOT_PREFIX}{k}")
            mirror = sight.geom(f"{constants.TREE_SLOT_PREFIX}{k}")
            np.testing.assert_array_equal(seen_data.geom_xpos[mirror.id],
                                          sim.data.mocap_pos[slot.mocapid[0]])
            np.testing.assert_array_equal(mirror.size, model.geom(slot.name).size)
        for k in range(size.no_fly):
            name = f"{constants.NO_FLY_SLOT_PREFIX}{k}"
            np.testing.assert_array_equal(sight.geom(name).pos, model.geom(name).pos)
            np.testing.assert_array_equal(sight.geom(name).size, model.geom(name).size)
        gap_s = np.hypot(sc[:, 0] - x, sc[:, 1] - y) - sr
        held_s = set(pool.nofly_of_slot[pool.nofly_of_slot >= 0].tolist())
        seen_s = set(pool.nofly_of_sight[pool.nofly_of_sight >= 0].tolist())
        assert not held_s & seen_s
        assert set(np.flatnonzero(gap_s <= size.sight_radius).tolist()) == held_s | seen_s
    assert seen_any > 200  # the sight slots were used


def test_a_refill_that_writes_only_the_changed_slots_leaves_the_world_a_full_write_gives() -> None:
    """A refill writes only the slots whose obstacle changed; along a walk with small
    steps (most slots keep theirs) the slots' poses, sizes, bounding spheres and boxes
    in the model and in the sight world, the mocap poses and the sight world's placed
    geoms are at every refill what writing every slot of the pool afresh gives."""
    scene = small_forest()
    sim = Simulation.from_scene(scene, WorldConfig(sensed_range=15.0))
    pool = sim.pool
    assert pool is not None and pool.sight_model is not None and pool.sight_data is not None
    slot_groups = [constants.TREE_SLOT_GROUP, constants.NO_FLY_SLOT_GROUP]
    models = (sim.model, pool.sight_model)
    geoms = [np.flatnonzero(np.isin(m.geom_group, slot_groups)) for m in models]
    assert len(geoms[1]) > 20
    names = ("geom_pos", "geom_size", "geom_rbound", "geom_aabb")

    def written() -> list[np.ndarray]:
        out = [getattr(m, name)[g].copy() for m, g in zip(models, geoms, strict=True)
               for name in names]
        assert pool.sight_data is not None
        return [*out, sim.data.mocap_pos.copy(), pool.sight_data.geom_xpos.copy()]

    changed = 0
    x, y = 5.0, 5.0
    for _ in range(120):
        x, y = x + 0.45, y + 0.4
        before = pool.sight_model.geom_pos[geoms[1]].copy()
        pool.fill(x, y)
        changed += int(np.any(pool.sight_model.geom_pos[geoms[1]] != before))
        refilled = written()
        pool._write()  # every slot
        for value, fresh in zip(refilled, written(), strict=True):
            np.testing.assert_array_equal(value, fresh)
    assert changed > 20  # the walk moved obstacles into and out of the slots


def _scripted_runs(
    scene: Scene, config: WorldConfig, starts: np.ndarray, velocities: np.ndarray, steps: int
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, object]]:
    """Each run: (qpos per step, tree contacts per step, no-fly distances sign, counts)."""
    sim = Simulation.from_scene(scene, config)
    hover = np.full(4, sim.vehicle.hover_thrust)
    out = []
    for start, velocity in zip(starts, velocities, strict=True):
        sim.reset(start.tolist())
        sim.data.qvel[0:3] = velocity
        sim.set_motors(hover)
        qpos, trees, inside = [], [], []
        for _ in range(steps):
            sim.step(1)
            qpos.append(sim.qpos())
            trees.append(sim.monitor.tree_contacts())
            inside.append(sim.monitor.no_fly_distances() < 0.0)
        out.append((np.array(qpos), np.array(trees), np.array(inside), sim.counts()))
    return out


@pytest.mark.parametrize("culled_config", [CULLED, WorldConfig(sensed_range=15.0)],
                         ids=["culled", "with-sight-slots"])
def test_culled_world_contacts_equal_the_full_world_s_on_a_small_forest(
    culled_config: WorldConfig,
) -> None:
    scene = small_forest()
    rng = np.random.default_rng(7)
    starts, velocities = [], []
    targets = [(*c, 4.0) for c in scene.cylinder_centers[:14]]
    targets += [tuple(s.center) for s in scene.spheres]
    for target in targets:
        target = np.array(target, dtype=float)
        heading = rng.uniform(0.0, 2.0 * math.pi)
        start = target + 6.0 * np.array([math.cos(heading), math.sin(heading), 0.0])
        start[2] = float(np.clip(start[2], 1.0, 15.0))
        speed = rng.uniform(2.0, 6.0)
        starts.append(start)
        velocities.append(speed * (target - start) / np.linalg.norm(target - start))
    full = _scripted_runs(scene, FULL, np.array(starts), np.array(velocities), 500)
    culled = _scripted_runs(scene, culled_config, np.array(starts), np.array(velocities), 500)
    touched = 0
    for (qf, tf, nf, cf), (qc, tc, nc, cc) in zip(full, culled, strict=True):
        np.testing.assert_array_equal(tc, tf)  # the same contacts, step by step, per tree
        np.testing.assert_array_equal(nc, nf)
        np.testing.assert_array_equal(qc, qf)  # and the same motion, bounces included
        for name in ("tree_steps", "tree_events", "no_fly_steps", "no_fly_events"):
            np.testing.assert_array_equal(getattr(cc, name), getattr(cf, name))
        assert (cc.ground_steps, cc.ground_events) == (cf.ground_steps, cf.ground_events)
        touched += int(cf.tree_events.sum() > 0)
    assert touched >= 10  # most runs did hit their tree
    assert sum(int(c.no_fly_events.sum() > 0) for *_, c in full) >= 2


def test_a_flight_into_a_tree_far_out_in_a_40000_tree_region_ends_in_mujoco_s_collision() -> None:
    region = get_scene("region:0")
    assert len(region.cylinders) == 40_000
    centers = region.cylinder_centers
    target = int(np.argmin(np.hypot(centers[:, 0] - 3600.0, centers[:, 1] - 3300.0)))
    tree = region.cylinders[target]
    assert math.hypot(*tree.center) > 4000.0
    start = (tree.center[0] - tree.radius - 12.0, tree.center[1], 4.0)
    beyond = (tree.center[0] + tree.radius + 12.0, tree.center[1], 4.0)
    scene = dataclasses.replace(region, start=start, goal=beyond, name="into a tree")
    waypoints = np.array([start, beyond])
    plan = PlanResult(
        planner="straight", success=True, reason=outcomes.REACHED, waypoints=waypoints,
        times=np.array([0.0, 10.0]), planning_time_s=0.0, energy_j=0.0,
    )
    flight = Flight(scene, "rrt", plan, FlightConfig(mode="track", safety_margin_m=0.0))
    assert flight.sim.pool is not None and flight.sim.model.nsensor < 100
    assert flight.run() == outcomes.COLLISION
    result = flight.finish()
    assert result.metrics["collided"] is True
    assert result.metrics["contacts"]["trees"] == {f"tree_{target}": 1}
    assert result.log.tree_contact[-1] == 1
