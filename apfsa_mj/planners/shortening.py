"""Shortening a collision-free polyline against exact geometry (shared by planners).

Grid A* and APF-SA+ both end with the same moves, each accepted only when the exact
segment test (:meth:`~apfsa_mj.geometry.ClearanceIndex.segment_is_free_xyz`) passes
with the required clearance:

* :func:`shortcut`: join each kept waypoint to the farthest later one it sees;
* :func:`move_towards`: slide one vertex towards a target as far as its two segments
  stay free (the target first, then bisection on the fraction of the move);
* :func:`cut_corners`: replace each corner by two points on its segments;
* :func:`drop_redundant`: remove vertices whose neighbours see each other.

None of them lengthens the path. Every test keeps ``TOUCH_SLACK_M`` beyond the asked
clearance: the moves slide points until a segment touches an obstacle, and without the
slack the exact checker's rounding (about 1e-15 m) would decide whether a touching path
counts as free.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from apfsa_mj.geometry import ClearanceIndex

TOUCH_SLACK_M = 1e-6


class TimedSegmentTest(Protocol):
    """A test of each new segment in time, beside the static one (e.g. moving spheres).

    :func:`shortcut` asks :meth:`free` about a segment from the last kept waypoint and,
    once it keeps a segment, calls :meth:`advance` so the test's clock moves on to the
    new kept waypoint.
    """

    def free(self, a: np.ndarray, b: np.ndarray) -> bool:
        """Whether ``a -> b``, flown from the current time, keeps its clearance."""
        ...

    def advance(self, a: np.ndarray, b: np.ndarray) -> None:
        """Move the clock on by the time ``a -> b`` takes."""
        ...


def segment_free(index: ClearanceIndex, a: np.ndarray, b: np.ndarray, margin: float) -> bool:
    """Whether segment ``a -> b`` keeps ``margin`` (plus the touch slack) of clearance."""
    return index.segment_is_free_xyz(
        float(a[0]), float(a[1]), float(a[2]), float(b[0]), float(b[1]), float(b[2]),
        margin + TOUCH_SLACK_M,
    )


def shortcut(
    path: np.ndarray,
    index: ClearanceIndex,
    margin: float,
    probes: int = 0,
    timed: TimedSegmentTest | None = None,
) -> list[np.ndarray]:
    """Join each kept waypoint to the farthest later one found visible.

    From waypoint ``i`` the search first probes up to ``probes`` later waypoints evenly
    spread from the last one back (a track that doubles back, as after an escape, is
    not visible in order; 0 skips this), then gallops and bisects from the farther of
    the probe found and ``i + 1``. Consecutive waypoints must see each other (they are
    a checked step of the path).

    Args:
        path: Waypoints [m], shape (N, 3).
        index: The scene's clearance index.
        margin: Clearance [m] every new segment keeps.
        probes: Later waypoints probed before galloping.
        timed: A test in time every new segment must also pass (None: static only).
            Consecutive waypoints are kept without asking it, so it should accept the
            track's own steps at their times (as the track was flown).

    Returns:
        The kept waypoints, first and last included.
    """

    def visible(a: np.ndarray, b: np.ndarray) -> bool:
        return segment_free(index, a, b, margin) and (timed is None or timed.free(a, b))

    out = [path[0]]
    i = 0
    last = len(path) - 1
    while i < last:
        good = i + 1
        if probes > 0:
            stride = max(1, (last - good) // probes)
            for j in range(last, good, -stride):
                if visible(path[i], path[j]):
                    good = j
                    break
        step = 1
        bad = -1
        while True:
            j = min(good + step, last)
            if j == good:
                break
            if visible(path[i], path[j]):
                good = j
                step *= 2
            else:
                bad = j
                break
        if bad > 0:
            while bad - good > 1:
                mid = (good + bad) // 2
                if visible(path[i], path[mid]):
                    good = mid
                else:
                    bad = mid
        if timed is not None:
            timed.advance(path[i], path[good])
        out.append(path[good])
        i = good
    return out


def move_towards(
    index: ClearanceIndex,
    fixed: np.ndarray,
    other: np.ndarray,
    v: np.ndarray,
    target: np.ndarray,
    margin: float,
    bisections: int,
) -> np.ndarray:
    """Move vertex ``v`` towards ``target`` as far as ``fixed -> x -> other`` stays free.

    The target itself is tried first, then ``bisections`` steps of bisection on the
    fraction of the move; ``v`` is returned when no move is free.
    """
    if segment_free(index, fixed, target, margin) and segment_free(index, target, other, margin):
        return target
    lo, hi = 0.0, 1.0
    best = v
    for _ in range(bisections):
        mid = 0.5 * (lo + hi)
        x = v + mid * (target - v)
        if segment_free(index, fixed, x, margin) and segment_free(index, x, other, margin):
            lo, best = mid, x
        else:
            hi = mid
    return best


def cut_corners(
    pts: list[np.ndarray], index: ClearanceIndex, margin: float, bisections: int
) -> None:
    """Replace each interior vertex ``v`` by two points on its segments, in place.

    The points are at the same distance ``s`` from ``v`` along ``v -> a`` and
    ``v -> b``, ``s`` the largest found (half the shorter segment first, then bisection)
    for which the segment between them is free; it is shorter than the corner, and
    only it needs checking. Where the path wraps an obstacle this doubles the vertices,
    so that later pulls can approach the arc.
    """
    out = [pts[0]]
    for k in range(1, len(pts) - 1):
        a, v, b = out[-1], pts[k], pts[k + 1]
        ua, ub = a - v, b - v
        la, lb = float(np.linalg.norm(ua)), float(np.linalg.norm(ub))
        if la == 0.0 or lb == 0.0:
            out.append(v)
            continue
        ua, ub = ua / la, ub / lb
        cap = 0.5 * min(la, lb)
        if segment_free(index, v + cap * ua, v + cap * ub, margin):
            out += [v + cap * ua, v + cap * ub]
            continue
        lo, hi = 0.0, cap
        for _ in range(bisections):
            mid = 0.5 * (lo + hi)
            if segment_free(index, v + mid * ua, v + mid * ub, margin):
                lo = mid
            else:
                hi = mid
        out += [v + lo * ua, v + lo * ub] if lo > 0.0 else [v]
    out.append(pts[-1])
    pts[:] = out


def drop_redundant(pts: list[np.ndarray], index: ClearanceIndex, margin: float) -> None:
    """Remove, in place, every interior vertex whose neighbours see each other."""
    k = 1
    while k < len(pts) - 1:
        if segment_free(index, pts[k - 1], pts[k + 1], margin):
            del pts[k]
        else:
            k += 1


def chord_point(a: np.ndarray, v: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Closest point to ``v`` of the chord ``a b`` (on it ``|a - x| + |x - b|`` is least)."""
    ab = b - a
    denom = float(ab @ ab)
    t = float(np.clip((v - a) @ ab / denom, 0.0, 1.0)) if denom > 0.0 else 0.0
    return a + t * ab
