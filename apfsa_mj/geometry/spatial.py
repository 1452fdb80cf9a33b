"""A uniform 2D grid over the footprints of a scene's obstacles: which ones are near?

Every query of apfsa-mj that used to loop over all obstacles (the guidance ray cast and
clearance, the field planners' neighbour lists, the verification of whole paths, the
flight's clearance series, the physics' obstacle pool, the video's visible trees) first
asks a :class:`FootprintGrid` for the obstacles that *can* matter, then runs the exact
computation on those alone. The grid answers with a superset, so the exact results are
those of the all-obstacle loop, bit for bit; its cost grows with what is near the query,
not with the size of the forest.

An obstacle is a disc ``(x, y, r)`` in the horizontal plane: a tree's trunk, or a
sphere's horizontal cross-section through its centre (its shadow on the ground). Since
the vertical extent is ignored, ``within`` and ``in_box`` may return obstacles that are
far away in ``z``; callers that care filter exactly.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from apfsa_mj.scene import Scene

__all__ = ["FootprintGrid", "exact_minimum", "sphere_grid", "tree_grid"]


class FootprintGrid:
    """Discs ``(x, y, r)`` hashed by centre into square cells (compressed rows).

    Args:
        x: Centres' ``x`` [m], shape (N,).
        y: Centres' ``y`` [m], shape (N,).
        radius: Disc radii [m], shape (N,).
        cell: Cell edge [m]; None picks about one disc per cell over the discs' bounding
            box (at least 1 m).

    Attributes:
        count: Number of discs N.
        cell: Cell edge [m].
        max_radius: Largest disc radius [m] (0 without discs).
    """

    def __init__(
        self, x: np.ndarray, y: np.ndarray, radius: np.ndarray, cell: float | None = None
    ) -> None:
        self._x = np.ascontiguousarray(x, dtype=float)
        self._y = np.ascontiguousarray(y, dtype=float)
        self._r = np.ascontiguousarray(radius, dtype=float)
        self.count = n = len(self._x)
        self.max_radius = float(self._r.max()) if n else 0.0
        if n:
            x0, x1 = float(self._x.min()), float(self._x.max())
            y0, y1 = float(self._y.min()), float(self._y.max())
        else:
            x0 = x1 = y0 = y1 = 0.0
        if cell is None:
            cell = max(math.sqrt(max(x1 - x0, 1.0) * max(y1 - y0, 1.0) / max(n, 1)), 1.0)
        if not (cell > 0.0 and math.isfinite(cell)):
            raise ValueError(f"cell {cell!r} must be finite and > 0")
        self.cell = float(cell)
        self._x0, self._y0 = x0, y0
        self._nx = max(1, math.floor((x1 - x0) / self.cell) + 1)
        self._ny = max(1, math.floor((y1 - y0) / self.cell) + 1)
        if n:
            ci = np.minimum(((self._x - x0) / self.cell).astype(np.int64), self._nx - 1)
            cj = np.minimum(((self._y - y0) / self.cell).astype(np.int64), self._ny - 1)
            flat = ci * self._ny + cj
            order = np.argsort(flat, kind="stable")
            counts = np.bincount(flat, minlength=self._nx * self._ny)
        else:
            order = np.zeros(0, dtype=np.int64)
            counts = np.zeros(self._nx * self._ny, dtype=np.int64)
        self._order = order.astype(np.int64)
        self._start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self._counts = counts

    def cells(self) -> tuple[np.ndarray, np.ndarray, float, float, float, int, int, float]:
        """The grid as plain arrays, for compiled kernels (:mod:`apfsa_mj.geometry.compiled`).

        ``(order, start, x0, y0, cell, nx, ny, max_radius)``: the discs of cell
        ``(i, j)`` are ``order[start[i ny + j] : start[i ny + j + 1]]``, cell ``(i, j)``
        spans ``x0 + i cell .. x0 + (i + 1) cell`` (and likewise in ``y``).
        """
        return (self._order, self._start, self._x0, self._y0, self.cell, self._nx,
                self._ny, self.max_radius)

    # --- candidates -----------------------------------------------------------------------

    def in_box(self, x_lo: float, y_lo: float, x_hi: float, y_hi: float, pad: float) -> np.ndarray:
        """Indices (ascending) of every disc that may come within ``pad`` of the box.

        Every disc whose footprint is within ``pad`` [m] of the axis-aligned rectangle
        ``[x_lo, x_hi] x [y_lo, y_hi]`` is returned (and some farther ones).
        """
        if self.count == 0:
            return np.zeros(0, dtype=np.int64)
        reach = pad + self.max_radius
        c = self.cell
        i0 = max(0, math.floor((x_lo - reach - self._x0) / c))
        i1 = min(self._nx - 1, math.floor((x_hi + reach - self._x0) / c))
        j0 = max(0, math.floor((y_lo - reach - self._y0) / c))
        j1 = min(self._ny - 1, math.floor((y_hi + reach - self._y0) / c))
        if i0 > i1 or j0 > j1:
            return np.zeros(0, dtype=np.int64)
        start, order, ny = self._start, self._order, self._ny
        if (i1 - i0 + 1) * (j1 - j0 + 1) >= self._nx * self._ny // 2:
            return np.arange(self.count, dtype=np.int64)  # most of the grid: all of it
        parts = [order[start[i * ny + j0] : start[i * ny + j1 + 1]] for i in range(i0, i1 + 1)]
        found = np.concatenate(parts)  # a copy: sorting must not touch the grid's order
        found.sort()
        return found

    def within(self, x: float, y: float, distance: float) -> np.ndarray:
        """Indices (ascending) of the discs whose edge is within ``distance`` of ``(x, y)``.

        Exactly those with ``hypot(x - x_k, y - y_k) - r_k <= distance`` (numpy's hypot).
        """
        idx = self.in_box(x, y, x, y, distance)
        if len(idx) == 0:
            return idx
        gap = np.hypot(self._x[idx] - x, self._y[idx] - y) - self._r[idx]
        return idx[gap <= distance]

    def max_in_disc(self, distance: float) -> int:
        """An upper bound on how many discs :meth:`within` can return for ``distance``.

        The largest count of disc centres in any 3 x 3 block of cells of edge
        ``distance + max_radius`` (a grid of that edge is built on the fly), which holds
        every centre such a query can return.
        """
        if self.count == 0:
            return 0
        edge = distance + self.max_radius
        if not math.isclose(edge, self.cell):
            return FootprintGrid(self._x, self._y, self._r, cell=edge).max_in_disc(distance)
        counts = self._counts.reshape(self._nx, self._ny)
        padded = np.pad(counts, 1)
        block = sum(
            padded[1 + di : 1 + di + self._nx, 1 + dj : 1 + dj + self._ny]
            for di in (-1, 0, 1)
            for dj in (-1, 0, 1)
        )
        return int(np.max(block))


def tree_grid(scene: Scene) -> FootprintGrid:
    """The scene's trees as a :class:`FootprintGrid`, built on first use and kept.

    Stored in the scene's instance dictionary (as its cached arrays are), so it lives
    exactly as long as the scene.
    """
    grid = scene.__dict__.get("_tree_grid")
    if not isinstance(grid, FootprintGrid):
        c = scene.cylinder_centers
        grid = FootprintGrid(c[:, 0], c[:, 1], scene.cylinder_radii)
        scene.__dict__["_tree_grid"] = grid
    return grid


def sphere_grid(scene: Scene) -> FootprintGrid:
    """The scene's static no-fly spheres (horizontal footprints), built once and kept."""
    grid = scene.__dict__.get("_sphere_grid")
    if not isinstance(grid, FootprintGrid):
        c = scene.sphere_centers
        grid = FootprintGrid(c[:, 0], c[:, 1], scene.sphere_radii)
        scene.__dict__["_sphere_grid"] = grid
    return grid


def exact_minimum(
    grid: FootprintGrid,
    lower: np.ndarray,
    upper: np.ndarray,
    evaluate: Callable[[np.ndarray, np.ndarray], np.ndarray],
    radius: float = 16.0,
    chunk: int = 256,
) -> np.ndarray:
    """Per row, the minimum over *every* disc of ``evaluate``, from nearby discs only.

    Row ``i`` is a query whose horizontal extent is the box ``lower[i] .. upper[i]``
    (shape (N, 2) each: a point, a segment's bounding box); ``evaluate(rows, discs)``
    returns, for each of ``rows``, the minimum over ``discs`` (ascending indices) of a
    distance that is at least the horizontal gap between the row's box and the disc
    (the signed distance to a tree or a sphere is). Rows are taken ``chunk`` at a time:
    the discs within ``radius`` of the chunk's box are evaluated, and a row whose
    minimum is at most ``radius`` is exact (every other disc is farther); the others
    are evaluated again with four times the radius, until the grid returns every disc.

    Returns:
        Shape (N,); ``inf`` for rows with no disc at all.
    """
    n = len(lower)
    out = np.full(n, math.inf)
    if grid.count == 0:
        return out
    for start in range(0, n, chunk):
        rows = np.arange(start, min(n, start + chunk))
        reach = radius
        while len(rows):
            lo = lower[rows].min(axis=0)
            hi = upper[rows].max(axis=0)
            discs = grid.in_box(float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]), reach)
            every = len(discs) == grid.count
            values = evaluate(rows, discs) if len(discs) else np.full(len(rows), math.inf)
            done = values <= reach if not every else np.ones(len(rows), dtype=bool)
            out[rows[done]] = values[done]
            rows = rows[~done]
            reach *= 4.0
    return out
