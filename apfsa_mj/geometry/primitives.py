"""Signed distances to the two obstacle shapes, their gradients, and segment minima.

No inflation here: these are distances to the obstacle's surface (negative inside);
clearance (:mod:`apfsa_mj.geometry.clearance`) subtracts the scene's ``uav_radius``.

* **Tree**, a solid vertical cylinder of radius ``r`` standing on ``z = 0`` with its top
  at ``z = h``. With ``q_r = |p_xy - c| - r`` and ``q_z = |p_z - h/2| - h/2`` the exact
  signed distance (top included) is ``d = min(max(q_r, q_z), 0) + |max(q, 0)|``.
* **Sphere** of centre ``c`` and radius ``r``: ``d = |p - c| - r``.

Each shape has its value and its value-with-gradient, vectorised (numpy, over points and
obstacles) and scalar (plain floats, for the planners' inner loops) side by side. The
scalar twins take the point relative to the obstacle (the tree's axis foot, the
sphere's centre) and use :mod:`math`; the vectorised twins use numpy. They agree to
rounding (:func:`math.hypot` and :func:`numpy.hypot` may differ in the last bit), and
each caller keeps the twin it has always used, so results stay bit-for-bit the same.

For segments the minimum is exact for spheres (closest point in closed form) and found to
``tol`` metres for trees by golden-section search, which finds the global minimum because
the signed distance of a convex body is convex along a line.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

# The scalar functions call ``hypot`` by this global name, so that a compiled twin can
# bind it to a compiled form of CPython's algorithm (``planners.plain_steps``).
hypot = math.hypot

__all__ = [
    "GOLDEN",
    "cylinder_distance",
    "cylinder_distance_gradient",
    "cylinder_distance_gradient_scalar",
    "cylinder_distance_local",
    "cylinder_distance_scalar",
    "pairwise_segment_cylinder_distance",
    "segment_cylinder_distance",
    "segment_sphere_distance",
    "segments_sphere_distance",
    "sphere_distance",
    "sphere_distance_gradient",
    "sphere_distance_gradient_scalar",
    "sphere_distance_local",
    "sphere_distance_scalar",
]

GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0
"""The golden-section ratio ``(sqrt 5 - 1) / 2`` of the segment searches."""


# ----------------------------------------------------------------------------------------
# Tree (vertical cylinder standing on z = 0)
# ----------------------------------------------------------------------------------------


def cylinder_distance_local(
    x: np.ndarray, y: np.ndarray, z: np.ndarray, radius: np.ndarray, half_height: np.ndarray
) -> np.ndarray:
    """Signed distance [m] to trees, from coordinates relative to the axis foot.

    The vectorised twin of :func:`cylinder_distance_scalar`; every argument broadcasts.

    Args:
        x: ``p_x - c_x`` [m].
        y: ``p_y - c_y`` [m].
        z: ``p_z`` [m] (the foot is on the ground).
        radius: ``r`` [m].
        half_height: ``h / 2`` [m].

    Returns:
        ``d`` [m], the broadcast shape; negative inside.
    """
    q_r = np.hypot(x, y) - radius
    q_z = np.abs(z - half_height) - half_height
    outside = np.hypot(np.maximum(q_r, 0.0), np.maximum(q_z, 0.0))
    return np.minimum(np.maximum(q_r, q_z), 0.0) + outside


def cylinder_distance_scalar(
    x: float, y: float, z: float, radius: float, half_height: float
) -> float:
    """Signed distance [m] to one tree, in plain floats (twin of :func:`cylinder_distance_local`).

    Args:
        x: ``p_x - c_x`` [m].
        y: ``p_y - c_y`` [m].
        z: ``p_z`` [m].
        radius: ``r`` [m].
        half_height: ``h / 2`` [m].
    """
    q_r = math.hypot(x, y) - radius
    q_z = abs(z - half_height) - half_height
    if q_r > 0.0 and q_z > 0.0:
        return math.hypot(q_r, q_z)
    return q_r if q_r > q_z else q_z


def cylinder_distance(
    points: np.ndarray, centers: np.ndarray, radii: np.ndarray, heights: np.ndarray
) -> np.ndarray:
    """Signed distance from points to trees, every point to every tree.

    Args:
        points: Shape ``(..., 3)`` [m].
        centers: Axis positions, shape ``(M, 2)`` [m].
        radii: Shape ``(M,)`` [m].
        heights: Shape ``(M,)`` [m].

    Returns:
        Shape ``(..., M)`` [m]; negative inside.
    """
    p = np.asarray(points, dtype=float)[..., None, :]
    return cylinder_distance_local(
        p[..., 0] - centers[:, 0], p[..., 1] - centers[:, 1], p[..., 2], radii, 0.5 * heights
    )


def cylinder_distance_gradient(
    points: np.ndarray, centers: np.ndarray, radii: np.ndarray, heights: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance to trees and its gradient with respect to the point.

    Args:
        points: Shape ``(N, 3)`` [m].
        centers: Shape ``(M, 2)`` [m].
        radii: Shape ``(M,)`` [m].
        heights: Shape ``(M,)`` [m].

    Returns:
        ``(d, grad)`` of shapes ``(N, M)`` [m] and ``(N, M, 3)``; ``grad`` is a unit vector
        wherever ``d`` is differentiable (on the axis it is taken as +x).
    """
    p = np.asarray(points, dtype=float)[:, None, :]
    dx = p[..., 0] - centers[:, 0]
    dy = p[..., 1] - centers[:, 1]
    radial = np.hypot(dx, dy)
    safe = np.where(radial > 0.0, radial, 1.0)
    ux = np.where(radial > 0.0, dx / safe, 1.0)
    uy = np.where(radial > 0.0, dy / safe, 0.0)
    q_r = radial - radii
    zc = p[..., 2] - 0.5 * heights
    sz = np.where(zc >= 0.0, 1.0, -1.0)
    q_z = np.abs(zc) - 0.5 * heights
    a = np.maximum(q_r, 0.0)
    b = np.maximum(q_z, 0.0)
    outside = np.hypot(a, b)
    d = np.minimum(np.maximum(q_r, q_z), 0.0) + outside
    # Gradient of d w.r.t. (q_r, q_z).
    out_safe = np.where(outside > 0.0, outside, 1.0)
    g_r = np.where(outside > 0.0, a / out_safe, np.where(q_r >= q_z, 1.0, 0.0))
    g_z = np.where(outside > 0.0, b / out_safe, np.where(q_r >= q_z, 0.0, 1.0))
    grad = np.stack([g_r * ux, g_r * uy, g_z * sz], axis=-1)
    return d, grad


def cylinder_distance_gradient_scalar(
    x: float, y: float, z: float, radius: float, half_height: float
) -> tuple[float, float, float, float]:
    """Signed distance to one tree and its gradient, in plain floats.

    The scalar twin of :func:`cylinder_distance_gradient`.

    Args:
        x: ``p_x - c_x`` [m].
        y: ``p_y - c_y`` [m].
        z: ``p_z`` [m].
        radius: ``r`` [m].
        half_height: ``h / 2`` [m].

    Returns:
        ``(d, gx, gy, gz)``: distance [m] and unit gradient (+x on the axis).
    """
    radial = hypot(x, y)
    if radial > 0.0:
        ux = x / radial
        uy = y / radial
    else:
        ux, uy = 1.0, 0.0
    q_r = radial - radius
    zc = z - half_height
    sz = 1.0 if zc >= 0.0 else -1.0
    q_z = abs(zc) - half_height
    if q_r > 0.0 or q_z > 0.0:
        a = q_r if q_r > 0.0 else 0.0
        b = q_z if q_z > 0.0 else 0.0
        d = hypot(a, b)
        g_r = a / d
        g_z = b / d
    elif q_r >= q_z:
        d, g_r, g_z = q_r, 1.0, 0.0
    else:
        d, g_r, g_z = q_z, 0.0, 1.0
    return d, g_r * ux, g_r * uy, g_z * sz


def _golden_minimum(
    f: Callable[[np.ndarray], np.ndarray], count: int, length: float, tol: float
) -> np.ndarray:
    """Minima over ``s`` in ``[0, 1]`` of ``count`` convex functions ``f(s)[k]``, to ``tol`` m.

    ``f`` maps parameters of shape ``(count,)`` (one per function) to values; ``length``
    is the longest segment [m], which sets the number of golden-section steps.
    """
    ends = np.minimum(f(np.zeros(count)), f(np.ones(count)))
    if length <= tol:
        return ends
    lo = np.zeros(count)
    hi = np.ones(count)
    c = hi - GOLDEN
    d = lo + GOLDEN
    fc = f(c)
    fd = f(d)
    for _ in range(math.ceil(math.log(tol / length) / math.log(GOLDEN))):
        left = fc < fd  # the minimum lies in [lo, d]
        hi = np.where(left, d, hi)
        lo = np.where(left, lo, c)
        new_c = np.where(left, hi - GOLDEN * (hi - lo), d)
        new_d = np.where(left, c, lo + GOLDEN * (hi - lo))
        fe = f(np.where(left, new_c, new_d))
        fc, fd = np.where(left, fe, fd), np.where(left, fc, fe)
        c, d = new_c, new_d
    return np.minimum(np.minimum(fc, fd), ends)


def _along(
    a: np.ndarray, ab: np.ndarray, centers: np.ndarray, radii: np.ndarray, half: np.ndarray
) -> Callable[[np.ndarray], np.ndarray]:
    """``s -> `` distance of the point ``a + s[k] ab`` to tree ``k`` (one point per tree)."""

    def f(s: np.ndarray) -> np.ndarray:
        pts = a + s[:, None] * ab
        return cylinder_distance_local(
            pts[:, 0] - centers[:, 0], pts[:, 1] - centers[:, 1], pts[:, 2], radii, half
        )

    return f


def segment_cylinder_distance(
    a: np.ndarray,
    b: np.ndarray,
    centers: np.ndarray,
    radii: np.ndarray,
    heights: np.ndarray,
    tol: float = 1e-7,
) -> np.ndarray:
    """Minimum signed distance from segment ``a -> b`` to each tree, ``(M,)`` [m].

    The signed distance to a convex body is convex along the segment, so golden-section
    search over the segment parameter converges to the global minimum. The search stops
    when the bracket is shorter than ``tol`` metres; as the distance is 1-Lipschitz, the
    result is within ``tol`` of the true minimum.
    """
    m = len(radii)
    if m == 0:
        return np.zeros(0)
    a = np.asarray(a, dtype=float)
    ab = np.asarray(b, dtype=float) - a
    length = float(np.linalg.norm(ab))
    return _golden_minimum(_along(a, ab, centers, radii, 0.5 * heights), m, length, tol)


def pairwise_segment_cylinder_distance(
    a: np.ndarray,
    ab: np.ndarray,
    centers: np.ndarray,
    radii: np.ndarray,
    heights: np.ndarray,
    tol: float = 1e-7,
) -> np.ndarray:
    """Minimum signed distance of segment ``k`` (``a[k] + s ab[k]``) to tree ``k``, ``(M,)``.

    Golden-section search on the convex distance along each segment, all pairs at once
    (see :func:`segment_cylinder_distance`); accurate to ``tol`` metres.
    """
    m = len(radii)
    if m == 0:
        return np.zeros(0)
    length = float(np.linalg.norm(ab, axis=1).max())
    return _golden_minimum(_along(a, ab, centers, radii, 0.5 * heights), m, length, tol)


# ----------------------------------------------------------------------------------------
# Sphere
# ----------------------------------------------------------------------------------------


def sphere_distance_local(
    x: np.ndarray, y: np.ndarray, z: np.ndarray, radius: np.ndarray
) -> np.ndarray:
    """Signed distance [m] to spheres from ``p - c``; every argument broadcasts.

    The vectorised twin of :func:`sphere_distance_scalar` (the same operations).
    """
    return np.sqrt(x * x + y * y + z * z) - radius


def sphere_distance_scalar(x: float, y: float, z: float, radius: float) -> float:
    """Signed distance [m] to one sphere from ``p - c``, in plain floats."""
    return math.sqrt(x * x + y * y + z * z) - radius


def sphere_distance(points: np.ndarray, centers: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Signed distance ``|p - c| - r`` from points to spheres, every point to every sphere.

    Args:
        points: Shape ``(..., 3)`` [m].
        centers: Shape ``(M, 3)`` [m], or ``(..., M, 3)``: one set of centres per point.
        radii: Shape ``(M,)`` [m].

    Returns:
        Shape ``(..., M)`` [m]; negative inside.
    """
    p = np.asarray(points, dtype=float)[..., None, :]
    return np.linalg.norm(p - centers, axis=-1) - radii


def sphere_distance_gradient(
    points: np.ndarray, centers: np.ndarray, radii: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance to spheres, ``(N, M)`` [m], and its unit gradient, ``(N, M, 3)``."""
    diff = np.asarray(points, dtype=float)[:, None, :] - centers
    norm = np.linalg.norm(diff, axis=-1)
    safe = np.where(norm > 0.0, norm, 1.0)[..., None]
    grad = np.where(norm[..., None] > 0.0, diff / safe, np.array([1.0, 0.0, 0.0]))
    return norm - radii, grad


def sphere_distance_gradient_scalar(
    x: float, y: float, z: float, radius: float
) -> tuple[float, float, float, float]:
    """Signed distance to one sphere from ``p - c`` and its unit gradient, in plain floats.

    The scalar twin of :func:`sphere_distance_gradient`; the gradient is +x at the centre.

    Returns:
        ``(d, gx, gy, gz)``.
    """
    norm = math.sqrt(x * x + y * y + z * z)
    if norm > 0.0:
        return norm - radius, x / norm, y / norm, z / norm
    return -radius, 1.0, 0.0, 0.0


def segment_sphere_distance(
    a: np.ndarray, b: np.ndarray, centers: np.ndarray, radii: np.ndarray
) -> np.ndarray:
    """Minimum signed distance from segment ``a -> b`` to each sphere, shape ``(M,)`` [m]."""
    ab = b - a
    denom = float(ab @ ab)
    if denom == 0.0:
        return sphere_distance(a, centers, radii)
    s = np.clip((centers - a) @ ab / denom, 0.0, 1.0)
    closest = a + s[:, None] * ab
    return np.linalg.norm(closest - centers, axis=-1) - radii


def segments_sphere_distance(
    a: np.ndarray, b: np.ndarray, centers: np.ndarray, radii: np.ndarray
) -> np.ndarray:
    """Minimum signed distance of each segment ``a[s] -> b[s]`` to each sphere.

    The many-segment form of :func:`segment_sphere_distance` (closest points in closed
    form; a zero-length segment is its point).

    Args:
        a: Segment starts, shape (S, 3) [m].
        b: Segment ends, shape (S, 3) [m].
        centers: Shape (M, 3) [m].
        radii: Shape (M,) [m].

    Returns:
        Shape (S, M) [m].
    """
    ab = b - a
    denom = np.einsum("ij,ij->i", ab, ab)
    safe = np.where(denom > 0.0, denom, 1.0)
    t = np.einsum("skj,sj->sk", centers[None, :, :] - a[:, None, :], ab) / safe[:, None]
    t = np.clip(np.where(denom[:, None] > 0.0, t, 0.0), 0.0, 1.0)
    closest = a[:, None, :] + t[..., None] * ab[:, None, :]
    return np.linalg.norm(closest - centers, axis=-1) - radii
