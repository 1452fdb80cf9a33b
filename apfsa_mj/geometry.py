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
        best = np.minimum(best, sphere_distance(p, scene.sphere_centers, scene.sphere_radii).min(-1))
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
        near = np.flatnonzero(lower_bound <= upper_bound)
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
    speed_bound = _mover_speed_bound(scene)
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


def _mover_speed_bound(scene: Scene) -> float:
    """Largest speed any moving sphere reaches, ``max |A w|`` [m/s]."""
    return max(
        (abs(m.motion.amplitude * m.motion.omega) for m in scene.moving_spheres), default=0.0
    )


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
        A :class:`PathCheck`.
    """
    w = np.atleast_2d(np.asarray(waypoints, dtype=float))
    if w.shape[0] == 0 or w.shape[-1] != 3 or not np.all(np.isfinite(w)):
        return PathCheck(False, -math.inf, 0, "waypoints must be a non-empty finite (N, 3) array")
    inside = inside_bounds(scene, w)
    best = math.inf
    segments = [(w[0], w[0])] if len(w) == 1 else list(zip(w[:-1], w[1:], strict=True))
    for i, (a, b) in enumerate(segments):
        if not (inside[i] and inside[min(i + 1, len(w) - 1)]):
            return PathCheck(False, best, i, "leaves bounds")
        c = segment_static_clearance(scene, a, b)
        best = min(best, c)
        if c < margin:
            return PathCheck(False, best, i, f"static clearance {c:.4f} m < {margin} m")
        if times is not None and scene.moving_spheres:
            t_a = float(times[i])
            t_b = float(times[min(i + 1, len(w) - 1)])
            cm = segment_mover_clearance(scene, a, b, t_a, t_b)
            best = min(best, cm)
            if cm < margin:
                return PathCheck(False, best, i, f"moving-sphere clearance {cm:.4f} m < {margin} m")
    return PathCheck(True, best, -1, "")


def path_length(waypoints: np.ndarray) -> float:
    """Sum of segment lengths of a polyline ``(N, 3)`` [m]."""
    w = np.asarray(waypoints, dtype=float)
    if len(w) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(w, axis=0), axis=1).sum())
