"""The MuJoCo world built from a scene: compiles, steps cleanly, names and places everything."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from apfsa_mj import constants
from apfsa_mj.exceptions import ConfigError
from apfsa_mj.scenarios import FAMILIES, SCENARIOS, get_scene
from apfsa_mj.scene import Cylinder, MovingSphere, Scene, SinusoidMotion, Sphere
from apfsa_mj.sim.divergence import captured_warnings
from apfsa_mj.sim.simulation import Simulation
from apfsa_mj.sim.world import WorldConfig, build_spec, build_world, uav_name
from tests.flight import open_scene

BUILTIN = [*SCENARIOS, "forest:0", "forest:1", "forest:7"]
FULL = WorldConfig(obstacle_pool=False)  # one geom and one sensor per obstacle
REGISTERED = [*SCENARIOS, *(f"{prefix}:0" for prefix in FAMILIES)]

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
    sim = Simulation.from_scene(scene, FULL)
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
        + (scene.terrain is not None)  # the terrain's contact sensor
    )
    sim.set_motors(np.full(4, sim.vehicle.hover_thrust))
    steps = round(1.0 / sim.timestep)
    status = sim.step(steps)
    assert sim.data.warning.number.sum() == 0
    assert not status.diverged
    assert math.isclose(sim.time, 1.0, abs_tol=1e-9)
    assert np.all(np.isfinite(sim.data.qpos))


@pytest.mark.parametrize("name", REGISTERED)
def test_every_registered_scene_builds_and_hovers_without_a_mujoco_warning(name: str) -> None:
    """In the spirit of mujoco_menagerie's model tests: every built-in scene and one
    member of every family compiles, and a tenth of a second of hover stays clean."""
    scene = get_scene(name)
    with captured_warnings() as texts:
        sim = Simulation.from_scene(scene)
        sim.set_motors(np.full(4, sim.vehicle.hover_thrust))
        status = [sim.step(2) for _ in range(10)]
    assert texts == []
    assert sim.data.warning.number.tolist() == [0] * len(sim.data.warning.number)
    assert not any(s.diverged or s.violation for s in status), status
    assert not sim.diverged
    assert sim.time == pytest.approx(20 * sim.timestep)
    for field in ("qpos", "qvel", "qacc", "sensordata", "mocap_pos", "xpos"):
        assert np.all(np.isfinite(getattr(sim.data, field))), field
    assert np.linalg.norm(sim.position - scene.start_array) < 0.01  # it hovers


def test_trees_no_fly_zones_and_movers_are_placed_as_the_scene_says() -> None:
    scene = open_scene(
        cylinders=[Cylinder((10.0, -3.0), 0.7, 12.0)],
        spheres=[Sphere((-10.0, 5.0, 6.0), 2.5)],
        movers=[
            MovingSphere((0.0, 20.0, 4.0), 1.5, SinusoidMotion((1.0, 0.0, 0.0), 3.0, 0.5, 0.25))
        ],
    )
    model = build_world(scene, FULL).model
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
    # Each is the half-width of its bounds plus the margin, and tiled at the same size.
    margin = WorldConfig().ground_margin
    assert small_size == pytest.approx(0.5 * small.size[0] + margin)
    assert big_size == pytest.approx(0.5 * big.size[0] + margin)
    for scene in (small, big):
        model = build_world(scene).model
        material = model.mat(model.geom(constants.GROUND_GEOM).matid[0])
        np.testing.assert_allclose(material.texrepeat, 1.0 / WorldConfig().ground_tile)


def small_world_scene() -> Scene:
    """Two trees, two no-fly spheres and two movers in the 100 x 100 x 20 m test box."""
    return open_scene(
        cylinders=[Cylinder((10.0, -3.0), 0.7, 12.0), Cylinder((-20.0, 15.0), 1.1, 20.0)],
        spheres=[Sphere((-10.0, 5.0, 6.0), 2.5), Sphere((25.0, 25.0, 4.0), 1.5)],
        movers=[
            MovingSphere((0.0, 20.0, 4.0), 1.5, SinusoidMotion((1.0, 0.0, 0.0), 3.0, 0.5)),
            MovingSphere((0.0, -20.0, 8.0), 0.8, SinusoidMotion((0.0, 0.0, 1.0), 2.0, 1.0)),
        ],
    )


@pytest.mark.parametrize("name", ["small", "forest:0", "paper-complex"])
def test_the_world_has_exactly_the_scene_s_geoms_sensors_and_collision_bits(name: str) -> None:
    scene = small_world_scene() if name == "small" else get_scene(name)
    config = FULL
    model = build_world(scene, config).model
    arena = mujoco.MjModel.from_xml_path(str(constants.ARENA_XML))
    quad = mujoco.MjModel.from_xml_path(str(constants.QUADROTOR_XML))
    n_tree, n_nofly, n_mover = (
        len(scene.cylinders),
        len(scene.spheres),
        len(scene.moving_spheres),
    )
    # Nothing more and nothing less than the arena, the obstacles and the quadrotor.
    assert model.ngeom == arena.ngeom + n_tree + n_nofly + n_mover + quad.ngeom
    assert model.nbody == arena.nbody + n_mover + quad.nbody - 1  # one world body
    assert model.nmocap == n_mover
    assert model.nsensor == quad.nsensor + n_tree + 1 + n_mover + n_nofly
    for imu in (constants.UAV_GYRO, constants.UAV_ACCELEROMETER, constants.UAV_ORIENTATION):
        assert model.sensor(uav_name(imu)).id >= 0
    static, mover_bit = constants.COLLISION_STATIC_BIT, constants.COLLISION_MOVER_BIT
    uav = model.body(uav_name(constants.UAV_BODY)).id
    found, contact = [1, 0, 1], mujoco.mjtSensor.mjSENS_CONTACT  # data="found", one each

    def assert_contact_sensor(name: str, reftype: mujoco.mjtObj, refid: int) -> None:
        sensor = model.sensor(name)
        assert sensor.type[0] == contact and sensor.dim[0] == 1
        assert sensor.objtype[0] == mujoco.mjtObj.mjOBJ_XBODY and sensor.objid[0] == uav
        assert sensor.reftype[0] == reftype and sensor.refid[0] == refid
        assert model.sensor_intprm[sensor.id][:3].tolist() == found

    ground = model.geom(constants.GROUND_GEOM)
    assert ground.contype[0] == static and ground.conaffinity[0] == static
    assert_contact_sensor(constants.GROUND_CONTACT_SENSOR, mujoco.mjtObj.mjOBJ_GEOM, ground.id)
    for i, tree in enumerate(scene.cylinders):
        geom = model.geom(f"{constants.TREE_PREFIX}{i}")
        assert geom.type[0] == mujoco.mjtGeom.mjGEOM_CYLINDER and geom.bodyid[0] == 0
        np.testing.assert_allclose(geom.size[:2], [tree.radius, 0.5 * tree.height])
        np.testing.assert_allclose(geom.pos, [*tree.center, 0.5 * tree.height])
        assert geom.contype[0] == static and geom.conaffinity[0] == static
        sensor = f"{constants.TREE_CONTACT_PREFIX}{i}"
        assert_contact_sensor(sensor, mujoco.mjtObj.mjOBJ_GEOM, geom.id)
    for i, sphere in enumerate(scene.spheres):
        geom = model.geom(f"{constants.NO_FLY_PREFIX}{i}")
        assert geom.type[0] == mujoco.mjtGeom.mjGEOM_SPHERE and geom.bodyid[0] == 0
        assert geom.size[0] == pytest.approx(sphere.radius)
        np.testing.assert_allclose(geom.pos, sphere.center)
        assert geom.contype[0] == 0 and geom.conaffinity[0] == 0
        sensor = model.sensor(f"{constants.NO_FLY_DISTANCE_PREFIX}{i}")
        assert sensor.type[0] == mujoco.mjtSensor.mjSENS_GEOMDIST and sensor.dim[0] == 1
        assert sensor.objtype[0] == mujoco.mjtObj.mjOBJ_BODY and sensor.objid[0] == uav
        assert sensor.reftype[0] == mujoco.mjtObj.mjOBJ_GEOM and sensor.refid[0] == geom.id
        assert sensor.cutoff[0] == config.no_fly_cutoff
    rest = scene.mover_centers(0.0)
    for i, mover in enumerate(scene.moving_spheres):
        body = model.body(f"{constants.MOVER_PREFIX}{i}")
        geom = model.geom(f"{constants.MOVER_PREFIX}{i}")
        assert body.mocapid[0] == i and geom.bodyid[0] == body.id
        np.testing.assert_allclose(body.pos, rest[i])
        assert geom.size[0] == pytest.approx(mover.radius)
        assert geom.contype[0] == mover_bit and geom.conaffinity[0] == 0
        sensor = f"{constants.MOVER_CONTACT_PREFIX}{i}"
        assert_contact_sensor(sensor, mujoco.mjtObj.mjOBJ_BODY, body.id)
    uav_geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == uav]
    collision = [g for g in uav_geoms if model.geom_contype[g] or model.geom_conaffinity[g]]
    assert collision
    for g in collision:
        assert model.geom_contype[g] == static
        assert model.geom_conaffinity[g] == static | mover_bit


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


def test_world_config_rejects_bad_values() -> None:
    with pytest.raises(ConfigError, match="timestep"):
        WorldConfig(timestep=0.01)
    with pytest.raises(ConfigError, match="no_fly_cutoff"):
        WorldConfig(no_fly_cutoff=0.0)
    with pytest.raises(ConfigError, match="render_width"):
        WorldConfig(render_width=0)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("chase_offset", (0.0, 0.0, 3.0)),  # straight above: no heading to look along
        ("chase_offset", (0.0, 0.0, -1.0)),
        ("chase_offset", (math.inf, 0.0, 1.0)),
        ("ground_tile", math.inf),
        ("ground_margin", math.inf),
        ("near_clip", math.inf),
        ("no_fly_cutoff", math.nan),
        ("max_render_size", 0),
        ("ground_grid", 0),
        ("ground_grid", 2.5),
        ("ground_grid", True),
    ],
)
def test_world_config_rejects_values_that_would_build_a_broken_world(
    field: str, value: object
) -> None:
    with pytest.raises(ConfigError, match=field):
        WorldConfig(**{field: value})


def test_the_chase_camera_has_a_unit_quaternion_for_any_accepted_offset() -> None:
    for offset in ((-2.0, 0.0, 0.9), (0.0, 1e-3, 5.0), (3.0, -4.0, -1.0)):
        model = build_world(open_scene(), WorldConfig(chase_offset=offset)).model
        camera = model.camera(constants.CHASE_CAMERA)
        assert np.linalg.norm(camera.quat) == pytest.approx(1.0)
        np.testing.assert_allclose(camera.pos, offset)


def test_timestep_comes_from_the_config() -> None:
    spec = build_spec(open_scene(), WorldConfig(timestep=0.002))
    assert spec.compile().opt.timestep == pytest.approx(0.002)


def test_the_hfield_surface_is_the_projects_terrain_to_1e_6_m() -> None:
    """10,000 rays straight down onto the hfield land where the geometry says the ground is."""
    from apfsa_mj.sim.world import build_world
    from tests.terrain import ridge_scene

    scene = ridge_scene()
    terrain = scene.terrain
    assert terrain is not None
    world = build_world(scene, WorldConfig(obstacle_pool=False))
    model = world.model
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    hfield = model.geom(constants.TERRAIN_GEOM).id
    groups = np.array([1, 0, 0, 0, 0, 0], dtype=np.uint8)  # group 0: the terrain (no trees here)
    hit = np.zeros(1, dtype=np.int32)
    rng = np.random.default_rng(0)
    x = rng.uniform(terrain.origin[0], terrain.x_max, 10_000)
    y = rng.uniform(terrain.origin[1], terrain.y_max, 10_000)
    ours = terrain.height(x, y)
    down = np.array([0.0, 0.0, -1.0])
    for xi, yi, zi in zip(x.tolist(), y.tolist(), ours.tolist(), strict=True):
        dist = mujoco.mj_ray(model, data, np.array([xi, yi, 100.0]), down, groups, 1, -1, hit)
        assert hit[0] == hfield
        assert abs((100.0 - dist) - zi) < 1e-6


def test_the_ground_is_drawn_in_a_bounded_grid_that_does_not_change_its_pixels() -> None:
    """A 200 m scene keeps its 5 m cells; a 2 km area gets wider ones; the image stays."""
    from apfsa_mj.sim.rendering import render_still

    def cell(scene_name: str, config: WorldConfig) -> float:
        model = build_world(get_scene(scene_name), config).model
        return float(model.geom(constants.GROUND_GEOM).size[2])

    config = WorldConfig()
    assert cell("demo", config) == config.ground_tile  # 120 m half-width / 24 = 5 m
    area = get_scene("area:0")
    half = 0.5 * float(max(area.size[0], area.size[1])) + config.ground_margin
    assert cell("area:0", config) == pytest.approx(half / config.ground_grid)
    fine = render_still(get_scene("demo"), width=160, height=120)
    coarse = render_still(get_scene("demo"), width=160, height=120,
                          config=WorldConfig(ground_grid=1))  # one 120 m cell
    diff = np.abs(fine.astype(int) - coarse.astype(int))
    assert diff.max() <= 1 and np.count_nonzero(diff) <= 0.001 * diff.size  # rounding only
