"""The MuJoCo world built from a scene: compiles, steps cleanly, names and places everything."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from apfsa_mj import constants
from apfsa_mj.exceptions import ConfigError
from apfsa_mj.scenarios import SCENARIOS, get_scene
from apfsa_mj.scene import Cylinder, MovingSphere, SinusoidMotion, Sphere
from apfsa_mj.sim.simulation import Simulation
from apfsa_mj.sim.vehicle import vehicle_params
from apfsa_mj.sim.world import WorldConfig, build_spec, build_world, uav_name
from tests.flight import open_scene

BUILTIN = [*SCENARIOS, "forest:0", "forest:1", "forest:7"]

NAMED_OBJECTS = (
    (mujoco.mjtObj.mjOBJ_BODY, "nbody"),
    (mujoco.mjtObj.mjOBJ_GEOM, "ngeom"),
    (mujoco.mjtObj.mjOBJ_SITE, "nsite"),
    (mujoco.mjtObj.mjOBJ_ACTUATOR, "nactuator"),
    (mujoco.mjtObj.mjOBJ_SENSOR, "nsensor"),
    (mujoco.mjtObj.mjOBJ_CAMERA, "ncam"),
    (mujoco.mjtObj.mjOBJ_JOINT, "njnt"),
)


@pytest.mark.parametrize("name", BUILTIN)
def test_builtin_scene_compiles_steps_one_second_cleanly_and_names_everything(name: str) -> None:
    scene = get_scene(name)
    sim = Simulation.from_scene(scene)
    model = sim.model
    for objtype, count in NAMED_OBJECTS:
        for i in range(getattr(model, count)):
            label = mujoco.mj_id2name(model, objtype, i)
            if objtype == mujoco.mjtObj.mjOBJ_BODY and i == 0:
                assert label == "world"
            assert label, f"{objtype.name} {i} has no name"
    assert model.ngeom >= len(scene.cylinders) + len(scene.spheres) + len(scene.moving_spheres)
    assert model.nsensor == (
        3 + len(scene.cylinders) + 1 + len(scene.moving_spheres) + len(scene.spheres)
    )
    sim.set_motors(np.full(4, sim.vehicle.hover_thrust))
    steps = round(1.0 / sim.timestep)
    status = sim.step(steps)
    assert sim.data.warning.number.sum() == 0
    assert not status.diverged
    assert math.isclose(sim.time, 1.0, abs_tol=1e-9)
    assert np.all(np.isfinite(sim.data.qpos))


def test_trees_no_fly_zones_and_movers_are_placed_as_the_scene_says() -> None:
    scene = open_scene(
        cylinders=[Cylinder((10.0, -3.0), 0.7, 12.0)],
        spheres=[Sphere((-10.0, 5.0, 6.0), 2.5)],
        movers=[
            MovingSphere((0.0, 20.0, 4.0), 1.5, SinusoidMotion((1.0, 0.0, 0.0), 3.0, 0.5, 0.25))
        ],
    )
    model = build_world(scene).model
    tree = model.geom(f"{constants.TREE_PREFIX}0")
    assert tree.type[0] == mujoco.mjtGeom.mjGEOM_CYLINDER
    np.testing.assert_allclose(tree.size[:2], [0.7, 6.0])
    np.testing.assert_allclose(tree.pos, [10.0, -3.0, 6.0])  # z in [0, 12]
    assert tree.bodyid[0] == 0 and tree.contype[0] and tree.conaffinity[0]

    nofly = model.geom(f"{constants.NO_FLY_PREFIX}0")
    assert nofly.type[0] == mujoco.mjtGeom.mjGEOM_SPHERE
    np.testing.assert_allclose(nofly.size[0], 2.5)
    np.testing.assert_allclose(nofly.pos, [-10.0, 5.0, 6.0])
    assert nofly.contype[0] == 0 and nofly.conaffinity[0] == 0
    assert model.geom_rgba[nofly.id][3] < 1.0 or model.mat_rgba[nofly.matid[0]][3] < 1.0

    body = model.body(f"{constants.MOVER_PREFIX}0")
    assert body.mocapid[0] >= 0
    mover = model.geom(f"{constants.MOVER_PREFIX}0")
    assert mover.bodyid[0] == body.id
    np.testing.assert_allclose(mover.size[0], 1.5)
    # Movers collide with the UAV's collision geoms and with nothing static.
    uav_geoms = [
        g for g in range(model.ngeom) if model.geom_bodyid[g] == model.body(uav_name("uav")).id
    ]
    collision = [g for g in uav_geoms if model.geom_contype[g] or model.geom_conaffinity[g]]
    assert collision
    for g in collision:
        assert model.geom_conaffinity[g] & model.geom_contype[mover.id]
    assert not (model.geom_contype[mover.id] & model.geom_conaffinity[tree.id])
    assert not (model.geom_contype[tree.id] & model.geom_conaffinity[mover.id])


def test_ground_and_overview_camera_follow_the_bounds() -> None:
    config = WorldConfig()
    for name in ("forest:0",):
        scene = get_scene(name)
        model = build_world(scene, config).model
        ground = model.geom(constants.GROUND_GEOM)
        center = 0.5 * (scene.lower + scene.upper)
        np.testing.assert_allclose(ground.pos[:2], center[:2])
        np.testing.assert_allclose(ground.size[:2], 0.5 * scene.size[:2] + config.ground_margin)
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        cam = model.camera(constants.OVERVIEW_CAMERA).id
        # Every corner of the bounds' footprint is in front of the camera and inside
        # its vertical field of view.
        rot = data.cam_xmat[cam].reshape(3, 3)
        half = math.radians(model.cam_fovy[cam]) / 2
        for x in (scene.lower[0], scene.upper[0]):
            for y in (scene.lower[1], scene.upper[1]):
                rel = rot.T @ (np.array([x, y, 0.0]) - data.cam_xpos[cam])
                assert rel[2] < 0.0  # the camera looks along -z
                assert abs(math.atan2(rel[1], -rel[2])) < half
        assert model.vis.global_.offwidth >= 640 and model.vis.global_.offheight >= 480
        assert model.vis.quality.offsamples == 0 and model.vis.quality.shadowsize == 0


def test_small_scene_ground_is_small_too() -> None:
    small = open_scene()
    big = get_scene("forest:0")
    small_size = build_world(small).model.geom(constants.GROUND_GEOM).size[0]
    big_size = build_world(big).model.geom(constants.GROUND_GEOM).size[0]
    assert small_size < big_size


def test_uav_collision_geometry_fits_in_the_bounding_radius() -> None:
    model = build_world(open_scene()).model
    uav = model.body(uav_name(constants.UAV_BODY)).id
    radius = open_scene().uav_radius
    found = 0
    for g in range(model.ngeom):
        if model.geom_bodyid[g] != uav or not (model.geom_contype[g] or model.geom_conaffinity[g]):
            continue
        found += 1
        # rbound is the radius of the geom's bounding sphere about its own centre.
        reach = np.linalg.norm(model.geom_pos[g]) + model.geom_rbound[g]
        assert reach <= radius, mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g)
    assert found >= 5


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


def test_world_config_rejects_bad_values() -> None:
    with pytest.raises(ConfigError, match="timestep"):
        WorldConfig(timestep=0.01)
    with pytest.raises(ConfigError, match="no_fly_cutoff"):
        WorldConfig(no_fly_cutoff=0.0)
    with pytest.raises(ConfigError, match="render_width"):
        WorldConfig(render_width=0)


def test_timestep_comes_from_the_config() -> None:
    spec = build_spec(open_scene(), WorldConfig(timestep=0.002))
    assert spec.compile().opt.timestep == pytest.approx(0.002)
