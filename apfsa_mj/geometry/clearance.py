"""Clearance of points and segments to a scene's obstacles, and the box the UAV flies in.

*Clearance* is the signed distance from the UAV centre to an obstacle's surface
(:mod:`apfsa_mj.geometry.primitives`) minus the scene's ``uav_radius``: positive in free
space, zero on contact of the UAV's bounding sphere, negative in penetration. Moving
spheres are taken at a time ``t`` or, along a segment flown in time, at the segment's
end times and at samples of their relative motion (every ``mover_step`` metres of
relative displacement). A scene's terrain is a static obstacle like the trees
(:mod:`apfsa_mj.geometry.terrain`): its clearance is part of every static clearance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from apfsa_mj.geometry.compiled import kernels
from apfsa_mj.geometry.primitives import (
    cylinder_distance,
    segment_cylinder_distance,
    segment_sphere_distance,
    sphere_distance,
)
from apfsa_mj.geometry.spatial import exact_minimum, sphere_grid, tree_grid
from apfsa_mj.geometry.terrain import terrain_index
from apfsa_mj.scene import Scene

__all__ = [
    "Clearances",
    "flight_box",
    "inside_bounds",
    "nearest_sphere_distance",
    "nearest_tree_distance",
    "point_clearances",
    "segment_mover_clearance",
    "segment_static_clearance",
    "static_clearance",
    "static_clearance_within",
]


@dataclass(frozen=True)
class Clearances:
    """Clearance of one point to each obstacle class [m] (``inf`` when a class is empty).

    Attributes:
        trees: Minimum clearance to the trees.
        no_fly: Minimum clearance to the static no-fly spheres.
        movers: Minimum clearance to the moving spheres (at the given time).
        ground: Height of the UAV's bounding sphere above the plane ``z = 0``.
        terrain: Minimum clearance to the terrain (``inf`` without one).

    """

    trees: float
    no_fly: float
    movers: float
    ground: float
    terrain: float = math.inf

    @property
    def minimum(self) -> float:
        """Smallest clearance over every class (the plane excluded: it is a bound)."""
        return min(self.trees, self.no_fly, self.movers, self.terrain)


def _min_or_inf(values: np.ndarray) -> float:
    return float(values.min()) if values.size else math.inf


def inside_bounds(scene: Scene, points: np.ndarray) -> np.ndarray:
    """Whether each point ``(..., 3)`` lies inside ``scene.bounds`` (boundary included)."""
    p = np.asarray(points, dtype=float)
    return np.all((p >= scene.lower) & (p <= scene.upper), axis=-1)


def point_clearances(scene: Scene, point: np.ndarray, t: float | None = 0.0) -> Clearances:
    """Clearance of ``point`` to every obstacle class; movers at time ``t`` [s] (None: ignore)."""
    p = np.asarray(point, dtype=float)
    r = scene.uav_radius
    trees = cylinder_distance(
        p, scene.cylinder_centers, scene.cylinder_radii, scene.cylinder_heights
    )
    no_fly = sphere_distance(p, scene.sphere_centers, scene.sphere_radii)
    movers = (
        sphere_distance(p, scene.mover_centers(t), scene.mover_radii)
        if t is not None
        else np.zeros(0)
    )
    index = terrain_index(scene)
    return Clearances(
        trees=_min_or_inf(trees) - r,
        no_fly=_min_or_inf(no_fly) - r,
        movers=_min_or_inf(movers) - r,
        ground=float(p[2]) - r,
        terrain=index.point_distance(p) - r if index is not None else math.inf,
    )


def static_clearance(scene: Scene, points: np.ndarray) -> np.ndarray:
    """Clearance of points ``(N, 3)`` to the static obstacles (trees, no-fly, terrain) [m], (N,)."""
    p = np.atleast_2d(np.asarray(points, dtype=float))
    best = np.full(len(p), math.inf)
    if scene.cylinders:
        d = cylinder_distance(
            p, scene.cylinder_centers, scene.cylinder_radii, scene.cylinder_heights
        )
        best = np.minimum(best, d.min(axis=-1))
    if scene.spheres:
        d_s = sphere_distance(p, scene.sphere_centers, scene.sphere_radii)
        best = np.minimum(best, d_s.min(axis=-1))
    index = terrain_index(scene)
    if index is not None:
        best = np.minimum(best, index.points_distance(p))
    return best - scene.uav_radius


def static_clearance_within(scene: Scene, point: np.ndarray, horizon: float) -> float:
    """``min(static_clearance(scene, point), horizon)`` [m], from the nearby obstacles only.

    Exactly the all-obstacle value (the same arithmetic on a subset that holds every
    obstacle closer than ``horizon``) whenever it is below ``horizon``; ``horizon``
    otherwise. Its cost does not grow with the number of obstacles.
    """
    p = np.asarray(point, dtype=float).reshape(3)
    x, y = float(p[0]), float(p[1])
    reach = horizon + scene.uav_radius
    best = math.inf
    compiled = kernels() if scene.cylinders else None
    if compiled is not None:  # the same trees and arithmetic, compiled
        c = scene.cylinder_centers
        best = compiled[0](
            x, y, float(p[2]), float(reach), c[:, 0], c[:, 1], scene.cylinder_radii,
            scene.cylinder_heights, *tree_grid(scene).cells(),
        )
    elif scene.cylinders:
        idx = tree_grid(scene).in_box(x, y, x, y, reach)
        if len(idx):
            d = cylinder_distance(
                p, scene.cylinder_centers[idx], scene.cylinder_radii[idx],
                scene.cylinder_heights[idx],
            )
            best = min(best, float(d.min()))
    if scene.spheres:
        idx = sphere_grid(scene).in_box(x, y, x, y, reach)
        if len(idx):
            d = sphere_distance(p, scene.sphere_centers[idx], scene.sphere_radii[idx])
            best = min(best, float(d.min()))
    index = terrain_index(scene)
    if index is not None:
        best = min(best, index.point_distance(p, reach))
    return min(best - scene.uav_radius, horizon)


def nearest_tree_distance(
    scene: Scene, points: np.ndarray, first_reach: float = 16.0
) -> np.ndarray:
    """Signed distance [m] of each point ``(N, 3)`` to the nearest tree, ``(N,)``.

    The same values as ``cylinder_distance(points, ...).min(axis=1)`` over every tree
    (``inf`` without trees), computed from the trees near each point: compiled, point
    by point (:mod:`apfsa_mj.geometry.compiled`), or else from the trees near each
    chunk of points (:func:`~apfsa_mj.geometry.spatial.exact_minimum`); a point that is
    not finite always takes the latter. Both look ``first_reach`` [m] around first,
    then four times as far while the nearest tree found lies beyond the reach.
    """
    p = np.atleast_2d(np.asarray(points, dtype=float))
    if not scene.cylinders:
        return np.full(len(p), math.inf)
    c, rr, hh = scene.cylinder_centers, scene.cylinder_radii, scene.cylinder_heights
    compiled = kernels()
    out = np.full(len(p), math.inf)
    # The rows the kernel takes (finite ones, when it is there); numpy the rest.
    fast = np.isfinite(p).all(axis=1) if compiled is not None else np.zeros(len(p), bool)
    if fast.any():
        q = p[fast]
        found = np.empty(len(q))
        compiled[3](
            np.ascontiguousarray(q[:, 0]), np.ascontiguousarray(q[:, 1]),
            np.ascontiguousarray(q[:, 2]), float(first_reach), c[:, 0], c[:, 1], rr, hh,
            *tree_grid(scene).cells(), found,
        )
        out[fast] = found
    rest = p[~fast]
    if len(rest):

        def evaluate(rows: np.ndarray, trees: np.ndarray) -> np.ndarray:
            d: np.ndarray = cylinder_distance(rest[rows], c[trees], rr[trees], hh[trees])
            return d.min(axis=1)

        out[~fast] = exact_minimum(tree_grid(scene), rest[:, :2], rest[:, :2], evaluate,
                                   radius=first_reach)
    return out


def nearest_sphere_distance(
    scene: Scene, points: np.ndarray, all_pairs_below: int = 64
) -> np.ndarray:
    """Signed distance [m] of each point to the nearest static no-fly sphere, ``(N,)``.

    The same values as ``sphere_distance(points, ...).min(axis=1)`` (``inf`` without
    spheres): for fewer than ``all_pairs_below`` spheres exactly that, a few thousand
    points at a time; else from the spheres near each chunk of points.
    """
    p = np.atleast_2d(np.asarray(points, dtype=float))
    if not scene.spheres:
        return np.full(len(p), math.inf)
    c, rr = scene.sphere_centers, scene.sphere_radii
    if len(rr) < all_pairs_below:
        out = np.empty(len(p))
        for start in range(0, len(p), 4096):  # bounded memory for a long flight
            out[start:start + 4096] = sphere_distance(p[start:start + 4096], c, rr).min(axis=1)
        return out

    def evaluate(rows: np.ndarray, spheres: np.ndarray) -> np.ndarray:
        d: np.ndarray = sphere_distance(p[rows], c[spheres], rr[spheres]).min(axis=1)
        return d

    return exact_minimum(sphere_grid(scene), p[:, :2], p[:, :2], evaluate)


def segment_static_clearance(scene: Scene, a: np.ndarray, b: np.ndarray) -> float:
    """Minimum clearance along segment ``a -> b`` to the static obstacles [m].

    A tree is evaluated exactly only when a lower bound of its distance (the gap between
    its bounding box and the segment's) does not exceed an upper bound of the minimum
    (the smallest distance at either end point), so skipping it cannot change the result.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    best = math.inf
    if scene.spheres:
        best = min(
            best,
            float(segment_sphere_distance(a, b, scene.sphere_centers, scene.sphere_radii).min()),
        )
    if scene.cylinders:
        c = scene.cylinder_centers
        rr = scene.cylinder_radii
        hh = scene.cylinder_heights
        lo = np.minimum(a, b)
        hi = np.maximum(a, b)
        gap_x = np.maximum(0.0, np.maximum(lo[0] - (c[:, 0] + rr), (c[:, 0] - rr) - hi[0]))
        gap_y = np.maximum(0.0, np.maximum(lo[1] - (c[:, 1] + rr), (c[:, 1] - rr) - hi[1]))
        gap_z = np.maximum(0.0, lo[2] - hh)
        lower_bound = np.sqrt(gap_x**2 + gap_y**2 + gap_z**2)
        upper_bound = float(cylinder_distance(np.stack([a, b]), c, rr, hh).min())
        # An end point inside a tree makes the upper bound negative, while the lower
        # bound of that tree is 0: compare against max(upper, 0) to keep it. The slack
        # absorbs rounding where a bound is tight (an end point level with a box face).
        near = np.flatnonzero(lower_bound <= max(upper_bound, 0.0) + 1e-9)
        best = min(best, float(segment_cylinder_distance(a, b, c[near], rr[near], hh[near]).min()))
    index = terrain_index(scene)
    if index is not None:
        best = min(best, index.segment_distance(a, b))
    return best - scene.uav_radius


def segment_mover_clearance(
    scene: Scene,
    a: np.ndarray,
    b: np.ndarray,
    t_a: float,
    t_b: float,
    mover_step: float = 0.05,
) -> float:
    """Minimum clearance to the moving spheres while flying ``a -> b`` from ``t_a`` to ``t_b``.

    The UAV moves linearly in time along the segment; the clearance is evaluated at both
    ends and at samples no more than ``mover_step`` metres of relative motion apart.
    """
    if not scene.moving_spheres:
        return math.inf
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    speed_bound = scene.mover_motions.max_speed
    span = float(np.linalg.norm(b - a)) + speed_bound * abs(t_b - t_a)
    n = max(2, math.ceil(span / mover_step) + 1)
    s = np.linspace(0.0, 1.0, n)
    best = math.inf
    for si in s:
        t = t_a + si * (t_b - t_a)
        p = a + si * (b - a)
        d = sphere_distance(p, scene.mover_centers(t), scene.mover_radii)
        best = min(best, float(d.min()))
    return best - scene.uav_radius


def flight_box(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """Return the box ``(lower, upper)`` [m] in which planners place the UAV centre.

    It is ``scene.bounds`` with the floor raised to ``uav_radius`` above the ground
    (``z = 0``), so the UAV's bounding sphere never touches the ground, or to
    ``scene.floor_m`` where that is higher, unless the start or the goal is lower (then
    the floor is the lower of the two, and never below ``bounds``).
    """
    lower = scene.lower.copy()
    floor = min(max(scene.uav_radius, scene.floor_m), float(scene.start_array[2]),
                float(scene.goal_array[2]))
    lower[2] = max(lower[2], floor)
    return lower, scene.upper.copy()
