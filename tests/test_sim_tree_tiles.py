"""The forest in tiles for the frames of a culled world (``apfsa_mj.sim.tree_tiles``)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from apfsa_mj import constants
from apfsa_mj.scene import Scene
from apfsa_mj.sim.rendering import VideoConfig, flight_frames
from apfsa_mj.sim.simulation import Simulation
from apfsa_mj.sim.tree_tiles import TreeTiles, far_tiles, tiled_render_model, tree_tiles
from apfsa_mj.sim.world import build_world
from tests.flight import DrawnGeom, drawn_obstacles, line_log, wide_forest


@pytest.fixture(scope="module")
def wide() -> Scene:
    return wide_forest()


def test_every_tree_is_in_the_one_tile_whose_square_holds_it(wide: Scene) -> None:
    tile_of_tree, members = tree_tiles(wide, 100.0)
    assert sorted(np.concatenate(members).tolist()) == list(range(len(wide.cylinders)))
    for k, trees in enumerate(members):
        assert (tile_of_tree[trees] == k).all()
        squares = np.floor(wide.cylinder_centers[trees] / 100.0)
        assert (squares == squares[0]).all()  # one square per tile
    assert len(members) == len({tuple(s) for s in np.floor(wide.cylinder_centers / 100.0)})


def test_the_render_model_is_the_flight_s_model_with_the_tiles_as_meshes(wide: Scene) -> None:
    world = build_world(wide)
    meshes_before = len(world.spec.meshes)
    model, tiles = tiled_render_model(world.spec, wide, 100.0)
    assert len(world.spec.meshes) == meshes_before  # the flight's spec is left as it is
    flown = world.model
    assert (model.nq, model.nmocap, model.ngeom, model.ncam) == (
        flown.nq, flown.nmocap, flown.ngeom, flown.ncam)
    np.testing.assert_array_equal(model.geom_type, flown.geom_type)
    np.testing.assert_array_equal(model.geom_size, flown.geom_size)
    np.testing.assert_array_equal(model.cam_pos, flown.cam_pos)
    assert model.nmesh == flown.nmesh + len(tiles.mesh_ids)
    _, members = tree_tiles(wide, 100.0)
    r, h, c = wide.cylinder_radii, wide.cylinder_heights, wide.cylinder_centers
    for k, trees in enumerate(members):
        mesh = int(tiles.mesh_ids[k])
        first, count = int(model.mesh_vertadr[mesh]), int(model.mesh_vertnum[mesh])
        local = model.mesh_vert[first:first + count].astype(float)
        placed = local @ tiles.rotations[k].reshape(3, 3).T + tiles.positions[k]
        # The mesh, put where the geom draws it, spans its trees' boxes (float32 vertices).
        low = np.array([(c[trees, 0] - r[trees]).min(), (c[trees, 1] - r[trees]).min(), 0.0])
        high = np.array([(c[trees, 0] + r[trees]).max(), (c[trees, 1] + r[trees]).max(),
                         h[trees].max()])
        np.testing.assert_allclose(placed.min(axis=0), low, atol=1e-3)
        np.testing.assert_allclose(placed.max(axis=0), high, atol=1e-3)
        assert count == 8 * len(trees)
        assert tiles.widest[k] == r[trees].max()
        assert (np.linalg.norm(placed - tiles.centers[k], axis=1) <= tiles.bounds[k] + 1e-3).all()


def _drawn(scene: Scene, camera: str, config: VideoConfig, with_tiles: bool) -> tuple[
        list[DrawnGeom], np.ndarray, float, TreeTiles]:
    """What ``camera`` draws in the tiled render model (its tiles used or not), and the tiles."""
    model, tiles = tiled_render_model(build_world(scene).spec, scene, config.tile_m)
    geoms, eye, pixels_per_m = drawn_obstacles(scene, model, camera, config,
                                               tiles if with_tiles else None)
    return geoms, eye, pixels_per_m, tiles


@pytest.mark.parametrize("camera", [constants.CHASE_CAMERA, constants.OVERVIEW_CAMERA])
def test_far_tiles_are_drawn_as_their_meshes_and_their_trees_not_again(
    wide: Scene, camera: str
) -> None:
    # 120 px high: a tree of 1 m radius is under 3 px beyond about 70 m.
    config = VideoConfig(width=160, height=120)
    mesh_type = int(mujoco.mjtGeom.mjGEOM_MESH)
    geoms, eye, pixels_per_m, tiles = _drawn(wide, camera, config, with_tiles=True)
    plain, _, _, _ = _drawn(wide, camera, config, with_tiles=False)
    far = far_tiles(tiles, eye, pixels_per_m, config.box_below_px)
    if camera == constants.CHASE_CAMERA:
        assert far.any() and not far.all()  # near trees one by one, far tiles whole
    else:
        assert far.all()  # the whole area from high above
    drawn_tiles = [g for g in geoms if g[0] == mesh_type]
    assert drawn_tiles and len(geoms) < len(plain)  # fewer draw calls
    by_mesh = {int(m): k for k, m in enumerate(tiles.mesh_ids)}
    for _, pos, _, dataid in drawn_tiles:
        k = by_mesh[dataid // 2]
        assert far[k]
        np.testing.assert_allclose(pos, tiles.positions[k])
    # Each tree drawn on its own stands in a tile not drawn whole, and every tree of the
    # plain frame is in the tiled one, on its own or in its tile's mesh.
    centers = wide.cylinder_centers

    def tree_at(pos: np.ndarray) -> int:
        return int(np.argmin(np.linalg.norm(centers - pos[:2], axis=1)))
    singles = {tree_at(pos) for kind, pos, _, _ in geoms if kind != mesh_type}
    assert not any(far[tiles.tile_of_tree[t]] for t in singles)
    meshed = {by_mesh[d // 2] for kind, _, _, d in geoms if kind == mesh_type}
    for _, pos, _, _ in plain:
        t = tree_at(pos)
        assert t in singles or tiles.tile_of_tree[t] in meshed


def test_a_frame_with_tiles_looks_like_one_drawn_tree_by_tree(wide: Scene) -> None:
    sim = Simulation.from_scene(wide)
    log = line_log(sim, (300.0, 300.0, 5.0), (1.0, 1.0, 0.0), rows=2)
    config = VideoConfig(width=160, height=120, fps=1)
    plain = next(iter(flight_frames(sim.model, log, config, (), None, scene=wide)))
    tiled = next(iter(flight_frames(sim.model, log, config, (), None, scene=wide,
                                    spec=sim.world.spec)))
    diff = np.abs(plain.astype(float) - tiled.astype(float))
    assert 0.0 < diff.mean() < 1.5  # tiles drawn, and the frame hardly changed
    off = next(iter(flight_frames(sim.model, log, VideoConfig(width=160, height=120, fps=1,
                                                              tile_m=0.0),
                                  (), None, scene=wide, spec=sim.world.spec)))
    np.testing.assert_array_equal(off, plain)  # tile_m = 0: tree by tree


def test_an_environment_frame_with_tiles_is_drawn_from_the_simulation_s_state(
    wide: Scene,
) -> None:
    from apfsa_mj.sim.rendering import FrameRenderer

    sim = Simulation.from_scene(wide)
    sim.reset([300.0, 300.0, 5.0])
    config = VideoConfig(width=160, height=120)
    plain = FrameRenderer(sim.model, config, wide)
    tiled = FrameRenderer(sim.model, config, wide, spec=sim.world.spec)
    try:
        a, b = plain.render(sim.data), tiled.render(sim.data)
        diff = np.abs(a.astype(float) - b.astype(float))
        assert 0.0 < diff.mean() < 1.5
        sim.reset([310.0, 290.0, 6.0])  # moved: the tiled frame follows the data
        c = tiled.render(sim.data)
        assert np.abs(c.astype(float) - b.astype(float)).mean() > diff.mean()
    finally:
        plain.close()
        tiled.close()


@pytest.mark.parametrize("value", [-1.0, 5.0, 20_000.0, float("nan"), float("inf")])
def test_video_config_rejects_a_bad_tile_size(value: float) -> None:
    from apfsa_mj.exceptions import ConfigError

    with pytest.raises(ConfigError, match="tile_m"):
        VideoConfig(tile_m=value)
