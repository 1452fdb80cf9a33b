"""Ray casts: how far the UAV can fly in a straight line before trouble."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from apfsa_mj.geometry.compiled import kernels
from apfsa_mj.geometry.spatial import FootprintGrid, sphere_grid, tree_grid
from apfsa_mj.geometry.terrain import terrain_index
from apfsa_mj.scene import Scene

__all__ = ["free_distance", "free_distances"]


def free_distance(
    scene: Scene, origin: np.ndarray, direction: np.ndarray, max_distance: float = math.inf
) -> float:
    """How far the UAV can fly from ``origin`` along ``direction`` before trouble [m].

    Trouble is the UAV's bounding sphere touching a static obstacle or its centre
    leaving ``bounds``. Trees are taken as cylinders of radius ``r + R`` and height
    ``h + R`` (``R = uav_radius``), a superset of the exactly inflated tree, so the
    distance errs short; spheres are inflated exactly; the terrain's surface is traced on
    its exact distance (:meth:`~apfsa_mj.geometry.terrain.TerrainIndex.free_distance`,
    short by at most 1 mm). An obstacle the origin is already inside only counts when
    the ray heads further in.

    With a finite ``max_distance`` only the obstacles near the ray's first
    ``max_distance`` metres are tested (:mod:`apfsa_mj.geometry.spatial`); the others
    cannot come closer, so the result is the same as testing all of them.

    Args:
        scene: The scene.
        origin: Start of the ray [m], shape (3,).
        direction: Direction of the ray, shape (3,) (normalised here; zero gives inf).
        max_distance: Cap of the result [m].

    Returns:
        The free distance, at most ``max_distance``.
    """
    o = np.asarray(origin, dtype=float)
    u = np.asarray(direction, dtype=float)
    norm = float(np.linalg.norm(u))
    if norm == 0.0:
        return max_distance
    u = u / norm
    best = max_distance
    # Leaving the bounds (centre): per axis, in plain floats (numpy's arithmetic).
    for o_k, u_k, lo_k, hi_k in zip(
        o.tolist(), u.tolist(), scene.lower.tolist(), scene.upper.tolist(), strict=True
    ):
        if u_k > 0.0:
            best = min(best, max((hi_k - o_k) / u_k, 0.0))
        elif u_k < 0.0:
            best = min(best, max((lo_k - o_k) / u_k, 0.0))
    r_uav = scene.uav_radius
    near = _near_ray(o, u, max_distance, r_uav)
    spheres = near(sphere_grid(scene)) if scene.spheres else None  # few: numpy
    if spheres is not None and len(spheres):
        c = scene.sphere_centers[spheres]
        rad = scene.sphere_radii[spheres] + r_uav
        oc = o - c
        b = oc @ u
        q = np.einsum("ij,ij->i", oc, oc) - rad**2
        disc = b * b - q
        hit = disc >= 0.0
        s_in = -b - np.sqrt(np.where(hit, disc, 0.0))
        inside = q < 0.0
        entering = hit & ~inside & (s_in >= 0.0)
        deeper = inside & (b < 0.0)  # heading towards the centre
        cand = np.where(entering, s_in, np.where(deeper, 0.0, math.inf))
        best = min(best, float(cand.min()))
    terrain = terrain_index(scene)
    if terrain is not None and best > 0.0:  # sphere tracing on the exact distance
        best = min(best, terrain.free_distance(o, u, r_uav, best))
    compiled = kernels() if math.isfinite(max_distance) else None
    if compiled is not None and scene.cylinders:  # the same trees and arithmetic, compiled
        g = tree_grid(scene)
        c = scene.cylinder_centers
        best = min(best, compiled[1](
            float(o[0]), float(o[1]), float(o[2]), float(u[0]), float(u[1]), float(u[2]),
            float(max_distance), float(r_uav), c[:, 0], c[:, 1], scene.cylinder_radii,
            scene.cylinder_heights, *g.cells(),
        ))
        return max(best, 0.0)
    trees = near(tree_grid(scene)) if scene.cylinders else None
    if trees is not None and len(trees):
        c = scene.cylinder_centers[trees]
        rad = scene.cylinder_radii[trees] + r_uav
        top = scene.cylinder_heights[trees] + r_uav
        dx, dy = o[0] - c[:, 0], o[1] - c[:, 1]
        a2 = u[0] ** 2 + u[1] ** 2
        b2 = dx * u[0] + dy * u[1]
        q2 = dx * dx + dy * dy - rad**2
        inside_xy = q2 < 0.0
        below_top = o[2] < top
        inside = inside_xy & below_top
        cand = np.full(len(rad), math.inf)
        if a2 > 0.0:
            disc = b2 * b2 - a2 * q2
            hit = disc >= 0.0
            s_side = (-b2 - np.sqrt(np.where(hit, disc, 0.0))) / a2
            z_side = o[2] + s_side * u[2]
            side = hit & ~inside_xy & (s_side >= 0.0) & (z_side <= top)
            cand = np.where(side, s_side, cand)
        if u[2] < 0.0:
            s_top = (top - o[2]) / u[2]
            px, py = dx + s_top * u[0], dy + s_top * u[1]
            cap = ~below_top & (px * px + py * py <= rad**2)
            cand = np.minimum(cand, np.where(cap, s_top, math.inf))
        heading_in = (b2 < 0.0) | (u[2] < 0.0)
        cand = np.where(inside & heading_in, 0.0, cand)
        best = min(best, float(cand.min()))
    return max(best, 0.0)


def _near_ray(
    origin: np.ndarray, unit: np.ndarray, length: float, pad: float
) -> Callable[[FootprintGrid], np.ndarray]:
    """Indices of the obstacles of a grid that may come within ``pad`` of the ray."""

    def near(grid: FootprintGrid) -> np.ndarray:
        if not math.isfinite(length):
            return np.arange(grid.count)
        end = origin + length * unit
        return grid.in_box(
            float(min(origin[0], end[0])), float(min(origin[1], end[1])),
            float(max(origin[0], end[0])), float(max(origin[1], end[1])), pad,
        )

    return near


def free_distances(
    scene: Scene, origins: np.ndarray, directions: np.ndarray, max_distance: float = math.inf
) -> np.ndarray:
    """:func:`free_distance` of many rays [m], shape (M,).

    Each ray is cast by :func:`free_distance` (the spatial grid, the compiled kernels),
    so the cost grows with the rays and the obstacles near each, not with the whole
    forest: a 2.8 km path through 10,000 trees is a few thousand grid queries.

    Args:
        scene: The scene.
        origins: Starts of the rays [m], shape (M, 3).
        directions: Directions, shape (M, 3) (normalised there; zero gives
            ``max_distance``).
        max_distance: Cap of the results [m].
    """
    o = np.atleast_2d(np.asarray(origins, dtype=float))
    u = np.atleast_2d(np.asarray(directions, dtype=float))
    return np.array(
        [free_distance(scene, oi, ui, max_distance) for oi, ui in zip(o, u, strict=True)],
        dtype=float,
    ).reshape(len(o))
