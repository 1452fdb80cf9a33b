"""Ray casts: how far the UAV can fly in a straight line before trouble."""

from __future__ import annotations

import math

import numpy as np

from apfsa_mj.scene import Scene

__all__ = ["free_distance", "free_distances"]


def free_distance(
    scene: Scene, origin: np.ndarray, direction: np.ndarray, max_distance: float = math.inf
) -> float:
    """How far the UAV can fly from ``origin`` along ``direction`` before trouble [m].

    Trouble is the UAV's bounding sphere touching a static obstacle or its centre
    leaving ``bounds``. Trees are taken as cylinders of radius ``r + R`` and height
    ``h + R`` (``R = uav_radius``), a superset of the exactly inflated tree, so the
    distance errs short; spheres are inflated exactly. An obstacle the origin is already
    inside only counts when the ray heads further in.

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
    # Leaving the bounds (centre).
    with np.errstate(divide="ignore", invalid="ignore"):
        exits = np.where(
            u > 0, (scene.upper - o) / u, np.where(u < 0, (scene.lower - o) / u, math.inf)
        )
    best = min(best, float(np.clip(exits, 0.0, None).min()))
    r_uav = scene.uav_radius
    if scene.spheres:
        c = scene.sphere_centers
        rad = scene.sphere_radii + r_uav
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
    if scene.cylinders:
        c = scene.cylinder_centers
        rad = scene.cylinder_radii + r_uav
        top = scene.cylinder_heights + r_uav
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


def free_distances(
    scene: Scene, origins: np.ndarray, directions: np.ndarray, max_distance: float = math.inf
) -> np.ndarray:
    """:func:`free_distance` of many rays at once [m], shape (M,).

    The same rule, vectorised over the rays (and the obstacles).

    Args:
        scene: The scene.
        origins: Starts of the rays [m], shape (M, 3).
        directions: Directions, shape (M, 3) (normalised here; zero gives
            ``max_distance``).
        max_distance: Cap of the results [m].
    """
    o = np.atleast_2d(np.asarray(origins, dtype=float))
    u = np.atleast_2d(np.asarray(directions, dtype=float))
    norm = np.linalg.norm(u, axis=1)
    zero = norm == 0.0
    u = u / np.where(zero, 1.0, norm)[:, None]
    best = np.full(len(o), float(max_distance))
    with np.errstate(divide="ignore", invalid="ignore"):
        exits = np.where(
            u > 0, (scene.upper - o) / u, np.where(u < 0, (scene.lower - o) / u, math.inf)
        )
    best = np.minimum(best, np.clip(exits, 0.0, None).min(axis=1))
    r_uav = scene.uav_radius
    if scene.spheres:
        c = scene.sphere_centers
        rad = scene.sphere_radii + r_uav
        oc = o[:, None, :] - c[None, :, :]  # (M, S, 3)
        b = np.einsum("msj,mj->ms", oc, u)
        q = np.einsum("msj,msj->ms", oc, oc) - rad**2
        disc = b * b - q
        hit = disc >= 0.0
        s_in = -b - np.sqrt(np.where(hit, disc, 0.0))
        inside = q < 0.0
        entering = hit & ~inside & (s_in >= 0.0)
        deeper = inside & (b < 0.0)
        cand = np.where(entering, s_in, np.where(deeper, 0.0, math.inf))
        best = np.minimum(best, cand.min(axis=1))
    if scene.cylinders:
        c = scene.cylinder_centers
        rad = scene.cylinder_radii + r_uav
        top = scene.cylinder_heights + r_uav
        dx = o[:, None, 0] - c[None, :, 0]  # (M, C)
        dy = o[:, None, 1] - c[None, :, 1]
        ux, uy, uz = u[:, None, 0], u[:, None, 1], u[:, None, 2]
        a2 = ux**2 + uy**2
        b2 = dx * ux + dy * uy
        q2 = dx * dx + dy * dy - rad**2
        inside_xy = q2 < 0.0
        below_top = o[:, None, 2] < top
        inside = inside_xy & below_top
        disc = b2 * b2 - a2 * q2
        hit = (disc >= 0.0) & (a2 > 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            s_side = (-b2 - np.sqrt(np.where(hit, disc, 0.0))) / np.where(a2 > 0.0, a2, 1.0)
            z_side = o[:, None, 2] + s_side * uz
            side = hit & ~inside_xy & (s_side >= 0.0) & (z_side <= top)
            cand = np.where(side, s_side, math.inf)
            s_top = (top - o[:, None, 2]) / np.where(uz < 0.0, uz, -1.0)
            px, py = dx + s_top * ux, dy + s_top * uy
            cap = (uz < 0.0) & ~below_top & (px * px + py * py <= rad**2)
            cand = np.minimum(cand, np.where(cap, s_top, math.inf))
        heading_in = (b2 < 0.0) | (uz < 0.0)
        cand = np.where(inside & heading_in, 0.0, cand)
        best = np.minimum(best, cand.min(axis=1))
    best = np.where(zero, float(max_distance), best)
    return np.maximum(best, 0.0)
