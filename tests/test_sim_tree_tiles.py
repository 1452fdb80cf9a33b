"""The forest in tiles for the frames of a culled world (``apfsa_mj.sim.tree_tiles``)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from apfsa_mj import constants
from apfsa_mj.scene import Scene
from apfsa_mj.sim.rendering import VideoConfig, flight_frames
from apfsa_mj.sim.simulation import Simulation
from apfsa_mj.sim.tree_tiles import (
    BYTES_PER_MESH_VERTEX,
    SHAPES,
    TreeTiles,
    tile_levels,
    tiled_render_model,
    tiles_near,
    tree_tiles,
)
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


SIDES = {"box": 4, "prism": 8, "fine_prism": 16}  # each shape's sides, as documented


def test_the_render_model_is_the_flight_s_model_with_the_tiles_as_meshes(wide: Scene) -> None:
    world = build_world(wide)
    meshes_before = len(world.spec.meshes)
    tiled = tiled_render_model(world.spec, wide, 100.0)
    assert tiled is not None
    model, tiles = tiled
    assert len(world.spec.meshes) == meshes_before  # the flight's spec is left as it is
    flown = world.model
    assert (model.nq, model.nmocap, model.ngeom, model.ncam) == (
        flown.nq, flown.nmocap, flown.ngeom, flown.ncam)
    np.testing.assert_array_equal(model.geom_type, flown.geom_type)
    np.testing.assert_array_equal(model.geom_size, flown.geom_size)
    np.testing.assert_array_equal(model.cam_pos, flown.cam_pos)
    assert model.nmesh == flown.nmesh + tiles.mesh_ids.size
    assert tiles.mesh_ids.shape[1] == len(SHAPES) == 3
    _, members = tree_tiles(wide, 100.0)
    r, h, c = wide.cylinder_radii, wide.cylinder_heights, wide.cylinder_centers
    for k, trees in enumerate(members):
        for level, shape in enumerate(SHAPES):
            mesh = int(tiles.mesh_ids[k, level])
            first, count = int(model.mesh_vertadr[mesh]), int(model.mesh_vertnum[mesh])
            local = model.mesh_vert[first:first + count].astype(float)
            placed = (local @ tiles.rotations[k, level].reshape(3, 3).T
                      + tiles.positions[k, level])
            # The mesh, put where the geom draws it, is its trees (float32 vertices):
            # every vertex on its tree's square (box) or circle (prism), at the ground
            # or at the tree's top.
            per_tree = placed.reshape(len(trees), -1, 3)
            sides = SIDES[shape]
            assert per_tree.shape[1] == (8 if shape == "box" else 2 * sides)
            # Its faces: a box's five, a prism's sides and top; none on the ground,
            # where no camera sees it (every face has a corner at its tree's top).
            faces = model.mesh_face[int(model.mesh_faceadr[mesh]):][
                :int(model.mesh_facenum[mesh])]
            assert len(faces) == (10 if shape == "box" else 3 * sides - 2) * len(trees)
            assert (placed[faces][:, :, 2].max(axis=1) > 0.5 * h[trees].min()).all()
            offset = per_tree[:, :, :2] - c[trees][:, None, :]
            extent = (np.abs(offset).max(axis=2) if shape == "box"
                      else np.linalg.norm(offset, axis=2))
            if shape != "box":  # its corners evenly around the circle: its sides
                turn = np.arctan2(offset[:, :sides, 1], offset[:, :sides, 0])
                np.testing.assert_allclose(np.diff(np.unwrap(turn, axis=1), axis=1),
                                           2.0 * np.pi / sides, atol=1e-3)
            np.testing.assert_allclose(extent, np.repeat(r[trees][:, None], extent.shape[1], 1),
                                       atol=1e-3)
            heights = np.unique(np.round(per_tree[:, :, 2], 3), axis=1)
            assert heights.shape[1] == 2 and np.allclose(heights[:, 0], 0.0, atol=1e-3)
            np.testing.assert_allclose(heights[:, 1], h[trees], atol=1e-3)
            assert (np.linalg.norm(placed - tiles.centers[k], axis=1)
                    <= tiles.bounds[k] + 1e-3).all()
        assert tiles.widest[k] == r[trees].max()


def _drawn(scene: Scene, camera: str, config: VideoConfig, with_tiles: bool) -> tuple[
        list[DrawnGeom], np.ndarray, float, TreeTiles]:
    """What ``camera`` draws in the tiled render model (its tiles used or not), and the tiles."""
    tiled = tiled_render_model(build_world(scene).spec, scene, config.tile_m)
    assert tiled is not None
    model, tiles = tiled
    geoms, eye, pixels_per_m = drawn_obstacles(scene, model, camera, config,
                                               tiles if with_tiles else None)
    return geoms, eye, pixels_per_m, tiles


@pytest.mark.parametrize("camera", [constants.CHASE_CAMERA, constants.OVERVIEW_CAMERA])
def test_far_tiles_are_drawn_as_their_meshes_and_their_trees_not_again(
    wide: Scene, camera: str
) -> None:
    # 120 px high: a tree of 1 m radius is under 3 px beyond about 70 m (the chase's
    # 60 degrees), under 12 px beyond about 17 m, under 48 px beyond about 4 m.
    config = VideoConfig(width=160, height=120, fine_prism_below_px=48.0)
    mesh_type = int(mujoco.mjtGeom.mjGEOM_MESH)
    geoms, eye, pixels_per_m, tiles = _drawn(wide, camera, config, with_tiles=True)
    plain, _, _, _ = _drawn(wide, camera, config, with_tiles=False)
    levels = tile_levels(tiles, eye, pixels_per_m, config.tile_thresholds_px)
    whole = levels >= 0
    if camera == constants.CHASE_CAMERA:  # near trees one by one, the others in tiles
        assert set(levels.tolist()) == {-1, 0, 1, 2}
    else:
        assert whole.all()  # the whole area from high above
    drawn_tiles = [g for g in geoms if g[0] == mesh_type]
    assert drawn_tiles and len(geoms) < len(plain)  # fewer draw calls
    by_mesh = {int(m): (k, level) for (k, level), m in np.ndenumerate(tiles.mesh_ids)}
    for _, pos, _, dataid in drawn_tiles:
        k, level = by_mesh[dataid // 2]
        assert level == levels[k]  # the tile's shape from this eye
        np.testing.assert_allclose(pos, tiles.positions[k, level])
    # Each tree drawn on its own stands in a tile not drawn whole, and every tree of the
    # plain frame is in the tiled one, on its own or in its tile's mesh.
    centers = wide.cylinder_centers

    def tree_at(pos: np.ndarray) -> int:
        return int(np.argmin(np.linalg.norm(centers - pos[:2], axis=1)))
    singles = {tree_at(pos) for kind, pos, _, _ in geoms if kind != mesh_type}
    assert not any(whole[tiles.tile_of_tree[t]] for t in singles)
    meshed = {by_mesh[d // 2][0] for kind, _, _, d in geoms if kind == mesh_type}
    for _, pos, _, _ in plain:
        t = tree_at(pos)
        assert t in singles or tiles.tile_of_tree[t] in meshed


def test_a_tile_takes_the_coarsest_shape_its_widest_tree_fits() -> None:
    tiles = TreeTiles(
        mesh_ids=np.zeros((4, 3), dtype=np.int64), positions=np.zeros((4, 3, 3)),
        rotations=np.zeros((4, 3, 9)),
        centers=np.array([[10.0, 0.0, 0.0], [50.0, 0.0, 0.0], [200.0, 0.0, 0.0],
                          [1000.0, 0.0, 0.0]]),
        bounds=np.full(4, 5.0), widest=np.full(4, 0.5), tile_of_tree=np.zeros(0, dtype=np.int64),
    )
    # 1 m at 100 px per metre spans 100 px at 1 m: the widest tree spans 100 / d px at
    # the nearest points d = 5, 45, 195, 995 m: 20, 2.2, 0.51, 0.10 px.
    levels = tile_levels(tiles, np.zeros(3), 100.0, (1.0, 3.0))
    assert levels.tolist() == [-1, 1, 0, 0]
    assert tile_levels(tiles, np.zeros(3), 100.0, (0.0, 3.0)).tolist() == [-1, 1, 1, 1]
    assert tile_levels(tiles, np.zeros(3), 100.0, (1.0, 0.0)).tolist() == [-1, -1, 0, 0]
    # Three levels: under 1, 3 and 25 px.
    assert tile_levels(tiles, np.zeros(3), 100.0, (1.0, 3.0, 25.0)).tolist() == [2, 1, 0, 0]
    assert tile_levels(tiles, np.zeros(3), 100.0, (1.0, 3.0, 20.0)).tolist() == [-1, 1, 0, 0]
    tiles.mesh_ids[1, 1] = -1  # a shape not built: the next finer one that was
    assert tile_levels(tiles, np.zeros(3), 100.0, (1.0, 3.0, 25.0)).tolist() == [2, 2, 0, 0]


def test_the_tiles_are_built_within_their_memory_budget_and_where_wanted(wide: Scene) -> None:
    spec = build_world(wide).spec
    trees = len(wide.cylinders)
    boxes_only = trees * 8 * BYTES_PER_MESH_VERTEX  # room for the boxes, not the prisms
    tiled = tiled_render_model(spec, wide, 100.0, budget_bytes=boxes_only)
    assert tiled is not None
    model, tiles = tiled
    assert (tiles.mesh_ids[:, 0] >= 0).all() and (tiles.mesh_ids[:, 1] == -1).all()
    assert model.nmeshvert == 8 * trees
    eye = np.array([300.0, 300.0, 5.0])
    assert set(tile_levels(tiles, eye, 415.0, (3.0, 12.0, 24.0)).tolist()) <= {-1, 0}
    assert tiled_render_model(spec, wide, 100.0, budget_bytes=boxes_only - 1.0) is None
    coarse_two = trees * (8 + 16) * BYTES_PER_MESH_VERTEX  # not the prisms of 16 sides
    tiled = tiled_render_model(spec, wide, 100.0, budget_bytes=coarse_two)
    assert tiled is not None
    model, tiles = tiled
    assert (tiles.mesh_ids[:, :2] >= 0).all() and (tiles.mesh_ids[:, 2] == -1).all()
    assert model.nmeshvert == (8 + 16) * trees
    assert set(tile_levels(tiles, eye, 415.0, (3.0, 12.0, 24.0)).tolist()) <= {-1, 0, 1}
    _, members = tree_tiles(wide, 100.0)
    wanted = np.zeros(len(members), dtype=bool)
    wanted[[0, 3]] = True
    tiled = tiled_render_model(spec, wide, 100.0, wanted=wanted)
    assert tiled is not None
    model, tiles = tiled
    assert ((tiles.mesh_ids >= 0).all(axis=1) == wanted).all()
    assert model.nmeshvert == (8 + 16 + 32) * (len(members[0]) + len(members[3]))
    far_away = np.array([5000.0, 5000.0, 500.0])  # every tile would be boxes from here
    assert (tile_levels(tiles, far_away, 415.0, (3.0, 12.0)) >= 0).tolist() == wanted.tolist()


def test_the_tiles_near_points_are_those_with_a_tree_within_reach(wide: Scene) -> None:
    tile_of_tree, members = tree_tiles(wide, 100.0)
    points = np.array([[120.0, 80.0, 5.0], [480.0, 520.0, 5.0]])
    reach = np.array([60.0, 25.0])
    near = tiles_near(wide, 100.0, points, reach)
    gap = np.linalg.norm(wide.cylinder_centers[:, None, :] - points[None, :, :2], axis=2)
    expected = np.zeros(len(members), dtype=bool)
    expected[tile_of_tree[(gap <= reach).any(axis=1)]] = True
    assert near.tolist() == expected.tolist() and 0 < near.sum() < len(members)


def test_a_video_builds_the_tiles_its_cameras_can_reach_along_the_flight(wide: Scene) -> None:
    import apfsa_mj.sim.rendering as rendering

    built: list[np.ndarray | None] = []
    real = rendering.tiled_render_model

    def spy(spec: object, scene: Scene, tile_m: float, wanted: np.ndarray | None = None,
            budget_bytes: float | None = None) -> object:
        built.append(wanted)
        assert budget_bytes == config.tile_memory_mb * 1e6  # the video's budget
        return real(spec, scene, tile_m, wanted, budget_bytes)

    sim = Simulation.from_scene(wide)
    log = line_log(sim, (40.0, 40.0, 5.0), (1.0, 0.0, 0.0), rows=2)  # near a corner
    config = VideoConfig(width=160, height=120, fps=1, overview_span_m=100.0,
                         draw_distance_m=60.0)
    rendering.tiled_render_model = spy  # type: ignore[assignment]
    try:
        frames = list(flight_frames(sim.model, log, config, (), None, scene=wide,
                                    spec=sim.world.spec))
    finally:
        rendering.tiled_render_model = real
    assert len(frames) == 1 and len(built) == 1 and built[0] is not None
    wanted = built[0]
    assert 0 < wanted.sum() < len(wanted)  # the tiles around the corner, not the far ones
    _, members = tree_tiles(wide, 100.0)
    for k, trees in enumerate(members):
        if wanted[k]:
            continue  # an unbuilt tile: all its trees beyond every camera's reach
        assert (np.linalg.norm(wide.cylinder_centers[trees] - [40.0, 40.0], axis=1) > 70.0).all()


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


def test_video_config_rejects_a_bad_tile_memory() -> None:
    from apfsa_mj.exceptions import ConfigError

    for value in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ConfigError, match="tile_memory_mb"):
            VideoConfig(tile_memory_mb=value)


@pytest.mark.parametrize("value", [-1.0, 5.0, 20_000.0, float("nan"), float("inf")])
def test_video_config_rejects_a_bad_tile_size(value: float) -> None:
    from apfsa_mj.exceptions import ConfigError

    with pytest.raises(ConfigError, match="tile_m"):
        VideoConfig(tile_m=value)
