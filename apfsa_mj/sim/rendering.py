"""Offscreen images of a scene's MuJoCo world (``mujoco.Renderer``, EGL by default).

* :func:`render_still`: one still, the UAV hovering at the scene's start and every mover
  at its position at ``t = 0``;
* :class:`FrameRenderer`: frames of a running simulation (an environment's ``render``),
  with the cameras of a :class:`VideoConfig` and the path flown so far;
* :func:`flight_frames`: the frames of a flight's video, replayed from its log (``qpos``
  and mover positions, sampled at the video's frame rate), with the planned and flown
  paths drawn into the overview camera. Rendering after the flight keeps the control
  loop from waiting for the renderer, and an interrupted flight can still be rendered;
  :mod:`apfsa_mj.outputs.video` encodes the frames.

In a culled world (:mod:`apfsa_mj.sim.pool`) the obstacle slots are hidden, and each
camera draws the scene's trees and no-fly zones itself: only those in its view (inside
its field of view and within ``VideoConfig.draw_distance_m``, at most
``max_drawn_obstacles``, nearest first), found through the scene's spatial grid, so a
frame of a 40,000-tree area costs what a frame of the paper's forest does. A tree
narrower than ``VideoConfig.box_below_px`` in the image is drawn as a box, and with the
flight's spec the frames are rendered in a copy of its model that holds the forest in
tiles (:mod:`apfsa_mj.sim.tree_tiles`): a tile of trees all that narrow is one mesh, one
draw call. When the scene is wider than ``VideoConfig.overview_span_m``, the overview
camera follows the UAV and frames that span around it instead of the whole area.

MuJoCo is imported through :mod:`apfsa_mj.sim._mujoco`, which selects EGL unless
``MUJOCO_GL`` is already set.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Generator, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from apfsa_mj import constants
from apfsa_mj.config import require
from apfsa_mj.exceptions import ConfigError
from apfsa_mj.geometry.spatial import sphere_grid, tree_grid
from apfsa_mj.scene import Scene
from apfsa_mj.sim._mujoco import mujoco
from apfsa_mj.sim.tree_tiles import TreeTiles, tile_levels, tiled_render_model, tiles_near
from apfsa_mj.sim.world import WorldConfig, build_world, overview_pose

__all__ = [
    "CAMERAS",
    "CAMERA_LAYOUTS",
    "FLOWN_PATH_RGBA",
    "PLANNED_PATH_RGBA",
    "FrameRenderer",
    "ReplayLog",
    "VideoConfig",
    "draw_obstacles",
    "flight_frames",
    "frame_indices",
    "render_still",
    "visible",
]

CAMERAS = (constants.OVERVIEW_CAMERA, constants.CHASE_CAMERA)
CAMERA_LAYOUTS = ("side-by-side", "chase", "overview")

# Colours of the paths drawn into the overview camera (RGBA in [0, 1]).
PLANNED_PATH_RGBA = (1.0, 0.8, 0.0, 0.8)  # yellow, translucent
FLOWN_PATH_RGBA = (0.1, 0.45, 1.0, 1.0)  # blue; also the UAV marker


def render_still(
    scene: Scene,
    camera: str = constants.OVERVIEW_CAMERA,
    width: int = 640,
    height: int = 480,
    config: WorldConfig | None = None,
) -> np.ndarray:
    """Render ``scene`` from one of its cameras.

    Args:
        scene: The scene.
        camera: ``"overview"`` or ``"chase"``.
        width: Image width [px], >= 1.
        height: Image height [px], >= 1.
        config: World settings; the offscreen buffer is enlarged to fit the image.

    Returns:
        RGB image, shape ``(height, width, 3)``, ``uint8``.

    Raises:
        ConfigError: For an unknown camera or a size outside ``[1, max_render_size]``.

    """
    if camera not in CAMERAS:
        raise ConfigError(f"--camera {camera!r}: must be one of {', '.join(CAMERAS)}")
    base = config or WorldConfig()
    largest = base.max_render_size
    if not (1 <= width <= largest and 1 <= height <= largest):
        raise ConfigError(
            f"image size {width}x{height}: width and height must be in [1, {largest}] px"
        )
    config = dataclasses.replace(
        base,
        render_width=max(base.render_width, width),
        render_height=max(base.render_height, height),
    )
    world = build_world(scene, config)
    model = world.model
    data = mujoco.MjData(model)
    key = model.key(constants.UAV_PREFIX + constants.UAV_HOVER_KEY).id
    mujoco.mj_resetDataKeyframe(model, data, key)
    joint = model.joint(constants.UAV_PREFIX + constants.UAV_FREEJOINT)
    adr = int(joint.qposadr[0])
    data.qpos[adr : adr + 3] = scene.start_array
    for i in range(len(scene.moving_spheres)):
        mocap = int(model.body(f"{constants.MOVER_PREFIX}{i}").mocapid[0])
        data.mocap_pos[mocap] = scene.mover_centers(0.0)[i]
    mujoco.mj_forward(model, data)
    renderer = mujoco.Renderer(model, height=height, width=width)
    try:
        renderer.update_scene(data, camera=camera)
        if world.pool is not None:
            # A still is drawn once: every tree as a cylinder, as the full world draws it.
            draw_obstacles(renderer.scene, model, data, scene, camera, width / height,
                           VideoConfig(box_below_px=0.0))
        image: np.ndarray = renderer.render().copy()
    finally:
        renderer.close()
    return image


@dataclass(frozen=True)
class VideoConfig:
    """How the video of a flight is rendered.

    Attributes:
        width: Width of one camera view [px] (>= 640 for the default 640x480).
        height: Height of one camera view [px].
        fps: Frames per second of the video [1/s]; frames are sampled from the log at
            this rate of simulation time, so the video plays in real time.
        layout: ``"side-by-side"`` (chase camera left, overview right), ``"chase"`` or
            ``"overview"``.
        path_px: Width of the flown path drawn in the overview [px] (the planned path
            is drawn thinner, translucent).
        marker_radius: Radius of the UAV marker drawn in the overview [m].
        max_path_points: Each drawn path is decimated to at most this many points.
        draw_distance_m: In a culled world a camera draws the trees and no-fly zones up
            to this far [m] (the fixed overview of a scene narrower than
            ``overview_span_m`` draws all it sees, the following overview of a wider
            one what lies within ``overview_span_m`` of the point it aims at).
        max_drawn_obstacles: ... and at most this many per camera, the nearest first.
        overview_span_m: A scene wider than this [m] gets an overview that follows the
            UAV, framing this span around it.
        box_below_px: In a culled world a tree that spans fewer pixels than this across
            the image is drawn as a box of its size (12 triangles, where MuJoCo's
            cylinder at its default quality has about 900): the cost of a frame then
            follows the number of near trees, not of all the trees in view. 0 draws
            every tree as a cylinder.
        tile_m: Side of the square tiles [m] in which the frames of a flight (given its
            spec) hold the forest: a tile whose widest tree spans fewer than
            ``box_below_px`` pixels at the tile's nearest point is drawn as one mesh of
            boxes, one under ``prism_below_px`` as one mesh of octagonal prisms, one
            under ``fine_prism_below_px`` as one mesh of prisms of 16 sides
            (:mod:`apfsa_mj.sim.tree_tiles`). 0: every tree on its own; else at least
            10 m (smaller tiles would make a mesh of almost every tree).
        prism_below_px: ... (0: no octagonal prisms).
        fine_prism_below_px: ... (0: no prisms of 16 sides).
        tile_memory_mb: The most memory building the tiles may take [MB] (MuJoCo's
            compiler takes about 1 kB a mesh vertex; 512 MB: the boxes of about 58,000
            trees, or all three shapes of 8,300): the finest shape is left out first,
            then the next, then every tile. Never more than a quarter of the free
            memory.
    """

    width: int = 640
    height: int = 480
    fps: int = 25
    layout: str = "side-by-side"
    path_px: float = 5.0
    marker_radius: float = 2.0
    max_path_points: int = 80
    draw_distance_m: float = 250.0
    max_drawn_obstacles: int = 3000
    overview_span_m: float = 400.0
    box_below_px: float = 3.0
    tile_m: float = 100.0
    prism_below_px: float = 12.0
    fine_prism_below_px: float = 24.0
    tile_memory_mb: float = 512.0

    def __post_init__(self) -> None:
        require(self.width >= 16 and self.height >= 16, "video: width and height must be >= 16")
        require(1 <= self.fps <= 240, "video: fps must be in [1, 240]")
        require(self.layout in CAMERA_LAYOUTS, f"video: layout must be one of {CAMERA_LAYOUTS}")
        require(self.path_px > 0, "video: path_px must be > 0")
        require(self.max_path_points >= 2, "video: max_path_points must be >= 2")
        require(self.draw_distance_m > 0, "video: draw_distance_m must be > 0")
        require(self.max_drawn_obstacles >= 0, "video: max_drawn_obstacles must be >= 0")
        require(self.overview_span_m > 0, "video: overview_span_m must be > 0")
        require(
            math.isfinite(self.box_below_px) and self.box_below_px >= 0,
            "video: box_below_px must be a finite number >= 0",
        )
        for name in ("prism_below_px", "fine_prism_below_px"):
            value = getattr(self, name)
            require(math.isfinite(value) and value >= 0,
                    f"video: {name} must be a finite number >= 0")
        require(
            math.isfinite(self.tile_memory_mb) and self.tile_memory_mb >= 0,
            "video: tile_memory_mb must be a finite number >= 0",
        )
        require(
            self.tile_m == 0 or 10.0 <= self.tile_m <= 10_000.0,
            f"video: tile_m: {self.tile_m} must be 0 (no tiles) or in [10, 10000] m",
        )

    @property
    def tile_thresholds_px(self) -> tuple[float, float, float]:
        """Pixels below which a tile is drawn as each of :data:`~apfsa_mj.sim.tree_tiles.SHAPES`."""
        return (self.box_below_px, self.prism_below_px, self.fine_prism_below_px)

    @property
    def cameras(self) -> tuple[str, ...]:
        """Camera names (see :mod:`apfsa_mj.constants`) in the order they are tiled."""
        if self.layout == "side-by-side":
            return (constants.CHASE_CAMERA, constants.OVERVIEW_CAMERA)
        return (constants.CHASE_CAMERA,) if self.layout == "chase" else (constants.OVERVIEW_CAMERA,)

    @property
    def frame_size(self) -> tuple[int, int]:
        """``(height, width)`` of a video frame [px]."""
        return self.height, self.width * len(self.cameras)


class ReplayLog(Protocol):
    """What :func:`flight_frames` reads of a flight log (a :class:`~apfsa_mj.flight.log.FlightLog`).

    ``N`` control steps, ``K`` moving spheres.
    """

    @property
    def t(self) -> np.ndarray:
        """Simulation time of each row [s], shape (N,)."""
        ...

    @property
    def position(self) -> np.ndarray:
        """UAV position [m], shape (N, 3)."""
        ...

    @property
    def qpos(self) -> np.ndarray:
        """MuJoCo ``qpos`` of each row, shape (N, nq)."""
        ...

    @property
    def mover_positions(self) -> np.ndarray:
        """Mover centres [m], shape (N, K, 3)."""
        ...


def frame_indices(t: np.ndarray, fps: int) -> np.ndarray:
    """Indices of the log rows shown at ``0, 1/fps, 2/fps, ...`` seconds of sim time."""
    if len(t) == 0:
        return np.zeros(0, dtype=int)
    times = np.arange(t[0], t[-1] + 1e-9, 1.0 / fps)
    return np.clip(np.searchsorted(t, times - 1e-9), 0, len(t) - 1)


def _decimate(points: np.ndarray, max_points: int) -> np.ndarray:
    """At most ``max_points`` of a polyline, first and last kept."""
    if len(points) <= max_points:
        return points
    idx = np.unique(np.linspace(0, len(points) - 1, max_points).round().astype(int))
    return points[idx]


def _add_polyline(scn: mujoco.MjvScene, points: np.ndarray, rgba: np.ndarray, width: float) -> None:
    """Append a polyline to an ``mjvScene`` as line connectors ``width`` pixels wide.

    Lines render about twice as fast as capsules on Mesa's software rasteriser.
    """
    for a, b in itertools.pairwise(points):
        if scn.ngeom >= scn.maxgeom:
            return
        geom = scn.geoms[scn.ngeom]
        mujoco.mjv_initGeom(
            geom, mujoco.mjtGeom.mjGEOM_LINE, np.zeros(3), np.zeros(3), np.zeros(9), rgba
        )
        mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_LINE, width, a, b)
        scn.ngeom += 1


def _add_marker(
    scn: mujoco.MjvScene, position: np.ndarray, rgba: np.ndarray, radius: float
) -> None:
    """Append a sphere marker to an ``mjvScene`` (if there is room)."""
    if scn.ngeom < scn.maxgeom:
        mujoco.mjv_initGeom(
            scn.geoms[scn.ngeom],
            mujoco.mjtGeom.mjGEOM_SPHERE,
            np.array([radius, 0.0, 0.0]),
            np.asarray(position, dtype=float),
            np.eye(3).ravel(),
            rgba,
        )
        scn.ngeom += 1


def flight_frames(
    model: mujoco.MjModel,
    log: ReplayLog,
    config: VideoConfig | None = None,
    mover_mocap_ids: Sequence[int] = (),
    planned_path: np.ndarray | None = None,
    scene: Scene | None = None,
    spec: mujoco.MjSpec | None = None,
) -> Generator[np.ndarray, None, None]:
    """Render the frames of ``log``'s video with ``model``'s cameras.

    One frame per row of :func:`frame_indices` (``len(frame_indices(log.t, config.fps))``
    frames): the row's ``qpos`` and mover positions are set, ``mj_forward`` run, and
    each camera of the layout rendered and tiled left to right. The overview camera
    also shows the planned path (yellow, translucent), the path flown so far (blue) and
    a marker at the UAV (blue); the chase camera flies on the path and shows neither.

    The renderer is made on the first frame and closed when the iterator is exhausted
    or closed.

    Args:
        model: The ``mujoco.MjModel`` the flight ran in (its offscreen buffer at least
            ``config.width`` x ``config.height``).
        log: The flight (a :class:`~apfsa_mj.flight.log.FlightLog`).
        config: Video settings.
        mover_mocap_ids: Mocap index of each moving sphere, in scene order.
        planned_path: Planned waypoints (M, 3) [m].
        scene: The scene flown; needed to draw the trees and no-fly zones of a culled
            world (whose slots are hidden) and for the overview that follows the UAV
            over a wide scene.
        spec: The spec ``model`` was compiled from (the flight's ``world.spec``): the
            frames of a culled world are then rendered in a copy of it that also holds
            the forest in tiles (``config.tile_m``; :mod:`apfsa_mj.sim.tree_tiles`).

    Yields:
        RGB frames, shape ``config.frame_size + (3,)``, ``uint8``.
    """
    cfg = config or VideoConfig()
    culled = scene is not None and _is_culled(model)
    rows = frame_indices(log.t, cfg.fps)
    model, tiles = _render_model(model, scene if culled else None, spec, cfg,
                                 log.position[rows])
    data = mujoco.MjData(model)
    renderer = mujoco.Renderer(model, height=cfg.height, width=cfg.width)
    planned = (
        _decimate(np.asarray(planned_path, dtype=float), cfg.max_path_points)
        if planned_path is not None and len(planned_path) > 1
        else None
    )
    yellow = np.array(PLANNED_PATH_RGBA, dtype=np.float32)
    blue = np.array(FLOWN_PATH_RGBA, dtype=np.float32)
    follow = scene is not None and float(max(scene.size[0], scene.size[1])) > cfg.overview_span_m
    overview_id = model.camera(constants.OVERVIEW_CAMERA).id
    fixed_overview = model.cam_pos[overview_id].copy()
    overview_fovy, overview_forward = _overview_look(model)
    aspect = cfg.width / cfg.height
    try:
        for row in rows:
            data.qpos[:] = log.qpos[row]
            for k, mocap in enumerate(mover_mocap_ids):
                data.mocap_pos[mocap] = log.mover_positions[row, k]
            if follow:
                model.cam_pos[overview_id] = overview_pose(
                    log.position[row], cfg.overview_span_m, overview_fovy, overview_forward
                )
            mujoco.mj_forward(model, data)
            images = []
            flown = _decimate(log.position[: row + 1], cfg.max_path_points)
            for camera in cfg.cameras:
                renderer.update_scene(data, camera=camera)
                if culled and scene is not None:
                    draw_obstacles(renderer.scene, model, data, scene, camera, aspect, cfg,
                                   tiles=tiles)
                if camera == constants.OVERVIEW_CAMERA:  # the chase camera flies on the path
                    if planned is not None:
                        _add_polyline(renderer.scene, planned, yellow, 0.6 * cfg.path_px)
                    if len(flown) > 1:
                        _add_polyline(renderer.scene, flown, blue, cfg.path_px)
                    _add_marker(renderer.scene, log.position[row], blue, cfg.marker_radius)
                images.append(renderer.render())
            yield np.concatenate(images, axis=1)
    finally:
        model.cam_pos[overview_id] = fixed_overview
        renderer.close()


def _render_model(
    model: mujoco.MjModel, scene: Scene | None, spec: mujoco.MjSpec | None,
    config: VideoConfig, positions: np.ndarray | None = None,
) -> tuple[mujoco.MjModel, TreeTiles | None]:
    """The model to render a culled world's frames in, with its tiles; else ``model`` itself.

    Tiles need the culled world's ``scene`` with trees, its ``spec``, ``config.tile_m``,
    one of ``config.tile_thresholds_px`` above 0, and the memory to build
    them (:func:`~apfsa_mj.sim.tree_tiles.tiled_render_model`). With the UAV's
    ``positions`` in the frames to come, only the tiles its cameras can reach from them
    are built (:func:`_reachable_tiles`); None: every tile.
    """
    if (scene is None or spec is None or not scene.cylinders or config.tile_m <= 0.0
            or max(config.tile_thresholds_px) <= 0.0):
        return model, None
    wanted = None if positions is None else _reachable_tiles(model, scene, positions, config)
    tiled = tiled_render_model(spec, scene, config.tile_m, wanted,
                               budget_bytes=config.tile_memory_mb * 1e6)
    return (model, None) if tiled is None else tiled


def _reachable_tiles(
    model: mujoco.MjModel, scene: Scene, positions: np.ndarray, config: VideoConfig
) -> np.ndarray | None:
    """The tiles a video's cameras can draw while the UAV is at ``positions`` (its frames').

    The chase camera draws within ``config.draw_distance_m`` of the UAV; the overview
    that follows the UAV over a wide scene within its reach around its own position
    (as :func:`draw_obstacles` has them). None (all tiles) for a narrow scene, whose
    fixed overview sees everything. The positions are taken every 10 m of the flight,
    and the reaches are 10 m longer.
    """
    if float(max(scene.size[0], scene.size[1])) <= config.overview_span_m or not len(positions):
        return None
    step = 10.0
    kept = [positions[0]]
    for p in positions[1:]:
        if float(np.linalg.norm(p[:2] - kept[-1][:2])) >= step:
            kept.append(p)
    kept.append(positions[-1])
    points = np.array(kept)
    fovy, forward = _overview_look(model)
    eyes = np.array([overview_pose(p, config.overview_span_m, fovy, forward) for p in points])
    far = np.array([_overview_reach(float(eye[2]), -float(forward[2]), config.overview_span_m)
                    for eye in eyes])
    return tiles_near(
        scene, config.tile_m, np.vstack([points, eyes]),
        np.concatenate([np.full(len(points), config.draw_distance_m + step), far + step]),
    )


def _overview_look(model: mujoco.MjModel) -> tuple[float, np.ndarray]:
    """The overview camera's vertical field of view [rad] and unit viewing direction."""
    overview = model.camera(constants.OVERVIEW_CAMERA).id
    rotation = np.zeros(9)
    mujoco.mju_quat2Mat(rotation, model.cam_quat[overview])
    forward: np.ndarray = -rotation.reshape(3, 3)[:, 2]  # a camera looks along its -z
    return math.radians(float(model.cam_fovy[overview])), forward


def _overview_reach(eye_height: float, down: float, span: float) -> float:
    """How far [m] the overview that follows the UAV draws from its eye.

    Its line of sight meets the ground ``eye_height / down`` away (``down``: the
    downward component of its unit viewing direction), and it draws ``span`` beyond.
    """
    return eye_height / max(down, 1e-6) + span


def _is_culled(model: mujoco.MjModel) -> bool:
    """Whether ``model`` is a culled world (it has obstacle slots, not obstacles)."""
    obj = mujoco.mjtObj.mjOBJ_GEOM
    return (
        mujoco.mj_name2id(model, obj, f"{constants.TREE_SLOT_PREFIX}0") >= 0
        or mujoco.mj_name2id(model, obj, f"{constants.NO_FLY_SLOT_PREFIX}0") >= 0
    )


def visible(
    centers: np.ndarray,
    radii: np.ndarray,
    eye: np.ndarray,
    rotation: np.ndarray,
    fovy: float,
    aspect: float,
    far: float,
) -> np.ndarray:
    """Which bounding spheres (``centers`` (N, 3), ``radii`` (N,)) a camera can see.

    The camera is at ``eye`` with orientation ``rotation`` (columns: its x, y, z axes;
    it looks along ``-z``), vertical field of view ``fovy`` [rad] and width / height
    ``aspect``; a sphere is kept when it reaches into the view pyramid up to ``far`` [m].
    """
    rel = centers - eye
    local = rel @ rotation  # camera coordinates
    depth = -local[:, 2]
    tan_y = math.tan(0.5 * fovy)
    tan_x = tan_y * aspect
    # Distance of the centre outside each side plane (normals of unit length).
    side_x = (np.abs(local[:, 0]) - tan_x * depth) / math.sqrt(1.0 + tan_x * tan_x)
    side_y = (np.abs(local[:, 1]) - tan_y * depth) / math.sqrt(1.0 + tan_y * tan_y)
    return (depth > -radii) & (depth < far + radii) & (side_x < radii) & (side_y < radii)


def draw_obstacles(
    scn: mujoco.MjvScene,
    model: mujoco.MjModel,
    data: mujoco.MjData,
    scene: Scene,
    camera: str,
    aspect: float,
    config: VideoConfig,
    image_height: int | None = None,
    tiles: TreeTiles | None = None,
) -> int:
    """Add the trees and no-fly zones ``camera`` sees to ``scn``; return how many geoms.

    Candidates come from the scene's spatial grid around the camera (within the draw
    distance, or everything for the fixed overview of a narrow scene), are culled to the
    view pyramid and drawn nearest first, at most ``config.max_drawn_obstacles`` geoms
    (and while ``scn`` has room), with the trees' and no-fly zones' materials. A tree
    whose diameter ``2 r`` at distance ``d`` spans fewer than ``config.box_below_px``
    pixels, ``2 r H / (2 d tan(fovy / 2)) < box_below_px`` for an image ``H =
    image_height`` pixels high (default ``config.height``), is drawn as a box of its
    size. With ``tiles`` (the render model's, :func:`~apfsa_mj.sim.tree_tiles.tiled_render_model`),
    a tile whose widest tree passes that test, or the one of ``config.prism_below_px``
    or ``config.fine_prism_below_px``, at the tile's nearest point is drawn as its one
    mesh of boxes or of prisms (``config.tile_thresholds_px``, the coarsest that passes)
    instead of tree by tree (after the single trees and the no-fly zones).
    """
    cam = model.camera(camera).id
    eye = data.cam_xpos[cam].copy()
    rotation = data.cam_xmat[cam].reshape(3, 3)
    fovy = math.radians(float(model.cam_fovy[cam]))
    # Pixels across the image per metre at 1 m from the camera.
    pixels_per_m = (config.height if image_height is None else image_height) / (
        2.0 * math.tan(0.5 * fovy)
    )
    narrow = float(max(scene.size[0], scene.size[1])) <= config.overview_span_m
    if camera != constants.OVERVIEW_CAMERA:
        far = config.draw_distance_m
    elif narrow:
        far = math.inf
    else:  # the following overview: what lies within its span around the point it aims at
        # rotation[2, 2]: -forward_z, as a camera looks along its -z
        far = _overview_reach(float(eye[2]), float(rotation[2, 2]), config.overview_span_m)
    reach = far if math.isfinite(far) else 2.0 * float(np.linalg.norm(scene.size)) + 1e3
    budget = min(config.max_drawn_obstacles, scn.maxgeom - scn.ngeom)
    drawn = 0
    kinds = []
    levels = None  # the shape each tile is drawn as (-1: tree by tree)
    if tiles is not None and scene.cylinders:
        levels = tile_levels(tiles, eye, pixels_per_m, config.tile_thresholds_px)
    if scene.cylinders:
        idx = tree_grid(scene).within(float(eye[0]), float(eye[1]), reach)
        if tiles is not None and levels is not None:  # a tile drawn whole: not its trees
            idx = idx[levels[tiles.tile_of_tree[idx]] < 0]
        half = 0.5 * scene.cylinder_heights[idx]
        r = scene.cylinder_radii[idx]
        centers = np.column_stack([scene.cylinder_centers[idx], half])
        kinds.append((mujoco.mjtGeom.mjGEOM_CYLINDER, centers, r, half, np.hypot(r, half),
                      constants.TREE_MATERIAL))
    if scene.spheres:
        idx = sphere_grid(scene).within(float(eye[0]), float(eye[1]), reach)
        r = scene.sphere_radii[idx]
        kinds.append((mujoco.mjtGeom.mjGEOM_SPHERE, scene.sphere_centers[idx], r, r, r,
                      constants.NO_FLY_MATERIAL))
    identity = np.eye(3).ravel()
    for geom_type, centers, r, half, bound, material in kinds:
        if not len(r) or drawn >= budget:
            continue
        seen = np.flatnonzero(visible(centers, bound, eye, rotation, fovy, aspect, far))
        distance = np.linalg.norm(centers[seen] - eye, axis=1)
        ranked = np.argsort(distance, kind="stable")[: budget - drawn]
        order = seen[ranked]
        box = np.zeros(len(order), dtype=bool)
        if geom_type == mujoco.mjtGeom.mjGEOM_CYLINDER:
            box = 2.0 * r[order] * pixels_per_m < config.box_below_px * distance[ranked]
        mat = model.material(material).id
        rgba = model.mat_rgba[mat].astype(np.float32)
        for k, as_box in zip(order.tolist(), box.tolist(), strict=True):
            geom = scn.geoms[scn.ngeom]
            if as_box:
                size = np.array([r[k], r[k], half[k]])
                mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_BOX, size, centers[k],
                                    identity, rgba)
            else:
                size = np.array([r[k], half[k], 0.0])
                mujoco.mjv_initGeom(geom, geom_type, size, centers[k], identity, rgba)
            geom.matid = mat
            scn.ngeom += 1
            drawn += 1
    if tiles is not None and levels is not None and drawn < budget:
        drawn += _draw_tiles(scn, model, tiles, levels, eye, rotation, fovy, aspect, far,
                             reach, budget - drawn)
    return drawn


def _draw_tiles(
    scn: mujoco.MjvScene, model: mujoco.MjModel, tiles: TreeTiles, levels: np.ndarray,
    eye: np.ndarray, rotation: np.ndarray, fovy: float, aspect: float, far: float,
    reach: float, budget: int,
) -> int:
    """Add the meshes of the tiles drawn whole that are in view, nearest first.

    ``levels`` >= 0: the shape each is drawn as; at most ``budget`` meshes.
    """
    horizontal = np.hypot(tiles.centers[:, 0] - eye[0], tiles.centers[:, 1] - eye[1])
    candidates = np.flatnonzero((levels >= 0) & (horizontal - tiles.bounds <= reach))
    seen = candidates[visible(tiles.centers[candidates], tiles.bounds[candidates], eye,
                              rotation, fovy, aspect, far)]
    order = seen[np.argsort(np.linalg.norm(tiles.centers[seen] - eye, axis=1),
                            kind="stable")][:budget]
    mat = model.material(constants.TREE_MATERIAL).id
    rgba = model.mat_rgba[mat].astype(np.float32)
    no_size = np.zeros(3)
    for k in order.tolist():
        level = int(levels[k])
        geom = scn.geoms[scn.ngeom]
        mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_MESH, no_size,
                            tiles.positions[k, level], tiles.rotations[k, level], rgba)
        geom.dataid = 2 * int(tiles.mesh_ids[k, level])  # MuJoCo's: 2 x the mesh (+1: hull)
        geom.matid = mat
        scn.ngeom += 1
    return len(order)


class FrameRenderer:
    """Frames of a running simulation's data with the cameras of a :class:`VideoConfig`.

    The overview camera also shows the path flown so far (blue) and a marker at the UAV,
    as in :func:`flight_frames`.

    Args:
        model: The model (its offscreen buffer at least ``config.width`` x
            ``config.height``).
        config: Camera layout and size.
        scene: The scene of a culled world (whose obstacle slots are hidden): each
            camera then draws the trees and no-fly zones it sees (:func:`draw_obstacles`).
        spec: The spec ``model`` was compiled from: the frames of a culled world are then
            rendered in a copy of it holding the forest in tiles, as in
            :func:`flight_frames` (each frame copies the positions of the data into it).
    """

    def __init__(
        self, model: mujoco.MjModel, config: VideoConfig | None = None,
        scene: Scene | None = None, spec: mujoco.MjSpec | None = None,
    ) -> None:
        self.config = cfg = config or VideoConfig()
        self._scene = scene if scene is not None and _is_culled(model) else None
        self._model, self._tiles = _render_model(model, self._scene, spec, cfg)
        # Where the frames are drawn from: the simulation's data, or a copy of its
        # positions in the render model's own.
        self._data = None if self._model is model else mujoco.MjData(self._model)
        self._renderer = mujoco.Renderer(self._model, height=cfg.height, width=cfg.width)
        self._blue = np.array(FLOWN_PATH_RGBA, dtype=np.float32)

    def render(self, data: mujoco.MjData, flown: np.ndarray | None = None) -> np.ndarray:
        """One RGB frame of ``data`` now, shape ``config.frame_size + (3,)``, ``uint8``.

        Args:
            data: The simulation's data (its positions as the last step left them).
            flown: Positions flown so far [m], shape (M, 3); the last one is the UAV.
        """
        cfg = self.config
        renderer = self._renderer
        path = _decimate(np.asarray(flown, dtype=float), cfg.max_path_points) if flown is not None \
            and len(flown) else None
        if self._data is not None:  # the positions into the render model, placed
            mine = self._data
            mine.qpos[:] = data.qpos
            mine.mocap_pos[:] = data.mocap_pos
            mine.mocap_quat[:] = data.mocap_quat
            mujoco.mj_kinematics(self._model, mine)
            mujoco.mj_comPos(self._model, mine)  # a camera may track the centre of mass
            mujoco.mj_camlight(self._model, mine)
            data = mine
        images = []
        for camera in cfg.cameras:
            renderer.update_scene(data, camera=camera)
            if self._scene is not None:
                draw_obstacles(renderer.scene, self._model, data, self._scene, camera,
                               cfg.width / cfg.height, cfg, tiles=self._tiles)
            if camera == constants.OVERVIEW_CAMERA and path is not None:
                if len(path) > 1:
                    _add_polyline(renderer.scene, path, self._blue, cfg.path_px)
                _add_marker(renderer.scene, path[-1], self._blue, cfg.marker_radius)
            images.append(renderer.render())
        return np.concatenate(images, axis=1)

    def close(self) -> None:
        """Free the renderer."""
        self._renderer.close()
