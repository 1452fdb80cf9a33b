"""Seeded random forests in the paper's 200 m x 200 m x 20 m box."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from apfsa_mj.scene import (
    Cylinder,
    MovingSphere,
    Scene,
    SinusoidMotion,
    Sphere,
)


@dataclass(frozen=True)
class ForestConfig:
    """How a random forest is drawn.

    Attributes:
        size: Box extent ``(l_x, l_y, l_z)`` [m]; the box starts at the origin.
        start: Start position [m].
        goal: Goal position [m].
        trees: Number of trees.
        tree_radius: Range of tree radii [m].
        tree_height: Range of tree heights [m].
        tree_gap: Minimum free gap between two trunks [m].
        no_fly: Number of static no-fly spheres.
        no_fly_radius: Range of their radii [m].
        no_fly_altitude: Range of their centre heights [m].
        endpoint_clearance: Free radius kept around start and goal [m].
        uav_radius: UAV bounding radius [m].
    """

    size: tuple[float, float, float] = (200.0, 200.0, 20.0)
    start: tuple[float, float, float] = (10.0, 10.0, 4.0)
    goal: tuple[float, float, float] = (190.0, 190.0, 6.0)
    trees: int = 120
    tree_radius: tuple[float, float] = (0.4, 1.5)
    tree_height: tuple[float, float] = (8.0, 19.0)
    tree_gap: float = 2.0
    no_fly: int = 4
    no_fly_radius: tuple[float, float] = (4.0, 8.0)
    no_fly_altitude: tuple[float, float] = (6.0, 14.0)
    endpoint_clearance: float = 5.0
    uav_radius: float = 0.3


def _far_from_endpoints(cfg: ForestConfig, xy: np.ndarray, reach: float) -> bool:
    for p in (cfg.start, cfg.goal):
        if np.hypot(xy[0] - p[0], xy[1] - p[1]) < reach + cfg.endpoint_clearance:
            return False
    return True


def make_forest(seed: int, cfg: ForestConfig | None = None, name: str | None = None) -> Scene:
    """Draw a forest with ``seed``; the same seed always gives the same scene."""
    cfg = cfg or ForestConfig()
    rng = np.random.default_rng(seed)
    lx, ly, lz = cfg.size
    trees: list[Cylinder] = []
    attempts = 0
    while len(trees) < cfg.trees and attempts < 100 * cfg.trees:
        attempts += 1
        r = float(rng.uniform(*cfg.tree_radius))
        xy = rng.uniform([r, r], [lx - r, ly - r])
        h = float(rng.uniform(*cfg.tree_height))
        if not _far_from_endpoints(cfg, xy, r):
            continue
        if any(
            np.hypot(xy[0] - t.center[0], xy[1] - t.center[1]) < r + t.radius + cfg.tree_gap
            for t in trees
        ):
            continue
        trees.append(Cylinder(center=(round(float(xy[0]), 3), round(float(xy[1]), 3)),
                              radius=round(r, 3), height=round(h, 3)))
    spheres: list[Sphere] = []
    attempts = 0
    while len(spheres) < cfg.no_fly and attempts < 1000:
        attempts += 1
        r = float(rng.uniform(*cfg.no_fly_radius))
        c = np.array([rng.uniform(r, lx - r), rng.uniform(r, ly - r),
                      rng.uniform(*cfg.no_fly_altitude)])
        if not _far_from_endpoints(cfg, c[:2], r):
            continue
        if any(np.linalg.norm(c - np.asarray(s.center)) < r + s.radius for s in spheres):
            continue
        x, y, z = (round(float(v), 3) for v in c)
        spheres.append(Sphere(center=(x, y, z), radius=round(r, 3)))
    return Scene(
        name=name or f"forest:{seed}",
        bounds=((0.0, 0.0, 0.0), (lx, ly, lz)),
        uav_radius=cfg.uav_radius,
        start=cfg.start,
        goal=cfg.goal,
        cylinders=tuple(trees),
        spheres=tuple(spheres),
    )


def random_forest(seed: int) -> Scene:
    """The ``forest:SEED`` family: 120 trees and 4 no-fly zones, start to goal 255 m."""
    return make_forest(seed)


def demo_scene() -> Scene:
    """The default scene of ``apfsa-mj fly``: a forest, two no-fly zones, two movers.

    The route (about 140 m) is shorter than the paper's diagonal so that the default run,
    video included, finishes in well under two minutes on a laptop.
    """
    cfg = ForestConfig(
        start=(40.0, 60.0, 4.0),
        goal=(160.0, 130.0, 6.0),
        trees=120,
        no_fly=2,
    )
    base = make_forest(7, cfg, name="demo")
    movers = (
        MovingSphere(
            center=(85.0, 88.0, 5.0),
            radius=1.5,
            motion=SinusoidMotion(direction=(1.0, -1.0, 0.0), amplitude=8.0, omega=0.4),
        ),
        MovingSphere(
            center=(125.0, 110.0, 6.0),
            radius=1.5,
            motion=SinusoidMotion(direction=(0.0, 0.0, 1.0), amplitude=3.0, omega=0.6,
                                  phase=1.0),
        ),
    )
    return Scene(
        name="demo",
        bounds=base.bounds,
        uav_radius=base.uav_radius,
        start=base.start,
        goal=base.goal,
        cylinders=base.cylinders,
        spheres=base.spheres,
        moving_spheres=movers,
    )
