"""Scene -> MuJoCo model, composed in code through :class:`mujoco.MjSpec`.

The base spec is ``models/arena.xml`` (sky, ground, light, overview camera). To it this
module adds, for a :class:`~apfsa_mj.scene.Scene`:

* every tree as a static cylinder geom ``tree_<i>`` of the world body, centred at
  ``(x, y, h / 2)`` with half-height ``h / 2`` so that it occupies ``z`` in ``[0, h]``;
* every static no-fly sphere as a translucent sphere geom ``nofly_<i>`` with
  ``contype = conaffinity = 0``: it exerts no force, it is only measured;
* every moving sphere as a mocap body ``mover_<i>`` holding a sphere geom ``mover_<i>``
  that collides with the UAV (and with nothing else);
* the terrain, when the scene has one, as an ``hfield`` geom ``terrain`` (static, the
  samples of :attr:`Terrain.normalized <apfsa_mj.scene.terrain.Terrain.normalized>`
  at the terrain's lowest sample, so MuJoCo's surface is the geometry's), textured by
  height so that relief reads in renderings; trees then stand on it, their trunks
  reaching down to the lowest ground under their footprints;
* the quadrotor of ``models/quadrotor.xml``, attached with the prefix ``uav/``;
* the sensors that the simulation reads its collision flags from: a ``<contact>``
  sensor (``data="found"``) between the UAV subtree and each tree, the ground, the
  terrain and each mover, and a ``<distance>`` sensor between the UAV body's geoms and each no-fly
  sphere (negative inside).

That is the *full* world (``WorldConfig(obstacle_pool=False)``). The default is the
*culled* world of :mod:`apfsa_mj.sim.pool`: instead of every tree and no-fly sphere it
holds a fixed pool of slots (mocap cylinders ``tree_slot_<k>``, spheres
``nofly_slot_<k>``, each with its sensor) that the simulation fills with the obstacles
near the UAV, so that a physics step costs the same in a 40,000-tree area as in the
paper's 120-tree box. The slot geoms are in group 3 (hidden); renderings draw the
scene's trees themselves (:mod:`apfsa_mj.sim.rendering`), only those a camera sees.

The ground plane, the overview camera, the model's extent and the clipping planes follow
the scene's bounds. Automatic reset on divergence is disabled, so a diverged state stays
visible to :mod:`apfsa_mj.sim.simulation` (which reports it) instead of being replaced by
the initial state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from apfsa_mj import constants
from apfsa_mj.config import require
from apfsa_mj.scene import Scene
from apfsa_mj.scene.terrain import Terrain
from apfsa_mj.sim._mujoco import mujoco
from apfsa_mj.sim.pool import PARK_DEPTH, PoolSize, pool_size

__all__ = [
    "World",
    "WorldConfig",
    "build_sight_spec",
    "build_spec",
    "build_world",
    "compile_spec",
    "overview_pose",
    "terrain_texture",
    "uav_name",
    "world_pool",
]

# Contact sensor parameters: intprm = (data bits, reduce, num); data bit 0 is "found"
# (the number of matching contacts), reduce 0 is "none".
_CONTACT_FOUND = 1

TERRAIN_PLANE_DROP = 0.05
"""How far [m] the arena's plane sits below ``z = 0`` under a scene with terrain."""
_CONTACT_REDUCE_NONE = 0


@dataclass(frozen=True)
class WorldConfig:
    """How a scene becomes a MuJoCo model.

    Attributes:
        timestep: Physics timestep ``dt`` [s]; 1e-4 <= dt <= 0.005.
        render_width: Offscreen framebuffer width [px] (largest image one can render).
        render_height: Offscreen framebuffer height [px].
        max_render_size: Largest width or height of a rendered image [px].
        offsamples: Multisamples of the offscreen buffer (0 is fastest on CPU GL).
        shadowsize: Shadow map size [px] (0 disables shadows, fastest on CPU GL).
        no_fly_cutoff: Distance sensors report at most this [m]; the flag only needs
            the sign, a small cutoff makes far spheres cheap.
        ground_margin: The ground plane extends this far beyond ``bounds`` [m].
        ground_tile: Edge length of one ground checker tile [m].
        ground_grid: The ground plane is drawn as a grid of cells (MuJoCo's plane
            ``size[2]``) ``ground_tile`` wide, or wider where the plane's half-width
            would hold more than this many: the texture's tiles do not depend on it
            (the same image, but for rounding in a pixel or two), and a 2 km area drawn
            in 5 m cells cost about 5 ms a frame more (640x480, this machine's CPU GL).
        overview_fovy: Vertical field of view of the overview camera [rad].
        overview_elevation: Angle of the overview camera above the horizon [rad].
        near_clip: Near clipping distance of every camera [m].
        chase_offset: Position of the chase camera relative to the UAV's centre of mass,
            world-aligned (it follows the UAV without turning with it) [m]; not
            vertical (the camera keeps the world's ``z`` up).
        chase_fovy: Vertical field of view of the chase camera [rad].
        obstacle_pool: Build the culled world (a pool of obstacle slots filled around
            the UAV, :mod:`apfsa_mj.sim.pool`) instead of one geom and sensor per
            obstacle. Both give the same contacts.
        pool_skin: The pool is filled again when the UAV has moved this far [m]
            (horizontally) from where it was last filled; > 0.
        uav_reach: Bound [m] on how far any UAV geom reaches from the UAV's body origin
            (checked against the model); the pool holds every obstacle within
            ``pool_skin + uav_reach`` of its centre, each in a slot with its sensor.
        sensed_range: A culled world also holds the obstacles within ``pool_skin +
            sensed_range`` [m] of the pool centre (>= 0), for range sensors cast in
            MuJoCo (a lidar of this range): beyond ``uav_reach`` they sit in *sight
            slots* of a second model, the sight world (:func:`build_sight_spec`), in
            which the rays are cast and no physics is stepped, so they cost the physics
            step nothing. 0: none.

    """

    timestep: float = 0.005
    render_width: int = 640
    render_height: int = 480
    max_render_size: int = 8192
    offsamples: int = 0
    shadowsize: int = 0
    no_fly_cutoff: float = 10.0
    ground_margin: float = 20.0
    ground_tile: float = 5.0
    ground_grid: int = 24
    overview_fovy: float = math.radians(45.0)
    overview_elevation: float = math.radians(55.0)
    near_clip: float = 0.05
    chase_offset: tuple[float, float, float] = (-2.0, 0.0, 0.9)
    chase_fovy: float = math.radians(60.0)
    obstacle_pool: bool = True
    pool_skin: float = 2.0
    uav_reach: float = 0.5
    sensed_range: float = 0.0

    def __post_init__(self) -> None:
        finite = math.isfinite
        require(
            1e-4 <= self.timestep <= 0.005, f"timestep: {self.timestep} must be in [1e-4, 0.005] s"
        )
        require(self.render_width >= 1, f"render_width: {self.render_width} must be >= 1")
        require(self.render_height >= 1, f"render_height: {self.render_height} must be >= 1")
        require(self.max_render_size >= 1, f"max_render_size: {self.max_render_size} must be >= 1")
        require(self.offsamples >= 0, f"offsamples: {self.offsamples} must be >= 0")
        require(self.shadowsize >= 0, f"shadowsize: {self.shadowsize} must be >= 0")
        require(
            self.no_fly_cutoff > 0.0 and finite(self.no_fly_cutoff),
            f"no_fly_cutoff: {self.no_fly_cutoff} must be a finite number > 0",
        )
        require(
            self.ground_margin >= 0.0 and finite(self.ground_margin),
            f"ground_margin: {self.ground_margin} must be a finite number >= 0",
        )
        require(
            self.ground_tile > 0.0 and finite(self.ground_tile),
            f"ground_tile: {self.ground_tile} must be a finite number > 0",
        )
        require(
            type(self.ground_grid) is int and self.ground_grid >= 1,
            f"ground_grid: {self.ground_grid!r} must be an integer >= 1",
        )
        require(
            0.0 < self.overview_fovy < math.pi,
            f"overview_fovy: {self.overview_fovy} must be in (0, pi) rad",
        )
        require(
            0.0 < self.overview_elevation <= math.pi / 2,
            f"overview_elevation: {self.overview_elevation} must be in (0, pi/2] rad",
        )
        require(
            self.near_clip > 0.0 and finite(self.near_clip),
            f"near_clip: {self.near_clip} must be a finite number > 0",
        )
        # The chase camera looks at the UAV with the world's z up: from straight above
        # or below its orientation is undefined.
        require(
            all(finite(v) for v in self.chase_offset)
            and math.hypot(self.chase_offset[0], self.chase_offset[1]) > 0.0,
            f"chase_offset: {self.chase_offset} must be finite and not vertical",
        )
        require(
            0.0 < self.chase_fovy < math.pi, f"chase_fovy: {self.chase_fovy} must be in (0, pi)"
        )
        require(
            self.pool_skin > 0.0 and finite(self.pool_skin),
            f"pool_skin: {self.pool_skin} must be a finite number > 0",
        )
        require(
            self.uav_reach > 0.0 and finite(self.uav_reach),
            f"uav_reach: {self.uav_reach} must be a finite number > 0",
        )
        require(
            self.sensed_range >= 0.0 and finite(self.sensed_range),
            f"sensed_range: {self.sensed_range} must be a finite number >= 0",
        )


@dataclass(frozen=True)
class World:
    """A scene compiled to MuJoCo.

    Attributes:
        scene: The scene it was built from.
        config: The build settings.
        spec: The spec it was compiled from (keep it to recompile after edits).
        model: The compiled model.
        pool: The slots of a culled world (None for the full world).
        sight_model: The sight world of a culled world built for a range sensor, in
            which rays are cast and no physics is stepped (:func:`build_sight_spec`);
            None otherwise.

    """

    scene: Scene
    config: WorldConfig
    spec: mujoco.MjSpec = field(repr=False)
    model: mujoco.MjModel = field(repr=False)
    pool: PoolSize | None = None
    sight_model: mujoco.MjModel | None = field(default=None, repr=False)


def uav_name(name: str) -> str:
    """Name of a quadrotor element after attachment, e.g. ``uav/motor_fl``."""
    return constants.UAV_PREFIX + name


def _look_at_quat(forward: np.ndarray, up_hint: np.ndarray) -> np.ndarray:
    """Camera orientation (w, x, y, z) looking along ``forward`` with ``up_hint`` up.

    A MuJoCo camera looks along its ``-z`` axis with ``+y`` up, so the frame is
    ``z = -f / |f|``, ``x = (f x up) / |f x up|``, ``y = z x x``.
    """
    z_axis = -forward / np.linalg.norm(forward)
    x_axis = np.cross(forward, up_hint)
    x_axis /= np.linalg.norm(x_axis)
    y_axis = np.cross(z_axis, x_axis)
    mat = np.column_stack([x_axis, y_axis, z_axis])
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, mat.reshape(-1))
    return quat


def overview_pose(
    target: np.ndarray, span: float, fovy: float, forward: np.ndarray | None = None
) -> np.ndarray:
    """Where an overview camera looking along ``forward`` frames ``span`` metres.

    The camera looks at ``(target_x, target_y, 0)`` from far enough that a square of
    ``span`` [m] fits its vertical field of view ``fovy`` [rad] (plus half of it again).
    ``forward`` (unit) defaults to the one of a world built with the default
    :class:`WorldConfig`.
    """
    if forward is None:
        elevation = WorldConfig.overview_elevation
        forward = np.array([0.0, math.cos(elevation), -math.sin(elevation)])
    reach = 0.5 * span
    distance = reach / math.tan(0.5 * fovy) + 0.5 * reach
    aim = np.array([float(target[0]), float(target[1]), 0.0])
    result: np.ndarray = aim - distance * np.asarray(forward, dtype=float)
    return result


def _configure_arena(spec: mujoco.MjSpec, scene: Scene, config: WorldConfig) -> None:
    """Size the ground, the overview camera, the extent and the rendering settings."""
    lo, hi = scene.lower, scene.upper
    size = hi - lo
    center = 0.5 * (lo + hi)
    diagonal = float(np.linalg.norm(size))

    spec.option.timestep = config.timestep
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)

    ground = spec.geom(constants.GROUND_GEOM)
    ground.size, ground.pos = _ground_plane(scene, config)
    ground.contype = constants.COLLISION_STATIC_BIT
    ground.conaffinity = constants.COLLISION_STATIC_BIT
    spec.material(ground.material).texrepeat = [
        1.0 / config.ground_tile,
        1.0 / config.ground_tile,
    ]

    # Overview: from the -y side, tilted down by overview_elevation, far enough that the
    # whole footprint fits the vertical field of view.
    span = max(float(size[0]), float(size[1]), float(size[2]))
    reach = 0.5 * span
    distance = reach / math.tan(0.5 * config.overview_fovy) + 0.5 * reach
    elevation = config.overview_elevation
    forward = np.array([0.0, math.cos(elevation), -math.sin(elevation)])
    camera = spec.camera(constants.OVERVIEW_CAMERA)
    camera.pos = overview_pose(center, span, config.overview_fovy, forward)
    camera.alt.type = mujoco.mjtOrientation.mjORIENTATION_QUAT  # ignore the XML's xyaxes
    camera.quat = _look_at_quat(forward, np.array([0.0, 0.0, 1.0]))
    camera.fovy = math.degrees(config.overview_fovy)

    # MuJoCo scales znear / zfar by the model extent; fix it so both are in metres.
    extent = max(diagonal, 1.0)
    spec.stat.extent = extent
    spec.stat.center = center
    spec.visual.map.znear = config.near_clip / extent
    spec.visual.map.zfar = (3.0 * diagonal + 2.0 * distance) / extent
    spec.visual.quality.offsamples = config.offsamples
    spec.visual.quality.shadowsize = config.shadowsize
    spec.visual.global_.offwidth = config.render_width
    spec.visual.global_.offheight = config.render_height


def _ground_plane(scene: Scene, config: WorldConfig) -> tuple[list[float], list[float]]:
    """The ground plane's MuJoCo ``size`` and ``pos`` [m] under ``scene``.

    Under a terrain the plane sits a little lower, so that the two never draw at the
    same depth (flat ground at z = 0 flickered); the bounds lie over the terrain.
    """
    lo, hi = scene.lower, scene.upper
    half_x = 0.5 * float(hi[0] - lo[0]) + config.ground_margin
    half_y = 0.5 * float(hi[1] - lo[1]) + config.ground_margin
    center = 0.5 * (lo + hi)
    z = -TERRAIN_PLANE_DROP if scene.terrain is not None else 0.0
    cell = max(config.ground_tile, max(half_x, half_y) / config.ground_grid)
    return [half_x, half_y, cell], [float(center[0]), float(center[1]), z]


def _add_obstacles(spec: mujoco.MjSpec, scene: Scene) -> None:
    """Trees, no-fly spheres and mocap movers (the full world)."""
    world = spec.worldbody
    for i, tree in enumerate(scene.cylinders):
        half_h = 0.5 * (tree.top - tree.base)
        world.add_geom(
            name=f"{constants.TREE_PREFIX}{i}",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[tree.radius, half_h, 0.0],
            pos=[tree.center[0], tree.center[1], tree.base + half_h],
            material=constants.TREE_MATERIAL,
            contype=constants.COLLISION_STATIC_BIT,
            conaffinity=constants.COLLISION_STATIC_BIT,
        )
    for i, sphere in enumerate(scene.spheres):
        world.add_geom(
            name=f"{constants.NO_FLY_PREFIX}{i}",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[sphere.radius, 0.0, 0.0],
            pos=list(sphere.center),
            material=constants.NO_FLY_MATERIAL,
            contype=0,
            conaffinity=0,
            group=constants.NO_FLY_GROUP,
        )
    _add_movers(spec, scene)


def terrain_texture(terrain: Terrain, max_size: int = 1024) -> np.ndarray:
    """RGB texture [0-255] of ``terrain``, coloured by height, shape (rows, cols, 3).

    Low ground green, slopes brown, the highest tenth pale, with a darker band every
    tenth of the height range (contour lines), so relief reads from above and in a
    chase view. At most ``max_size`` texels a side (the samples are strided).
    """
    h = terrain.heights
    step = max(1, math.ceil(max(h.shape) / max_size))
    h = h[::step, ::step]
    lo, hi = float(h.min()), float(h.max())
    s = (h - lo) / (hi - lo) if hi > lo else np.zeros_like(h)
    stops = np.array([0.0, 0.45, 0.8, 1.0])
    colours = np.array([[70, 120, 55], [120, 140, 70], [130, 105, 75], [225, 225, 215]], float)
    rgb = np.stack([np.interp(s, stops, colours[:, k]) for k in range(3)], axis=-1)
    band = (s * 10.0) % 1.0
    rgb *= np.where((band < 0.06)[..., None], 0.8, 1.0)
    out: np.ndarray = np.clip(rgb, 0, 255).astype(np.uint8)
    return out


def _add_terrain(spec: mujoco.MjSpec, scene: Scene, textured: bool = True) -> None:
    """The terrain as an hfield geom ``terrain`` (static) with a height-coloured texture.

    The geom sits at the grid's centre and the terrain's lowest sample; MuJoCo's
    ``size`` is (half the grid's x and y extent, the height span, a base reaching
    below ``z = 0``). Row ``i`` of the hfield is row ``i`` of the elevation (along +y).
    ``textured=False`` (the sight world): no texture, no material, no collision bits.
    """
    terrain = scene.terrain
    if terrain is None:
        return
    half_x = 0.5 * (terrain.cols - 1) * terrain.cell
    half_y = 0.5 * (terrain.rows - 1) * terrain.cell
    spec.add_hfield(
        name=constants.TERRAIN_GEOM,
        nrow=terrain.rows,
        ncol=terrain.cols,
        size=[half_x, half_y, terrain.span, terrain.base_z + 1.0],
        userdata=np.ascontiguousarray(terrain.normalized.ravel()),
    )
    pos = [terrain.origin[0] + half_x, terrain.origin[1] + half_y, terrain.base_z]
    if not textured:
        spec.worldbody.add_geom(name=constants.TERRAIN_GEOM, type=mujoco.mjtGeom.mjGEOM_HFIELD,
                                hfieldname=constants.TERRAIN_GEOM, pos=pos,
                                contype=0, conaffinity=0)
        return
    texture = terrain_texture(terrain)
    # A 2D texture's first row is drawn at the far (+y) side: flip so row 0 lies at -y.
    image = np.ascontiguousarray(texture[::-1])
    spec.add_texture(
        name=constants.TERRAIN_MATERIAL,
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        width=image.shape[1],
        height=image.shape[0],
        nchannel=3,
        data=image.ravel(),
    )
    material = spec.add_material(name=constants.TERRAIN_MATERIAL, reflectance=0.0)
    material.textures[int(mujoco.mjtTextureRole.mjTEXROLE_RGB)] = constants.TERRAIN_MATERIAL
    spec.worldbody.add_geom(
        name=constants.TERRAIN_GEOM,
        type=mujoco.mjtGeom.mjGEOM_HFIELD,
        hfieldname=constants.TERRAIN_GEOM,
        pos=pos,
        material=constants.TERRAIN_MATERIAL,
        contype=constants.COLLISION_STATIC_BIT,
        conaffinity=constants.COLLISION_STATIC_BIT,
    )


def _add_movers(spec: mujoco.MjSpec, scene: Scene) -> None:
    """Mocap movers (the same in the full and the culled world)."""
    rest = scene.mover_centers(0.0)
    for i, mover in enumerate(scene.moving_spheres):
        body = spec.worldbody.add_body(
            name=f"{constants.MOVER_PREFIX}{i}", mocap=True, pos=rest[i].tolist()
        )
        body.add_geom(
            name=f"{constants.MOVER_PREFIX}{i}",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[mover.radius, 0.0, 0.0],
            material=constants.MOVER_MATERIAL,
            contype=constants.COLLISION_MOVER_BIT,
            conaffinity=0,
        )


def _add_pool(spec: mujoco.MjSpec, scene: Scene, size: PoolSize) -> None:
    """The obstacle slots of a culled world, parked (the simulation fills them).

    A tree slot is a mocap body with one cylinder geom, compiled at the largest tree's
    size; a no-fly slot is a non-colliding world sphere. Both are hidden (groups
    ``TREE_SLOT_GROUP`` and ``NO_FLY_SLOT_GROUP``). The sight slots are not here: they
    are in the sight world (:func:`build_sight_spec`), which only rays meet.
    """
    world = spec.worldbody
    r_max, half_max, s_max = _slot_sizes(scene)
    for k in range(size.trees):
        body = world.add_body(
            name=f"{constants.TREE_SLOT_PREFIX}{k}", mocap=True, pos=[0.0, 0.0, -PARK_DEPTH]
        )
        body.add_geom(
            name=f"{constants.TREE_SLOT_PREFIX}{k}",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[r_max, half_max, 0.0],
            material=constants.TREE_MATERIAL,
            contype=constants.COLLISION_STATIC_BIT,
            conaffinity=constants.COLLISION_STATIC_BIT,
            group=constants.TREE_SLOT_GROUP,
        )
    _add_slot_spheres(spec, constants.NO_FLY_SLOT_PREFIX, size.no_fly, s_max)


def _slot_sizes(scene: Scene) -> tuple[float, float, float]:
    """A slot's compiled size [m]: the largest tree's radius and half height, sphere radius."""
    r_max = float(scene.cylinder_radii.max()) if len(scene.cylinders) else 1.0
    half_max = 0.5 * float(scene.cylinder_heights.max()) if len(scene.cylinders) else 1.0
    s_max = float(scene.sphere_radii.max()) if len(scene.spheres) else 1.0
    return r_max, half_max, s_max


def _add_slot_spheres(
    spec: mujoco.MjSpec, prefix: str, count: int, radius: float, material: bool = True
) -> None:
    """``count`` parked, hidden, non-colliding world spheres ``<prefix><k>``.

    With the no-fly material, or (``material=False``, the sight world) none.
    """
    for k in range(count):
        geom = spec.worldbody.add_geom(
            name=f"{prefix}{k}",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[radius, 0.0, 0.0],
            pos=[0.0, 0.0, -PARK_DEPTH],
            contype=0,
            conaffinity=0,
            group=constants.NO_FLY_SLOT_GROUP,
        )
        if material:
            geom.material = constants.NO_FLY_MATERIAL


def build_sight_spec(
    scene: Scene, config: WorldConfig | None = None
) -> mujoco.MjSpec | None:
    """The spec of the *sight world* of ``scene``'s culled world, or None if it has none.

    A culled world built for a range sensor (``config.sensed_range`` beyond
    ``uav_reach``) comes with a second, small model in which the sensor's rays are cast
    (:class:`~apfsa_mj.sim.lidar.Lidar`) and no physics is stepped: the ground and the
    terrain as in the world, every slot of the pool (``tree_slot_<k>``,
    ``nofly_slot_<k>``) and the sight slots (``tree_sight_<k>``, ``nofly_sight_<k>``,
    the obstacles beyond the UAV's reach and within the sensor's) as world geoms of the
    same types and groups (no materials: the rays see every geom that is not fully
    transparent, and none here is), and each mover as a world sphere ``mover_<i>``
    (placed where the world's mover is before each cast). No UAV, no sensor, and
    nothing but the ground with collision bits. The pool fills its slots in both
    models; the physics step pays for none of the sight slots (a geom of the stepped
    model costs its kinematics at every physics step, 8 per lidar reading at the
    defaults).
    """
    config = config or WorldConfig()
    size = world_pool(scene, config)
    if size is None or not size.sensed:
        return None
    spec = mujoco.MjSpec()  # no textures, materials, lights or cameras: quick to compile
    spec.modelname = _model_name(scene.name) + "_sight"
    world = spec.worldbody
    plane_size, plane_pos = _ground_plane(scene, config)
    # The ground keeps its collision bits (nothing is stepped here): MuJoCo gives the
    # world body a bounding volume only when one of its geoms collides, and without one
    # mj_multiRay neither drops far geoms nor culls by angle (every ray tests every geom).
    world.add_geom(name=constants.GROUND_GEOM, type=mujoco.mjtGeom.mjGEOM_PLANE,
                   size=plane_size, pos=plane_pos, contype=constants.COLLISION_STATIC_BIT,
                   conaffinity=constants.COLLISION_STATIC_BIT)
    _add_terrain(spec, scene, textured=False)
    rest = scene.mover_centers(0.0)
    for i, mover in enumerate(scene.moving_spheres):
        world.add_geom(
            name=f"{constants.MOVER_PREFIX}{i}",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[mover.radius, 0.0, 0.0],
            pos=rest[i].tolist(),
            contype=0,
            conaffinity=0,
        )
    r_max, half_max, s_max = _slot_sizes(scene)
    for prefix, count in (
        (constants.TREE_SLOT_PREFIX, size.trees),
        (constants.TREE_SIGHT_PREFIX, size.sight_trees),
    ):
        for k in range(count):
            world.add_geom(
                name=f"{prefix}{k}",
                type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                size=[r_max, half_max, 0.0],
                pos=[0.0, 0.0, -PARK_DEPTH],
                contype=0,
                conaffinity=0,
                group=constants.TREE_SLOT_GROUP,
            )
    _add_slot_spheres(spec, constants.NO_FLY_SLOT_PREFIX, size.no_fly, s_max, material=False)
    _add_slot_spheres(spec, constants.NO_FLY_SIGHT_PREFIX, size.sight_no_fly, s_max,
                      material=False)
    return spec


def _attach_uav(spec: mujoco.MjSpec, scene: Scene, config: WorldConfig) -> None:
    """Attach models/quadrotor.xml at the scene's start (prefix ``uav/``), add the chase camera.

    The chase camera ``chase`` is a ``trackcom`` camera of the UAV body: it keeps its
    offset from the UAV's centre of mass and its orientation in the world frame.
    """
    quad = mujoco.MjSpec.from_file(str(constants.QUADROTOR_XML))
    quad.option.timestep = spec.option.timestep  # the world's timestep wins, silently
    frame = spec.worldbody.add_frame(name=constants.UAV_ATTACH_FRAME)
    spec.attach(quad, prefix=constants.UAV_PREFIX, frame=frame)
    body = spec.body(uav_name(constants.UAV_BODY))
    body.pos = list(scene.start)
    for geom in body.find_all(mujoco.mjtObj.mjOBJ_GEOM):
        if geom.contype or geom.conaffinity:  # collision geoms also accept movers
            geom.contype = constants.COLLISION_STATIC_BIT
            geom.conaffinity = constants.COLLISION_STATIC_BIT | constants.COLLISION_MOVER_BIT
    offset = np.asarray(config.chase_offset, dtype=float)
    body.add_camera(
        name=constants.CHASE_CAMERA,
        mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM,
        pos=offset.tolist(),
        quat=_look_at_quat(-offset, np.array([0.0, 0.0, 1.0])).tolist(),
        fovy=math.degrees(config.chase_fovy),
    )


def _add_sensors(
    spec: mujoco.MjSpec, scene: Scene, config: WorldConfig, pool: PoolSize | None = None
) -> None:
    """Contact sensors (trees or tree slots, ground, movers) and no-fly distance sensors."""
    uav = uav_name(constants.UAV_BODY)
    contact = mujoco.mjtSensor.mjSENS_CONTACT
    params = [_CONTACT_FOUND, _CONTACT_REDUCE_NONE, 1]
    subtree = mujoco.mjtObj.mjOBJ_XBODY  # "subtree1" in MJCF
    if pool is None:
        trees = [
            (f"{constants.TREE_CONTACT_PREFIX}{i}", f"{constants.TREE_PREFIX}{i}")
            for i in range(len(scene.cylinders))
        ]
        no_fly = [
            (f"{constants.NO_FLY_DISTANCE_PREFIX}{i}", f"{constants.NO_FLY_PREFIX}{i}")
            for i in range(len(scene.spheres))
        ]
    else:
        trees = [
            (f"{constants.TREE_SLOT_CONTACT_PREFIX}{k}", f"{constants.TREE_SLOT_PREFIX}{k}")
            for k in range(pool.trees)
        ]
        no_fly = [
            (f"{constants.NO_FLY_SLOT_DISTANCE_PREFIX}{k}", f"{constants.NO_FLY_SLOT_PREFIX}{k}")
            for k in range(pool.no_fly)
        ]
    for name, geom in trees:
        spec.add_sensor(
            name=name,
            type=contact,
            objtype=subtree,
            objname=uav,
            reftype=mujoco.mjtObj.mjOBJ_GEOM,
            refname=geom,
            intprm=params,
        )
    spec.add_sensor(
        name=constants.GROUND_CONTACT_SENSOR,
        type=contact,
        objtype=subtree,
        objname=uav,
        reftype=mujoco.mjtObj.mjOBJ_GEOM,
        refname=constants.GROUND_GEOM,
        intprm=params,
    )
    if scene.terrain is not None:
        spec.add_sensor(
            name=constants.TERRAIN_CONTACT_SENSOR,
            type=contact,
            objtype=subtree,
            objname=uav,
            reftype=mujoco.mjtObj.mjOBJ_GEOM,
            refname=constants.TERRAIN_GEOM,
            intprm=params,
        )
    for i in range(len(scene.moving_spheres)):
        spec.add_sensor(
            name=f"{constants.MOVER_CONTACT_PREFIX}{i}",
            type=contact,
            objtype=subtree,
            objname=uav,
            reftype=mujoco.mjtObj.mjOBJ_BODY,
            refname=f"{constants.MOVER_PREFIX}{i}",
            intprm=params,
        )
    for name, geom in no_fly:
        spec.add_sensor(
            name=name,
            type=mujoco.mjtSensor.mjSENS_GEOMDIST,
            objtype=mujoco.mjtObj.mjOBJ_BODY,
            objname=uav,
            reftype=mujoco.mjtObj.mjOBJ_GEOM,
            refname=geom,
            cutoff=config.no_fly_cutoff,
        )


def build_spec(scene: Scene, config: WorldConfig | None = None) -> mujoco.MjSpec:
    """Compose the spec of ``scene``: arena, obstacles, quadrotor and sensors.

    Args:
        scene: The scene.
        config: Build settings (defaults: :class:`WorldConfig`).

    Returns:
        An uncompiled spec; edit it (e.g. delete a sensor) and compile it with
        :func:`compile_spec`, or use :func:`build_world` for both steps.

    """
    config = config or WorldConfig()
    spec = mujoco.MjSpec.from_file(str(constants.ARENA_XML))
    spec.modelname = _model_name(scene.name)
    _configure_arena(spec, scene, config)
    _add_terrain(spec, scene)
    pool = world_pool(scene, config)
    if pool is None:
        _add_obstacles(spec, scene)
    else:
        _add_movers(spec, scene)
        _add_pool(spec, scene, pool)
    _attach_uav(spec, scene, config)
    _add_sensors(spec, scene, config, pool)
    return spec


def world_pool(scene: Scene, config: WorldConfig) -> PoolSize | None:
    """The obstacle pool the world of ``scene`` has under ``config`` (None: full world)."""
    if not config.obstacle_pool:
        return None
    return pool_size(scene, config.pool_skin, config.uav_reach, config.sensed_range)


def _model_name(name: str) -> str:
    """Return ``name`` with unsafe characters replaced, for the model name."""
    safe = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in name)
    return safe or "scene"


def compile_spec(scene: Scene, spec: mujoco.MjSpec, config: WorldConfig | None = None) -> World:
    """Compile ``spec`` (built by :func:`build_spec` for ``scene``) into a :class:`World`."""
    config = config or WorldConfig()
    sight = build_sight_spec(scene, config)
    return World(
        scene=scene,
        config=config,
        spec=spec,
        model=spec.compile(),
        pool=world_pool(scene, config),
        sight_model=None if sight is None else sight.compile(),
    )


def build_world(scene: Scene, config: WorldConfig | None = None) -> World:
    """Build and compile the MuJoCo world of ``scene``.

    Args:
        scene: The scene.
        config: Build settings (defaults: :class:`WorldConfig`).

    Returns:
        The compiled :class:`World`.

    """
    config = config or WorldConfig()
    return compile_spec(scene, build_spec(scene, config), config)
