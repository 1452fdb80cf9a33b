"""The paper's grid model of the scene (Section II-A, eq. 2): a boolean occupancy grid.

The box ``l_x x l_y x l_z`` is cut into cubic cells of edge ``dl``, ``N_x = l_x / dl``
cells along x and so on (eq. 2). When ``l_x / dl`` is not an integer, ``N_x`` is rounded
up so that the cells cover the whole box; the last layer then reaches past the upper
bound. Cell ``(i, j, k)`` spans ``origin + dl * [i, i+1) x [j, j+1) x [k, k+1)`` with
``origin`` the lower corner of the scene's bounds.

**Occupancy rule.** A cell is occupied when the clearance of its centre (distance to the
obstacle surface minus ``uav_radius``, :mod:`apfsa_mj.geometry`) is below ``margin``
plus, by default, the cell's half-diagonal ``sqrt(3)/2 dl``. The clearance is 1-Lipschitz,
so every point of a free cell then has clearance ``>= margin``: a path through free
cells' interiors is collision-free whatever its shape inside them (conservative). With
``conservative=False`` only the centre is tested (clearance ``< margin``), which keeps
more cells free but may let a free cell's corner touch an obstacle. Moving spheres are
time-dependent and are ignored unless ``movers=True``, which occupies the ball each
sweeps over all time (rest centre, radius plus amplitude).

The grid is built per obstacle over the sub-box of cells it can reach (vectorised), so
its cost grows with the obstacles' volume, not with the number of cells times the
number of obstacles.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from apfsa_mj.config import require
from apfsa_mj.geometry.primitives import cylinder_distance, sphere_distance
from apfsa_mj.scene import Scene

__all__ = ["OccupancyGrid", "build_grid"]


@dataclass(frozen=True)
class OccupancyGrid:
    """A boolean occupancy grid of a scene (eq. 2).

    Attributes:
        origin: Lower corner of cell ``(0, 0, 0)`` [m], shape (3,).
        cell: Cell edge ``dl`` [m].
        occupied: ``occupied[i, j, k]`` is True when cell ``(i, j, k)`` is not free, shape
            ``(N_x, N_y, N_z)``, dtype bool.
        threshold: Clearance [m] of a cell centre below which the cell is occupied
            (``margin``, plus the half-diagonal when conservative).
        build_time_s: Wall-clock time to build the grid [s].
    """

    origin: np.ndarray
    cell: float
    occupied: np.ndarray
    threshold: float
    build_time_s: float

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(N_x, N_y, N_z)``."""
        nx, ny, nz = self.occupied.shape
        return int(nx), int(ny), int(nz)

    @property
    def free(self) -> np.ndarray:
        """Boolean array of free cells (a new array, the negation of ``occupied``)."""
        return ~self.occupied

    @property
    def nbytes(self) -> int:
        """Memory of the occupancy array [bytes] (one byte per cell)."""
        return int(self.occupied.nbytes)

    @property
    def cell_count(self) -> int:
        """``N_x N_y N_z``."""
        return int(self.occupied.size)

    def index_of(self, points: np.ndarray) -> np.ndarray:
        """Integer cell indices ``(i, j, k)`` of world points.

        Args:
            points: Shape ``(3,)`` or ``(N, 3)`` [m].

        Returns:
            Indices of the same leading shape, dtype int64 (may lie outside the grid: see
            :meth:`contains`).
        """
        p = np.asarray(points, dtype=float)
        return np.floor((p - self.origin) / self.cell).astype(np.int64)

    def center_of(self, indices: np.ndarray) -> np.ndarray:
        """World coordinates [m] of the centres of cells ``(i, j, k)``; shape as given."""
        idx = np.asarray(indices, dtype=float)
        return self.origin + (idx + 0.5) * self.cell

    def contains(self, indices: np.ndarray) -> np.ndarray:
        """Whether each index ``(..., 3)`` lies inside the grid."""
        idx = np.asarray(indices)
        return np.all((idx >= 0) & (idx < np.array(self.shape)), axis=-1)

    def is_free(self, indices: np.ndarray) -> np.ndarray:
        """Whether each index ``(..., 3)`` is inside the grid and free."""
        idx = np.asarray(indices, dtype=np.int64)
        flat = idx.reshape(-1, 3)
        inside = self.contains(flat)
        out = np.zeros(len(flat), dtype=bool)
        good = flat[inside]
        out[inside] = ~self.occupied[good[:, 0], good[:, 1], good[:, 2]]
        return out.reshape(idx.shape[:-1])


def _axis_span(origin: float, cell: float, n: int, lo: float, hi: float) -> slice:
    """Cells along one axis whose centres lie in ``[lo, hi]``."""
    first = max(0, math.ceil((lo - origin) / cell - 0.5))
    last = min(n - 1, math.floor((hi - origin) / cell - 0.5))
    return slice(first, last + 1)


def build_grid(
    scene: Scene,
    cell: float,
    *,
    margin: float = 0.0,
    conservative: bool = True,
    movers: bool = False,
) -> OccupancyGrid:
    """Build the occupancy grid of ``scene`` with cells of edge ``cell`` (eq. 2).

    Args:
        scene: The scene.
        cell: Cell edge ``dl`` [m], > 0.
        margin: Clearance [m] every point of a free cell keeps (conservative) or its
            centre keeps (not conservative), >= 0.
        conservative: Add the half-diagonal ``sqrt(3)/2 dl`` to the threshold (see the
            module docstring).
        movers: Occupy each moving sphere's swept ball as well.

    Returns:
        The :class:`OccupancyGrid`.

    Raises:
        ConfigError: For a non-positive ``cell`` or a negative ``margin``.
    """
    require(cell > 0.0 and math.isfinite(cell), f"grid cell {cell} must be a finite number > 0")
    require(margin >= 0.0, f"grid margin {margin} must be >= 0")
    started = time.perf_counter()
    origin = scene.lower.copy()
    counts = [max(1, math.ceil(float(s) / cell - 1e-9)) for s in scene.size]
    nx, ny, nz = counts
    occupied = np.zeros((nx, ny, nz), dtype=bool)
    threshold = margin + (0.5 * math.sqrt(3.0) * cell if conservative else 0.0)
    # A cell centre is occupied when its distance to the obstacle is below ``reach``.
    reach = threshold + scene.uav_radius
    centres = [origin[a] + (np.arange(counts[a]) + 0.5) * cell for a in range(3)]

    def mark(spans: tuple[slice, slice, slice], distance: np.ndarray) -> None:
        occupied[spans] |= distance < reach

    for c in scene.cylinders:
        r = c.radius + reach
        spans = (
            _axis_span(origin[0], cell, nx, c.center[0] - r, c.center[0] + r),
            _axis_span(origin[1], cell, ny, c.center[1] - r, c.center[1] + r),
            _axis_span(origin[2], cell, nz, -reach, c.height + reach),
        )
        if any(s.start >= s.stop for s in spans):
            continue
        pts = np.stack(
            np.meshgrid(*(centres[a][spans[a]] for a in range(3)), indexing="ij"), axis=-1
        )
        d = cylinder_distance(
            pts, np.array([c.center]), np.array([c.radius]), np.array([c.height])
        )[..., 0]
        mark(spans, d)
    balls = [(np.asarray(s.center, dtype=float), s.radius) for s in scene.spheres]
    if movers:
        balls += [
            (np.asarray(m.center, dtype=float), m.radius + m.motion.max_excursion)
            for m in scene.moving_spheres
        ]
    for center, radius in balls:
        r = radius + reach
        spans = (
            _axis_span(origin[0], cell, nx, center[0] - r, center[0] + r),
            _axis_span(origin[1], cell, ny, center[1] - r, center[1] + r),
            _axis_span(origin[2], cell, nz, center[2] - r, center[2] + r),
        )
        if any(s.start >= s.stop for s in spans):
            continue
        pts = np.stack(
            np.meshgrid(*(centres[a][spans[a]] for a in range(3)), indexing="ij"), axis=-1
        )
        d = sphere_distance(pts, center[None, :], np.array([radius]))[..., 0]
        mark(spans, d)
    return OccupancyGrid(
        origin=origin,
        cell=float(cell),
        occupied=occupied,
        threshold=float(threshold),
        build_time_s=time.perf_counter() - started,
    )
