"""Compiled (numba) twins of the guidance's two tree queries, the same numbers as numpy's.

Online guidance asks, 25 times a simulated second, how far it is to the nearest tree
and how far it can fly ahead (:func:`~apfsa_mj.geometry.clearance.static_clearance_within`,
:func:`~apfsa_mj.geometry.raycast.free_distance`); a flight's metrics ask the nearest
tree of every logged point (:func:`~apfsa_mj.geometry.clearance.nearest_tree_distance`).
Their numpy forms stay the reference; the kernels here walk the cells of the scene's
:class:`~apfsa_mj.geometry.spatial.FootprintGrid` around the query and evaluate each
tree with the same floating-point operations in the same order as the numpy
expressions (elementwise arithmetic, ``np.hypot`` being the C library's ``hypot`` in
both), so the minimum over the trees is bit-for-bit the same; the tests compare them.
Without numba, or with ``APFSA_MJ_JIT=0``, :func:`kernels` returns None and the numpy
forms run.
"""

from __future__ import annotations

import math
import os
import types
from typing import Any

from apfsa_mj.geometry.primitives import cylinder_distance_scalar

__all__ = ["built_once", "kernels", "rebound", "trees_segment_free"]

_CACHE: dict[str, Any] = {}


def _cell_range(
    lo: float, hi: float, origin: float, cell: float, count: int
) -> tuple[int, int]:
    """Cells ``first..last`` of an axis that ``[lo, hi]`` overlaps; empty if first > last.

    numba does not check indices: callers must not index with an empty range.
    """
    first = max(0, math.floor((lo - origin) / cell))
    last = min(count - 1, math.floor((hi - origin) / cell))
    return first, last


def _nearest_tree(  # checked against numpy by the tests
    px: float, py: float, pz: float, reach: float,
    cx: Any, cy: Any, radius: Any, height: Any,
    order: Any, start: Any, x0: float, y0: float, cell: float, nx: int, ny: int,
    max_radius: float,
) -> float:
    """Smallest signed distance from ``p`` to a tree in the cells within ``reach``."""
    best = math.inf
    pad = reach + max_radius
    i0, i1 = _cell_range(px - pad, px + pad, x0, cell, nx)
    j0, j1 = _cell_range(py - pad, py + pad, y0, cell, ny)
    if i0 > i1 or j0 > j1:  # no cell of the grid within reach (start[] unguarded)
        return best
    for i in range(i0, i1 + 1):
        for k in range(start[i * ny + j0], start[i * ny + j1 + 1]):
            t = order[k]
            half = 0.5 * height[t]
            q_r = math.hypot(px - cx[t], py - cy[t]) - radius[t]
            q_z = abs(pz - half) - half
            outside = math.hypot(max(q_r, 0.0), max(q_z, 0.0))
            d = min(max(q_r, q_z), 0.0) + outside
            if d < best:
                best = d
    return best


def _nearest_trees(  # checked against numpy by the tests
    px: Any, py: Any, pz: Any, first_reach: float,
    cx: Any, cy: Any, radius: Any, height: Any,
    order: Any, start: Any, x0: float, y0: float, cell: float, nx: int, ny: int,
    max_radius: float, out: Any,
) -> None:
    """``out[n]``: the signed distance from point ``n`` to the nearest tree of all.

    Per point, :func:`_nearest_tree` within ``first_reach``, then four times as far,
    until the nearest tree found lies within the reach (no other can be nearer) or
    the reach spans every cell of the grid. The points must be finite.
    """
    for n in range(len(px)):
        reach = first_reach
        while True:
            best = _nearest_tree(px[n], py[n], pz[n], reach, cx, cy, radius, height,
                                 order, start, x0, y0, cell, nx, ny, max_radius)
            if best <= reach:
                break
            pad = reach + max_radius
            i0, i1 = _cell_range(px[n] - pad, px[n] + pad, x0, cell, nx)
            j0, j1 = _cell_range(py[n] - pad, py[n] + pad, y0, cell, ny)
            if i0 == 0 and i1 == nx - 1 and j0 == 0 and j1 == ny - 1:
                break  # every cell, every tree
            reach *= 4.0
        out[n] = best


def _ray_trees(  # checked against numpy by the tests
    ox: float, oy: float, oz: float, ux: float, uy: float, uz: float,
    length: float, r_uav: float,
    cx: Any, cy: Any, radius: Any, height: Any,
    order: Any, start: Any, x0: float, y0: float, cell: float, nx: int, ny: int,
    max_radius: float,
) -> float:
    """Smallest free distance along the unit ray to the inflated trees near it."""
    best = math.inf
    ex, ey = ox + length * ux, oy + length * uy
    pad = r_uav + max_radius
    i0, i1 = _cell_range(min(ox, ex) - pad, max(ox, ex) + pad, x0, cell, nx)
    j0, j1 = _cell_range(min(oy, ey) - pad, max(oy, ey) + pad, y0, cell, ny)
    if i0 > i1 or j0 > j1:  # the ray passes no cell of the grid (start[] unguarded)
        return best
    a2 = ux * ux + uy * uy
    for i in range(i0, i1 + 1):
        for k in range(start[i * ny + j0], start[i * ny + j1 + 1]):
            t = order[k]
            rad = radius[t] + r_uav
            top = height[t] + r_uav
            dx = ox - cx[t]
            dy = oy - cy[t]
            b2 = dx * ux + dy * uy
            q2 = dx * dx + dy * dy - rad * rad
            inside_xy = q2 < 0.0
            below_top = oz < top
            cand = math.inf
            if a2 > 0.0:
                disc = b2 * b2 - a2 * q2
                hit = disc >= 0.0
                s_side = (-b2 - math.sqrt(disc if hit else 0.0)) / a2
                z_side = oz + s_side * uz
                if hit and not inside_xy and s_side >= 0.0 and z_side <= top:
                    cand = s_side
            if uz < 0.0:
                s_top = (top - oz) / uz
                qx = dx + s_top * ux
                qy = dy + s_top * uy
                if not below_top and qx * qx + qy * qy <= rad * rad:
                    cand = min(cand, s_top)
            if inside_xy and below_top and (b2 < 0.0 or uz < 0.0):
                cand = 0.0
            if cand < best:
                best = cand
    return best


def trees_segment_free(
    ids: Any, ax: float, ay: float, az: float, dx: float, dy: float, dz: float,
    rho: float, cx: Any, cy: Any, radius: Any, half: Any, tol: float, golden: float,
) -> bool:
    """Whether segment ``a -> a + d`` keeps ``rho`` [m] from every tree of ``ids``.

    Per tree: the horizontal distance at the closest approach of the axis, the heights,
    the signed distance at that point and at both ends, then a golden-section search of
    ``min_t sd(a + t d)`` that is conservative within ``tol`` (not free when it cannot
    tell). Plain Python over lists (:class:`~apfsa_mj.geometry.index.ClearanceIndex`'s
    reference) or compiled over arrays (:func:`kernels`), the same operations.
    """
    for k in ids:
        ex = ax - cx[k]
        ey = ay - cy[k]
        r = radius[k]
        half_h = half[k]
        a2 = dx * dx + dy * dy
        t_star = 0.0
        if a2 > 0.0:
            t_star = min(1.0, max(0.0, -(ex * dx + ey * dy) / a2))
        px = ex + t_star * dx
        py = ey + t_star * dy
        if math.sqrt(px * px + py * py) - r >= rho:
            continue  # the horizontal distance alone clears it
        z_lo = min(az, az + dz)
        z_hi = max(az, az + dz)
        if z_lo - 2.0 * half_h >= rho or -z_hi >= rho:
            continue  # entirely above the top or below the foot
        if cylinder_distance_scalar(px, py, az + t_star * dz, r, half_h) < rho:
            return False
        if cylinder_distance_scalar(ex, ey, az, r, half_h) < rho:
            return False
        if cylinder_distance_scalar(ex + dx, ey + dy, az + dz, r, half_h) < rho:
            return False
        # Golden-section search of min_t sd(a + t d).
        length = math.sqrt(dx * dx + dy * dy + dz * dz)
        lo, hi = 0.0, 1.0
        c = hi - golden * (hi - lo)
        d = lo + golden * (hi - lo)
        fc = cylinder_distance_scalar(ex + c * dx, ey + c * dy, az + c * dz, r, half_h)
        fd = cylinder_distance_scalar(ex + d * dx, ey + d * dy, az + d * dz, r, half_h)
        while True:
            best = fc if fc < fd else fd
            if best < rho:
                return False
            slack = length * (hi - lo)
            if best - slack >= rho:
                break
            if slack <= tol:
                return False  # within tol of the margin: conservatively not free
            if fc < fd:
                hi, d, fd = d, c, fc
                c = hi - golden * (hi - lo)
                fc = cylinder_distance_scalar(ex + c * dx, ey + c * dy, az + c * dz, r, half_h)
            else:
                lo, c, fc = c, d, fd
                d = lo + golden * (hi - lo)
                fd = cylinder_distance_scalar(ex + d * dx, ey + d * dy, az + d * dz, r, half_h)
    return True


def _build() -> Any:
    try:
        import numba
    except ImportError:
        return None
    # Module-level functions, compiled with the helper bound to its compiled form: no
    # closure, so numba's on-disk cache finds them again in the next process.
    jit = numba.njit(cache=True)
    helpers = {"_cell_range": jit(_cell_range)}
    distance = {"cylinder_distance_scalar": jit(cylinder_distance_scalar)}
    segment = jit(rebound(trees_segment_free, distance))
    nearest = jit(rebound(_nearest_tree, helpers))
    many = jit(rebound(_nearest_trees, {**helpers, "_nearest_tree": nearest}))
    return nearest, jit(rebound(_ray_trees, helpers)), segment, many


def rebound(fn: Any, helpers: dict[str, Any]) -> Any:
    """``fn`` with the global names in ``helpers`` bound to other functions.

    A kernel calls its helpers by their global names, so it runs as plain Python; bound
    to the helpers' compiled forms, it can be compiled, and, having no closure, it is
    found again in numba's on-disk cache by the next process.
    """
    return types.FunctionType(fn.__code__, {**fn.__globals__, **helpers}, fn.__name__)


def built_once(cache: dict[str, Any], build: Any) -> Any:
    """``build()``'s kernels, built on first use and kept in ``cache``.

    None with ``APFSA_MJ_JIT=0`` in the environment (or when ``build`` finds no numba).
    """
    if os.environ.get("APFSA_MJ_JIT", "1") == "0":
        return None
    if "kernels" not in cache:
        cache["kernels"] = build()
    return cache["kernels"]


def kernels() -> Any:
    """``(nearest_tree, ray_trees, trees_segment_free, nearest_trees)`` compiled, or None.

    None when numba is missing or switched off (``APFSA_MJ_JIT=0``).
    """
    return built_once(_CACHE, _build)
