"""Offscreen rendering (``apfsa_mj.sim.rendering``): stills (``apfsa-mj scene render``) and
the frames of a flight's video, with the planned and flown paths in the overview."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import mediapy
import numpy as np
import pytest

from apfsa_mj import constants
from apfsa_mj.cli import main
from apfsa_mj.exceptions import ConfigError
from apfsa_mj.scenarios import get_scene
from apfsa_mj.scene import Cylinder
from apfsa_mj.sim.rendering import VideoConfig, flight_frames, frame_indices, render_still
from apfsa_mj.sim.simulation import Simulation
from tests.flight import drawn_obstacles, line_log, open_scene, wide_forest


def render(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    status = main(["scene", "render", *args])
    out, err = capsys.readouterr()
    return status, out, err


def test_render_writes_an_overview_png_of_the_requested_size(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    png = tmp_path / "demo.png"
    status, out, err = render(
        ["demo", "--out", str(png), "--width", "200", "--height", "150"], capsys
    )
    assert status == 0, err
    assert "wrote" in out and err == ""
    image = mediapy.read_image(png)
    assert image.shape[:2] == (150, 200)
    rgb = image[..., :3].astype(float)
    # Sky on top (blue-ish), ground below (green dominant), and real structure.
    top = rgb[:10].mean(axis=(0, 1))
    middle = rgb[60:110, 60:140].mean(axis=(0, 1))
    assert top[2] > top[0]
    assert middle[1] > middle[0] and middle[1] > middle[2]
    assert rgb.std() > 10.0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo.png"]


def test_chase_camera_sees_the_uav_from_behind(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scene_file = tmp_path / "open.json"
    scene_file.write_text(json.dumps(open_scene().to_dict()))
    chase, overview = tmp_path / "chase.png", tmp_path / "overview.png"
    for camera, png in (("chase", chase), ("overview", overview)):
        status, _, err = render(
            [
                str(scene_file),
                "--out",
                str(png),
                "--camera",
                camera,
                "--width",
                "160",
                "--height",
                "120",
            ],
            capsys,
        )
        assert status == 0, err
    a = mediapy.read_image(chase)[..., :3].astype(float)
    b = mediapy.read_image(overview)[..., :3].astype(float)
    assert np.abs(a - b).mean() > 5.0
    # The UAV is dark against the ground at the centre of the chase view.
    centre = a[50:75, 65:95].min(axis=-1)
    assert centre.min() < 0.5 * a.mean()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["nosuch", "--out", "{dir}/x.png"], "neither a scene file nor a built-in"),
        (["demo", "--out", "{dir}/x.jpg"], "must be a .png file"),
        (["demo", "--out", "{dir}/missing/x.png"], "does not exist"),
        (["demo", "--out", "{dir}/x.png", "--camera", "top"], "invalid choice"),
        (["demo", "--out", "{dir}/x.png", "--width", "0"], "must be >= 1"),
        (["demo", "--out", "{dir}/x.png", "--height", "100000"], "must be in [1, 8192]"),
        (["{dir}/bad.json", "--out", "{dir}/x.png"], "bounds"),
    ],
)
def test_bad_input_exits_2_with_one_line_and_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], message: str
) -> None:
    (tmp_path / "bad.json").write_text('{"bounds": 1}')
    status, out, err = render([a.format(dir=tmp_path) for a in args], capsys)
    assert status == 2
    assert out == ""
    assert err.count("\n") == 1 and message in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.json"]


def sky_and_ground(image: np.ndarray) -> None:
    """Assert that ``image`` shows the arena: structure, sky on top, green ground below."""
    rgb = image[..., :3].astype(float)
    assert rgb.std() > 10.0  # not a uniform (e.g. all-black) frame
    top = rgb[: len(rgb) // 12].mean(axis=(0, 1))
    bottom = rgb[-len(rgb) // 6 :].mean(axis=(0, 1))
    assert top[2] > top[0] and top[2] > 150  # a light blue sky
    assert bottom[1] > bottom[0] and bottom[1] > bottom[2]  # green ground


def test_render_still_returns_rgb_of_the_scene() -> None:
    image = render_still(get_scene("forest:0"), "overview", width=96, height=64)
    assert image.shape == (64, 96, 3) and image.dtype == np.uint8
    sky_and_ground(image)
    # Another camera, another picture.
    chase = render_still(get_scene("forest:0"), "chase", width=96, height=64)
    sky_and_ground(chase)
    assert np.abs(chase.astype(float) - image).mean() > 5.0


# --- the frames of a flight's video --------------------------------------------------------

TILE = (120, 160)  # (height, width) of one camera view


def is_blue(rgb: np.ndarray) -> np.ndarray:
    """Pixels of the flown path and the UAV marker (RGB 0.1, 0.45, 1.0)."""
    r, g, b = (rgb[..., i].astype(int) for i in range(3))
    return (b > 180) & (r < 90) & (g > 60) & (g < 170)


def is_yellow(rgb: np.ndarray) -> np.ndarray:
    """Pixels of the planned path (RGB 1.0, 0.8, 0.0)."""
    r, g, b = (rgb[..., i].astype(int) for i in range(3))
    return (r > 180) & (g > 130) & (b < 90)


@pytest.fixture(scope="module")
def replay() -> tuple[Simulation, object, np.ndarray]:
    """A 3 s level flight along x (no movers), and a planned dog-leg beside it."""
    scene = open_scene(
        start=(-20.0, 0.0, 5.0), cylinders=(Cylinder(center=(0.0, 8.0), radius=1.0, height=10.0),)
    )
    sim = Simulation.from_scene(scene)
    log = line_log(sim, scene.start, (10.0, 0.0, 0.0), rows=301)
    planned = np.array([[-20.0, 0.0, 5.0], [0.0, -6.0, 5.0], [20.0, 0.0, 5.0]])
    return sim, log, planned


def test_a_frame_per_sample_of_the_log_tiled_chase_then_overview(
    replay: tuple[Simulation, object, np.ndarray],
) -> None:
    sim, log, planned = replay
    config = VideoConfig(width=TILE[1], height=TILE[0], fps=2)
    frames = list(flight_frames(sim.model, log, config, sim.mover_mocap_ids, planned))
    assert config.cameras == (constants.CHASE_CAMERA, constants.OVERVIEW_CAMERA)
    assert len(frames) == len(frame_indices(log.t, 2)) == 7  # 0, 0.5, ..., 3 s
    for frame in frames:
        assert frame.shape == (*config.frame_size, 3) == (120, 320, 3)
        assert frame.dtype == np.uint8
        sky_and_ground(frame[:, : TILE[1]])
        sky_and_ground(frame[:, TILE[1] :])
    # The chase camera flies with the UAV over the ground: its view moves on; the
    # overview camera stands still, and only what is drawn into it changes.
    first, last = frames[0].astype(float), frames[-1].astype(float)
    assert np.abs(first[:, : TILE[1]] - last[:, : TILE[1]]).mean() > 1.0


def test_the_planned_and_flown_paths_are_drawn_in_the_overview_only(
    replay: tuple[Simulation, object, np.ndarray],
) -> None:
    sim, log, planned = replay
    config = VideoConfig(width=TILE[1], height=TILE[0], fps=1)
    with_plan = list(flight_frames(sim.model, log, config, sim.mover_mocap_ids, planned))[-1]
    no_plan = list(flight_frames(sim.model, log, config, sim.mover_mocap_ids, None))[-1]
    chase, overview = with_plan[:, : TILE[1]], with_plan[:, TILE[1] :]
    # Planned path: yellow in the overview, nowhere in the chase view, gone without a plan.
    assert is_yellow(overview).sum() > 30
    assert is_yellow(chase).sum() == 0
    assert is_yellow(no_plan[:, TILE[1] :]).sum() == 0
    changed = np.any(with_plan != no_plan, axis=-1)
    assert not changed[:, : TILE[1]].any()  # the chase tile is the same pixel for pixel
    assert is_yellow(with_plan)[changed].mean() > 0.5  # what the plan added is yellow
    # Flown path and UAV marker: blue in the overview, nowhere in the chase view.
    assert is_blue(overview).sum() > 30
    assert is_blue(chase).sum() == 0


def test_frames_are_rendered_lazily_and_the_renderer_is_released(
    replay: tuple[Simulation, object, np.ndarray],
) -> None:
    sim, log, planned = replay
    frames = flight_frames(
        sim.model, log, VideoConfig(width=64, height=48, layout="overview", fps=4), (), planned
    )
    first = next(frames)
    assert first.shape == (48, 64, 3)
    frames.close()  # releases the renderer
    with pytest.raises(StopIteration):
        next(frames)


def test_the_scene_s_trees_are_in_the_overview() -> None:
    """A grove in the middle of an empty box adds a brown patch to the centre of the view."""
    grove = [Cylinder((x, y), 2.5, 18.0) for x in (-10.0, 0.0, 10.0) for y in (-10.0, 0.0, 10.0)]
    empty = render_still(open_scene(start=(-40.0, -40.0, 5.0)), width=96, height=64)
    trees = render_still(
        open_scene(start=(-40.0, -40.0, 5.0), cylinders=grove), width=96, height=64
    )
    changed = np.abs(trees.astype(float) - empty.astype(float)).max(axis=-1) > 30.0
    assert changed.sum() > 60  # a visible patch ...
    rows, cols = np.nonzero(changed)
    assert 38 < cols.mean() < 58 and 16 < rows.mean() < 48  # ... around the centre ...
    red, green, blue = trees[changed].astype(float).mean(axis=0)
    assert red > green > blue  # ... of tree bark, not of grass


def test_the_chase_camera_shows_another_view_than_the_overview() -> None:
    scene = open_scene()
    overview = render_still(scene, constants.OVERVIEW_CAMERA, width=80, height=60)
    chase = render_still(scene, constants.CHASE_CAMERA, width=80, height=60)
    assert np.abs(chase.astype(float) - overview.astype(float)).mean() > 5.0
    # The UAV is dark against the ground at the centre of the chase view.
    centre = chase[25:38, 32:48].astype(float).min(axis=-1)
    assert centre.min() < 0.5 * chase.astype(float).mean()


@pytest.mark.parametrize(
    ("camera", "width", "height", "message"),
    [
        ("top", 64, 48, "must be one of overview, chase"),
        ("overview", 0, 48, r"must be in \[1, 8192\]"),
        ("overview", 64, 9000, r"must be in \[1, 8192\]"),
    ],
)
def test_an_unknown_camera_or_size_is_a_config_error(
    camera: str, width: int, height: int, message: str
) -> None:
    with pytest.raises(ConfigError, match=message):
        render_still(open_scene(), camera, width=width, height=height)


def test_an_image_larger_than_the_default_buffer_is_rendered() -> None:
    image = render_still(open_scene(), width=700, height=500)
    assert image.shape == (500, 700, 3)
    assert image.astype(float).std() > 10.0


def test_the_culled_world_renders_what_the_full_world_renders() -> None:
    """Its slots are hidden and the trees and no-fly zones in view are drawn instead."""
    from apfsa_mj.sim.world import WorldConfig

    scene = get_scene("demo")
    for camera in (constants.OVERVIEW_CAMERA, constants.CHASE_CAMERA):
        culled = render_still(scene, camera, width=120, height=90)
        full = render_still(scene, camera, width=120, height=90,
                            config=WorldConfig(obstacle_pool=False))
        assert np.abs(culled.astype(float) - full.astype(float)).mean() < 0.5


def test_only_what_a_camera_sees_is_drawn() -> None:
    from apfsa_mj.sim.rendering import visible

    centers = np.array([[0.0, 0.0, -10.0], [0.0, 0.0, 10.0], [30.0, 0.0, -10.0],
                        [0.0, 0.0, -500.0], [2.5, 0.0, -3.0]])
    seen = visible(centers, np.full(5, 1.0), np.zeros(3), np.eye(3), np.radians(60.0), 1.0, 100.0)
    # In front, behind, far to the side, beyond the far distance, at the edge of the view.
    assert seen.tolist() == [True, False, False, False, True]


def test_a_wide_area_s_overview_follows_the_uav_and_draws_a_bounded_number_of_trees() -> None:
    import mujoco

    from apfsa_mj.scenarios.forest import ForestConfig, make_forest
    from apfsa_mj.sim.rendering import draw_obstacles
    from apfsa_mj.sim.world import build_world, overview_pose

    scene = make_forest(2, ForestConfig(size=(1500.0, 1500.0, 20.0), goal=(1490.0, 1490.0, 6.0),
                                        trees=4000, no_fly=0))
    sim = Simulation.from_scene(scene)
    log = line_log(sim, (600.0, 700.0, 5.0), (2000.0, 0.0, 0.0), rows=8)  # 80 m a frame
    config = VideoConfig(width=96, height=72, layout="overview", fps=25, max_drawn_obstacles=500)

    def change(span_m: float) -> float:
        cfg = dataclasses.replace(config, overview_span_m=span_m)
        frames = list(flight_frames(sim.model, log, cfg, (), None, scene=scene))
        assert len(frames) == 2
        return float(np.abs(frames[0].astype(float) - frames[1].astype(float)).mean())

    # The overview moved with the UAV (the trees it shows moved by a fifth of the frame):
    # the frames differ far more than under a fixed camera over the whole area, where
    # only the marker and the flown line move.
    assert change(400.0) > 2.5 * change(5000.0) > 0.0
    world = build_world(scene)
    data = mujoco.MjData(world.model)
    overview = world.model.camera(constants.OVERVIEW_CAMERA).id
    world.model.cam_pos[overview] = overview_pose(
        np.array([750.0, 750.0, 5.0]), config.overview_span_m,
        np.radians(world.model.cam_fovy[overview]),
    )
    mujoco.mj_forward(world.model, data)
    renderer = mujoco.Renderer(world.model, height=72, width=96)
    try:
        renderer.update_scene(data, camera=constants.OVERVIEW_CAMERA)
        drawn = draw_obstacles(renderer.scene, world.model, data, scene,
                               constants.OVERVIEW_CAMERA, 96 / 72, config)
    finally:
        renderer.close()
    assert 0 < drawn <= 500


def test_the_terrain_is_drawn_textured_by_height() -> None:
    """A peak in the near half of the scene: the overview shows it, pale where it is high."""
    from apfsa_mj.scene import scene_from_dict

    x = np.arange(41) * 2.0
    y = np.arange(31) * 2.0
    gx, gy = np.meshgrid(x, y)
    peak = 20.0 * np.exp(-((gx - 20.0) ** 2 + (gy - 12.0) ** 2) / (2.0 * 6.0**2))
    base = {"bounds": [[0, 0, 0], [80, 60, 40]], "uav_radius": 0.3,
            "start": [75, 55, 30], "goal": [5, 55, 30]}
    flat = render_still(scene_from_dict(base), width=160, height=120).astype(float)
    hill = render_still(scene_from_dict({**base, "terrain": {
        "origin": [0, 0], "cell": 2.0, "elevation": peak.tolist()}}), width=160, height=120)
    # Pale pixels (the texture's highest band) that the flat scene does not have (the
    # sky is pale in both): the peak, drawn left of centre (x = 20 of 80 m).
    pale = (hill.astype(float).sum(axis=2) > 450.0) & (flat.sum(axis=2) < 450.0)
    _, cols = np.nonzero(pale)
    assert pale.sum() > 20
    assert cols.mean() < 70


def _drawn_geoms(
    camera: str, config: VideoConfig
) -> tuple[list[tuple[int, float, float, np.ndarray]], float]:
    """The geoms ``draw_obstacles`` adds for ``camera`` over a wide forest's culled world.

    Each as (type, distance to the camera [m], tree radius [m], size); and the pixels
    across the image per metre at 1 m from the camera.
    """
    from apfsa_mj.sim.world import build_world

    scene = wide_forest()
    geoms, eye, pixels_per_m = drawn_obstacles(scene, build_world(scene).model, camera, config)
    assert geoms
    return [(kind, float(np.linalg.norm(pos - eye)), float(size[0]), size)
            for kind, pos, size, _ in geoms], pixels_per_m


@pytest.mark.parametrize("camera", [constants.CHASE_CAMERA, constants.OVERVIEW_CAMERA])
def test_trees_narrower_than_the_threshold_in_the_image_are_drawn_as_boxes_of_their_size(
    camera: str,
) -> None:
    import mujoco

    box, cylinder = int(mujoco.mjtGeom.mjGEOM_BOX), int(mujoco.mjtGeom.mjGEOM_CYLINDER)
    config = VideoConfig(layout="side-by-side", box_below_px=3.0)
    geoms, pixels_per_m = _drawn_geoms(camera, config)
    kinds = set()
    for kind, distance, radius, size in geoms:
        narrow = 2.0 * radius * pixels_per_m / distance < config.box_below_px
        assert kind == (box if narrow else cylinder)
        kinds.add(kind)
        if kind == box:  # the tree's own footprint and height: (r, r, h / 2)
            assert size[1] == size[0] and size[2] > 0.0
    if camera == constants.CHASE_CAMERA:
        assert kinds == {box, cylinder}  # near trees as cylinders, far ones as boxes
    else:
        assert box in kinds
    everything, _ = _drawn_geoms(camera, dataclasses.replace(config, box_below_px=0.0))
    assert {kind for kind, *_ in everything} == {cylinder}
    assert len(everything) == len(geoms)  # the same trees, only drawn differently


def test_a_video_frame_with_far_trees_as_boxes_looks_like_one_with_cylinders() -> None:
    scene = wide_forest()
    sim = Simulation.from_scene(scene)
    log = line_log(sim, (300.0, 300.0, 5.0), (1.0, 1.0, 0.0), rows=2)
    frames = {}
    for px in (0.0, 3.0):
        config = VideoConfig(width=160, height=120, fps=1, box_below_px=px)
        frames[px] = next(iter(flight_frames(sim.model, log, config, (), None, scene=scene)))
    diff = np.abs(frames[0.0].astype(float) - frames[3.0].astype(float))
    assert 0.0 < diff.mean() < 1.5  # boxes drawn, and the frame hardly changed


@pytest.mark.parametrize("value", [-1.0, math.nan, math.inf])
@pytest.mark.parametrize("name", ["box_below_px", "prism_below_px", "fine_prism_below_px"])
def test_video_config_rejects_a_bad_tile_threshold(name: str, value: float) -> None:
    with pytest.raises(ConfigError, match=name):
        VideoConfig(**{name: value})
