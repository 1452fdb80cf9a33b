"""Exact clearance to a heightfield terrain: points, segments, rays (pure numpy).

The terrain's surface is the triangulated heightfield of :mod:`apfsa_mj.scene.terrain`
(MuJoCo's hfield triangles, from the samples as MuJoCo stores them). Below the surface is
solid ground, so the *signed distance* of a point is its Euclidean distance to the
surface, positive above and negative below; the *clearance* is that minus
``uav_radius``, as for every obstacle (:mod:`apfsa_mj.geometry.clearance`).

:class:`TerrainIndex` (one per scene, :func:`terrain_index`) answers the queries from the
cells near them only: a max-pyramid over the cells (level ``k`` holds the highest sample
of each block of ``2^k x 2^k`` cells) bounds the ground under any rectangle with at most
3 x 3 blocks, so a query far above the ground is answered from the pyramid and one near
it evaluates the triangles of the few cells within reach. A 1,000 x 1,000 terrain costs
no more per query than a 100 x 100 one.

* :meth:`TerrainIndex.point_distance`: exact. The vertical gap ``g = z - h(x, y)`` bounds
  the distance from above, so only the triangles of cells within ``|g|`` whose highest
  sample can be that close are tested (closest point on a triangle, Ericson 5.1.5).
* :meth:`TerrainIndex.segment_distance`: exact for a segment above the surface: the
  minimum over candidate triangles of the segment-triangle distance (its end points to
  the triangle, the segment to the triangle's edges), candidates from the segment's
  pieces as for a point. A segment that dips below the surface gets the (negative)
  signed distance of its deepest point below the surface (the vertical gap is linear
  between the segment's crossings of the grid lines and diagonals, so it is taken at
  those), which is what a collision test needs.
* :meth:`TerrainIndex.segment_is_free`: the fast boolean form (``>= margin``).
* :meth:`TerrainIndex.free_distance`: how far along a ray before the inflated terrain
  (sphere tracing on the exact distance: conservative, it errs short by at most 1 mm).
"""

from __future__ import annotations

import math

import numpy as np

from apfsa_mj.geometry.terrain_kernels import terrain_kernels
from apfsa_mj.scene import Scene
from apfsa_mj.scene.terrain import Terrain, cell_triangles, closest_on_triangles

__all__ = ["TerrainIndex", "index_of", "segment_triangle_distance", "terrain_index"]


def _segments_distance(
    p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray
) -> np.ndarray:
    """Distance between segments ``p1[k] q1[k]`` and ``p2[k] q2[k]`` [m] (Ericson 5.1.9), (K,).

    ``p1``, ``q1`` may also be one segment, shape (3,).
    """
    d1 = np.broadcast_to(q1 - p1, p2.shape)
    d2 = q2 - p2
    r = np.broadcast_to(p1, p2.shape) - p2
    a = np.einsum("ij,ij->i", d1, d1)
    e = np.einsum("ij,ij->i", d2, d2)
    f = np.einsum("ij,ij->i", d2, r)
    c = np.einsum("ij,ij->i", d1, r)
    b = np.einsum("ij,ij->i", d1, d2)
    tiny = 1e-24
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = a * e - b * b
        s = np.where(denom > tiny * np.maximum(a * e, 1e-300),
                     np.clip((b * f - c * e) / denom, 0.0, 1.0), 0.0)
        t = np.where(e > tiny, (b * s + f) / e, 0.0)
        s = np.where(t < 0.0, np.where(a > tiny, np.clip(-c / a, 0.0, 1.0), 0.0), s)
        s = np.where(t > 1.0, np.where(a > tiny, np.clip((b - c) / a, 0.0, 1.0), 0.0), s)
        t = np.clip(t, 0.0, 1.0)
    c1 = np.broadcast_to(p1, p2.shape) + s[:, None] * d1
    c2 = p2 + t[:, None] * d2
    out: np.ndarray = np.sqrt(((c1 - c2) ** 2).sum(axis=1))
    return out


def segment_triangle_distance(
    p: np.ndarray, q: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray
) -> np.ndarray:
    """Distance [m] of segment ``p q`` to each triangle ``(a[k], b[k], c[k])`` it does not cross.

    ``p`` and ``q`` are one segment (3,) or one per triangle (K, 3). The smallest of its
    end points' distances to the triangle and its distances to the triangle's three
    edges (for a segment that crosses a triangle the true distance is 0; callers know
    it does not). Shape (K,).
    """
    best = np.sqrt(((closest_on_triangles(p, a, b, c) - p) ** 2).sum(axis=1))
    best = np.minimum(best, np.sqrt(((closest_on_triangles(q, a, b, c) - q) ** 2).sum(axis=1)))
    for u, v in ((a, b), (b, c), (c, a)):
        best = np.minimum(best, _segments_distance(p, q, u, v))
    return best


def _pyramid(base: np.ndarray) -> list[np.ndarray]:
    """Level ``k`` holds the maximum of ``base`` over each ``2^k x 2^k`` block."""
    levels = [base]
    while levels[-1].shape[0] > 1 or levels[-1].shape[1] > 1:
        top = levels[-1]
        ny, nx = top.shape
        padded = np.full((ny + ny % 2, nx + nx % 2), -np.inf)
        padded[:ny, :nx] = top
        levels.append(
            padded.reshape(padded.shape[0] // 2, 2, padded.shape[1] // 2, 2).max(axis=(1, 3))
        )
    return levels


def _as_lists(levels: list[np.ndarray]) -> list[list[list[float]] | None]:
    """Small pyramid levels as Python lists (plain-float lookups); big ones stay arrays.

    A level of more than 2^18 cells as lists would cost tens of bytes per cell.
    """
    return [lv.tolist() if lv.size <= 2**18 else None for lv in levels]


def _block_max(
    levels: list[np.ndarray],
    lists: list[list[list[float]] | None],
    cells: tuple[int, int, int, int],
) -> float:
    """An upper bound of a pyramid's base over cells ``i0..i1 x j0..j1`` (<= 3 x 3 blocks)."""
    i0, i1, j0, j1 = cells
    span = max(i1 - i0, j1 - j0) + 1
    k = min(max(0, (span - 1).bit_length() - 1), len(levels) - 1)
    i0, i1, j0, j1 = i0 >> k, i1 >> k, j0 >> k, j1 >> k
    rows = lists[k]
    if rows is not None:
        return max(max(rows[i][j0 : j1 + 1]) for i in range(i0, i1 + 1))
    return float(levels[k][i0 : i1 + 1, j0 : j1 + 1].max())


def _sliding_max(a: np.ndarray, width: int, axis: int) -> np.ndarray:
    """``out[k] = max(a[k : k + width])`` along ``axis`` (``-inf`` padding past the end)."""
    m = np.moveaxis(a, axis, 0).copy()
    n = m.shape[0]

    def shifted(x: np.ndarray, by: int) -> np.ndarray:
        out = np.full_like(x, -np.inf)
        if by < n:
            out[: n - by] = x[by:]
        return out

    span = 1
    while span * 2 <= width:
        m = np.maximum(m, shifted(m, span))
        span *= 2
    if span < width:
        m = np.maximum(m, shifted(m, width - span))
    return np.moveaxis(m, 0, axis)


class TerrainIndex:
    """Distances to one terrain's surface, asked of the cells near each query.

    Args:
        terrain: The terrain.
    """

    SCAN_CELLS = 4096
    """A limit, not a setting: a compiled point query scans at most this many cells; a
    wider reach is bounded by the pyramid first (the numpy form's path)."""

    def __init__(self, terrain: Terrain) -> None:
        self.terrain = terrain
        # The compiled kernels, or None for the numpy form (``APFSA_MJ_JIT=0`` when the
        # index is built, or no numba): looked up once, not at every query.
        self._kernels = terrain_kernels()
        h = terrain.heights
        self._x0, self._y0 = terrain.origin
        self._c = terrain.cell
        self._nx = terrain.cols - 1  # cells along x
        self._ny = terrain.rows - 1  # cells along y
        corners = np.stack([h[:-1, :-1], h[:-1, 1:], h[1:, :-1], h[1:, 1:]])
        self.cell_max = corners.max(axis=0)  # (ny, nx)
        self.cell_min = corners.min(axis=0)
        c = self._c
        h00, h01, h10, h11 = h[:-1, :-1], h[:-1, 1:], h[1:, :-1], h[1:, 1:]
        # The steepest slope |grad h| of each cell's two triangles (dimensionless).
        self.cell_slope = np.maximum(
            np.hypot(h01 - h00, h11 - h01), np.hypot(h11 - h10, h10 - h00)
        ) / c
        self.cell_slope = np.ascontiguousarray(self.cell_slope)
        self._levels = _pyramid(self.cell_max)
        self._level_lists = _as_lists(self._levels)
        self._heights = np.ascontiguousarray(h, dtype=np.float64)
        self.cell_max = np.ascontiguousarray(self.cell_max)
        self._slopes = _pyramid(self.cell_slope)
        self._slope_lists = _as_lists(self._slopes)

    @property
    def compiled(self) -> bool:
        """Whether the queries run compiled (:mod:`apfsa_mj.geometry.terrain_kernels`)."""
        return self._kernels is not None

    @property
    def heights_array(self) -> np.ndarray:
        """The samples [m], ``(rows, cols)``, as the compiled queries read them."""
        return self._heights

    @property
    def grid_origin_cell(self) -> tuple[float, float, float]:
        """``(x0, y0, cell)`` [m] of the sample grid, as the compiled queries read them."""
        return self._x0, self._y0, self._c

    # --- bounds from the pyramid ---------------------------------------------------------

    def _cell_range(
        self, x_lo: float, y_lo: float, x_hi: float, y_hi: float
    ) -> tuple[int, int, int, int] | None:
        c = self._c
        j0 = max(0, math.floor((x_lo - self._x0) / c))
        j1 = min(self._nx - 1, math.floor((x_hi - self._x0) / c))
        i0 = max(0, math.floor((y_lo - self._y0) / c))
        i1 = min(self._ny - 1, math.floor((y_hi - self._y0) / c))
        if j0 > j1 or i0 > i1:
            return None
        return i0, i1, j0, j1

    def max_height(self, x_lo: float, y_lo: float, x_hi: float, y_hi: float) -> float:
        """An upper bound [m] of the ground over the rectangle (``-inf`` off the grid).

        The highest sample of at most 3 x 3 pyramid blocks that cover the rectangle's
        cells (exact per cell at level 0).
        """
        cells = self._cell_range(x_lo, y_lo, x_hi, y_hi)
        if cells is None:
            return -math.inf
        return _block_max(self._levels, self._level_lists, cells)

    def max_slope(self, x_lo: float, y_lo: float, x_hi: float, y_hi: float) -> float:
        """An upper bound of the ground's slope ``|grad h|`` over the rectangle (0 off it)."""
        cells = self._cell_range(x_lo, y_lo, x_hi, y_hi)
        if cells is None:
            return 0.0
        return _block_max(self._slopes, self._slope_lists, cells)

    def max_height_columns(self, xs: np.ndarray, ys: np.ndarray, reach: float) -> np.ndarray:
        """Upper bounds [m] of the ground within ``reach`` of each column ``(xs[i], ys[j])``.

        The highest sample of the cells meeting the square of half-side ``reach`` around
        each column (a sliding maximum over the cells, vectorised); ``-inf`` for a
        column whose square misses the grid. Shape ``(len(xs), len(ys))``.
        """
        c = self._c
        width = math.ceil(2.0 * reach / c) + 2
        by_y = _sliding_max(self.cell_max, width, axis=0)
        both = _sliding_max(by_y, width, axis=1)  # both[i, j]: cells i.., j.. (ny, nx)
        j0 = np.floor((np.asarray(xs, dtype=float) - reach - self._x0) / c).astype(np.int64)
        i0 = np.floor((np.asarray(ys, dtype=float) - reach - self._y0) / c).astype(np.int64)
        # A square that starts before the grid starts at cell 0 (the window still covers).
        j_hi = j0 + width - 1
        i_hi = i0 + width - 1
        jx = np.clip(j0, 0, self._nx - 1)
        iy = np.clip(i0, 0, self._ny - 1)
        out = both[iy[None, :], jx[:, None]]  # (len(xs), len(ys))
        miss_x = (j_hi < 0) | (j0 > self._nx - 1)
        miss_y = (i_hi < 0) | (i0 > self._ny - 1)
        result: np.ndarray = np.where(miss_x[:, None] | miss_y[None, :], -np.inf, out)
        return result

    # --- points -----------------------------------------------------------------------------

    def height(self, x: float, y: float) -> float:
        """Ground height [m] at ``(x, y)`` (0 off the grid): ``Terrain.height_at``, compiled."""
        kernels = self._kernels
        if kernels is not None:
            return float(kernels[2](self._heights, self._x0, self._y0, self._c, x, y))
        return self.terrain.height_at(x, y)

    def _candidates(
        self, x_lo: float, y_lo: float, x_hi: float, y_hi: float, z_floor: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Cells meeting the rectangle whose highest sample is at least ``z_floor``."""
        cells = self._cell_range(x_lo, y_lo, x_hi, y_hi)
        if cells is None:
            empty = np.zeros(0, dtype=np.int64)
            return empty, empty
        i0, i1, j0, j1 = cells
        block = self.cell_max[i0 : i1 + 1, j0 : j1 + 1]
        ii, jj = np.nonzero(block >= z_floor)
        return ii + i0, jj + j0

    def _vertical_bound(self, x: float, y: float, z: float) -> tuple[float, bool]:
        """``(|g|, below)``: an upper bound of the distance, and whether below the surface.

        On the grid ``g = z - h(x, y)``; off it the horizontal gap to the grid plus the
        vertical gap at the nearest grid point (the point is then above the terrain's
        solid, or beside it).
        """
        t = self.terrain
        xc = min(max(x, t.origin[0]), t.x_max)
        yc = min(max(y, t.origin[1]), t.y_max)
        g = z - t.height_at(xc, yc)
        if xc == x and yc == y:
            return abs(g), g < 0.0
        return math.hypot(x - xc, y - yc) + abs(g), False

    def point_distance(self, point: np.ndarray, horizon: float = math.inf) -> float:
        """Signed distance [m] of ``point`` to the surface (negative below it).

        With a finite ``horizon`` the result is ``min(distance, horizon)`` (exact when
        below it), from the cells within ``horizon`` only (a point below the surface
        gets its exact negative distance).
        """
        return self.point_distance_gradient(point, horizon)[0]

    def _compiled_point(
        self, x: float, y: float, z: float, horizon: float
    ) -> tuple[float, float, float, float] | None:
        """The compiled point query ``(distance, gx, gy, gz)``, or None.

        None without the kernels or for a reach too wide to scan (the caller then takes
        the numpy form's path).
        """
        if self._kernels is None:
            return None
        d, gx, gy, gz = self._kernels[3](
            x, y, z, horizon, self._heights, self.cell_max, self._x0, self._y0, self._c,
            self.SCAN_CELLS,
        )
        return None if math.isnan(d) else (d, gx, gy, gz)

    def _compiled_segment(
        self, ax: float, ay: float, az: float, bx: float, by: float, bz: float,
        horizon: float,
    ) -> float | None:
        """The compiled segment distance; None as for :meth:`_compiled_point`."""
        if self._kernels is None:
            return None
        d = self._kernels[5](
            ax, ay, az, bx, by, bz, horizon, self._heights, self.cell_max, self.cell_slope,
            self._x0, self._y0, self._c, self.SCAN_CELLS,
        )
        return None if math.isnan(d) else float(d)

    def distance_gradient_xyz(
        self, x: float, y: float, z: float, horizon: float = math.inf
    ) -> tuple[float, float, float, float]:
        """:meth:`point_distance_gradient` in plain floats: ``(distance, gx, gy, gz)``."""
        compiled = self._compiled_point(x, y, z, horizon)
        if compiled is not None:
            return compiled
        dist, grad = self.point_distance_gradient(np.array([x, y, z]), horizon)
        gx, gy, gz = grad.tolist()
        return dist, gx, gy, gz

    def point_distance_gradient(
        self, point: np.ndarray, horizon: float = math.inf
    ) -> tuple[float, np.ndarray]:
        """Signed distance [m] (as :meth:`point_distance`) and its gradient (unit, (3,)).

        The gradient points away from the closest surface point (up where the distance
        is only bounded by ``horizon``).
        """
        x, y, z = np.asarray(point, dtype=float).reshape(3).tolist()
        compiled = self._compiled_point(x, y, z, horizon)  # unless its reach is wide
        if compiled is not None:
            dist, gx, gy, gz = compiled
            return dist, np.array([gx, gy, gz])
        kernels = self._kernels
        bound, below = self._vertical_bound(x, y, z)
        reach = bound if below else min(bound, horizon)  # below: the exact depth
        up = np.array([0.0, 0.0, 1.0])
        if (
            not below
            and reach > 2.0 * self._c  # a few cells are cheaper to test than to bound
            and z - self.max_height(x - reach, y - reach, x + reach, y + reach) >= reach
        ):
            return reach, up
        z_floor = -math.inf if below else z - reach
        p = np.array([x, y, z])
        if kernels is not None:  # the same cells and triangles, compiled
            cells = self._cell_range(x - reach, y - reach, x + reach, y + reach)
            if cells is None:
                return (-reach if below else reach), up
            dist, qx, qy, qz = kernels[0](
                x, y, z, self._heights, self.cell_max, self._x0, self._y0, self._c, *cells,
                z_floor,
            )
            closest = np.array([qx, qy, qz])
        else:
            rows, cols = self._candidates(x - reach, y - reach, x + reach, y + reach, z_floor)
            if not len(rows):
                return (-reach if below else reach), up
            a, b, c = cell_triangles(self.terrain, rows, cols)
            q = closest_on_triangles(p, a, b, c)
            d = np.sqrt(((q - p) ** 2).sum(axis=1))
            k = int(np.argmin(d))
            dist, closest = float(d[k]), q[k]
        if dist >= reach:
            return (-reach if below else reach), up
        grad = (p - closest) / dist if dist > 0.0 else up
        if below:
            return -dist, -grad
        return dist, grad

    def points_distance(self, points: np.ndarray, horizon: float = math.inf) -> np.ndarray:
        """:meth:`point_distance` of each point ``(N, 3)``, shape (N,)."""
        p = np.atleast_2d(np.asarray(points, dtype=float))
        return np.array([self.point_distance(row, horizon) for row in p], dtype=float)

    # --- segments ---------------------------------------------------------------------------

    def _breakpoints(self, a: np.ndarray, b: np.ndarray, n_pieces: int) -> np.ndarray:
        """Parameters in [0, 1] where ``a -> b`` crosses grid lines or diagonals.

        With the ends of the ``n_pieces`` equal pieces of the segment.
        """
        c = self._c
        ua, va = (a[0] - self._x0) / c, (a[1] - self._y0) / c
        ub, vb = (b[0] - self._x0) / c, (b[1] - self._y0) / c
        ts = [np.linspace(0.0, 1.0, n_pieces + 1)]
        for s0, s1 in ((ua, ub), (va, vb), (ua - va, ub - vb)):
            if s1 != s0:
                lo, hi = math.ceil(min(s0, s1)), math.floor(max(s0, s1))
                if hi >= lo:
                    ts.append((np.arange(lo, hi + 1, dtype=float) - s0) / (s1 - s0))
        t: np.ndarray = np.unique(np.clip(np.concatenate(ts), 0.0, 1.0))
        return t

    def segment_distance(
        self, a: np.ndarray, b: np.ndarray, horizon: float = math.inf
    ) -> float:
        """Smallest signed distance [m] along segment ``a -> b`` (see the module docstring).

        With a finite ``horizon``: ``min(distance, horizon)``, exact when below it.

        The segment is cut into pieces of at most two cells horizontally. The vertical
        gap is linear between its crossings of the grid lines and diagonals, so its
        minimum over each piece is taken at those; a piece whose gap ``g`` and the
        steepest slope ``L`` near it give ``g / sqrt(1 + L^2) >= reach`` cannot come
        closer than ``reach`` (the surface rises at most ``L r`` within ``r``), the
        others are evaluated on the triangles of their cells within ``reach``.
        """
        a = np.asarray(a, dtype=float).reshape(3)
        b = np.asarray(b, dtype=float).reshape(3)
        ax, ay, az = a.tolist()
        bx, by, bz = b.tolist()
        whole = self._compiled_segment(ax, ay, az, bx, by, bz, horizon)  # unless wide
        if whole is not None:
            return whole
        kernels = self._kernels
        lo = np.minimum(a, b)
        hi = np.maximum(a, b)
        if math.isfinite(horizon):
            top = self.max_height(lo[0] - horizon, lo[1] - horizon,
                                  hi[0] + horizon, hi[1] + horizon)
            if lo[2] - top >= horizon:
                return horizon
        length = math.hypot(float(b[0] - a[0]), float(b[1] - a[1]))
        n_pieces = max(1, math.ceil(length / (2.0 * self._c)))
        t = self._breakpoints(a, b, n_pieces)
        pts = a + t[:, None] * (b - a)
        tr = self.terrain
        gap = pts[:, 2] - tr.height(pts[:, 0], pts[:, 1])
        on = (
            (pts[:, 0] >= tr.origin[0]) & (pts[:, 0] <= tr.x_max)
            & (pts[:, 1] >= tr.origin[1]) & (pts[:, 1] <= tr.y_max)
        )
        gap = np.where(on, gap, math.inf)
        k = int(np.argmin(gap))
        if gap[k] < 0.0:
            return self.point_distance(pts[k])  # below the surface: its deepest point
        ends = min(self._vertical_bound(*a.tolist())[0], self._vertical_bound(*b.tolist())[0])
        best = min(float(gap[k]), ends, horizon)
        if best <= 0.0:
            return best
        # Per piece: the lowest gap (at the breakpoints within it).
        # A breakpoint bounds the piece it lies in, and both pieces at a piece's end.
        tn = t * n_pieces
        first = np.clip(np.floor(tn - 1e-9), 0, n_pieces - 1).astype(np.int64)
        last = np.clip(np.floor(tn + 1e-9), 0, n_pieces - 1).astype(np.int64)
        piece_gap = np.full(n_pieces, math.inf)
        bound = np.where(on, gap, -math.inf)  # off the grid the slope bound says nothing
        np.minimum.at(piece_gap, first, bound)
        np.minimum.at(piece_gap, last, bound)
        d = b - a
        for j in np.argsort(piece_gap).tolist():
            r = best
            pa, pb = a + (j / n_pieces) * d, a + ((j + 1) / n_pieces) * d
            x_lo, x_hi = min(pa[0], pb[0]) - r, max(pa[0], pb[0]) + r
            y_lo, y_hi = min(pa[1], pb[1]) - r, max(pa[1], pb[1]) + r
            slope = self.max_slope(x_lo, y_lo, x_hi, y_hi)
            if piece_gap[j] >= r * math.sqrt(1.0 + slope * slope):
                continue
            z_lo = min(pa[2], pb[2])
            if kernels is not None:  # the same cells and triangles, compiled
                cells = self._cell_range(x_lo, y_lo, x_hi, y_hi)
                if cells is not None:
                    best = min(best, kernels[1](
                        float(pa[0]), float(pa[1]), float(pa[2]),
                        float(pb[0]), float(pb[1]), float(pb[2]),
                        self._heights, self.cell_max, self._x0, self._y0, self._c, *cells,
                        z_lo - r,
                    ))
                continue
            rows, cols = self._candidates(x_lo, y_lo, x_hi, y_hi, z_lo - r)
            if len(rows):
                ta, tb, tc = cell_triangles(self.terrain, rows, cols)
                best = min(best, float(segment_triangle_distance(pa, pb, ta, tb, tc).min()))
        return best

    def segment_is_free(self, a: np.ndarray, b: np.ndarray, clearance: float) -> bool:
        """Whether every point of ``a -> b`` is at least ``clearance`` [m] from the surface."""
        return self.segment_distance(a, b, horizon=clearance) >= clearance

    def segment_is_free_xyz(
        self, ax: float, ay: float, az: float, bx: float, by: float, bz: float,
        clearance: float,
    ) -> bool:
        """:meth:`segment_is_free` in plain floats, with the pyramid's answer first."""
        r = clearance
        whole = self._compiled_segment(ax, ay, az, bx, by, bz, r)  # bounds the ground itself
        if whole is not None:
            return whole >= r
        top = self.max_height(min(ax, bx) - r, min(ay, by) - r, max(ax, bx) + r, max(ay, by) + r)
        if min(az, bz) - top >= r:
            return True
        return self.segment_distance(np.array([ax, ay, az]), np.array([bx, by, bz]), r) >= r

    def point_is_free_xyz(self, x: float, y: float, z: float, clearance: float) -> bool:
        """Whether ``(x, y, z)`` is at least ``clearance`` [m] from the surface."""
        r = clearance
        compiled = self._compiled_point(x, y, z, r)
        if compiled is not None:
            return compiled[0] >= r
        if z - self.max_height(x - r, y - r, x + r, y + r) >= r:
            return True
        return self.point_distance(np.array([x, y, z]), r) >= r

    # --- rays -------------------------------------------------------------------------------

    def free_distance(
        self, origin: np.ndarray, direction: np.ndarray, clearance: float, max_distance: float
    ) -> float:
        """How far [m] from ``origin`` along unit ``direction`` the distance stays >= ``clearance``.

        Sphere tracing on the exact distance (each step is the distance minus the
        clearance, so it never passes the surface): it stops within 1 mm of the inflated
        surface, so it errs short by at most that. A ray starting closer than
        ``clearance`` counts only when it heads closer.
        """
        o = np.asarray(origin, dtype=float)
        u = np.asarray(direction, dtype=float)
        kernels = self._kernels
        if kernels is not None:  # the same tracing, compiled, unless a reach is wide
            ox, oy, oz = o.tolist()
            ux, uy, uz = u.tolist()
            free = kernels[4](
                ox, oy, oz, ux, uy, uz, clearance, max_distance, self._heights,
                self.cell_max, self._x0, self._y0, self._c, self.SCAN_CELLS,
            )
            if not math.isnan(free):
                return float(free)
        t = 0.0
        d0, grad = self.point_distance_gradient(o, clearance + max_distance)
        if d0 - clearance < 1e-3:
            return 0.0 if float(grad @ u) < 0.0 else max_distance
        for _ in range(200):
            if t >= max_distance:
                return max_distance
            d = self.point_distance(o + t * u, clearance + max_distance - t) - clearance
            if d < 1e-3:
                return t
            t += d
        return t


def terrain_index(scene: Scene) -> TerrainIndex | None:
    """The scene's :class:`TerrainIndex`, built on first use and kept (None without terrain)."""
    if scene.terrain is None:
        return None
    return index_of(scene.terrain)


def index_of(terrain: Terrain) -> TerrainIndex:
    """The :class:`TerrainIndex` of ``terrain``, built on first use and kept with it.

    Stored in the terrain's instance dictionary, so the scenes that share a terrain (a
    scene and its planning views) share one index.
    """
    index = terrain.__dict__.get("_index")
    if not isinstance(index, TerrainIndex):
        index = TerrainIndex(terrain)
        terrain.__dict__["_index"] = index
    return index
