"""Compiled (numba) kernels of the terrain's exact queries: points and segments to cells.

:class:`~apfsa_mj.geometry.terrain.TerrainIndex` picks the cells a query can reach and
asks for the closest triangle among them. Its numpy form (vectorised over the cells'
triangles, :func:`~apfsa_mj.scene.terrain.closest_on_triangles` and
:func:`~apfsa_mj.geometry.terrain.segment_triangle_distance`) stays the reference; the
kernels here loop over the same cells and triangles in plain floats (Ericson's closest
point on a triangle, 5.1.5, and between segments, 5.1.9), so a guidance tick or a
planner step near the ground costs microseconds instead of a hundred. They agree with
the numpy form to rounding (1e-12 m; the tests compare them). Without numba, or with
``APFSA_MJ_JIT=0``, :func:`terrain_kernels` returns None and the numpy form runs.
"""

from __future__ import annotations

import math
from typing import Any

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
    return jit(rebound(_point_to_cells, glb)), jit(rebound(_segment_to_cells, glb))


def terrain_kernels() -> Any:
    """``(point_to_cells, segment_to_cells)`` compiled, or None (no numba, ``APFSA_MJ_JIT=0``)."""
    return built_once(_CACHE, _build)
