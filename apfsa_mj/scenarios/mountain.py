"""Fire in the mountains: seeded terrain scenes (``mountain:SEED``) and ``paper-mountain``.

The paper's task is detecting fire in the mountains (Section II-A). These scenes give the
ground relief (:mod:`apfsa_mj.scene.terrain`):

* ``mountain:SEED``: a 2 km x 1 km (2 km^2) range on a 10 m grid: a ridge across the
  middle with a saddle, hills and small-scale relief, forest on the slopes below the
  treeline (no trees on slopes steeper than 40 degrees), no-fly zones hanging over the
  terrain, the start in the western valley and the goal beyond the ridge in the eastern
  one, both 8 m above the ground in a clearing;
* ``paper-mountain``: ``paper-complex`` (Section IV) placed on a slope that rises 16 m
  along its diagonal route (with 1 m of waviness): the trees stand on the ground, the
  start, the goal, the no-fly zones and the moving spheres keep their heights above it.

Everything random comes from ``numpy.random.default_rng(seed)``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from apfsa_mj.scene import Cylinder, MovingSphere, Scene, Sphere
from apfsa_mj.scene.terrain import Terrain

__all__ = ["MountainConfig", "make_mountain", "mountain_scene", "paper_mountain_scene"]


@dataclasses.dataclass(frozen=True)
class MountainConfig:
    """The shape of a ``mountain:SEED`` scene (lengths in metres).

    Attributes:
        size_x: Extent along x (start to goal).
        size_y: Extent along y.
        cell: Terrain sample spacing.
        ridge_height: Range of the ridge's height above the valleys.
        ridge_width: Range of the ridge's Gaussian width (standard deviation).
        saddle_depth: Fraction of the ridge's height the saddle takes away.
        hills: Number of random hills.
        trees: Number of trees (drawn on slopes below the treeline).
        treeline: Trees grow below this fraction of the highest ground.
        max_tree_slope: Trees grow where the slope is below this (rise over run).
        no_fly: Number of no-fly spheres.
        start_agl: Height of the start and the goal above the ground.
        clearing: Radius of the clearing around the start and the goal (no trees).
        headroom: Height of the bounds above the highest ground.
        uav_radius: The UAV's bounding radius.
        min_agl: The flights' ``min_agl_m`` (the scene's ``"flight"`` section): planning
            and guidance keep this far above the ground.
    """

    size_x: float = 2000.0
    size_y: float = 1000.0
    cell: float = 10.0
    ridge_height: tuple[float, float] = (120.0, 180.0)
    ridge_width: tuple[float, float] = (110.0, 170.0)
    saddle_depth: float = 0.55
    hills: int = 6
    trees: int = 2000
    treeline: float = 0.8
    max_tree_slope: float = math.tan(math.radians(40.0))
    no_fly: int = 10
    start_agl: float = 8.0
    clearing: float = 40.0
    headroom: float = 80.0
    uav_radius: float = 0.3
    min_agl: float = 3.0


def _elevation(cfg: MountainConfig, rng: np.random.Generator) -> np.ndarray:
    """The samples [m], rows along y: valleys, a ridge with a saddle, hills, relief."""
    xs = np.arange(0.0, cfg.size_x + 0.5 * cfg.cell, cfg.cell)
    ys = np.arange(0.0, cfg.size_y + 0.5 * cfg.cell, cfg.cell)
    gx, gy = np.meshgrid(xs, ys)
    ridge_x = 0.5 * cfg.size_x + rng.uniform(-0.075, 0.075) * cfg.size_x
    height = rng.uniform(*cfg.ridge_height)
    width = rng.uniform(*cfg.ridge_width)
    saddle_y = rng.uniform(0.25, 0.75) * cfg.size_y
    saddle = 1.0 - cfg.saddle_depth * np.exp(-((gy - saddle_y) ** 2) / (2.0 * 120.0**2))
    bend = 60.0 * np.sin(2.0 * math.pi * gy / cfg.size_y + rng.uniform(0, 2 * math.pi))
    h = height * saddle * np.exp(-((gx - ridge_x - bend) ** 2) / (2.0 * width**2))
    for _ in range(cfg.hills):
        cx, cy = rng.uniform(0, cfg.size_x), rng.uniform(0, cfg.size_y)
        amp, sig = rng.uniform(15.0, 50.0), rng.uniform(70.0, 180.0)
        h += amp * np.exp(-((gx - cx) ** 2 + (gy - cy) ** 2) / (2.0 * sig**2))
    for _ in range(4):  # small-scale relief
        kx, ky = rng.uniform(0.01, 0.03, size=2)
        h += rng.uniform(1.0, 3.0) * np.sin(kx * gx + rng.uniform(0, 6.3)) * np.cos(
            ky * gy + rng.uniform(0, 6.3)
        )
    h += 5.0 + 10.0 * gy / cfg.size_y  # the valleys tilt gently
    return np.maximum(h, 0.0)


def make_mountain(seed: int, cfg: MountainConfig | None = None, name: str | None = None) -> Scene:
    """A ``mountain`` scene drawn with ``seed`` (see the module docstring)."""
    cfg = cfg or MountainConfig()
    rng = np.random.default_rng(seed)
    elevation = _elevation(cfg, rng)
    elevation.flags.writeable = False
    terrain = Terrain(origin=(0.0, 0.0), cell=cfg.cell, elevation=elevation)
    peak = terrain.peak
    margin = 50.0
    sy = rng.uniform(0.3, 0.7) * cfg.size_y
    gy = rng.uniform(0.3, 0.7) * cfg.size_y
    sx, gx = margin + 50.0, cfg.size_x - margin - 50.0
    start = (sx, sy, terrain.height_at(sx, sy) + cfg.start_agl)
    goal = (gx, gy, terrain.height_at(gx, gy) + cfg.start_agl)
    ends = np.array([start[:2], goal[:2]])

    # Trees: uniform draws kept on moderate slopes below the treeline, off the clearings.
    n_draw = cfg.trees * 4
    x = rng.uniform(0.0, cfg.size_x, n_draw)
    y = rng.uniform(0.0, cfg.size_y, n_draw)
    ground = terrain.height(x, y)
    step = 0.5 * cfg.cell
    slope = np.hypot(
        terrain.height(np.clip(x + step, 0, cfg.size_x), y)
        - terrain.height(np.clip(x - step, 0, cfg.size_x), y),
        terrain.height(x, np.clip(y + step, 0, cfg.size_y))
        - terrain.height(x, np.clip(y - step, 0, cfg.size_y)),
    ) / (2.0 * step)
    far = np.min(np.hypot(x[:, None] - ends[None, :, 0], y[:, None] - ends[None, :, 1]), axis=1)
    keep = np.flatnonzero(
        (ground < cfg.treeline * peak) & (slope < cfg.max_tree_slope) & (far > cfg.clearing)
    )[: cfg.trees]
    radius = rng.uniform(0.3, 0.6, len(keep))
    height = rng.uniform(8.0, 22.0, len(keep))
    trees = tuple(
        Cylinder(center=(float(x[k]), float(y[k])), radius=float(r), height=float(h))
        for k, r, h in zip(keep.tolist(), radius.tolist(), height.tolist(), strict=True)
    )

    spheres: list[Sphere] = []
    while len(spheres) < cfg.no_fly:
        r = rng.uniform(25.0, 45.0)
        cx = rng.uniform(0.15, 0.85) * cfg.size_x
        cy = rng.uniform(0.1, 0.9) * cfg.size_y
        if np.min(np.hypot(ends[:, 0] - cx, ends[:, 1] - cy)) < r + 80.0:
            continue
        cz = terrain.height_at(cx, cy) + rng.uniform(15.0, 50.0)
        spheres.append(Sphere(center=(cx, cy, cz), radius=r))
    top = peak + cfg.headroom
    return Scene(
        name=name or f"mountain:{seed}",
        bounds=((0.0, 0.0, 0.0), (cfg.size_x, cfg.size_y, top)),
        uav_radius=cfg.uav_radius,
        start=start,
        goal=goal,
        cylinders=trees,
        spheres=tuple(spheres),
        terrain=terrain,
        # The 3D hint grid of APF-SA+ over a 2 km x 1 km x 250 m box at its default 2 m
        # cell would be refused (6e7 nodes); 5 m cells are 4e6.
        planner_overrides={"apfsa-plus": {"hint_cell": 5.0, "hint_fine_cell": 2.5}},
        flight_overrides={"min_agl_m": cfg.min_agl},
    )


def mountain_scene(seed: int) -> Scene:
    """``mountain:SEED``: a 2 km^2 range, a ridge between the start and the goal."""
    return make_mountain(seed)


def _slope(x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
    """The ground of ``paper-mountain`` [m]: 16 m of rise along the diagonal, 1 m waves."""
    xa, ya = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    result: np.ndarray = 1.5 + 16.0 * (xa + ya) / 400.0 + np.sin(xa / 23.0) * np.cos(ya / 31.0)
    return result


def paper_mountain_scene() -> Scene:
    """``paper-mountain``: ``paper-complex`` on a slope (see the module docstring)."""
    from apfsa_mj.scenarios.paper import complex_scene

    base = complex_scene()
    cell = 2.0
    lo, hi = base.lower, base.upper
    xs = np.arange(lo[0], hi[0] + 0.5 * cell, cell)
    ys = np.arange(lo[1], hi[1] + 0.5 * cell, cell)
    gx, gy = np.meshgrid(xs, ys)
    elevation = np.maximum(_slope(gx, gy), 0.0)
    elevation.flags.writeable = False
    terrain = Terrain(origin=(float(lo[0]), float(lo[1])), cell=cell, elevation=elevation)

    def lifted(p: tuple[float, float, float]) -> tuple[float, float, float]:
        return (p[0], p[1], p[2] + terrain.height_at(p[0], p[1]))

    movers = tuple(
        MovingSphere(center=lifted(m.center), radius=m.radius, motion=m.motion)
        for m in base.moving_spheres
    )
    spheres = tuple(Sphere(center=lifted(s.center), radius=s.radius) for s in base.spheres)
    return dataclasses.replace(
        base,
        name="paper-mountain",
        bounds=(base.bounds[0], (base.bounds[1][0], base.bounds[1][1],
                                 base.bounds[1][2] + terrain.peak)),
        start=lifted(base.start),
        goal=lifted(base.goal),
        spheres=spheres,
        moving_spheres=movers,
        terrain=terrain,
    )
