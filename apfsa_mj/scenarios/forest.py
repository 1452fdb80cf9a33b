"""Seeded random forests: the paper's 200 m x 200 m x 20 m box, and rescue areas of kilometres.

:func:`make_forest` draws trees (and no-fly spheres) by rejection sampling with a minimum
gap between trunks. The gap test looks only at the trees in the neighbouring cells of a
uniform grid (cells of ``2 r_max + gap``, so no tree that could be too close is left
out), which makes drawing ``n`` trees O(n) instead of O(n^2) and gives exactly the trees
the all-pairs test gave: the same draws from the same generator, the same decisions.

A forest is sized by :attr:`ForestConfig.size` and by either a tree count
(:attr:`ForestConfig.trees`) or a density (:attr:`ForestConfig.density_per_ha`). Asking
for more trees than fit at the minimum gap is a :class:`~apfsa_mj.exceptions.ConfigError`
(one line), told before drawing when even the densest disc packing cannot hold them,
and after drawing when the attempts ran out.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from apfsa_mj.config import require
from apfsa_mj.exceptions import ConfigError
from apfsa_mj.scene import (
    Cylinder,
    MovingSphere,
    Scene,
    SinusoidMotion,
    Sphere,
)
from apfsa_mj.scene.capacity import check_obstacles_fit

__all__ = [
    "AREA_CONFIG",
    "REGION_CONFIG",
    "ForestConfig",
    "area_forest",
    "demo_scene",
    "make_forest",
    "random_forest",
    "region_forest",
]

# Densest packing of equal discs in the plane (hexagonal): pi / (2 sqrt 3).
_HEX_PACKING = math.pi / (2.0 * math.sqrt(3.0))
_M2_PER_HA = 10_000.0


@dataclass(frozen=True)
class ForestConfig:
    """How a random forest is drawn.

    Attributes:
        size: Box extent ``(l_x, l_y, l_z)`` [m]; the box starts at the origin.
        start: Start position [m].
        goal: Goal position [m].
        trees: Number of trees (used when ``density_per_ha`` is 0).
        density_per_ha: Trees per hectare (10,000 m^2) of the box's footprint; when > 0
            the forest has ``round(density_per_ha * l_x * l_y / 10,000)`` trees and
            ``trees`` is ignored.
        tree_radius: Range of tree radii [m].
        tree_height: Range of tree heights [m].
        tree_gap: Minimum free gap between two trunks [m].
        no_fly: Number of static no-fly spheres.
        no_fly_radius: Range of their radii [m].
        no_fly_altitude: Range of their centre heights [m].
        endpoint_clearance: Free radius kept around start and goal [m].
        uav_radius: UAV bounding radius [m].
        attempts_per_tree: Draws allowed per requested tree (and per no-fly sphere)
            before the generator gives up and says how many it placed.
    """

    size: tuple[float, float, float] = (200.0, 200.0, 20.0)
    start: tuple[float, float, float] = (10.0, 10.0, 4.0)
    goal: tuple[float, float, float] = (190.0, 190.0, 6.0)
    trees: int = 120
    density_per_ha: float = 0.0
    tree_radius: tuple[float, float] = (0.4, 1.5)
    tree_height: tuple[float, float] = (8.0, 19.0)
    tree_gap: float = 2.0
    no_fly: int = 4
    no_fly_radius: tuple[float, float] = (4.0, 8.0)
    no_fly_altitude: tuple[float, float] = (6.0, 14.0)
    endpoint_clearance: float = 5.0
    uav_radius: float = 0.3
    attempts_per_tree: int = 100

    def __post_init__(self) -> None:
        def finite(*values: float) -> bool:
            return all(math.isfinite(v) for v in values)

        require(
            len(self.size) == 3 and finite(*self.size) and min(self.size) > 0.0,
            f"forest size: {self.size} must be three finite lengths > 0 m",
        )
        require(self.trees >= 0, f"forest trees: {self.trees} must be >= 0")
        require(
            finite(self.density_per_ha) and self.density_per_ha >= 0.0,
            f"forest density_per_ha: {self.density_per_ha} must be >= 0 trees per hectare",
        )
        lo, hi = self.tree_radius
        require(
            finite(lo, hi) and 0.0 < lo <= hi,
            f"forest tree_radius: {self.tree_radius} must be a range 0 < min <= max [m]",
        )
        lo, hi = self.tree_height
        require(
            finite(lo, hi) and 0.0 < lo <= hi,
            f"forest tree_height: {self.tree_height} must be a range 0 < min <= max [m]",
        )
        require(
            finite(self.tree_gap) and self.tree_gap >= 0.0,
            f"forest tree_gap: {self.tree_gap} must be >= 0 m",
        )
        require(self.no_fly >= 0, f"forest no_fly: {self.no_fly} must be >= 0")
        lo, hi = self.no_fly_radius
        require(
            finite(lo, hi) and 0.0 < lo <= hi,
            f"forest no_fly_radius: {self.no_fly_radius} must be a range 0 < min <= max [m]",
        )
        require(
            self.attempts_per_tree >= 1,
            f"forest attempts_per_tree: {self.attempts_per_tree} must be >= 1",
        )
        require(
            2.0 * self.tree_radius[0] < min(self.size[0], self.size[1]),
            f"forest size: {self.size[:2]} m cannot hold a tree of radius {self.tree_radius[0]} m",
        )

    @property
    def tree_count(self) -> int:
        """Number of trees asked for (from the density when it is set)."""
        if self.density_per_ha > 0.0:
            return round(self.density_per_ha * self.size[0] * self.size[1] / _M2_PER_HA)
        return self.trees

    @property
    def max_trees(self) -> int:
        """More trees than this cannot fit in the box at the minimum gap.

        Two trunks at least ``tree_gap`` apart have disjoint discs of radius
        ``r + tree_gap / 2``; at most the hexagonal packing density of the footprint can
        be covered by such discs of the smallest radius.
        """
        disc = math.pi * (self.tree_radius[0] + 0.5 * self.tree_gap) ** 2
        return math.floor(_HEX_PACKING * self.size[0] * self.size[1] / disc)


class _CellHash:
    """Items hashed by a point ``(x, y)`` into square cells of edge ``cell`` [m].

    :meth:`near` returns the items of the 3 x 3 cells around a point: every item whose
    point is closer than ``cell`` to it is among them.
    """

    def __init__(self, cell: float) -> None:
        self.cell = cell
        self._cells: defaultdict[tuple[int, int], list[Any]] = defaultdict(list)

    def _key(self, x: float, y: float) -> tuple[int, int]:
        return math.floor(x / self.cell), math.floor(y / self.cell)

    def near(self, x: float, y: float) -> list[Any]:
        """The items of the cell of ``(x, y)`` and of its eight neighbours."""
        i, j = self._key(x, y)
        found: list[Any] = []
        cells = self._cells
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                key = (i + di, j + dj)
                if key in cells:
                    found.extend(cells[key])
        return found

    def add(self, x: float, y: float, item: Any) -> None:
        """Hash ``item`` at ``(x, y)``."""
        self._cells[self._key(x, y)].append(item)


def _far_from_endpoints(cfg: ForestConfig, xy: np.ndarray, reach: float) -> bool:
    for p in (cfg.start, cfg.goal):
        if np.hypot(xy[0] - p[0], xy[1] - p[1]) < reach + cfg.endpoint_clearance:
            return False
    return True


def _draw_trees(cfg: ForestConfig, rng: np.random.Generator, count: int) -> list[Cylinder]:
    """Rejection-sample ``count`` trees; raise when the attempts run out.

    Each attempt draws, in this order, the radius ``r ~ U(tree_radius)``, the centre
    ``~ U([r, l_x - r] x [r, l_y - r])`` and the height ``~ U(tree_height)``: four
    doubles of the generator, ``low + (high - low) u`` each, exactly as
    :meth:`numpy.random.Generator.uniform` computes them. They are drawn in blocks
    (vectorised) and the generator is then set to just after the last attempt made,
    so what follows draws the same numbers as one attempt at a time would.
    """
    lx, ly, _ = cfg.size
    r_lo, r_hi = cfg.tree_radius
    h_lo, h_hi = cfg.tree_height
    gap = cfg.tree_gap
    # A trunk closer than the gap to a new one has its centre within 2 r_max + gap.
    grid = _CellHash(2.0 * r_hi + gap + 0.01)
    trees: list[Cylinder] = []
    limit = cfg.attempts_per_tree * count
    attempts = 0
    state = rng.bit_generator.state
    while len(trees) < count and attempts < limit:
        block = min(max(64, 2 * (count - len(trees))), limit - attempts)
        u = rng.random(4 * block).reshape(block, 4)
        r = r_lo + (r_hi - r_lo) * u[:, 0]
        x = r + ((lx - r) - r) * u[:, 1]
        y = r + ((ly - r) - r) * u[:, 2]
        h = h_lo + (h_hi - h_lo) * u[:, 3]
        reach = r + cfg.endpoint_clearance
        far = np.ones(block, dtype=bool)
        for p in (cfg.start, cfg.goal):
            far &= ~(np.hypot(x - p[0], y - p[1]) < reach)
        rows = zip(r.tolist(), x.tolist(), y.tolist(), h.tolist(), far.tolist(), strict=True)
        for ri, xi, yi, hi, ok in rows:
            attempts += 1
            if ok:
                near = grid.near(xi, yi)
                if near:
                    other = np.array(near)
                    too_close = np.hypot(xi - other[:, 0], yi - other[:, 1]) < (
                        ri + other[:, 2] + gap
                    )
                    ok = not too_close.any()
            if ok:
                tree = Cylinder(
                    center=(round(xi, 3), round(yi, 3)), radius=round(ri, 3), height=round(hi, 3)
                )
                trees.append(tree)
                grid.add(tree.center[0], tree.center[1], (*tree.center, tree.radius))
                if len(trees) == count:
                    break
    # Leave the generator just after the last attempt made.
    rng.bit_generator.state = state
    # default_rng's PCG64 (what make_forest seeds) can jump ahead; BitGenerator cannot.
    cast(np.random.PCG64, rng.bit_generator).advance(4 * attempts)
    if len(trees) < count:
        raise ConfigError(
            f"forest: placed only {len(trees)} of {count} trees in {lx:g} x {ly:g} m "
            f"with a {gap:g} m gap after {attempts} attempts; ask for fewer trees, "
            "a smaller gap or a larger area"
        )
    return trees


def _draw_no_fly(cfg: ForestConfig, rng: np.random.Generator) -> list[Sphere]:
    lx, ly, _ = cfg.size
    spheres: list[Sphere] = []
    # A sphere overlapping a new one has its centre within 2 r_max horizontally.
    grid = _CellHash(2.0 * cfg.no_fly_radius[1] + 0.01)
    attempts = 0
    limit = max(1000, cfg.attempts_per_tree * cfg.no_fly)
    while len(spheres) < cfg.no_fly and attempts < limit:
        attempts += 1
        r = float(rng.uniform(*cfg.no_fly_radius))
        c = np.array([rng.uniform(r, lx - r), rng.uniform(r, ly - r),
                      rng.uniform(*cfg.no_fly_altitude)])
        if not _far_from_endpoints(cfg, c[:2], r):
            continue
        if any(
            np.linalg.norm(c - np.asarray(s.center)) < r + s.radius
            for s in grid.near(float(c[0]), float(c[1]))
        ):
            continue
        x, y, z = (round(float(v), 3) for v in c)
        sphere = Sphere(center=(x, y, z), radius=round(r, 3))
        spheres.append(sphere)
        grid.add(x, y, sphere)
    return spheres


def make_forest(seed: int, cfg: ForestConfig | None = None, name: str | None = None) -> Scene:
    """Draw a forest with ``seed``; the same seed always gives the same scene.

    Raises:
        ConfigError: When the trees asked for cannot fit at the minimum gap (before
            drawing, from the packing bound :attr:`ForestConfig.max_trees`), or were not
            all placed within ``attempts_per_tree`` draws each.
        SceneError: When so many obstacles would not fit in this machine's memory.
    """
    cfg = cfg or ForestConfig()
    lx, ly, lz = cfg.size
    count = cfg.tree_count
    if count > cfg.max_trees:
        raise ConfigError(
            f"forest: {count} trees do not fit in {lx:g} x {ly:g} m with a "
            f"{cfg.tree_gap:g} m gap and radii from {cfg.tree_radius[0]:g} m "
            f"(at most {cfg.max_trees})"
        )
    check_obstacles_fit(count + cfg.no_fly, "forest")
    rng = np.random.default_rng(seed)
    trees = _draw_trees(cfg, rng, count)
    spheres = _draw_no_fly(cfg, rng)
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


AREA_CONFIG = ForestConfig(
    size=(2000.0, 2000.0, 20.0),
    goal=(1990.0, 1990.0, 6.0),
    trees=10_000,
    no_fly=100,
)
"""The ``area:SEED`` family: a 2 km x 2 km rescue area, 25 trees per hectare."""

REGION_CONFIG = ForestConfig(
    size=(4000.0, 4000.0, 20.0),
    goal=(3990.0, 3990.0, 6.0),
    trees=40_000,
    no_fly=400,
)
"""The ``region:SEED`` family: a 4 km x 4 km rescue region, 25 trees per hectare."""


def area_forest(seed: int) -> Scene:
    """The ``area:SEED`` family: 10,000 trees and 100 no-fly zones in 2 km x 2 km, 2.8 km route."""
    return make_forest(seed, AREA_CONFIG, name=f"area:{seed}")


def region_forest(seed: int) -> Scene:
    """The ``region:SEED`` family: 40,000 trees, 400 no-fly zones in 4 x 4 km, 5.6 km route."""
    return make_forest(seed, REGION_CONFIG, name=f"region:{seed}")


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
