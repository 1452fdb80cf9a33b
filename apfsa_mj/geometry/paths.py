"""Verifying whole paths against exact geometry: per-segment clearances, the path check.

The vectorised forms of :mod:`apfsa_mj.geometry.clearance` over the segments of a
polyline: static clearance exact (to 1e-7 m for trees), moving spheres flown in time
and sampled every ``mover_step`` metres of relative motion. :func:`check_path` is the
one validity check of the project: every planner's result and every test's path goes
through it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from apfsa_mj.geometry.clearance import inside_bounds, nearest_tree_distance
from apfsa_mj.geometry.primitives import (
    pairwise_segment_cylinder_distance,
    segments_sphere_distance,
    sphere_distance,
)
from apfsa_mj.geometry.spatial import exact_minimum, sphere_grid, tree_grid
from apfsa_mj.geometry.terrain import terrain_index
from apfsa_mj.scene import Scene

# Up to this many (segment, sphere) pairs are evaluated all at once, as they always were,
# when the scene has at most _DIRECT_SPHERES spheres; more spheres (a rescue area has
# hundreds) are taken from the sphere grid near the path, so the cost follows the path.
_DIRECT_PAIRS = 2_000_000
_DIRECT_SPHERES = 64
_BATCH_TREES = 2_000

__all__ = [
    "MoverConflict",
    "PathCheck",
    "check_path",
    "first_mover_conflict",
    "path_length",
    "path_mover_clearances",
    "path_static_clearances",
]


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


def path_static_clearances(scene: Scene, waypoints: np.ndarray) -> np.ndarray:
    """Exact minimum clearance of each segment of a polyline to the static obstacles [m].

    The same rule as :func:`segment_static_clearance`, vectorised over the segments: a
    tree is searched exactly for a segment only when the gap between their bounding
    boxes does not exceed the smaller of the segment's end-point distances. The trees
    (and, in a scene with more than 64, the spheres) are taken from the scene's spatial grid
    near each chunk of segments, so the cost grows with the path's length, not with the
    forest; the selection and every exact value are those of the all-tree loop. The
    terrain, when the scene has one, counts as a static obstacle.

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
    lo_all, hi_all = np.minimum(a, b), np.maximum(a, b)
    if scene.spheres:
        sc, sr = scene.sphere_centers, scene.sphere_radii
        if len(sr) <= _DIRECT_SPHERES and n_seg * len(sr) <= _DIRECT_PAIRS:
            d_s = segments_sphere_distance(a, b, sc, sr)
            best = np.minimum(best, d_s.min(axis=1))
        else:

            def sphere_min(rows: np.ndarray, spheres: np.ndarray) -> np.ndarray:
                d: np.ndarray = segments_sphere_distance(
                    a[rows], b[rows], sc[spheres], sr[spheres]
                ).min(axis=1)
                return d

            near = exact_minimum(sphere_grid(scene), lo_all[:, :2], hi_all[:, :2], sphere_min)
            best = np.minimum(best, near)
    if scene.cylinders:
        c, rr, hh = scene.cylinder_centers, scene.cylinder_radii, scene.cylinder_heights
        grid = tree_grid(scene)
        # Upper bound of each segment's minimum: the nearer end point's nearest tree.
        upper = np.minimum(nearest_tree_distance(scene, a), nearest_tree_distance(scene, b))
        bound_all = np.maximum(upper, 0.0) + 1e-9
        # Up to 2,000 trees, as many segments per batch as always (every batch then has
        # at most _DIRECT_PAIRS segment-tree pairs). In a larger forest a batch starts at
        # 1,000 segments and is halved until the trees near it make at most that many
        # pairs: the batches follow the path, not the size of the forest.
        widest = max(1, _DIRECT_PAIRS // min(len(rr), _BATCH_TREES))
        start = 0
        while start < n_seg:
            chunk = widest
            while True:
                lo, hi = lo_all[start : start + chunk], hi_all[start : start + chunk]
                bound = bound_all[start : start + chunk]
                trees = grid.in_box(
                    float(lo[:, 0].min()), float(lo[:, 1].min()),
                    float(hi[:, 0].max()), float(hi[:, 1].max()), float(bound.max()),
                )
                if chunk == 1 or len(lo) * len(trees) <= _DIRECT_PAIRS:
                    break
                chunk = max(1, chunk // 2)
            sa, sb = a[start : start + chunk], b[start : start + chunk]
            ct, rt, ht = c[trees], rr[trees], hh[trees]
            gap_x = np.maximum(
                0.0, np.maximum(lo[:, None, 0] - (ct[:, 0] + rt), (ct[:, 0] - rt) - hi[:, None, 0])
            )
            gap_y = np.maximum(
                0.0, np.maximum(lo[:, None, 1] - (ct[:, 1] + rt), (ct[:, 1] - rt) - hi[:, None, 1])
            )
            gap_z = np.maximum(0.0, lo[:, None, 2] - ht)
            lower = np.sqrt(gap_x**2 + gap_y**2 + gap_z**2)
            seg_idx, near_idx = np.nonzero(lower <= bound[:, None])
            tree_idx = trees[near_idx]
            exact = pairwise_segment_cylinder_distance(
                sa[seg_idx], (sb - sa)[seg_idx], c[tree_idx], rr[tree_idx], hh[tree_idx]
            )
            part = np.full(len(sa), math.inf)
            np.minimum.at(part, seg_idx, exact)
            best[start : start + chunk] = np.minimum(best[start : start + chunk], part)
            start += chunk
    index = terrain_index(scene)
    if index is not None:  # the terrain: exact per segment (apfsa_mj.geometry.terrain)
        ground = np.array([index.segment_distance(a[k], b[k]) for k in range(n_seg)])
        best = np.minimum(best, ground)
    return best - scene.uav_radius


def _mover_samples(
    scene: Scene, waypoints: np.ndarray, times: np.ndarray, mover_step: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Samples of a polyline flown in time, for the moving-sphere checks.

    Each segment is flown linearly from its start time to its end time and sampled no
    more than ``mover_step`` metres of relative motion apart (both ends included).

    Returns:
        ``(points (S, 3) [m], times (S,) [s], segment of each sample (S,), index of each
        segment's first sample (n_seg,))``.
    """
    w = np.atleast_2d(np.asarray(waypoints, dtype=float))
    tt = np.atleast_1d(np.asarray(times, dtype=float))
    a, b = (w[:-1], w[1:]) if len(w) > 1 else (w, w)
    ta, tb = (tt[:-1], tt[1:]) if len(w) > 1 else (tt, tt)
    n_seg = len(a)
    span = np.linalg.norm(b - a, axis=1) + scene.mover_motions.max_speed * np.abs(tb - ta)
    counts = np.maximum(2, np.ceil(span / mover_step).astype(int) + 1)
    seg = np.repeat(np.arange(n_seg), counts)
    offsets = np.concatenate([[0], np.cumsum(counts)[:-1]])
    frac = (np.arange(len(seg)) - offsets[seg]) / (counts[seg] - 1)
    points = a[seg] + frac[:, None] * (b - a)[seg]
    t = ta[seg] + frac * (tb - ta)[seg]
    return points, t, seg, offsets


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
    n_seg = max(len(w) - 1, 1)
    if not scene.moving_spheres:
        return np.full(n_seg, math.inf)
    points, t, _, offsets = _mover_samples(scene, w, times, mover_step)
    centers = scene.mover_rest_centers + scene.mover_motions.offsets(t)
    d = sphere_distance(points, centers, scene.mover_radii).min(axis=1)
    return np.minimum.reduceat(d, offsets) - scene.uav_radius


@dataclass(frozen=True)
class MoverConflict:
    """Where a path flown in time first comes too close to a moving sphere.

    Attributes:
        sphere: Index of the moving sphere in ``scene.moving_spheres``.
        time_s: Time of the conflict [s] (the first sample below the margin).
        position: UAV position then [m], shape (3,).
        distance_m: Distance flown along the path until then [m].
        clearance_m: Clearance to that sphere then [m] (below the margin).
        segment: Index ``i`` of the segment ``w[i] -> w[i+1]`` it lies on.

    """

    sphere: int
    time_s: float
    position: np.ndarray
    distance_m: float
    clearance_m: float
    segment: int

    def describe(self) -> str:
        """One line: which sphere, when, where along the path, how close."""
        return (
            f"moving sphere {self.sphere} at t = {self.time_s:.2f} s, "
            f"{self.distance_m:.1f} m along the path (clearance {self.clearance_m:.2f} m)"
        )


def first_mover_conflict(
    scene: Scene,
    waypoints: np.ndarray,
    times: np.ndarray,
    margin: float = 0.0,
    mover_step: float = 0.05,
) -> MoverConflict | None:
    """The first sample of a timed path whose clearance to a moving sphere is below ``margin``.

    The path is sampled as :func:`path_mover_clearances` samples it, so a path whose
    moving-sphere clearances all reach ``margin`` has no conflict and one that
    :func:`check_path` rejects for a moving sphere has one.

    Returns:
        The :class:`MoverConflict`, or None when there is none (or no moving sphere).
    """
    if not scene.moving_spheres:
        return None
    w = np.atleast_2d(np.asarray(waypoints, dtype=float))
    points, t, seg, _ = _mover_samples(scene, w, times, mover_step)
    centers = scene.mover_rest_centers + scene.mover_motions.offsets(t)
    clearance = sphere_distance(points, centers, scene.mover_radii) - scene.uav_radius
    bad = clearance.min(axis=1) < margin
    if not bad.any():
        return None
    k = int(np.argmax(bad))
    sphere = int(np.argmin(clearance[k]))
    before = path_length(w[: seg[k] + 1])
    return MoverConflict(
        sphere=sphere,
        time_s=float(t[k]),
        position=points[k].copy(),
        distance_m=before + float(np.linalg.norm(points[k] - w[seg[k]])),
        clearance_m=float(clearance[k, sphere]),
        segment=int(seg[k]),
    )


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
        return PathCheck(
            False,
            float(np.minimum(static[:i], movers[:i]).min()) if i else math.inf,
            i,
            "leaves bounds",
        )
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
