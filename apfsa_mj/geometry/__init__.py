"""Exact clearance of points and segments to the scene's obstacles (pure numpy).

This is the one validity checker of the project: every planner plans against it, the
tests verify every path with it, and the MuJoCo world is built from the same
:class:`~apfsa_mj.scene.Scene`, so planning and simulation agree on where obstacles are.

*Clearance* is the signed distance from the UAV centre to an obstacle's surface minus
the scene's ``uav_radius``: positive in free space, zero on contact of the UAV's bounding
sphere, negative in penetration.

* Tree (cylinder of radius ``r``, ``z`` in ``[0, h]``), with ``q_r = |p_xy - c| - r`` and
  ``q_z = |p_z - h/2| - h/2``:
  ``d = min(max(q_r, q_z), 0) + |max(q, 0)|`` (the exact signed distance, top included).
* Sphere of centre ``c`` and radius ``r``: ``d = |p - c| - r``.

For segments the minimum over the segment is exact for spheres (closest point in
closed form) and found to 1e-9 m for trees by golden-section search, which is exact up to
that tolerance because the signed distance of a convex body is convex along a line.
Moving spheres are checked at the segment's end times and at samples of their relative
motion (every ``mover_step`` metres of relative displacement).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from apfsa_mj.scene import Scene

_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


# ----------------------------------------------------------------------------------------
# Primitive signed distances (no inflation)
# ----------------------------------------------------------------------------------------


def cylinder_distance(
    points: np.ndarray, centers: np.ndarray, radii: np.ndarray, heights: np.ndarray
) -> np.ndarray:
    """Signed distance from points to finite vertical cylinders standing on ``z = 0``.

    Args:
        points: Shape ``(..., 3)`` [m].
        centers: Axis positions, shape ``(M, 2)`` [m].
        radii: Shape ``(M,)`` [m].
        heights: Shape ``(M,)`` [m].

    Returns:
        Shape ``(..., M)`` [m]; negative inside.

    """
    p = np.asarray(points, dtype=float)[..., None, :]
    q_r = np.hypot(p[..., 0] - centers[:, 0], p[..., 1] - centers[:, 1]) - radii
    q_z = np.abs(p[..., 2] - 0.5 * heights) - 0.5 * heights
    outside = np.hypot(np.maximum(q_r, 0.0), np.maximum(q_z, 0.0))
    return np.minimum(np.maximum(q_r, q_z), 0.0) + outside


def cylinder_distance_gradient(
    points: np.ndarray, centers: np.ndarray, radii: np.ndarray, heights: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance to vertical cylinders and its gradient with respect to the point.

    Args:
        points: Shape ``(N, 3)`` [m].
        centers: Shape ``(M, 2)`` [m].
        radii: Shape ``(M,)`` [m].
        heights: Shape ``(M,)`` [m].

    Returns:
        ``(d, grad)`` of shapes ``(N, M)`` and ``(N, M, 3)``; ``grad`` is a unit vector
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


def sphere_distance(points: np.ndarray, centers: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Signed distance ``|p - c| - r`` from points ``(..., 3)`` to spheres; ``(..., M)`` [m]."""
    p = np.asarray(points, dtype=float)[..., None, :]
    return np.linalg.norm(p - centers, axis=-1) - radii


def sphere_distance_gradient(
    points: np.ndarray, centers: np.ndarray, radii: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance to spheres, ``(N, M)``, and its unit gradient, ``(N, M, 3)``."""
    diff = np.asarray(points, dtype=float)[:, None, :] - centers
    norm = np.linalg.norm(diff, axis=-1)
    safe = np.where(norm > 0.0, norm, 1.0)[..., None]
    grad = np.where(norm[..., None] > 0.0, diff / safe, np.array([1.0, 0.0, 0.0]))
    return norm - radii, grad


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


def segment_cylinder_distance(
    a: np.ndarray,
    b: np.ndarray,
    centers: np.ndarray,
    radii: np.ndarray,
    heights: np.ndarray,
    tol: float = 1e-7,
) -> np.ndarray:
    """Minimum signed distance from segment ``a -> b`` to each cylinder, ``(M,)`` [m].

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
    half_h = 0.5 * heights

    def f(s: np.ndarray) -> np.ndarray:
        # Distance of the point at parameter s[k] to cylinder k (one point per cylinder).
        pts = a + s[:, None] * ab
        q_r = np.hypot(pts[:, 0] - centers[:, 0], pts[:, 1] - centers[:, 1]) - radii
        q_z = np.abs(pts[:, 2] - half_h) - half_h
        outside = np.hypot(np.maximum(q_r, 0.0), np.maximum(q_z, 0.0))
        return np.minimum(np.maximum(q_r, q_z), 0.0) + outside

    ends = np.minimum(f(np.zeros(m)), f(np.ones(m)))
    if length <= tol:
        return ends
    lo = np.zeros(m)
    hi = np.ones(m)
    c = hi - _GOLDEN
    d = lo + _GOLDEN
    fc = f(c)
    fd = f(d)
    iterations = math.ceil(math.log(tol / length) / math.log(_GOLDEN))
    for _ in range(iterations):
        left = fc < fd  # the minimum lies in [lo, d]
        hi = np.where(left, d, hi)
        lo = np.where(left, lo, c)
        new_c = np.where(left, hi - _GOLDEN * (hi - lo), d)
        new_d = np.where(left, c, lo + _GOLDEN * (hi - lo))
        fe = f(np.where(left, new_c, new_d))
        fc, fd = np.where(left, fe, fd), np.where(left, fc, fe)
        c, d = new_c, new_d
    return np.minimum(np.minimum(fc, fd), ends)


# ----------------------------------------------------------------------------------------
# Scene-level checker
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Clearances:
    """Clearance of one point to each obstacle class [m] (``inf`` when a class is empty).

    Attributes:
        trees: Minimum clearance to the trees.
        no_fly: Minimum clearance to the static no-fly spheres.
        movers: Minimum clearance to the moving spheres (at the given time).
        ground: Height of the UAV's bounding sphere above the ground.

    """

    trees: float
    no_fly: float
    movers: float
    ground: float

    @property
    def minimum(self) -> float:
        """Smallest clearance over every class (ground excluded: it is a bound)."""
        return min(self.trees, self.no_fly, self.movers)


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
    return Clearances(
        trees=_min_or_inf(trees) - r,
        no_fly=_min_or_inf(no_fly) - r,
        movers=_min_or_inf(movers) - r,
        ground=float(p[2]) - r,
    )


def static_clearance(scene: Scene, points: np.ndarray) -> np.ndarray:
    """Clearance of points ``(N, 3)`` to the static obstacles (trees, no-fly), ``(N,)`` [m]."""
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
    return best - scene.uav_radius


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


@dataclass(frozen=True)
class PathCheck:
    """Result of verifying a path against exact geometry.

    Attributes:
        ok: No waypoint and no segment leaves the bounds or has clearance below ``margin``.
        min_clearance: Smallest clearance over every segment [m].
        first_bad_segment: Index ``i`` of the first bad segment ``w[i] -> w[i+1]``
            (or of the waypoint when the path has one point); ``-1`` when ``ok``.
        reason: What is wrong with the first bad segment, ``""`` when ``ok``.

    """

    ok: bool
    min_clearance: float
    first_bad_segment: int
    reason: str


def _pairwise_cylinder_distance(
    a: np.ndarray, ab: np.ndarray, centers: np.ndarray, radii: np.ndarray,
    heights: np.ndarray, tol: float = 1e-7,
) -> np.ndarray:
    """Minimum signed distance of segment ``k`` (``a[k] + s ab[k]``) to cylinder ``k``.

    Golden-section search on the convex distance along each segment, all pairs at once
    (see :func:`segment_cylinder_distance`); accurate to ``tol`` metres.
    """
    m = len(radii)
    if m == 0:
        return np.zeros(0)
    half_h = 0.5 * heights

    def f(s: np.ndarray) -> np.ndarray:
        pts = a + s[:, None] * ab
        q_r = np.hypot(pts[:, 0] - centers[:, 0], pts[:, 1] - centers[:, 1]) - radii
        q_z = np.abs(pts[:, 2] - half_h) - half_h
        outside = np.hypot(np.maximum(q_r, 0.0), np.maximum(q_z, 0.0))
        return np.minimum(np.maximum(q_r, q_z), 0.0) + outside

    ends = np.minimum(f(np.zeros(m)), f(np.ones(m)))
    length = float(np.linalg.norm(ab, axis=1).max())
    if length <= tol:
        return ends
    lo = np.zeros(m)
    hi = np.ones(m)
    c = hi - _GOLDEN
    d = lo + _GOLDEN
    fc = f(c)
    fd = f(d)
    for _ in range(math.ceil(math.log(tol / length) / math.log(_GOLDEN))):
        left = fc < fd
        hi = np.where(left, d, hi)
        lo = np.where(left, lo, c)
        new_c = np.where(left, hi - _GOLDEN * (hi - lo), d)
        new_d = np.where(left, c, lo + _GOLDEN * (hi - lo))
        fe = f(np.where(left, new_c, new_d))
        fc, fd = np.where(left, fe, fd), np.where(left, fc, fe)
        c, d = new_c, new_d
    return np.minimum(np.minimum(fc, fd), ends)


def path_static_clearances(scene: Scene, waypoints: np.ndarray) -> np.ndarray:
    """Exact minimum clearance of each segment of a polyline to the static obstacles [m].

    The same rule as :func:`segment_static_clearance`, vectorised over the segments: a
    tree is searched exactly for a segment only when the gap between their bounding
    boxes does not exceed the smaller of the segment's end-point distances.

    Args:
        scene: The scene.
        waypoints: Shape (N, 3) [m]; one point counts as one zero-length segment.

    Returns:
        Shape (max(N - 1, 1),).
    """
    w = np.atleast_2d(np.asarray(waypoints, dtype=float))
    a = w[:-1] if len(w) > 1 else w
    b = w[1:] if len(w) > 1 else w
    n_seg = len(a)
    best = np.full(n_seg, math.inf)
    ab = b - a
    if scene.spheres:
        cs, rs = scene.sphere_centers, scene.sphere_radii
        denom = np.einsum("ij,ij->i", ab, ab)
        safe = np.where(denom > 0.0, denom, 1.0)
        t = np.einsum("skj,sj->sk", cs[None, :, :] - a[:, None, :], ab) / safe[:, None]
        t = np.clip(np.where(denom[:, None] > 0.0, t, 0.0), 0.0, 1.0)
        closest = a[:, None, :] + t[..., None] * ab[:, None, :]
        best = np.minimum(best, (np.linalg.norm(closest - cs, axis=-1) - rs).min(axis=1))
    if scene.cylinders:
        c, rr, hh = scene.cylinder_centers, scene.cylinder_radii, scene.cylinder_heights
        chunk = max(1, 2_000_000 // len(rr))
        for start in range(0, n_seg, chunk):
            sa, sb = a[start : start + chunk], b[start : start + chunk]
            lo, hi = np.minimum(sa, sb), np.maximum(sa, sb)
            gap_x = np.maximum(0.0, np.maximum(lo[:, None, 0] - (c[:, 0] + rr),
                                               (c[:, 0] - rr) - hi[:, None, 0]))
            gap_y = np.maximum(0.0, np.maximum(lo[:, None, 1] - (c[:, 1] + rr),
                                               (c[:, 1] - rr) - hi[:, None, 1]))
            gap_z = np.maximum(0.0, lo[:, None, 2] - hh)
            lower = np.sqrt(gap_x**2 + gap_y**2 + gap_z**2)
            upper = np.minimum(cylinder_distance(sa, c, rr, hh), cylinder_distance(sb, c, rr, hh))
            bound = np.maximum(upper.min(axis=1), 0.0) + 1e-9
            seg_idx, tree_idx = np.nonzero(lower <= bound[:, None])
            exact = _pairwise_cylinder_distance(
                sa[seg_idx], (sb - sa)[seg_idx], c[tree_idx], rr[tree_idx], hh[tree_idx]
            )
            part = np.full(len(sa), math.inf)
            np.minimum.at(part, seg_idx, exact)
            best[start : start + chunk] = np.minimum(best[start : start + chunk], part)
    return best - scene.uav_radius


def path_mover_clearances(
    scene: Scene, waypoints: np.ndarray, times: np.ndarray, mover_step: float = 0.05
) -> np.ndarray:
    """Minimum clearance of each segment to the moving spheres, flown in time [m].

    Each segment is flown linearly from its start time to its end time and sampled no
    more than ``mover_step`` metres of relative motion apart (both ends included), as
    :func:`segment_mover_clearance`.

    Returns:
        Shape (max(N - 1, 1),); ``inf`` without moving spheres.
    """
    w = np.atleast_2d(np.asarray(waypoints, dtype=float))
    tt = np.atleast_1d(np.asarray(times, dtype=float))
    a, b = (w[:-1], w[1:]) if len(w) > 1 else (w, w)
    ta, tb = (tt[:-1], tt[1:]) if len(w) > 1 else (tt, tt)
    n_seg = len(a)
    if not scene.moving_spheres:
        return np.full(n_seg, math.inf)
    span = np.linalg.norm(b - a, axis=1) + scene.mover_motions.max_speed * np.abs(tb - ta)
    counts = np.maximum(2, np.ceil(span / mover_step).astype(int) + 1)
    seg = np.repeat(np.arange(n_seg), counts)
    offsets = np.concatenate([[0], np.cumsum(counts)[:-1]])
    frac = (np.arange(len(seg)) - offsets[seg]) / (counts[seg] - 1)
    points = a[seg] + frac[:, None] * (b - a)[seg]
    t = ta[seg] + frac * (tb - ta)[seg]
    centers = scene.mover_rest_centers + scene.mover_motions.offsets(t)
    d = (np.linalg.norm(points[:, None, :] - centers, axis=-1) - scene.mover_radii).min(axis=1)
    return np.minimum.reduceat(d, offsets) - scene.uav_radius


def check_path(
    scene: Scene,
    waypoints: np.ndarray,
    times: np.ndarray | None = None,
    margin: float = 0.0,
) -> PathCheck:
    """Verify every waypoint and segment of a path against the scene.

    Args:
        scene: The scene.
        waypoints: Shape ``(N, 3)`` [m].
        times: Waypoint times ``(N,)`` [s]; needed to check moving spheres (skipped when
            None).
        margin: Required clearance [m] beyond ``uav_radius``.

    Returns:
        A :class:`PathCheck`; ``min_clearance`` is the smallest segment clearance up to
        and including the first bad segment.

    """
    w = np.atleast_2d(np.asarray(waypoints, dtype=float))
    if w.shape[0] == 0 or w.shape[-1] != 3 or not np.all(np.isfinite(w)):
        return PathCheck(False, -math.inf, 0, "waypoints must be a non-empty finite (N, 3) array")
    inside = inside_bounds(scene, w)
    seg_inside = inside[:-1] & inside[1:] if len(w) > 1 else inside
    static = path_static_clearances(scene, w)
    movers = (
        path_mover_clearances(scene, w, np.asarray(times, dtype=float))
        if times is not None and scene.moving_spheres
        else np.full(len(static), math.inf)
    )
    bad = ~seg_inside | (static < margin) | (movers < margin)
    if not bad.any():
        return PathCheck(True, float(np.minimum(static, movers).min()), -1, "")
    i = int(np.argmax(bad))
    best = float(np.minimum(static[: i + 1], movers[: i + 1]).min()) if i else math.inf
    if not seg_inside[i]:
        return PathCheck(False, float(np.minimum(static[:i], movers[:i]).min()) if i else
                         math.inf, i, "leaves bounds")
    best = float(min(best, static[i], movers[i]))
    if static[i] < margin:
        return PathCheck(False, best, i, f"static clearance {static[i]:.4f} m < {margin} m")
    return PathCheck(False, best, i, f"moving-sphere clearance {movers[i]:.4f} m < {margin} m")


def path_length(waypoints: np.ndarray) -> float:
    """Sum of segment lengths of a polyline ``(N, 3)`` [m]."""
    w = np.asarray(waypoints, dtype=float)
    if len(w) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(w, axis=0), axis=1).sum())


# ----------------------------------------------------------------------------------------
# Fast boolean clearance tests (for planners' validity callbacks)
# ----------------------------------------------------------------------------------------


def _cylinder_sd(x: float, y: float, z: float, r: float, half_h: float) -> float:
    """Signed distance of the point ``(x, y, z)`` (relative to the axis foot) to a tree."""
    q_r = math.sqrt(x * x + y * y) - r
    q_z = abs(z - half_h) - half_h
    if q_r > 0.0 and q_z > 0.0:
        return math.hypot(q_r, q_z)
    return q_r if q_r > q_z else q_z


class ClearanceIndex:
    """Per-scene spatial index answering "is this point / segment free?" quickly and exactly.

    Trees and static no-fly spheres are hashed into a uniform 2D grid over ``(x, y)``:
    an obstacle is listed in every cell that its footprint (disc of radius ``r``),
    grown by ``uav_radius + pad``, touches. A point query visits its own cell; a segment
    query visits the cells that the segment's ``(x, y)`` projection crosses (Amanatides-Woo
    traversal), so far-away obstacles cost nothing. Any obstacle whose clearance to the
    segment is below a ``margin <= pad`` is listed in one of those cells, because the
    closest point lies on the segment inside the grown footprint. Larger margins fall back
    to testing every obstacle, so answers never depend on the index.

    Each candidate obstacle is then tested exactly:

    * spheres: closest point of the segment in closed form;
    * trees: culled by the closed-form minimum of the horizontal distance (which bounds
      the 3D distance from below) and by the segment's height range; a point of
      violation is looked for at the horizontal closest point and the end points;
      if neither decides, a golden-section search on the signed distance (convex along
      the segment) runs until either a sample violates the margin (not free) or the
      1-Lipschitz lower bound ``min(samples) - length * bracket`` clears it (free).

    The answer is conservative: ``True`` means the clearance is ``>= margin`` (up to
    floating-point rounding); ``False`` means a violation was found or the clearance is
    within ``tol`` metres of ``margin`` and could not be told apart from it.

    Moving spheres and the scene bounds are not part of these tests (as
    :func:`segment_static_clearance`); planners bound their samples to the box
    themselves.

    Args:
        scene: The scene to index (only its static obstacles are read).
        cell_size: Grid cell edge [m]; ``None`` picks about ``sqrt(area / n)`` for ``n``
            obstacles (about one obstacle per cell), but at least twice the largest
            grown footprint radius.
        pad: Extra growth of the footprints [m]; margins up to ``pad`` use the grid.
        tol: Tolerance [m] of the tree test near tangency, > 0.

    """

    def __init__(
        self,
        scene: Scene,
        cell_size: float | None = None,
        pad: float = 1.0,
        tol: float = 1e-9,
    ) -> None:
        if pad < 0.0 or not math.isfinite(pad):
            raise ValueError(f"pad {pad!r} must be finite and >= 0")
        if not tol > 0.0:
            raise ValueError(f"tol {tol!r} must be > 0")
        self.scene = scene
        self.pad = float(pad)
        self.tol = float(tol)
        self._uav_radius = float(scene.uav_radius)
        # (cx, cy, r, h/2) per tree and (cx, cy, cz, r) per sphere, as Python floats.
        self._trees: list[tuple[float, float, float, float]] = [
            (float(c.center[0]), float(c.center[1]), float(c.radius), 0.5 * float(c.height))
            for c in scene.cylinders
        ]
        self._spheres: list[tuple[float, float, float, float]] = [
            (float(s.center[0]), float(s.center[1]), float(s.center[2]), float(s.radius))
            for s in scene.spheres
        ]
        grow = self._uav_radius + self.pad
        # Footprints (x, y, grown radius) of every obstacle; trees first, then spheres.
        feet = [(cx, cy, r + grow) for cx, cy, r, _ in self._trees]
        feet += [(cx, cy, r + grow) for cx, cy, _, r in self._spheres]
        x0 = float(scene.lower[0])
        y0 = float(scene.lower[1])
        x1 = float(scene.upper[0])
        y1 = float(scene.upper[1])
        for cx, cy, rg in feet:
            x0, y0 = min(x0, cx - rg), min(y0, cy - rg)
            x1, y1 = max(x1, cx + rg), max(y1, cy + rg)
        if cell_size is None:
            n = max(len(feet), 1)
            cell_size = math.sqrt((x1 - x0) * (y1 - y0) / n)
            cell_size = max(cell_size, 2.0 * max((rg for _, _, rg in feet), default=0.0))
        if not (cell_size > 0.0 and math.isfinite(cell_size)):
            raise ValueError(f"cell_size {cell_size!r} must be finite and > 0")
        self.cell_size = float(cell_size)
        self._x0 = x0
        self._y0 = y0
        self._nx = max(1, math.ceil((x1 - x0) / self.cell_size))
        self._ny = max(1, math.ceil((y1 - y0) / self.cell_size))
        self._x1 = x0 + self._nx * self.cell_size
        self._y1 = y0 + self._ny * self.cell_size
        cells: list[list[int]] = [[] for _ in range(self._nx * self._ny)]
        slack = 1e-9 * max(1.0, abs(x0), abs(y0), abs(x1), abs(y1))
        for k, (cx, cy, rg) in enumerate(feet):
            rg += slack
            i_lo = max(0, math.floor((cx - rg - x0) / self.cell_size))
            i_hi = min(self._nx - 1, math.floor((cx + rg - x0) / self.cell_size))
            j_lo = max(0, math.floor((cy - rg - y0) / self.cell_size))
            j_hi = min(self._ny - 1, math.floor((cy + rg - y0) / self.cell_size))
            for i in range(i_lo, i_hi + 1):
                gx = max(x0 + i * self.cell_size - cx, 0.0, cx - (x0 + (i + 1) * self.cell_size))
                for j in range(j_lo, j_hi + 1):
                    gy = max(
                        y0 + j * self.cell_size - cy, 0.0, cy - (y0 + (j + 1) * self.cell_size)
                    )
                    if gx * gx + gy * gy <= rg * rg:
                        cells[i * self._ny + j].append(k)
        n_trees = len(self._trees)
        # Per cell: (tree indices, sphere indices).
        self._cells: list[tuple[tuple[int, ...], tuple[int, ...]]] = [
            (tuple(k for k in c if k < n_trees), tuple(k - n_trees for k in c if k >= n_trees))
            for c in cells
        ]
        self._all = (tuple(range(n_trees)), tuple(range(len(self._spheres))))
        self._stamp_t = [0] * n_trees
        self._stamp_s = [0] * len(self._spheres)
        # Query numbers for de-duplicating candidates; next() on a count is atomic in
        # CPython, so concurrent queries never share a number (at worst they re-test).
        self._queries = itertools.count(1)

    # --- candidates -------------------------------------------------------------------

    def _cell_of(self, x: float, y: float) -> int:
        i = min(self._nx - 1, max(0, math.floor((x - self._x0) / self.cell_size)))
        j = min(self._ny - 1, max(0, math.floor((y - self._y0) / self.cell_size)))
        return i * self._ny + j

    def _segment_cells(self, ax: float, ay: float, bx: float, by: float) -> list[int]:
        """Flat indices of the grid cells that the 2D segment ``a -> b`` touches."""
        c = self.cell_size
        inside_a = self._x0 <= ax < self._x1 and self._y0 <= ay < self._y1
        if inside_a and self._x0 <= bx < self._x1 and self._y0 <= by < self._y1:
            i = int((ax - self._x0) // c)
            j = int((ay - self._y0) // c)
            if i == int((bx - self._x0) // c) and j == int((by - self._y0) // c):
                return [i * self._ny + j]  # the common case: one cell
        dx = bx - ax
        dy = by - ay
        # Clip to the grid rectangle (Liang-Barsky); outside it there are no obstacles.
        t0, t1 = 0.0, 1.0
        for p, q in (
            (-dx, ax - self._x0),
            (dx, self._x1 - ax),
            (-dy, ay - self._y0),
            (dy, self._y1 - ay),
        ):
            if p == 0.0:
                if q < 0.0:
                    return []
            else:
                t = q / p
                if p < 0.0:
                    t0 = max(t0, t)
                else:
                    t1 = min(t1, t)
        if t0 > t1:
            return []
        sx, sy = ax + t0 * dx, ay + t0 * dy
        ex, ey = ax + t1 * dx, ay + t1 * dy
        i = min(self._nx - 1, max(0, math.floor((sx - self._x0) / c)))
        j = min(self._ny - 1, max(0, math.floor((sy - self._y0) / c)))
        i_end = min(self._nx - 1, max(0, math.floor((ex - self._x0) / c)))
        j_end = min(self._ny - 1, max(0, math.floor((ey - self._y0) / c)))
        out = [i * self._ny + j]
        if i == i_end and j == j_end:
            return out
        step_i = 1 if dx > 0.0 else -1
        step_j = 1 if dy > 0.0 else -1
        # Parameter (along a -> b) at which the ray crosses the next x / y cell boundary.
        if dx != 0.0:
            next_x = self._x0 + (i + (1 if dx > 0.0 else 0)) * c
            t_max_x = (next_x - ax) / dx
            t_delta_x = c / abs(dx)
        else:
            t_max_x = t_delta_x = math.inf
        if dy != 0.0:
            next_y = self._y0 + (j + (1 if dy > 0.0 else 0)) * c
            t_max_y = (next_y - ay) / dy
            t_delta_y = c / abs(dy)
        else:
            t_max_y = t_delta_y = math.inf
        limit = abs(i_end - i) + abs(j_end - j)
        for _ in range(limit):
            if t_max_x < t_max_y:
                i += step_i
                t_max_x += t_delta_x
            elif t_max_y < t_max_x:
                j += step_j
                t_max_y += t_delta_y
            else:  # Through a corner; rounding may hide a sliver of a side cell: list both.
                if 0 <= i + step_i < self._nx:
                    out.append((i + step_i) * self._ny + j)
                if 0 <= j + step_j < self._ny:
                    out.append(i * self._ny + j + step_j)
                i += step_i
                j += step_j
                t_max_x += t_delta_x
                t_max_y += t_delta_y
            if not (0 <= i < self._nx and 0 <= j < self._ny):
                break
            out.append(i * self._ny + j)
            if i == i_end and j == j_end:
                break
        return out

    # --- exact per-obstacle tests ----------------------------------------------------------

    def _tree_segment_free(
        self,
        k: int,
        ax: float,
        ay: float,
        az: float,
        dx: float,
        dy: float,
        dz: float,
        rho: float,
    ) -> bool:
        cx, cy, r, half_h = self._trees[k]
        ex = ax - cx
        ey = ay - cy
        a2 = dx * dx + dy * dy
        t_star = 0.0
        if a2 > 0.0:
            t_star = min(1.0, max(0.0, -(ex * dx + ey * dy) / a2))
        px = ex + t_star * dx
        py = ey + t_star * dy
        if math.sqrt(px * px + py * py) - r >= rho:
            return True  # the horizontal distance alone clears it
        z_lo = min(az, az + dz)
        z_hi = max(az, az + dz)
        if z_lo - 2.0 * half_h >= rho or -z_hi >= rho:
            return True  # entirely above the top or below the foot
        if _cylinder_sd(px, py, az + t_star * dz, r, half_h) < rho:
            return False
        if _cylinder_sd(ex, ey, az, r, half_h) < rho:
            return False
        if _cylinder_sd(ex + dx, ey + dy, az + dz, r, half_h) < rho:
            return False
        return self._golden_free(ex, ey, az, dx, dy, dz, r, half_h, rho)

    def _golden_free(
        self,
        ex: float,
        ey: float,
        az: float,
        dx: float,
        dy: float,
        dz: float,
        r: float,
        half_h: float,
        rho: float,
    ) -> bool:
        """Decide ``min_t sd(a + t d) >= rho`` for one tree by golden-section search."""
        length = math.sqrt(dx * dx + dy * dy + dz * dz)
        lo, hi = 0.0, 1.0
        c = hi - _GOLDEN * (hi - lo)
        d = lo + _GOLDEN * (hi - lo)
        fc = _cylinder_sd(ex + c * dx, ey + c * dy, az + c * dz, r, half_h)
        fd = _cylinder_sd(ex + d * dx, ey + d * dy, az + d * dz, r, half_h)
        while True:
            best = fc if fc < fd else fd
            if best < rho:
                return False
            slack = length * (hi - lo)
            if best - slack >= rho:
                return True
            if slack <= self.tol:
                return False  # within tol of the margin: conservatively not free
            if fc < fd:
                hi, d, fd = d, c, fc
                c = hi - _GOLDEN * (hi - lo)
                fc = _cylinder_sd(ex + c * dx, ey + c * dy, az + c * dz, r, half_h)
            else:
                lo, c, fc = c, d, fd
                d = lo + _GOLDEN * (hi - lo)
                fd = _cylinder_sd(ex + d * dx, ey + d * dy, az + d * dz, r, half_h)

    def _sphere_segment_free(
        self,
        k: int,
        ax: float,
        ay: float,
        az: float,
        dx: float,
        dy: float,
        dz: float,
        rho: float,
    ) -> bool:
        cx, cy, cz, r = self._spheres[k]
        ex = ax - cx
        ey = ay - cy
        ez = az - cz
        a2 = dx * dx + dy * dy + dz * dz
        t = 0.0
        if a2 > 0.0:
            t = min(1.0, max(0.0, -(ex * dx + ey * dy + ez * dz) / a2))
        px = ex + t * dx
        py = ey + t * dy
        pz = ez + t * dz
        return math.sqrt(px * px + py * py + pz * pz) - r >= rho

    # --- public queries ----------------------------------------------------------------

    def point_is_free_xyz(self, x: float, y: float, z: float, margin: float = 0.0) -> bool:
        """Whether the point ``(x, y, z)`` [m] has static clearance ``>= margin`` [m]."""
        rho = self._uav_radius + margin
        trees, spheres = self._cells[self._cell_of(x, y)] if margin <= self.pad else self._all
        for k in trees:
            cx, cy, r, half_h = self._trees[k]
            if _cylinder_sd(x - cx, y - cy, z, r, half_h) < rho:
                return False
        for k in spheres:
            cx, cy, cz, r = self._spheres[k]
            ex, ey, ez = x - cx, y - cy, z - cz
            if math.sqrt(ex * ex + ey * ey + ez * ez) - r < rho:
                return False
        return True

    def segment_is_free_xyz(
        self,
        ax: float,
        ay: float,
        az: float,
        bx: float,
        by: float,
        bz: float,
        margin: float = 0.0,
    ) -> bool:
        """Whether segment ``a -> b`` [m] has static clearance ``>= margin`` [m] everywhere.

        The scalar fast path of :meth:`segment_is_free` (no array conversion), for
        planner callbacks. Conservative within :attr:`tol`, see the class docstring.
        """
        rho = self._uav_radius + margin
        dx, dy, dz = bx - ax, by - ay, bz - az
        if margin > self.pad:
            tree_ids: list[int] | tuple[int, ...] = self._all[0]
            sphere_ids: list[int] | tuple[int, ...] = self._all[1]
        else:
            cells = self._segment_cells(ax, ay, bx, by)
            if len(cells) == 1:
                tree_ids, sphere_ids = self._cells[cells[0]]
            else:
                q = next(self._queries)
                stamp_t = self._stamp_t
                stamp_s = self._stamp_s
                tree_ids = []
                sphere_ids = []
                for cell in cells:
                    t_ids, s_ids = self._cells[cell]
                    for k in t_ids:
                        if stamp_t[k] != q:
                            stamp_t[k] = q
                            tree_ids.append(k)
                    for k in s_ids:
                        if stamp_s[k] != q:
                            stamp_s[k] = q
                            sphere_ids.append(k)
        for k in tree_ids:
            if not self._tree_segment_free(k, ax, ay, az, dx, dy, dz, rho):
                return False
        return all(self._sphere_segment_free(k, ax, ay, az, dx, dy, dz, rho) for k in sphere_ids)

    def point_is_free(self, point: np.ndarray, margin: float = 0.0) -> bool:
        """Whether ``point`` (3,) [m] has static clearance ``>= margin`` [m]."""
        x, y, z = np.asarray(point, dtype=float).tolist()
        return self.point_is_free_xyz(x, y, z, margin)

    def segment_is_free(self, a: np.ndarray, b: np.ndarray, margin: float = 0.0) -> bool:
        """Whether every point of segment ``a -> b`` (3,) [m] has clearance ``>= margin``."""
        ax, ay, az = np.asarray(a, dtype=float).tolist()
        bx, by, bz = np.asarray(b, dtype=float).tolist()
        return self.segment_is_free_xyz(ax, ay, az, bx, by, bz, margin)


def clearance_index(scene: Scene) -> ClearanceIndex:
    """Return the scene's default :class:`ClearanceIndex`, built on first use and kept.

    The index is stored in the scene's instance dictionary (as the scene's own cached
    properties are), so it lives exactly as long as the scene.
    """
    index = scene.__dict__.get("_clearance_index")
    if not isinstance(index, ClearanceIndex):
        index = ClearanceIndex(scene)
        scene.__dict__["_clearance_index"] = index
    return index


def point_is_free(scene: Scene, point: np.ndarray, margin: float = 0.0) -> bool:
    """Whether ``point`` [m] has static clearance (trees, no-fly spheres) ``>= margin`` [m].

    Exact; agrees with ``static_clearance(scene, point) >= margin``.
    """
    return clearance_index(scene).point_is_free(point, margin)


def segment_is_free(scene: Scene, a: np.ndarray, b: np.ndarray, margin: float = 0.0) -> bool:
    """Whether the whole segment ``a -> b`` [m] has static clearance ``>= margin`` [m].

    A fast boolean form of ``segment_static_clearance(scene, a, b) >= margin`` for
    planners' motion checks (see :class:`ClearanceIndex`; conservative within 1e-9 m).
    """
    return clearance_index(scene).segment_is_free(a, b, margin)


def flight_box(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """Return the box ``(lower, upper)`` [m] in which planners place the UAV centre.

    It is ``scene.bounds`` with the floor raised to ``uav_radius`` above the ground
    (``z = 0``), so the UAV's bounding sphere never touches the ground, unless the start
    or the goal is lower (then the floor is the lower of the two, and never below
    ``bounds``).
    """
    lower = scene.lower.copy()
    floor = min(scene.uav_radius, float(scene.start_array[2]), float(scene.goal_array[2]))
    lower[2] = max(lower[2], floor)
    return lower, scene.upper.copy()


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
        exits = np.where(u > 0, (scene.upper - o) / u, np.where(u < 0, (scene.lower - o) / u,
                                                                  math.inf))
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
