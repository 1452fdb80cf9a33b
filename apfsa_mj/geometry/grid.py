"""The paper's grid model of the scene (Section II-A, eq. 2): clearances of cell centres.

The box ``l_x x l_y x l_z`` is cut into cubic cells of edge ``dl``, ``N_x = l_x / dl``
cells along x and so on (eq. 2). A :class:`GridLayout` places the cell centres in a box:

* :meth:`GridLayout.cells` (the grid A* searches): ``N_x = floor(l_x / dl)`` cells, the
  grid centred in the box when ``l_x`` is not a multiple of ``dl``;
* :meth:`GridLayout.nodes` (the hint grid of APF-SA+): centres on a lattice that reaches
  both faces of the box (``floor(l_x / dl) + 1`` per axis), or one horizontal layer at a
  given altitude.

A :class:`ClearanceGrid` holds the exact clearance of every cell centre (distance to the
nearest tree or no-fly sphere minus ``uav_radius``, :mod:`apfsa_mj.geometry.primitives`),
capped at ``cap``: values below the cap are exact, the rest read ``cap``. A cell is
*occupied* at threshold ``tau`` when its centre's clearance is below ``tau``. The
clearance is 1-Lipschitz, so with ``tau = margin + sqrt(3)/2 dl`` (the half-diagonal,
:attr:`ClearanceGrid.half_diagonal`) every point of a free cell keeps ``margin``: a path
through free cells' interiors is collision-free whatever its shape inside them. Moving
spheres are time-dependent and left out unless asked for (``movers=True``), which takes
the ball each one sweeps over all time (rest centre, radius plus its largest excursion).
A scene's terrain enters as a lower bound of its clearance (the cap, or the height above
the highest ground within the cap): never above the exact value, so free cells stay
free of the terrain too.

The grid is filled by stencils around each obstacle, vectorised over every obstacle of a
kind, so its cost grows with the obstacles' volume, not with the number of cells times
the number of obstacles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from apfsa_mj.config import require
from apfsa_mj.geometry.primitives import cylinder_distance_local, sphere_distance_local
from apfsa_mj.geometry.terrain import terrain_index
from apfsa_mj.scene import Scene, Vec3

__all__ = ["ClearanceGrid", "GridLayout", "clearance_grid"]


@dataclass(frozen=True)
class GridLayout:
    """Where the cells of a grid lie.

    Attributes:
        origin: Centre of cell ``(0, 0, 0)`` [m], shape (3,).
        cell: Cell edge ``dl`` [m], > 0.
        shape: ``(N_x, N_y, N_z)``.
    """

    origin: np.ndarray
    cell: float
    shape: tuple[int, int, int]

    @classmethod
    def cells(cls, lower: np.ndarray, upper: np.ndarray, cell: float) -> GridLayout:
        """``floor(l / dl)`` cells per axis (at least one) inside ``[lower, upper]``, centred.

        Args:
            lower: Lower corner of the box [m], shape (3,).
            upper: Upper corner of the box [m], shape (3,).
            cell: Cell edge ``dl`` [m], > 0.

        Raises:
            ConfigError: For a cell that is not > 0.
        """
        _check_cell(cell)
        size = upper - lower
        counts = np.maximum(1, np.floor(size / cell + 1e-9).astype(int))
        origin = lower + 0.5 * (size - counts * cell) + 0.5 * cell
        nx, ny, nz = (int(v) for v in counts)
        return cls(origin, float(cell), (nx, ny, nz))

    @classmethod
    def nodes(
        cls, lower: np.ndarray, upper: np.ndarray, cell: float, z_slice: float | None = None
    ) -> GridLayout:
        """Centres ``dl`` apart spanning ``[lower, upper]`` (both faces), or one layer.

        Args:
            lower: Lower corner of the box [m], shape (3,).
            upper: Upper corner of the box [m], shape (3,).
            cell: Cell edge ``dl`` [m], > 0.
            z_slice: Altitude [m] of a one-layer grid (clamped into the box), or None for
                the whole box.

        Raises:
            ConfigError: For a cell that is not > 0.
        """
        _check_cell(cell)
        x0, nx = _span(float(lower[0]), float(upper[0]), cell)
        y0, ny = _span(float(lower[1]), float(upper[1]), cell)
        if z_slice is None:
            z0, nz = _span(float(lower[2]), float(upper[2]), cell)
        else:
            z0, nz = float(min(max(z_slice, lower[2]), upper[2])), 1
        return cls(np.array([x0, y0, z0]), float(cell), (nx, ny, nz))


def _check_cell(cell: float) -> None:
    require(cell > 0.0, f"grid cell {cell} must be > 0")


def _span(lo: float, hi: float, cell: float) -> tuple[float, int]:
    """First centre and count of centres ``cell`` apart covering ``[lo, hi]``, centred."""
    n = max(1, math.floor((hi - lo) / cell + 1e-9) + 1)
    first = lo + 0.5 * ((hi - lo) - (n - 1) * cell)
    return first, n


@dataclass(frozen=True)
class ClearanceGrid:
    """Exact clearances of cell centres (trees and no-fly spheres), capped (eq. 2).

    Build one with :func:`clearance_grid`.

    Attributes:
        origin: Centre of cell ``(0, 0, 0)`` [m], shape (3,).
        cell: Cell edge ``dl`` [m].
        shape: ``(N_x, N_y, N_z)``.
        clearance: Clearance of each centre beyond ``uav_radius`` [m], exact below
            ``cap`` and ``cap`` above it, shape ``shape``.
        cap: Clearance [m] up to which values are exact.
    """

    origin: np.ndarray
    cell: float
    shape: tuple[int, int, int]
    clearance: np.ndarray
    cap: float

    @property
    def half_diagonal(self) -> float:
        """``sqrt(3)/2 dl`` [m]: no point of a cell is farther from its centre."""
        return 0.5 * math.sqrt(3.0) * self.cell

    def occupied(self, threshold: float) -> np.ndarray:
        """Cells whose centre's clearance is below ``threshold`` [m] (exact up to ``cap``)."""
        return self.clearance < threshold

    def index_of(self, point: np.ndarray) -> tuple[int, int, int]:
        """Indices of the cell whose centre is nearest ``point``, clamped into the grid."""
        idx = np.rint((np.asarray(point, dtype=float) - self.origin) / self.cell).astype(int)
        hi = np.array(self.shape) - 1
        i, j, k = (int(v) for v in np.clip(idx, 0, hi))
        return i, j, k

    def center(self, i: int, j: int, k: int) -> Vec3:
        """Centre of cell ``(i, j, k)`` [m]."""
        o = self.origin
        c = self.cell
        return float(o[0] + i * c), float(o[1] + j * c), float(o[2] + k * c)

    def centers(self, indices: np.ndarray) -> np.ndarray:
        """Centres [m] of cells ``indices`` (shape ``(..., 3)``); same shape."""
        return self.origin + self.cell * np.asarray(indices, dtype=float)


def clearance_grid(
    scene: Scene, layout: GridLayout, cap: float, *, movers: bool = False
) -> ClearanceGrid:
    """Fill ``layout`` with the exact clearance of every cell centre, capped at ``cap``.

    Each obstacle writes the clearance of the centres within ``cap`` of it through a
    fixed stencil around it, vectorised over every obstacle of a kind.

    Args:
        scene: The scene (its trees and no-fly spheres).
        layout: Where the cells lie.
        cap: Clearances above this [m] are reported as ``cap``.
        movers: Also take each moving sphere as the ball it sweeps over all time.

    Returns:
        The :class:`ClearanceGrid`.

    Raises:
        ConfigError: For a negative ``cap``.
    """
    require(cap >= 0.0, f"grid cap {cap} must be >= 0")
    x0, y0, z0 = (float(v) for v in layout.origin)
    cell = layout.cell
    nx, ny, nz = layout.shape
    r_uav = float(scene.uav_radius)
    flat = np.full(nx * ny * nz, cap)
    reach = cap + r_uav

    def scatter(ci: np.ndarray, cj: np.ndarray, ck: np.ndarray, d: np.ndarray) -> None:
        ok = (ci >= 0) & (ci < nx) & (cj >= 0) & (cj < ny) & (ck >= 0) & (ck < nz) & (d < cap)
        idx = ((ci[ok] * ny) + cj[ok]) * nz + ck[ok]
        np.minimum.at(flat, idx, d[ok])

    zs = z0 + cell * np.arange(nz)
    if scene.cylinders:
        cxy = scene.cylinder_centers
        rr = scene.cylinder_radii
        hh = scene.cylinder_heights
        if nz == 1:  # trees that reach the layer within ``cap``
            keep = z0 - hh < reach
            cxy, rr, hh = cxy[keep], rr[keep], hh[keep]
        if len(rr):
            half = math.ceil((float(rr.max()) + reach) / cell)
            offs = np.arange(-half, half + 1)
            bi = np.rint((cxy[:, 0] - x0) / cell).astype(int)
            bj = np.rint((cxy[:, 1] - y0) / cell).astype(int)
            ci = bi[:, None, None] + offs[None, :, None]
            cj = bj[:, None, None] + offs[None, None, :]
            px = x0 + ci * cell - cxy[:, 0, None, None]
            py = y0 + cj * cell - cxy[:, 1, None, None]
            d = (
                cylinder_distance_local(
                    px[..., None],
                    py[..., None],
                    zs[None, None, None, :],
                    rr[:, None, None, None],
                    0.5 * hh[:, None, None, None],
                )
                - r_uav
            )  # (n, s, s, nz)
            shape = d.shape
            scatter(
                np.broadcast_to(ci[..., None], shape).ravel(),
                np.broadcast_to(cj[..., None], shape).ravel(),
                np.broadcast_to(np.arange(nz)[None, None, None, :], shape).ravel(),
                d.ravel(),
            )
    sc = scene.sphere_centers
    sr = scene.sphere_radii
    if movers and scene.moving_spheres:
        sc = np.concatenate([sc, scene.mover_rest_centers])
        sr = np.concatenate([sr, scene.mover_radii + scene.mover_motions.max_excursions])
    if len(sr) and nz == 1:  # spheres that reach the layer within ``cap``
        keep = np.abs(sc[:, 2] - z0) < sr + reach
        sc, sr = sc[keep], sr[keep]
    if len(sr):
        half = math.ceil((float(sr.max()) + reach) / cell)
        offs = np.arange(-half, half + 1)
        bi = np.rint((sc[:, 0] - x0) / cell).astype(int)
        bj = np.rint((sc[:, 1] - y0) / cell).astype(int)
        if nz > 1:
            bk = np.rint((sc[:, 2] - z0) / cell).astype(int)
            koffs = offs
        else:
            bk = np.zeros(len(sr), dtype=int)
            koffs = np.zeros(1, dtype=int)
        ci = bi[:, None, None, None] + offs[None, :, None, None]
        cj = bj[:, None, None, None] + offs[None, None, :, None]
        ck = bk[:, None, None, None] + koffs[None, None, None, :]
        px = x0 + ci * cell - sc[:, 0, None, None, None]
        py = y0 + cj * cell - sc[:, 1, None, None, None]
        pz = z0 + ck * cell - sc[:, 2, None, None, None]
        d = sphere_distance_local(px, py, pz, sr[:, None, None, None]) - r_uav
        shape = d.shape
        scatter(
            np.broadcast_to(ci, shape).ravel(),
            np.broadcast_to(cj, shape).ravel(),
            np.broadcast_to(ck, shape).ravel(),
            d.ravel(),
        )
    index = terrain_index(scene)
    if index is not None:
        # A lower bound of the clearance to the terrain: within ``reach`` horizontally
        # the ground is at most ``H``, so no surface point is closer than min(reach,
        # z - H). Conservative (a cell may read blocked that is free by less than the
        # slope hides), which every user of the grid accepts: each edge it keeps is
        # still tested exactly.
        xs = x0 + cell * np.arange(nx)
        ys = y0 + cell * np.arange(ny)
        high = index.max_height_columns(xs, ys, reach)  # (nx, ny)
        lower = np.minimum(reach, zs[None, None, :] - high[:, :, None]) - r_uav
        flat = np.minimum(flat, np.minimum(lower, cap).ravel())
    return ClearanceGrid(layout.origin, cell, layout.shape, flat.reshape(nx, ny, nz), float(cap))
