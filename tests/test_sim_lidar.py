"""The simulated lidar (``apfsa_mj.sim.lidar``): MuJoCo's ray casting against exact geometry."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from apfsa_mj.exceptions import ConfigError
from apfsa_mj.geometry import cylinder_distance, sphere_distance
from apfsa_mj.scenarios.forest import ForestConfig, make_forest
from apfsa_mj.scene import Cylinder, Scene, Sphere
from apfsa_mj.sim.lidar import Lidar, LidarConfig
from apfsa_mj.sim.simulation import Simulation
from apfsa_mj.sim.world import WorldConfig
from tests.flight import open_scene


def full_world(scene: Scene) -> Simulation:
    """One geom per obstacle, so that the beams' geom names are the obstacles'."""
    return Simulation.from_scene(scene, WorldConfig(obstacle_pool=False))


TREE = Cylinder(center=(10.0, 0.0), radius=1.5, height=12.0)
LEVEL = LidarConfig(azimuths=8, elevations_deg=(0.0,), max_range_m=30.0)


def test_beam_layout_is_elevation_major_with_the_first_straight_ahead() -> None:
    cfg = LidarConfig(azimuths=4, elevations_deg=(-30.0, 0.0), max_range_m=10.0)
    dirs = cfg.directions()
    assert dirs.shape == (8, 3) == (cfg.beams, 3)
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0)
    np.testing.assert_allclose(dirs[4], [1.0, 0.0, 0.0], atol=1e-12)  # layer 1, azimuth 0
    np.testing.assert_allclose(dirs[5], [0.0, 1.0, 0.0], atol=1e-12)  # quarter turn left
    assert dirs[0, 2] == pytest.approx(-0.5)  # 30 degrees down


@pytest.mark.parametrize("x", [0.0, 3.0, 6.5])
def test_range_to_a_tree_agrees_with_the_exact_geometry(x: float) -> None:
    sim = full_world(open_scene(start=(x, 0.0, 5.0), cylinders=[TREE]))
    lidar = Lidar(sim, LEVEL)
    ranges = lidar.read()
    exact = float(cylinder_distance(
        np.array([[x, 0.0, 5.0]]), np.array([TREE.center]), np.array([TREE.radius]),
        np.array([TREE.height]),
    )[0, 0])
    assert ranges[0] == pytest.approx(exact, abs=1e-6)
    assert lidar.geom_names()[0] == "tree_0"
    assert ranges[4] == 30.0  # straight back: nothing within range
    assert lidar.hit_geoms()[4] == -1


def test_downward_beam_sees_the_ground_and_range_caps_far_hits() -> None:
    sim = full_world(open_scene(start=(0.0, 0.0, 5.0)))
    down = LidarConfig(azimuths=1, elevations_deg=(-30.0,), max_range_m=30.0)
    assert Lidar(sim, down).read()[0] == pytest.approx(5.0 / math.sin(math.radians(30.0)), abs=1e-6)
    short = LidarConfig(azimuths=1, elevations_deg=(-30.0,), max_range_m=4.0)
    assert Lidar(sim, short).read()[0] == 4.0


def test_the_uav_does_not_see_itself() -> None:
    sim = full_world(open_scene(start=(0.0, 0.0, 5.0)))
    ranges = Lidar(sim, LidarConfig(azimuths=16, elevations_deg=(0.0, 45.0))).read()
    assert np.all(ranges == 20.0)


def test_heading_frame_turns_with_yaw_and_world_frame_does_not() -> None:
    scene = open_scene(start=(0.0, 0.0, 5.0), cylinders=[TREE])
    sim = full_world(scene)
    sim.reset(scene.start, yaw=math.pi / 2)  # facing +y: the tree is on the right
    heading = Lidar(sim, LEVEL).read()
    world = Lidar(sim, LidarConfig(azimuths=8, elevations_deg=(0.0,), max_range_m=30.0,
                                   frame="world")).read()
    exact = 10.0 - TREE.radius
    assert world[0] == pytest.approx(exact, abs=1e-6)
    assert heading[6] == pytest.approx(exact, abs=1e-6)  # three quarters left = right
    assert heading[0] == 30.0


def test_body_frame_tilts_with_the_attitude() -> None:
    scene = open_scene(start=(0.0, 0.0, 5.0))
    sim = full_world(scene)
    lidar = Lidar(sim, LidarConfig(azimuths=1, elevations_deg=(0.0,), frame="body"))
    pitch = math.radians(30.0)  # nose down: body x points 30 degrees below the horizon
    q = [math.cos(pitch / 2), 0.0, math.sin(pitch / 2), 0.0]
    assert lidar.read(scene.start, q)[0] == pytest.approx(5.0 / math.sin(pitch), abs=1e-6)
    heading = Lidar(sim, LidarConfig(azimuths=1, elevations_deg=(0.0,)))
    assert heading.read(scene.start, q)[0] == 20.0  # gimballed: stays level


def test_no_fly_spheres_are_seen_only_on_request() -> None:
    sphere = Sphere(center=(8.0, 0.0, 5.0), radius=2.0)
    scene = open_scene(start=(0.0, 0.0, 5.0), spheres=[sphere])
    sim = full_world(scene)
    assert Lidar(sim, LEVEL).read()[0] == 30.0
    seen = Lidar(sim, LidarConfig(azimuths=8, elevations_deg=(0.0,), max_range_m=30.0,
                                  see_no_fly=True)).read()[0]
    exact = float(sphere_distance(
        np.array([scene.start]), np.array([sphere.center]), np.array([sphere.radius])
    )[0, 0])
    assert seen == pytest.approx(exact, abs=1e-6)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"azimuths": 0}, "azimuths"),
        ({"elevations_deg": ()}, "at least one layer"),
        ({"elevations_deg": (90.0,)}, "elevations_deg"),
        ({"max_range_m": 0.0}, "max_range_m"),
        ({"frame": "camera"}, "frame"),
    ],
)
def test_bad_settings_are_rejected(changes: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        LidarConfig(**changes)  # type: ignore[arg-type]


def test_a_culled_world_reads_as_the_full_one_if_it_holds_the_range_else_refuses() -> None:
    scene = make_forest(1, ForestConfig(size=(120.0, 120.0, 20.0), goal=(110.0, 110.0, 6.0),
                                        trees=150, no_fly=4))  # fmt: skip
    cfg = LidarConfig(azimuths=24, elevations_deg=(-20.0, 0.0, 15.0), max_range_m=25.0,
                      see_no_fly=True)  # fmt: skip
    with pytest.raises(ConfigError, match=r"lidar\.max_range_m: 25 m reaches beyond"):
        Lidar(Simulation.from_scene(scene), cfg)  # the default pool holds 0.5 m around the UAV
    culled = Simulation.from_scene(scene, WorldConfig(sensed_range=25.0))
    assert culled.pool is not None
    full = full_world(scene)
    rng = np.random.default_rng(2)
    readings = []
    for sim in (culled, full):
        lidar = Lidar(sim, cfg)
        rows = []
        for x, y, z in zip(rng.uniform(5, 115, 20), rng.uniform(5, 115, 20),
                           rng.uniform(2, 15, 20), strict=True):  # fmt: skip
            sim.reset(position=(float(x), float(y), float(z)))
            rows.append(lidar.read())
        readings.append(np.array(rows))
        rng = np.random.default_rng(2)  # the same positions for both worlds
    assert (readings[0] < cfg.max_range_m).any()  # the beams hit something
    np.testing.assert_allclose(readings[0], readings[1], atol=1e-9)


def test_the_sight_world_sees_the_movers_and_the_terrain_where_the_stepped_world_has_them(
) -> None:
    """In a culled world for the lidar's range the rays are cast in the sight world:
    with two moving spheres crossing the beams over a ridge of terrain (and trees on
    it), every reading along a run equals the full world's, where everything is in the
    stepped model, and the beams see the movers, the terrain and the trees."""
    from apfsa_mj.scene import MovingSphere, SinusoidMotion
    from tests.terrain import ridge_scene

    movers = tuple(
        MovingSphere(center=(15.0, 20.0 + dy, 6.0), radius=1.2,
                     motion=SinusoidMotion(direction=(0.0, 1.0, 0.0), amplitude=4.0,
                                           omega=2.0))
        for dy in (-3.0, 3.0)
    )
    trees = (Cylinder(center=(10.0, 26.0), radius=0.8, height=14.0),
             Cylinder(center=(40.0, 14.0), radius=1.0, height=20.0))  # fmt: skip
    scene = ridge_scene(start=[5.0, 20.0, 6.0])
    scene = dataclasses.replace(scene, moving_spheres=movers, cylinders=trees)
    cfg = LidarConfig(azimuths=36, elevations_deg=(-30.0, 0.0, 10.0), max_range_m=30.0)
    culled = Simulation.from_scene(scene, WorldConfig(sensed_range=30.0))
    full = full_world(scene)
    assert culled.pool is not None and culled.pool.sight_model is not None
    lidars = [Lidar(culled, cfg), Lidar(full, cfg)]
    assert lidars[0].ray_model is culled.pool.sight_model and lidars[1].ray_model is full.model
    seen: set[str] = set()
    for sim in (culled, full):
        sim.reset()
        sim.set_motors(np.full(4, sim.vehicle.hover_thrust))
    for _ in range(60):
        readings = []
        for sim, lidar in zip((culled, full), lidars, strict=True):
            sim.step(4)
            readings.append(lidar.read())
        np.testing.assert_allclose(readings[0], readings[1], atol=1e-9)
        seen |= {name.split("_")[0] for name in lidars[1].geom_names() if name}
    assert {"mover", "terrain", "tree"} <= seen


def compiled_and_numpy(
    sim: Simulation, cfg: LidarConfig, monkeypatch: pytest.MonkeyPatch
) -> tuple[Lidar, Lidar]:
    """A lidar of ``sim`` with the compiled forms, and one with the numpy forms."""
    compiled = Lidar(sim, cfg)
    with monkeypatch.context() as patch:
        patch.setenv("APFSA_MJ_JIT", "0")
        return compiled, Lidar(sim, cfg)


def test_compiled_lidar_kernels_are_the_numpy_forms_bit_for_bit(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The compiled beam turn and hit-to-range kernels against the numpy forms (which run
    without numba or with ``APFSA_MJ_JIT=0``): the same readings and directions, to the
    bit, in a forest at random positions and headings; and each kernel, run as plain
    Python, against its numpy twin on edge values (no hit, hits beyond the range)."""
    from apfsa_mj.sim import lidar as lidar_module

    kernels = lidar_module.lidar_kernels()
    if kernels is None:
        pytest.skip("numba not available (or APFSA_MJ_JIT=0)")
    scene = make_forest(3, ForestConfig(trees=40))
    sim = full_world(scene)
    cfg = LidarConfig(azimuths=24, elevations_deg=(-20.0, 0.0, 15.0), max_range_m=18.0)
    compiled, reference = compiled_and_numpy(sim, cfg, monkeypatch)
    assert compiled._turn is not None and reference._turn is None
    rng = np.random.default_rng(0)
    readings = []
    for _ in range(50):
        position = [*rng.uniform(20.0, 180.0, 2), rng.uniform(1.0, 12.0)]
        yaw = rng.uniform(-math.pi, math.pi)
        quaternion = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
        a = compiled.read(position, quaternion)
        directions = compiled.world_directions(quaternion)
        b = reference.read(position, quaternion)
        readings.append(a)
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(directions, reference.world_directions(quaternion))
    seen = np.concatenate(readings)  # hits and misses both compared
    assert np.sum(seen < cfg.max_range_m) > 50 and np.any(seen == cfg.max_range_m)
    dist = np.array([-1.0, 0.0, 3.5, 18.0, 18.5, np.nan, 7.0])
    geom = np.array([-1, 4, 4, 7, 7, 2, -1], dtype=np.int32)
    for ranges in (kernels[1], lidar_module.ranges_of_hits):
        out = np.empty(len(dist))
        ranges(dist, geom, 18.0, out)
        expected = np.minimum(dist, 18.0)
        expected[geom < 0] = 18.0
        np.testing.assert_array_equal(out, expected)
    x, y = rng.normal(size=9), rng.normal(size=9)
    c, s = math.cos(0.7), math.sin(0.7)
    for turn in (kernels[0], lidar_module.turn_by_heading):
        dirs = np.full((9, 3), 5.0)
        turn(x, y, c, s, dirs)
        np.testing.assert_array_equal(dirs[:, 0], x * c - y * s)
        np.testing.assert_array_equal(dirs[:, 1], x * s + y * c)
        assert np.all(dirs[:, 2] == 5.0)


@pytest.mark.parametrize("frame", ["heading", "body", "world"])
def test_the_one_call_compiled_reading_is_the_numpy_reading_bit_for_bit(
    frame: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The compiled reading (the turn, MuJoCo's ``mj_multiRay`` called from numba and the
    ranges, in one call) against the numpy forms with the bindings' ``mj_multiRay``:
    the same readings and hit geoms, to the bit, in a culled forest and with the
    no-fly spheres seen, in each frame, into a new array, a float64 ``out`` and a
    float32 ``out`` (an observation's slice); and the reading falls back to the numpy
    forms where MuJoCo's library may not be called from compiled code."""
    from apfsa_mj.sim import lidar as lidar_module
    from apfsa_mj.sim import native

    if lidar_module.cast_kernel() is None:
        pytest.skip("numba not available (or APFSA_MJ_JIT=0)")
    scene = make_forest(4, ForestConfig(trees=60))
    scene = dataclasses.replace(scene, spheres=(Sphere(center=(100.0, 100.0, 6.0), radius=5.0),))
    sim = Simulation.from_scene(scene, WorldConfig(sensed_range=18.0))
    cfg = LidarConfig(azimuths=20, elevations_deg=(-25.0, 0.0, 10.0), max_range_m=18.0,
                      frame=frame, see_no_fly=True)
    compiled, reference = compiled_and_numpy(sim, cfg, monkeypatch)
    assert compiled._cast is not None and reference._cast is None
    rng = np.random.default_rng(1)
    hits = 0
    into64, into32 = np.full(cfg.beams, -1.0), np.zeros(2 * cfg.beams, dtype=np.float32)
    for _ in range(40):
        position = (*rng.uniform(60.0, 140.0, 2), rng.uniform(1.0, 12.0))
        sim.reset(position=tuple(float(v) for v in position))
        q = rng.normal(size=4) * (0.1, 0.05, 0.05, 1.0) + (1.0, 0.0, 0.0, 0.0)
        quaternion = (q / np.linalg.norm(q)).tolist()
        expected = reference.read(position, quaternion)
        geoms = reference.hit_geoms()
        np.testing.assert_array_equal(compiled.read(position, quaternion), expected)
        np.testing.assert_array_equal(compiled.hit_geoms(), geoms)
        assert compiled.read(position, quaternion, out=into64) is into64
        np.testing.assert_array_equal(into64, expected)
        compiled.read(position, quaternion, out=into32[cfg.beams:])
        np.testing.assert_array_equal(into32[cfg.beams:], expected.astype(np.float32))
        assert not into32[:cfg.beams].any()  # only the slice given was written
        for bad in (into32, into64[:-1], np.zeros(cfg.beams, dtype=int), list(into64)):
            with pytest.raises(ValueError, match="out: expected"):  # never written past
                compiled.read(position, quaternion, out=bad)  # type: ignore[arg-type]
        hits += int(np.sum(expected < cfg.max_range_m))
    assert hits > 100
    monkeypatch.setattr(native, "_mapped_mujoco_libraries", lambda: {"/a/libmujoco.so", "/b/x"})
    native.forget()
    try:
        assert lidar_module.cast_kernel() is None
        fallback = Lidar(sim, cfg)
        assert fallback._cast is None
        np.testing.assert_array_equal(fallback.read(position, quaternion),
                                      reference.read(position, quaternion))
    finally:
        monkeypatch.undo()
        native.forget()
