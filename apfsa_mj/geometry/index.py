"""A per-scene spatial index answering "is this point / segment free?" fast and exactly.

The planners' validity callbacks (OMPL's state and motion checks, A*'s edges, the
potential-field steps, path shortening) ask these boolean questions millions of times;
:class:`ClearanceIndex` answers them in plain Python floats over a uniform 2D grid of
the static obstacles, agreeing with :func:`~apfsa_mj.geometry.static_clearance` and
:func:`~apfsa_mj.geometry.segment_static_clearance` (conservative within 1e-9 m).
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from apfsa_mj.geometry.compiled import kernels, trees_segment_free
from apfsa_mj.geometry.primitives import GOLDEN, cylinder_distance_scalar, sphere_distance_scalar
from apfsa_mj.geometry.terrain import terrain_index
from apfsa_mj.scene import Scene

_COMPILED_FROM = 4
"""A segment test with more trees than this asks the compiled kernel (one call); fewer
are tested in Python (the call and the id array would cost more than they save)."""

__all__ = ["ClearanceIndex", "clearance_index", "point_is_free", "segment_is_free"]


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

    The scene's terrain, when it has one, is tested too (after the trees and spheres),
    by :class:`~apfsa_mj.geometry.terrain.TerrainIndex` (exact, with its max-pyramid).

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
        self._terrain = terrain_index(scene)
        # (cx, cy, r, h/2) per tree and (cx, cy, cz, r) per sphere, as Python floats.
        self._trees: list[tuple[float, float, float, float]] = [
            (float(c.center[0]), float(c.center[1]), float(c.radius), 0.5 * float(c.top))
            for c in scene.cylinders
        ]
        self._spheres: list[tuple[float, float, float, float]] = [
            (float(s.center[0]), float(s.center[1]), float(s.center[2]), float(s.radius))
            for s in scene.spheres
        ]
        # The same trees as arrays, for the compiled segment test of many trees at once
        # (None: numba missing or switched off when the index was built).
        compiled = kernels()
        self._segment_kernel = compiled[2] if compiled is not None else None
        columns = np.array(self._trees, dtype=np.float64).reshape(-1, 4)
        self._tree_columns = tuple(np.ascontiguousarray(columns[:, k]) for k in range(4))
        self._tree_lists = tuple(column.tolist() for column in self._tree_columns)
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
        cells = self._fill_cells(feet, x0, y0)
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

    def _fill_cells(
        self, feet: list[tuple[float, float, float]], x0: float, y0: float
    ) -> list[list[int]]:
        """Obstacle indices listed in each cell (ascending), vectorised over obstacles.

        Obstacle ``k`` is listed in cell ``(i, j)`` when its grown footprint disc (plus a
        rounding slack) touches the cell rectangle: the same test, in the same floating
        point operations, as one obstacle and one cell at a time.
        """
        n_cells = self._nx * self._ny
        if not feet:
            return [[] for _ in range(n_cells)]
        c = self.cell_size
        x1, y1 = self._x1, self._y1
        slack = 1e-9 * max(1.0, abs(x0), abs(y0), abs(x1), abs(y1))
        fx = np.array([f[0] for f in feet])
        fy = np.array([f[1] for f in feet])
        rg = np.array([f[2] for f in feet]) + slack
        i_lo = np.maximum(0, np.floor((fx - rg - x0) / c)).astype(np.int64)
        i_hi = np.minimum(self._nx - 1, np.floor((fx + rg - x0) / c)).astype(np.int64)
        j_lo = np.maximum(0, np.floor((fy - rg - y0) / c)).astype(np.int64)
        j_hi = np.minimum(self._ny - 1, np.floor((fy + rg - y0) / c)).astype(np.int64)
        keys: list[np.ndarray] = []
        ids: list[np.ndarray] = []
        index = np.arange(len(feet))
        for di in range(int((i_hi - i_lo).max()) + 1):
            i = i_lo + di
            gx = np.maximum(np.maximum(x0 + i * c - fx, 0.0), fx - (x0 + (i + 1) * c))
            for dj in range(int((j_hi - j_lo).max()) + 1):
                j = j_lo + dj
                gy = np.maximum(np.maximum(y0 + j * c - fy, 0.0), fy - (y0 + (j + 1) * c))
                ok = (i <= i_hi) & (j <= j_hi) & (gx * gx + gy * gy <= rg * rg)
                keys.append((i * self._ny + j)[ok])
                ids.append(index[ok])
        key = np.concatenate(keys)
        obstacle = np.concatenate(ids)
        order = np.lexsort((obstacle, key))
        listed = obstacle[order].tolist()
        counts = np.bincount(key, minlength=n_cells).tolist()
        cells: list[list[int]] = []
        start = 0
        for count in counts:
            cells.append(listed[start : start + count])
            start += count
        return cells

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
        return sphere_distance_scalar(px, py, pz, r) >= rho

    # --- public queries ----------------------------------------------------------------

    def point_is_free_xyz(self, x: float, y: float, z: float, margin: float = 0.0) -> bool:
        """Whether the point ``(x, y, z)`` [m] has static clearance ``>= margin`` [m]."""
        rho = self._uav_radius + margin
        trees, spheres = self._cells[self._cell_of(x, y)] if margin <= self.pad else self._all
        for k in trees:
            cx, cy, r, half_h = self._trees[k]
            if cylinder_distance_scalar(x - cx, y - cy, z, r, half_h) < rho:
                return False
        for k in spheres:
            cx, cy, cz, r = self._spheres[k]
            if sphere_distance_scalar(x - cx, y - cy, z - cz, r) < rho:
                return False
        terrain = self._terrain
        return terrain is None or terrain.point_is_free_xyz(x, y, z, rho)

    def load_compiled(self) -> None:
        """Load the compiled many-tree segment test now (numba loads it at its first call).

        For :func:`~apfsa_mj.geometry.prepared.prepare`, ahead of any planner's clock; it
        tests no tree.
        """
        if self._segment_kernel is not None:
            cx, cy, r, half = self._tree_columns
            self._segment_kernel(np.zeros(0, dtype=np.int64), 0.0, 0.0, 0.0, 1.0, 0.0, 0.0,
                                 0.0, cx, cy, r, half, self.tol, GOLDEN)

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
        kernel = self._segment_kernel
        if kernel is not None and len(tree_ids) > _COMPILED_FROM:  # one call for many
            cx, cy, r, half = self._tree_columns
            free = kernel(np.asarray(tree_ids, dtype=np.int64), ax, ay, az, dx, dy, dz, rho,
                          cx, cy, r, half, self.tol, GOLDEN)
        else:
            cx, cy, r, half = self._tree_lists
            free = trees_segment_free(tree_ids, ax, ay, az, dx, dy, dz, rho,
                                      cx, cy, r, half, self.tol, GOLDEN)
        if not free:
            return False
        if not all(self._sphere_segment_free(k, ax, ay, az, dx, dy, dz, rho) for k in sphere_ids):
            return False
        terrain = self._terrain
        return terrain is None or terrain.segment_is_free_xyz(ax, ay, az, bx, by, bz, rho)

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
