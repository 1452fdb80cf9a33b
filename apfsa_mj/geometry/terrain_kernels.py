"""Compiled (numba) kernels of the terrain's exact queries: points and segments to cells.

:class:`~apfsa_mj.geometry.terrain.TerrainIndex` picks the cells a query can reach and
asks for the closest triangle among them. Its numpy form (vectorised over the cells'
triangles, :func:`~apfsa_mj.scene.terrain.closest_on_triangles` and
:func:`~apfsa_mj.geometry.terrain.segment_triangle_distance`) stays the reference; the
kernels here loop over the same cells and triangles in plain floats (Ericson's closest
point on a triangle, 5.1.5, and between segments, 5.1.9), so a guidance tick or a
planner step near the ground costs microseconds instead of a hundred. They agree with
the numpy form to rounding (1e-12 m; the tests compare them). Whole queries are
compiled too (the height, a point's distance and gradient, a ray's sphere tracing, a
segment's distance), so a query costs one call from Python, not a dozen: they return NaN
when a reach would make them scan more than ``max_cells`` cells, and the index then
takes its pyramid's path. Without numba, or with ``APFSA_MJ_JIT=0`` when an index is
built, :func:`terrain_kernels` returns None and the numpy form runs.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from apfsa_mj.geometry.compiled import built_once, rebound

__all__ = ["terrain_kernels"]

_CACHE: dict[str, Any] = {}


def _closest(  # the closest point of triangle abc to p (Ericson 5.1.5), plain floats
    px: float, py: float, pz: float,
    ax: float, ay: float, az: float, bx: float, by: float, bz: float,
    cx: float, cy: float, cz: float,
) -> tuple[float, float, float]:
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return ax, ay, az
    bpx, bpy, bpz = px - bx, py - by, pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return bx, by, bz
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        return ax + v * abx, ay + v * aby, az + v * abz
    cpx, cpy, cpz = px - cx, py - cy, pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return cx, cy, cz
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return ax + w * acx, ay + w * acy, az + w * acz
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return bx + w * (cx - bx), by + w * (cy - by), bz + w * (cz - bz)
    denom = 1.0 / (va + vb + vc)
    v = vb * denom
    w = vc * denom
    return ax + abx * v + acx * w, ay + aby * v + acy * w, az + abz * v + acz * w


def _segments(  # squared distance between segments p1q1 and p2q2 (Ericson 5.1.9)
    p1x: float, p1y: float, p1z: float, q1x: float, q1y: float, q1z: float,
    p2x: float, p2y: float, p2z: float, q2x: float, q2y: float, q2z: float,
) -> float:
    d1x, d1y, d1z = q1x - p1x, q1y - p1y, q1z - p1z
    d2x, d2y, d2z = q2x - p2x, q2y - p2y, q2z - p2z
    rx, ry, rz = p1x - p2x, p1y - p2y, p1z - p2z
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    tiny = 1e-24
    if a <= tiny:
        s = 0.0
        t = min(max(f / e, 0.0), 1.0) if e > tiny else 0.0
    else:
        c = d1x * rx + d1y * ry + d1z * rz
        if e <= tiny:
            t = 0.0
            s = min(max(-c / a, 0.0), 1.0)
        else:
            b = d1x * d2x + d1y * d2y + d1z * d2z
            denom = a * e - b * b
            s = min(max((b * f - c * e) / denom, 0.0), 1.0) if denom > tiny * a * e else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                t = 0.0
                s = min(max(-c / a, 0.0), 1.0)
            elif t > 1.0:
                t = 1.0
                s = min(max((b - c) / a, 0.0), 1.0)
    dx = (p1x + s * d1x) - (p2x + t * d2x)
    dy = (p1y + s * d1y) - (p2y + t * d2y)
    dz = (p1z + s * d1z) - (p2z + t * d2z)
    return dx * dx + dy * dy + dz * dz


def _corners(
    heights: Any, i: int, j: int, tri: int, x0: float, y0: float, c: float
) -> tuple[float, float, float, float, float, float, float, float, float]:
    """The vertices of triangle ``tri`` (0 or 1) of cell ``(i, j)`` (MuJoCo's diagonal)."""
    xa = x0 + j * c
    xb = x0 + (j + 1) * c
    ya = y0 + i * c
    yb = y0 + (i + 1) * c
    if tri == 0:
        return xa, ya, heights[i, j], xb, ya, heights[i, j + 1], xb, yb, heights[i + 1, j + 1]
    return xa, ya, heights[i, j], xb, yb, heights[i + 1, j + 1], xa, yb, heights[i + 1, j]


def _point_to_cells(
    px: float, py: float, pz: float, heights: Any, cell_max: Any,
    x0: float, y0: float, c: float, i0: int, i1: int, j0: int, j1: int, z_floor: float,
) -> tuple[float, float, float, float]:
    """``(distance, closest point)`` of ``p`` to the triangles of cells ``i0..i1 x j0..j1``.

    Cells whose highest sample is below ``z_floor`` are skipped; ``inf`` when none is left.
    """
    best = math.inf
    bx = by = bz = 0.0
    for i in range(i0, i1 + 1):
        for j in range(j0, j1 + 1):
            if cell_max[i, j] < z_floor:
                continue
            for tri in range(2):
                ax, ay, az, ux, uy, uz, vx, vy, vz = _corners(heights, i, j, tri, x0, y0, c)
                qx, qy, qz = _closest(px, py, pz, ax, ay, az, ux, uy, uz, vx, vy, vz)
                d2 = (qx - px) ** 2 + (qy - py) ** 2 + (qz - pz) ** 2
                if d2 < best:
                    best, bx, by, bz = d2, qx, qy, qz
    return math.sqrt(best), bx, by, bz


def _segment_to_cells(
    px: float, py: float, pz: float, qx: float, qy: float, qz: float,
    heights: Any, cell_max: Any, x0: float, y0: float, c: float,
    i0: int, i1: int, j0: int, j1: int, z_floor: float,
) -> float:
    """Distance of segment ``p q`` to the triangles of the cells it does not cross."""
    best = math.inf
    for i in range(i0, i1 + 1):
        for j in range(j0, j1 + 1):
            if cell_max[i, j] < z_floor:
                continue
            for tri in range(2):
                ax, ay, az, ux, uy, uz, vx, vy, vz = _corners(heights, i, j, tri, x0, y0, c)
                for sx, sy, sz in ((px, py, pz), (qx, qy, qz)):
                    cx_, cy_, cz_ = _closest(sx, sy, sz, ax, ay, az, ux, uy, uz, vx, vy, vz)
                    d2 = (cx_ - sx) ** 2 + (cy_ - sy) ** 2 + (cz_ - sz) ** 2
                    best = min(best, d2)
                best = min(best, _segments(px, py, pz, qx, qy, qz, ax, ay, az, ux, uy, uz))
                best = min(best, _segments(px, py, pz, qx, qy, qz, ux, uy, uz, vx, vy, vz))
                best = min(best, _segments(px, py, pz, qx, qy, qz, vx, vy, vz, ax, ay, az))
    return math.sqrt(best)


def _height(heights: Any, x0: float, y0: float, c: float, x: float, y: float) -> float:
    """Ground height [m] at ``(x, y)``, 0 off the grid (``Terrain.height_at``'s arithmetic)."""
    rows, cols = heights.shape
    u = (x - x0) / c
    v = (y - y0) / c
    eps = 1e-9 * max(1.0, c)
    if not (-eps <= u <= cols - 1 + eps and -eps <= v <= rows - 1 + eps):
        return 0.0
    j = min(max(math.floor(u), 0), cols - 2)
    i = min(max(math.floor(v), 0), rows - 2)
    fu = u - j
    fv = v - i
    h00, h01 = heights[i, j], heights[i, j + 1]
    h10, h11 = heights[i + 1, j], heights[i + 1, j + 1]
    if fu >= fv:
        return h00 + fu * (h01 - h00) + fv * (h11 - h01)
    return h00 + fu * (h11 - h10) + fv * (h10 - h00)


def _point_distance(
    px: float, py: float, pz: float, horizon: float, heights: Any, cell_max: Any,
    x0: float, y0: float, c: float, max_cells: int,
) -> tuple[float, float, float, float]:
    """``TerrainIndex.point_distance_gradient`` whole: ``(distance, gradient)``.

    The vertical bound, the cells within reach, the closest triangle, the sign. NaN when
    the reach spans more than ``max_cells`` cells: the caller then bounds the query with
    its pyramid first (a far query on a fine grid).
    """
    rows, cols = heights.shape
    x_max = x0 + (cols - 1) * c
    y_max = y0 + (rows - 1) * c
    xc = min(max(px, x0), x_max)
    yc = min(max(py, y0), y_max)
    g = pz - _height(heights, x0, y0, c, xc, yc)
    if xc == px and yc == py:
        bound = abs(g)
        below = g < 0.0
    else:
        bound = math.hypot(px - xc, py - yc) + abs(g)
        below = False
    reach = bound if below else min(bound, horizon)
    sign = -1.0 if below else 1.0
    j0 = max(0, math.floor((px - reach - x0) / c))
    j1 = min(cols - 2, math.floor((px + reach - x0) / c))
    i0 = max(0, math.floor((py - reach - y0) / c))
    i1 = min(rows - 2, math.floor((py + reach - y0) / c))
    if j0 > j1 or i0 > i1:
        return sign * reach, 0.0, 0.0, 1.0
    if (j1 - j0 + 1) * (i1 - i0 + 1) > max_cells:
        return math.nan, 0.0, 0.0, 1.0
    z_floor = -math.inf if below else pz - reach
    dist, qx, qy, qz = _point_to_cells(
        px, py, pz, heights, cell_max, x0, y0, c, i0, i1, j0, j1, z_floor
    )
    if dist >= reach:
        return sign * reach, 0.0, 0.0, 1.0
    if dist > 0.0:
        gx, gy, gz = (px - qx) / dist, (py - qy) / dist, (pz - qz) / dist
    else:
        gx, gy, gz = 0.0, 0.0, 1.0
    return sign * dist, sign * gx, sign * gy, sign * gz


def _free_distance(
    ox: float, oy: float, oz: float, ux: float, uy: float, uz: float,
    clearance: float, max_distance: float, heights: Any, cell_max: Any,
    x0: float, y0: float, c: float, max_cells: int,
) -> float:
    """``TerrainIndex.free_distance`` whole: sphere tracing on :func:`_point_distance`.

    NaN when one of its point queries is (the caller then traces in Python).
    """
    d0, gx, gy, gz = _point_distance(
        ox, oy, oz, clearance + max_distance, heights, cell_max, x0, y0, c, max_cells
    )
    if math.isnan(d0):
        return math.nan
    if d0 - clearance < 1e-3:
        return 0.0 if gx * ux + gy * uy + gz * uz < 0.0 else max_distance
    t = 0.0
    for _ in range(200):
        if t >= max_distance:
            return max_distance
        d, _gx, _gy, _gz = _point_distance(
            ox + t * ux, oy + t * uy, oz + t * uz, clearance + max_distance - t,
            heights, cell_max, x0, y0, c, max_cells,
        )
        if math.isnan(d):
            return math.nan
        d -= clearance
        if d < 1e-3:
            return t
        t += d
    return t


def _box_max(
    grid: Any, c: float, x0: float, y0: float, x_lo: float, y_lo: float, x_hi: float,
    y_hi: float, empty: float, max_cells: int,
) -> float:
    """The largest value of per-cell ``grid`` (ny, nx) over the cells a rectangle meets.

    ``empty`` when it meets none; NaN when it meets more than ``max_cells``.
    """
    ny, nx = grid.shape
    j0 = max(0, math.floor((x_lo - x0) / c))
    j1 = min(nx - 1, math.floor((x_hi - x0) / c))
    i0 = max(0, math.floor((y_lo - y0) / c))
    i1 = min(ny - 1, math.floor((y_hi - y0) / c))
    if j0 > j1 or i0 > i1:
        return empty
    if (j1 - j0 + 1) * (i1 - i0 + 1) > max_cells:
        return math.nan
    top = -math.inf
    for i in range(i0, i1 + 1):
        for j in range(j0, j1 + 1):
            top = max(top, grid[i, j])
    return top


def _segment_distance(
    ax: float, ay: float, az: float, bx: float, by: float, bz: float, horizon: float,
    heights: Any, cell_max: Any, cell_slope: Any, x0: float, y0: float, c: float,
    max_cells: int,
) -> float:
    """``TerrainIndex.segment_distance`` whole (the same pieces, gaps and bounds).

    Its bounds of the ground and the slope are the exact maxima over the cells (the
    numpy form takes its pyramid's, which may be larger: a piece skipped here is one
    that cannot come within reach either way, so the distance is the same). NaN when a
    rectangle to bound spans more than ``max_cells`` cells (the caller then asks the
    numpy form, with its pyramid).
    """
    rows, cols = heights.shape
    x_max = x0 + (cols - 1) * c
    y_max = y0 + (rows - 1) * c
    if math.isfinite(horizon):
        top = _box_max(
            cell_max, c, x0, y0, min(ax, bx) - horizon, min(ay, by) - horizon,
            max(ax, bx) + horizon, max(ay, by) + horizon, -math.inf, max_cells,
        )
        if math.isnan(top):
            return math.nan
        if min(az, bz) - top >= horizon:
            return horizon
    length = math.hypot(bx - ax, by - ay)
    n_pieces = max(1, math.ceil(length / (2.0 * c)))
    # The breakpoints: the pieces' ends, and where the segment crosses a grid line or a
    # cell's diagonal (between them the gap to the ground is linear).
    ua, va = (ax - x0) / c, (ay - y0) / c
    ub, vb = (bx - x0) / c, (by - y0) / c
    starts = (ua, va, ua - va)
    stops = (ub, vb, ub - vb)
    count = n_pieces + 1
    for k in range(3):
        s0, s1 = starts[k], stops[k]
        if s1 != s0:
            lo, hi = math.ceil(min(s0, s1)), math.floor(max(s0, s1))
            if hi >= lo:
                count += hi - lo + 1
    ts = np.empty(count)
    step = 1.0 / n_pieces
    for k in range(n_pieces + 1):
        ts[k] = k * step + 0.0  # numpy's linspace
    ts[n_pieces] = 1.0
    at = n_pieces + 1
    for k in range(3):
        s0, s1 = starts[k], stops[k]
        if s1 != s0:
            lo, hi = math.ceil(min(s0, s1)), math.floor(max(s0, s1))
            for m in range(lo, hi + 1):
                ts[at] = (float(m) - s0) / (s1 - s0)
                at += 1
    t = np.unique(np.minimum(np.maximum(ts, 0.0), 1.0))
    n = len(t)
    dx, dy, dz = bx - ax, by - ay, bz - az
    gap = np.empty(n)
    on = np.empty(n, dtype=np.bool_)
    k_low = 0
    for k in range(n):
        px, py, pz = ax + t[k] * dx, ay + t[k] * dy, az + t[k] * dz
        on[k] = x0 <= px <= x_max and y0 <= py <= y_max
        gap[k] = pz - _height(heights, x0, y0, c, px, py) if on[k] else math.inf
        if gap[k] < gap[k_low]:
            k_low = k
    if gap[k_low] < 0.0:  # below the surface: the depth of its deepest point
        tk = t[k_low]
        d, _gx, _gy, _gz = _point_distance(
            ax + tk * dx, ay + tk * dy, az + tk * dz, math.inf, heights, cell_max,
            x0, y0, c, max_cells,
        )
        return d
    ends = math.inf
    for px, py, pz in ((ax, ay, az), (bx, by, bz)):
        xc = min(max(px, x0), x_max)
        yc = min(max(py, y0), y_max)
        g = pz - _height(heights, x0, y0, c, xc, yc)
        if xc == px and yc == py:
            ends = min(ends, abs(g))
        else:
            ends = min(ends, math.hypot(px - xc, py - yc) + abs(g))
    best = min(gap[k_low], ends, horizon)
    if best <= 0.0:
        return best
    # Per piece: the lowest gap (at the breakpoints within it).
    piece_gap = np.full(n_pieces, math.inf)
    for k in range(n):
        bound = gap[k] if on[k] else -math.inf  # off the grid the slope says nothing
        tn = t[k] * n_pieces
        first = min(max(math.floor(tn - 1e-9), 0), n_pieces - 1)
        last = min(max(math.floor(tn + 1e-9), 0), n_pieces - 1)
        piece_gap[first] = min(piece_gap[first], bound)
        piece_gap[last] = min(piece_gap[last], bound)
    for j in np.argsort(piece_gap):
        r = best
        fa, fb = j / n_pieces, (j + 1) / n_pieces
        pax, pay, paz = ax + fa * dx, ay + fa * dy, az + fa * dz
        pbx, pby, pbz = ax + fb * dx, ay + fb * dy, az + fb * dz
        x_lo, x_hi = min(pax, pbx) - r, max(pax, pbx) + r
        y_lo, y_hi = min(pay, pby) - r, max(pay, pby) + r
        slope = _box_max(cell_slope, c, x0, y0, x_lo, y_lo, x_hi, y_hi, 0.0, max_cells)
        if math.isnan(slope):
            return math.nan
        if piece_gap[j] >= r * math.sqrt(1.0 + slope * slope):
            continue
        j0 = max(0, math.floor((x_lo - x0) / c))
        j1 = min(cols - 2, math.floor((x_hi - x0) / c))
        i0 = max(0, math.floor((y_lo - y0) / c))
        i1 = min(rows - 2, math.floor((y_hi - y0) / c))
        if j0 <= j1 and i0 <= i1:
            best = min(best, _segment_to_cells(
                pax, pay, paz, pbx, pby, pbz, heights, cell_max, x0, y0, c,
                i0, i1, j0, j1, min(paz, pbz) - r,
            ))
    return best


def _build() -> Any:
    try:
        import numba
    except ImportError:
        return None
    jit = numba.njit(cache=True)
    closest = jit(_closest)
    segments = jit(_segments)
    corners = jit(_corners)
    glb = {"_closest": closest, "_segments": segments, "_corners": corners}
    point_to_cells = jit(rebound(_point_to_cells, glb))
    height = jit(_height)
    point_distance = jit(rebound(
        _point_distance, {"_height": height, "_point_to_cells": point_to_cells}
    ))
    free_distance = jit(rebound(_free_distance, {"_point_distance": point_distance}))
    segment_to_cells = jit(rebound(_segment_to_cells, glb))
    segment_distance = jit(rebound(_segment_distance, {
        "_height": height, "_point_distance": point_distance,
        "_segment_to_cells": segment_to_cells, "_box_max": jit(_box_max),
    }))
    return (
        point_to_cells, segment_to_cells, height, point_distance, free_distance,
        segment_distance,
    )


def terrain_kernels() -> Any:
    """The kernels compiled, or None (no numba, ``APFSA_MJ_JIT=0``).

    ``(point_to_cells, segment_to_cells, height, point_distance, free_distance,
    segment_distance)``.
    """
    return built_once(_CACHE, _build)
