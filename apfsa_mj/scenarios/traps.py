"""Seeded trap scenes: the wide local minima a rescue drone meets (beyond the paper).

The paper's simulated-annealing escape leaves a *small* local minimum: a random jump of
a few metres breaks the force balance. These families are built so that the minimum of
the potential field is *wide*: leaving it takes tens of metres of motion away from the
goal. Every family is seeded (``prefix:SEED``; the same seed always gives the same
scene), keeps a path from start to goal (gaps are wider than ``2 (uav_radius +
margin)``, walls that do not have gaps leave the box open at one end at least) and keeps
the start and goal outside every inflated obstacle.

* ``wall:SEED``: a wall of overlapping full-height trees (``height`` = the box ceiling,
  so it cannot be flown over) across the start-goal line, 40-90 m long, with open ends.
* ``wall-gap:SEED``: the same wall spanning the whole box, with 1-3 gaps away from the
  straight line.
* ``cup:SEED``: a concave cup of overlapping no-fly spheres, deeper than a hemisphere,
  opening towards the start and centred on the straight line.
* ``gauntlet:SEED``: 3-4 staggered full-width walls of full-height trees, each with one
  gap, on alternating sides of the straight line.
* ``dense:SEED``: a dense full-height forest (700 trunks, a third of them in clumps of
  touching trees), every two clumps at least ``min_gap`` apart so that the free space
  stays connected.

Walls are lines of trees whose neighbouring centres are ``overlap (r_i + r_j)`` apart
(``overlap < 1``: the trunks intersect), so no UAV fits between them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from apfsa_mj.config import require
from apfsa_mj.scene import Cylinder, Scene, Sphere

__all__ = [
    "CupConfig",
    "DenseConfig",
    "GauntletConfig",
    "WallConfig",
    "cup_scene",
    "dense_scene",
    "gauntlet_scene",
    "make_cup",
    "make_dense",
    "make_gauntlet",
    "make_wall",
    "wall_gap_scene",
    "wall_scene",
]

# Decorrelate the families' random streams (``wall:3`` and ``cup:3`` share no draws).
_SALT = {"wall": 101, "wall-gap": 102, "cup": 103, "gauntlet": 104, "dense": 105}

Disc = tuple[float, float, float]  # (x, y, radius) footprint of a tree [m]


def _rng(family: str, seed: int) -> np.random.Generator:
    return np.random.default_rng([_SALT[family], seed])


def _r3(value: float) -> float:
    return round(float(value), 3)


def _tree(x: float, y: float, radius: float, height: float) -> Cylinder:
    return Cylinder(center=(_r3(x), _r3(y)), radius=_r3(radius), height=_r3(height))


@dataclass(frozen=True)
class RouteConfig:
    """Where start and goal are drawn (opposite corners of the box, like ``forest``).

    Attributes:
        size: Box extent ``(l_x, l_y, l_z)`` [m]; the box starts at the origin.
        start_xy: Range of the start's ``x`` and ``y`` [m].
        goal_xy: Range of the goal's ``x`` and ``y`` [m].
        altitude: Range of the start and goal heights [m].
        uav_radius: UAV bounding radius [m].
    """

    size: tuple[float, float, float] = (200.0, 200.0, 20.0)
    start_xy: tuple[float, float] = (8.0, 25.0)
    goal_xy: tuple[float, float] = (175.0, 192.0)
    altitude: tuple[float, float] = (3.0, 10.0)
    uav_radius: float = 0.3

    def __post_init__(self) -> None:
        """Check the ranges."""
        require(all(s > 0.0 for s in self.size), f"size {self.size} must be > 0")
        require(self.uav_radius >= 0.0, f"uav_radius {self.uav_radius} must be >= 0")
        require(
            0.0 < self.altitude[0] <= self.altitude[1] < self.size[2],
            f"altitude {self.altitude} must lie inside the box height",
        )


def _route(rng: np.random.Generator, cfg: RouteConfig) -> tuple[np.ndarray, np.ndarray]:
    """Draw ``(start, goal)`` [m], shape (3,) each."""
    start = np.array([*rng.uniform(*cfg.start_xy, 2), rng.uniform(*cfg.altitude)])
    goal = np.array([*rng.uniform(*cfg.goal_xy, 2), rng.uniform(*cfg.altitude)])
    return np.round(start, 3), np.round(goal, 3)


def _line_of_trees(
    rng: np.random.Generator,
    origin: np.ndarray,
    axis: np.ndarray,
    s_from: float,
    s_to: float,
    radius: tuple[float, float],
    overlap: float,
    gaps: list[tuple[float, float]],
) -> list[Disc]:
    """Footprints of overlapping trees along ``origin + s axis`` for ``s`` in the range.

    Neighbouring centres are ``overlap (r_i + r_j)`` apart; at each gap ``(s_gap,
    width)`` the surfaces of the two trees beside it are ``width`` apart [m] instead.
    """
    out: list[Disc] = []
    pending = sorted(gaps)
    s = s_from
    r_prev = float(rng.uniform(*radius))
    out.append((*(origin + s * axis), r_prev))
    while s < s_to:
        r = float(rng.uniform(*radius))
        step = overlap * (r_prev + r)
        if pending and s + step + r > pending[0][0] - 0.5 * pending[0][1]:
            width = pending.pop(0)[1]
            step = r_prev + width + r
        s += step
        out.append((*(origin + s * axis), r))
        r_prev = r
    return out


def _far_from(xy: np.ndarray, r: float, discs: list[Disc], gap: float) -> bool:
    """Whether a disc at ``xy`` of radius ``r`` keeps ``gap`` [m] from every disc."""
    return all(math.hypot(xy[0] - x, xy[1] - y) >= r + rr + gap for x, y, rr in discs)


def _background(
    rng: np.random.Generator,
    count: int,
    size: tuple[float, float, float],
    radius: tuple[float, float],
    height: tuple[float, float],
    keep_out: list[Disc],
    gap: float,
) -> list[Cylinder]:
    """Ordinary trees (shorter than the box) that keep ``gap`` from ``keep_out`` and each other."""
    trees: list[Cylinder] = []
    placed: list[Disc] = []
    attempts = 0
    while len(trees) < count and attempts < 200 * max(count, 1):
        attempts += 1
        r = float(rng.uniform(*radius))
        xy = rng.uniform([r, r], [size[0] - r, size[1] - r])
        h = float(rng.uniform(*height))
        if not (_far_from(xy, r, keep_out, gap) and _far_from(xy, r, placed, gap)):
            continue
        placed.append((float(xy[0]), float(xy[1]), r))
        trees.append(_tree(xy[0], xy[1], r, h))
    return trees


def _endpoint_discs(start: np.ndarray, goal: np.ndarray, clearance: float) -> list[Disc]:
    return [(float(start[0]), float(start[1]), clearance), (float(goal[0]), float(goal[1]),
                                                             clearance)]


# ----------------------------------------------------------------------------------------
# Walls across the start-goal line
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class WallConfig:
    """A wall of overlapping full-height trees across the start-goal line.

    Attributes:
        route: Box, start and goal.
        length: Range of the wall's length [m] (ignored with ``span_box``).
        position: Range of the fraction of the route at which the wall crosses it.
        offset: Range of the wall's centre offset from the crossing point, as a fraction
            of its length (the line crosses the wall away from its middle).
        tilt_deg: The wall is perpendicular to the route within this angle [deg].
        tree_radius: Range of the wall trees' radii [m].
        overlap: Centre spacing of neighbouring wall trees over the sum of their radii,
            in (0, 1): below 1 the trunks intersect.
        span_box: Extend the wall across the whole box (then only its gaps let through).
        gaps: Range of the number of gaps.
        gap_width: Range of a gap's width between the tree surfaces [m].
        gap_offset: Range of a gap's distance from the crossing point along the wall [m].
        gap_spacing: Least distance between two gaps along the wall [m].
        margin: Clearance [m] beyond ``uav_radius`` a gap must offer on both sides:
            ``gap_width`` is at least ``2 (uav_radius + margin)``.
        side_clearance: An open wall end keeps this distance from the box sides [m].
        background: Number of ordinary (shorter) trees elsewhere.
        background_radius: Their radii [m].
        background_height: Their heights [m].
        background_gap: Least gap between a background tree and any other tree [m].
        endpoint_clearance: Free radius around start and goal [m].
    """

    route: RouteConfig = RouteConfig()
    length: tuple[float, float] = (40.0, 90.0)
    position: tuple[float, float] = (0.35, 0.65)
    offset: tuple[float, float] = (-0.3, 0.3)
    tilt_deg: float = 25.0
    tree_radius: tuple[float, float] = (0.8, 1.3)
    overlap: float = 0.75
    span_box: bool = False
    gaps: tuple[int, int] = (0, 0)
    gap_width: tuple[float, float] = (3.0, 4.5)
    gap_offset: tuple[float, float] = (10.0, 50.0)
    gap_spacing: float = 15.0
    margin: float = 1.0
    side_clearance: float = 10.0
    background: int = 40
    background_radius: tuple[float, float] = (0.4, 1.5)
    background_height: tuple[float, float] = (8.0, 19.0)
    background_gap: float = 4.0
    endpoint_clearance: float = 5.0

    def __post_init__(self) -> None:
        """Check the ranges."""
        require(0.0 < self.overlap < 1.0, f"overlap {self.overlap} must be in (0, 1)")
        require(
            self.gap_width[0] >= 2.0 * (self.route.uav_radius + self.margin),
            f"gap_width {self.gap_width} must be >= 2 (uav_radius + margin)",
        )
        require(0 <= self.gaps[0] <= self.gaps[1], f"gaps {self.gaps} must be a range >= 0")
        require(
            0.0 < self.length[0] <= self.length[1], f"length {self.length} must be a range > 0"
        )


def make_wall(seed: int, cfg: WallConfig, family: str, name: str) -> Scene:
    """Draw a wall scene with ``seed`` (see :class:`WallConfig`)."""
    rng = _rng(family, seed)
    route = cfg.route
    lx, ly, lz = route.size
    start, goal = _route(rng, route)
    d = goal[:2] - start[:2]
    d /= np.linalg.norm(d)
    tilt = math.radians(float(rng.uniform(-cfg.tilt_deg, cfg.tilt_deg)))
    normal = np.array([-d[1], d[0]])
    axis = math.cos(tilt) * normal + math.sin(tilt) * d
    cross = start[:2] + float(rng.uniform(*cfg.position)) * (goal[:2] - start[:2])
    r_max = cfg.tree_radius[1]
    if cfg.span_box:
        # The chord of the wall's line through the box, extended past the sides.
        ts = []
        for k, size in ((0, lx), (1, ly)):
            if abs(axis[k]) > 1e-12:
                ts += [(0.0 - cross[k]) / axis[k], (size - cross[k]) / axis[k]]
        inside = [t for t in ts if np.all(cross + t * axis >= -1e-9)
                  and np.all(cross + t * axis <= np.array([lx, ly]) + 1e-9)]
        s_from, s_to = min(inside) - r_max, max(inside) + r_max
    else:
        length = float(rng.uniform(*cfg.length))
        centre = float(rng.uniform(*cfg.offset)) * length
        s_from, s_to = centre - 0.5 * length, centre + 0.5 * length
    gaps: list[tuple[float, float]] = []
    n_gaps = int(rng.integers(cfg.gaps[0], cfg.gaps[1] + 1))
    tries = 0
    while len(gaps) < n_gaps and tries < 100:
        tries += 1
        s = float(rng.choice([-1.0, 1.0]) * rng.uniform(*cfg.gap_offset))
        if not (s_from + 5.0 < s < s_to - 5.0):
            continue
        if any(abs(s - g) < cfg.gap_spacing for g, _ in gaps):
            continue
        gaps.append((s, float(rng.uniform(*cfg.gap_width))))
    discs = _line_of_trees(rng, cross, axis, s_from, s_to, cfg.tree_radius, cfg.overlap, gaps)
    if not cfg.span_box:
        # Open ends stay away from the box sides, so the wall can be flown around.
        keep = cfg.side_clearance
        discs = [
            (x, y, r) for x, y, r in discs
            if keep + r <= x <= lx - keep - r and keep + r <= y <= ly - keep - r
        ]
    ends = _endpoint_discs(start, goal, cfg.endpoint_clearance)
    discs = [(x, y, r) for x, y, r in discs if _far_from(np.array([x, y]), r, ends, 0.0)]
    wall = [_tree(x, y, r, lz) for x, y, r in discs]
    background = _background(
        rng, cfg.background, route.size, cfg.background_radius, cfg.background_height,
        discs + ends, cfg.background_gap,
    )
    return Scene(
        name=name,
        bounds=((0.0, 0.0, 0.0), (lx, ly, lz)),
        uav_radius=route.uav_radius,
        start=(float(start[0]), float(start[1]), float(start[2])),
        goal=(float(goal[0]), float(goal[1]), float(goal[2])),
        cylinders=tuple(wall + background),
    )


def wall_scene(seed: int) -> Scene:
    """The ``wall:SEED`` family: a 40-90 m wall of full-height trees with open ends."""
    return make_wall(seed, WallConfig(), "wall", f"wall:{seed}")


def wall_gap_scene(seed: int) -> Scene:
    """The ``wall-gap:SEED`` family: a wall across the whole box with 1-3 gaps."""
    cfg = WallConfig(span_box=True, gaps=(1, 3))
    return make_wall(seed, cfg, "wall-gap", f"wall-gap:{seed}")


# ----------------------------------------------------------------------------------------
# Concave cup of no-fly spheres
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CupConfig:
    """A cup of overlapping no-fly spheres opening towards the start.

    The sphere centres lie on the part of a sphere of radius ``cup_radius`` around a
    point of the straight line within ``half_angle`` of the direction to the goal
    (``> 90`` deg: deeper than a hemisphere), at the spacing ``spacing r_s`` of a
    Fibonacci lattice, so the spheres overlap and the shell has no hole the UAV fits
    through.

    Attributes:
        route: Box, start and goal.
        position: Range of the fraction of the route at the cup's centre.
        cup_radius: Range of the radius of the centres' shell [m].
        sphere_radius: Range of the no-fly spheres' radius ``r_s`` [m].
        half_angle_deg: Range of the cup's half-angle around its axis [deg].
        spacing: Lattice spacing over ``r_s`` (< sqrt(3): the shell is closed).
        background: Number of ordinary trees elsewhere.
        background_radius: Their radii [m].
        background_height: Their heights [m].
        background_gap: Least gap between a tree and the cup or another tree [m].
        endpoint_clearance: Free radius around start and goal [m].
    """

    route: RouteConfig = RouteConfig(altitude=(6.0, 10.0))
    position: tuple[float, float] = (0.4, 0.6)
    cup_radius: tuple[float, float] = (10.0, 16.0)
    sphere_radius: tuple[float, float] = (2.5, 4.0)
    half_angle_deg: tuple[float, float] = (100.0, 120.0)
    spacing: float = 1.2
    background: int = 40
    background_radius: tuple[float, float] = (0.4, 1.5)
    background_height: tuple[float, float] = (8.0, 19.0)
    background_gap: float = 4.0
    endpoint_clearance: float = 5.0

    def __post_init__(self) -> None:
        """Check the ranges."""
        require(0.0 < self.spacing < math.sqrt(3.0), f"spacing {self.spacing} must be < sqrt 3")
        require(
            90.0 < self.half_angle_deg[0] <= self.half_angle_deg[1] < 180.0,
            f"half_angle_deg {self.half_angle_deg} must lie in (90, 180)",
        )


def make_cup(seed: int, cfg: CupConfig, name: str) -> Scene:
    """Draw a cup scene with ``seed`` (see :class:`CupConfig`)."""
    rng = _rng("cup", seed)
    route = cfg.route
    lx, ly, lz = route.size
    start, goal = _route(rng, route)
    centre = start + float(rng.uniform(*cfg.position)) * (goal - start)
    axis = goal - start
    axis /= np.linalg.norm(axis)
    radius = float(rng.uniform(*cfg.cup_radius))
    r_s = float(rng.uniform(*cfg.sphere_radius))
    cos_max = math.cos(math.radians(float(rng.uniform(*cfg.half_angle_deg))))
    # Fibonacci lattice on the whole sphere with about the requested spacing.
    cell = cfg.spacing * r_s
    n = max(8, math.ceil(4.0 * math.pi * radius * radius / (0.5 * math.sqrt(3.0) * cell**2)))
    k = np.arange(n) + 0.5
    polar = np.arccos(1.0 - 2.0 * k / n)
    azimuth = math.pi * (1.0 + math.sqrt(5.0)) * k
    dirs = np.stack(
        [np.cos(azimuth) * np.sin(polar), np.sin(azimuth) * np.sin(polar), np.cos(polar)],
        axis=1,
    )
    dirs = dirs[dirs @ axis >= cos_max]
    centres = centre + radius * dirs
    # Spheres wholly below the ground or above the ceiling change nothing.
    keep = (centres[:, 2] > -r_s) & (centres[:, 2] < lz + r_s)
    spheres = tuple(
        Sphere(center=(_r3(c[0]), _r3(c[1]), _r3(c[2])), radius=_r3(r_s)) for c in centres[keep]
    )
    ends = _endpoint_discs(start, goal, cfg.endpoint_clearance)
    cup_disc: Disc = (float(centre[0]), float(centre[1]), radius + r_s)
    trees = _background(
        rng, cfg.background, route.size, cfg.background_radius, cfg.background_height,
        [*ends, cup_disc], cfg.background_gap,
    )
    return Scene(
        name=name,
        bounds=((0.0, 0.0, 0.0), (lx, ly, lz)),
        uav_radius=route.uav_radius,
        start=(float(start[0]), float(start[1]), float(start[2])),
        goal=(float(goal[0]), float(goal[1]), float(goal[2])),
        cylinders=tuple(trees),
        spheres=spheres,
    )


def cup_scene(seed: int) -> Scene:
    """The ``cup:SEED`` family: a cup of no-fly spheres on the line, open to the start."""
    return make_cup(seed, CupConfig(), f"cup:{seed}")


# ----------------------------------------------------------------------------------------
# Staggered walls
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GauntletConfig:
    """Staggered full-width walls of full-height trees, one gap each, alternating sides.

    The route runs along ``x``; wall ``i`` stands at ``x_i`` across the whole box
    (``y`` from 0 to ``l_y``, its end trees past the sides) with one gap centred at
    ``l_y / 2 +- gap_offset``, the sign alternating from wall to wall.

    Attributes:
        size: Box extent [m].
        start_y: Range of the start's (and the goal's) ``y`` [m].
        start_x: ``x`` of the start; the goal is at ``l_x - start_x`` [m].
        altitude: Range of the start and goal heights [m].
        uav_radius: UAV bounding radius [m].
        walls: Range of the number of walls.
        first_wall: ``x`` of the first wall [m]; the others are spread evenly up to
            ``l_x - first_wall``.
        jitter: Each wall's ``x`` moves by up to this [m].
        gap_offset: Range of a gap's distance from the box's mid-line [m].
        gap_width: Range of a gap's width between the tree surfaces [m].
        margin: Clearance beyond ``uav_radius`` a gap offers on both sides [m].
        tree_radius: Range of the wall trees' radii [m].
        overlap: Centre spacing over the sum of neighbouring radii, in (0, 1).
    """

    size: tuple[float, float, float] = (240.0, 100.0, 20.0)
    start_y: tuple[float, float] = (40.0, 60.0)
    start_x: float = 10.0
    altitude: tuple[float, float] = (3.0, 10.0)
    uav_radius: float = 0.3
    walls: tuple[int, int] = (3, 4)
    first_wall: float = 55.0
    jitter: float = 4.0
    gap_offset: tuple[float, float] = (12.0, 32.0)
    gap_width: tuple[float, float] = (3.0, 4.5)
    margin: float = 1.0
    tree_radius: tuple[float, float] = (0.8, 1.3)
    overlap: float = 0.75

    def __post_init__(self) -> None:
        """Check the ranges."""
        require(0.0 < self.overlap < 1.0, f"overlap {self.overlap} must be in (0, 1)")
        require(
            self.gap_width[0] >= 2.0 * (self.uav_radius + self.margin),
            f"gap_width {self.gap_width} must be >= 2 (uav_radius + margin)",
        )
        require(1 <= self.walls[0] <= self.walls[1], f"walls {self.walls} must be >= 1")
        require(
            self.gap_offset[1] + self.gap_width[1] < 0.5 * self.size[1],
            "gaps must lie inside the box",
        )


def make_gauntlet(seed: int, cfg: GauntletConfig, name: str) -> Scene:
    """Draw a gauntlet scene with ``seed`` (see :class:`GauntletConfig`)."""
    rng = _rng("gauntlet", seed)
    lx, ly, lz = cfg.size
    start = np.array([cfg.start_x, rng.uniform(*cfg.start_y), rng.uniform(*cfg.altitude)])
    goal = np.array([lx - cfg.start_x, rng.uniform(*cfg.start_y), rng.uniform(*cfg.altitude)])
    start, goal = np.round(start, 3), np.round(goal, 3)
    n = int(rng.integers(cfg.walls[0], cfg.walls[1] + 1))
    xs = np.linspace(cfg.first_wall, lx - cfg.first_wall, n)
    side = float(rng.choice([-1.0, 1.0]))
    r_max = cfg.tree_radius[1]
    trees: list[Cylinder] = []
    for i, x in enumerate(xs):
        x_wall = float(x + rng.uniform(-cfg.jitter, cfg.jitter))
        gap_y = 0.5 * ly + side * (1.0 if i % 2 == 0 else -1.0) * float(
            rng.uniform(*cfg.gap_offset)
        )
        width = float(rng.uniform(*cfg.gap_width))
        discs = _line_of_trees(
            rng, np.array([x_wall, 0.0]), np.array([0.0, 1.0]), -r_max, ly + r_max,
            cfg.tree_radius, cfg.overlap, [(gap_y, width)],
        )
        trees += [_tree(xx, yy, r, lz) for xx, yy, r in discs]
    return Scene(
        name=name,
        bounds=((0.0, 0.0, 0.0), (lx, ly, lz)),
        uav_radius=cfg.uav_radius,
        start=(float(start[0]), float(start[1]), float(start[2])),
        goal=(float(goal[0]), float(goal[1]), float(goal[2])),
        cylinders=tuple(trees),
    )


def gauntlet_scene(seed: int) -> Scene:
    """The ``gauntlet:SEED`` family: 3-4 staggered walls, one gap each."""
    return make_gauntlet(seed, GauntletConfig(), f"gauntlet:{seed}")


# ----------------------------------------------------------------------------------------
# Dense full-height forest
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DenseConfig:
    """A dense forest of full-height trees, partly in clumps of touching trunks.

    A clump is a short chain of overlapping trunks (centre spacing ``overlap (r_i +
    r_j)``) in a random direction. Trunks of different clumps (a single tree is a clump
    of one) keep at least ``min_gap`` between their surfaces, which is wider than
    ``2 (uav_radius + margin)``, so the free space between the clumps is connected.

    Attributes:
        route: Box, start and goal.
        trees: Number of trunks.
        tree_radius: Range of the radii [m].
        clump_fraction: Fraction of the trunks that are in clumps.
        clump_size: Range of the trunks per clump.
        overlap: Centre spacing over the sum of radii within a clump, in (0, 1).
        min_gap: Least gap between trunks of different clumps [m].
        margin: Clearance beyond ``uav_radius`` each such gap offers on both sides [m].
        side_gap: Least gap between a trunk and the box sides [m].
        endpoint_clearance: Free radius around start and goal [m].
    """

    route: RouteConfig = RouteConfig()
    trees: int = 700
    tree_radius: tuple[float, float] = (0.4, 1.2)
    clump_fraction: float = 0.35
    clump_size: tuple[int, int] = (3, 5)
    overlap: float = 0.8
    min_gap: float = 2.2
    margin: float = 0.5
    side_gap: float = 2.2
    endpoint_clearance: float = 5.0

    def __post_init__(self) -> None:
        """Check the ranges."""
        require(
            self.min_gap >= 2.0 * (self.route.uav_radius + self.margin),
            f"min_gap {self.min_gap} must be >= 2 (uav_radius + margin)",
        )
        require(0.0 < self.overlap < 1.0, f"overlap {self.overlap} must be in (0, 1)")
        require(0.0 <= self.clump_fraction <= 1.0, "clump_fraction must be in [0, 1]")
        require(1 <= self.clump_size[0] <= self.clump_size[1], "clump_size must be >= 1")


def make_dense(seed: int, cfg: DenseConfig, name: str) -> Scene:
    """Draw a dense forest with ``seed`` (see :class:`DenseConfig`)."""
    rng = _rng("dense", seed)
    route = cfg.route
    lx, ly, lz = route.size
    start, goal = _route(rng, route)
    ends = _endpoint_discs(start, goal, cfg.endpoint_clearance)
    placed: list[Disc] = []
    # Spatial hash of the placed trunks for the gap test (cells of 8 m).
    cell = 8.0
    buckets: dict[tuple[int, int], list[Disc]] = {}

    def near(x: float, y: float) -> list[Disc]:
        i, j = int(x // cell), int(y // cell)
        return [d for di in (-1, 0, 1) for dj in (-1, 0, 1)
                for d in buckets.get((i + di, j + dj), ())]

    def fits(group: list[Disc]) -> bool:
        for x, y, r in group:
            lo = r + cfg.side_gap
            if not (lo <= x <= lx - lo and lo <= y <= ly - lo):
                return False
            if not _far_from(np.array([x, y]), r, ends, 0.0):
                return False
            if not _far_from(np.array([x, y]), r, near(x, y), cfg.min_gap):
                return False
        return True

    attempts = 0
    while len(placed) < cfg.trees and attempts < 60 * cfg.trees:
        attempts += 1
        size = 1
        if rng.random() < cfg.clump_fraction:
            size = int(rng.integers(cfg.clump_size[0], cfg.clump_size[1] + 1))
        size = min(size, cfg.trees - len(placed))
        r = float(rng.uniform(*cfg.tree_radius))
        xy = rng.uniform([0.0, 0.0], [lx, ly])
        heading = float(rng.uniform(0.0, 2.0 * math.pi))
        group: list[Disc] = [(float(xy[0]), float(xy[1]), r)]
        for _ in range(size - 1):
            heading += float(rng.uniform(-0.6, 0.6))
            r_next = float(rng.uniform(*cfg.tree_radius))
            step = cfg.overlap * (group[-1][2] + r_next)
            x, y, _ = group[-1]
            group.append((x + step * math.cos(heading), y + step * math.sin(heading), r_next))
        if not fits(group):
            continue
        for d in group:
            placed.append(d)
            buckets.setdefault((int(d[0] // cell), int(d[1] // cell)), []).append(d)
    return Scene(
        name=name,
        bounds=((0.0, 0.0, 0.0), (lx, ly, lz)),
        uav_radius=route.uav_radius,
        start=(float(start[0]), float(start[1]), float(start[2])),
        goal=(float(goal[0]), float(goal[1]), float(goal[2])),
        cylinders=tuple(_tree(x, y, r, lz) for x, y, r in placed),
    )


def dense_scene(seed: int) -> Scene:
    """The ``dense:SEED`` family: 700 full-height trunks, a third in clumps."""
    return make_dense(seed, DenseConfig(), f"dense:{seed}")
