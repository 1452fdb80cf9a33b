"""Heightfield terrain: the scene's ``"terrain"`` section, its surface, its files.

The section (all lengths in metres)::

    "terrain": {"origin": [x0, y0], "cell": c,
                "elevation": [[e00, e01, ...], [e10, e11, ...], ...]}

``elevation[i][j]`` (>= 0) is the ground height at ``x = x0 + j c``, ``y = y0 + i c``:
rows run along ``y``, columns along ``x``; at least 2 x 2 samples; the grid covers the
``x``/``y`` extent of the scene's ``bounds``. Instead of ``elevation`` the samples may
come from a file beside the scene, ``"elevation_file": "dem.npy"`` (a 2D numeric NumPy
array) or ``"elevation_file": "dem.png"`` (a 16-bit greyscale PNG, row ``i`` of the
array being image row ``i``), multiplied by ``"elevation_scale"`` (m per unit, default
1).

**The surface between samples** is the one MuJoCo builds for the same samples as an
``hfield`` (:mod:`apfsa_mj.sim.world` builds it): each cell
``[x_j, x_{j+1}] x [y_i, y_{i+1}]`` is split along the diagonal from ``(x_j, y_i)`` to
``(x_{j+1}, y_{i+1})`` into two planar triangles, ``(i, j), (i, j+1), (i+1, j+1)``
(below the diagonal, local ``u >= v``) and ``(i, j), (i+1, j+1), (i+1, j)`` (above it).
MuJoCo stores an hfield's samples as 32-bit floats normalised to ``[0, 1]``;
:attr:`Terrain.heights` are the samples exactly as MuJoCo sees them
(``min + float32((e - min) / span) * span``, within ``6e-8 span`` of the written ones),
and every height and distance of apfsa-mj is computed from them, so that the geometry
and the physics agree to rounding. Outside the grid there is no terrain (the arena's
plane ``z = 0`` is the ground there).

:func:`terrain_from_dict` validates the section; each broken rule is one
:class:`~apfsa_mj.exceptions.SceneError` naming the field (ragged rows, a non-finite or
negative sample, too few samples, a grid that misses a side of the bounds, a missing or
unreadable file, more than :data:`MAX_TERRAIN_SAMPLES` samples).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from apfsa_mj.exceptions import SceneError
from apfsa_mj.scene.capacity import check_terrain_fits
from apfsa_mj.scene.validation import fields, fmt, number, positive, vector

__all__ = [
    "MAX_TERRAIN_SAMPLES",
    "TERRAIN_FIELDS",
    "Terrain",
    "cell_triangles",
    "cells_near",
    "check_covers",
    "closest_on_triangles",
    "load_elevation_file",
    "surface_distance_within",
    "terrain_from_dict",
]

MAX_TERRAIN_SAMPLES = 4096 * 4096
"""Most samples a terrain may have (16.8 million: 4096 x 4096). A run keeps up to
:data:`~apfsa_mj.scene.capacity.BYTES_PER_TERRAIN_SAMPLE` bytes a sample; a terrain that
would not fit in the memory free now is refused too."""

TERRAIN_FIELDS = ("origin", "cell", "elevation", "elevation_file", "elevation_scale")


@dataclass(frozen=True, eq=False)
class Terrain:
    """A heightfield: ground heights on a regular grid, triangulated as MuJoCo's hfield.

    Attributes:
        origin: ``(x0, y0)`` [m] of sample ``[0][0]``.
        cell: Sample spacing [m], > 0.
        elevation: Ground heights [m], shape ``(rows, cols)`` (rows along ``y``), >= 0,
            read-only.
        elevation_file: The file the samples came from, as the scene wrote it (None:
            inline); a saved scene refers to it again.
        elevation_scale: Metres per unit of the file's samples.
    """

    origin: tuple[float, float]
    cell: float
    elevation: np.ndarray = field(repr=False)
    elevation_file: str | None = None
    elevation_scale: float = 1.0

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Terrain):
            return NotImplemented
        return (
            self.origin == other.origin
            and self.cell == other.cell
            and self.elevation.shape == other.elevation.shape
            and bool(np.array_equal(self.elevation, other.elevation))
        )

    __hash__ = None  # type: ignore[assignment]  # mutable-looking array content: unhashable

    @property
    def rows(self) -> int:
        """Samples along ``y``."""
        return int(self.elevation.shape[0])

    @property
    def cols(self) -> int:
        """Samples along ``x``."""
        return int(self.elevation.shape[1])

    @property
    def x_max(self) -> float:
        """``x`` [m] of the last column."""
        return self.origin[0] + (self.cols - 1) * self.cell

    @property
    def y_max(self) -> float:
        """``y`` [m] of the last row."""
        return self.origin[1] + (self.rows - 1) * self.cell

    @cached_property
    def base_z(self) -> float:
        """The lowest sample [m] (the hfield's position)."""
        return float(self.elevation.min())

    @cached_property
    def span(self) -> float:
        """Highest minus lowest sample [m] (MuJoCo's ``size[2]``; 1 for a flat terrain)."""
        span = float(self.elevation.max()) - self.base_z
        return span if span > 0.0 else 1.0

    @cached_property
    def normalized(self) -> np.ndarray:
        """The samples as MuJoCo stores them: float32 in ``[0, 1]``, shape (rows, cols)."""
        if float(self.elevation.max()) == self.base_z:
            return np.zeros(self.elevation.shape, dtype=np.float32)
        out = ((self.elevation - self.base_z) / self.span).astype(np.float32)
        out.flags.writeable = False
        return out

    @cached_property
    def heights(self) -> np.ndarray:
        """The samples as the surface has them [m] (see the module docstring), read-only."""
        out = self.base_z + self.normalized.astype(np.float64) * self.span
        out.flags.writeable = False
        return out

    @cached_property
    def peak(self) -> float:
        """The highest point of the surface [m]."""
        return float(self.heights.max())

    def height(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        """Ground height [m] of the triangulated surface at ``(x, y)`` (0 outside the grid)."""
        xa = np.asarray(x, dtype=float)
        ya = np.asarray(y, dtype=float)
        u = (xa - self.origin[0]) / self.cell
        v = (ya - self.origin[1]) / self.cell
        j = np.clip(np.floor(u), 0, self.cols - 2).astype(np.int64)
        i = np.clip(np.floor(v), 0, self.rows - 2).astype(np.int64)
        fu = u - j
        fv = v - i
        h = self.heights
        h00 = h[i, j]
        h01 = h[i, j + 1]
        h10 = h[i + 1, j]
        h11 = h[i + 1, j + 1]
        lower = fu >= fv
        z = np.where(
            lower,
            h00 + fu * (h01 - h00) + fv * (h11 - h01),
            h00 + fu * (h11 - h10) + fv * (h10 - h00),
        )
        eps = 1e-9 * max(1.0, self.cell)
        inside = (
            (u >= -eps) & (u <= self.cols - 1 + eps) & (v >= -eps) & (v <= self.rows - 1 + eps)
        )
        return np.where(inside, z, 0.0)

    @cached_property
    def _rows_list(self) -> list[list[float]]:
        """:attr:`heights` as nested Python lists (for :meth:`height_at`)."""
        rows: list[list[float]] = self.heights.tolist()
        return rows

    def height_at(self, x: float, y: float) -> float:
        """:meth:`height` of one point, in plain floats (the same operations)."""
        u = (x - self.origin[0]) / self.cell
        v = (y - self.origin[1]) / self.cell
        eps = 1e-9 * max(1.0, self.cell)
        if not (-eps <= u <= self.cols - 1 + eps and -eps <= v <= self.rows - 1 + eps):
            return 0.0
        j = min(max(math.floor(u), 0), self.cols - 2)
        i = min(max(math.floor(v), 0), self.rows - 2)
        fu = u - j
        fv = v - i
        if self.rows * self.cols <= 2**20:
            h = self._rows_list
            h00, h01 = h[i][j], h[i][j + 1]
            h10, h11 = h[i + 1][j], h[i + 1][j + 1]
        else:  # a big terrain: as lists it would cost tens of bytes per sample
            a = self.heights
            h00, h01 = float(a[i, j]), float(a[i, j + 1])
            h10, h11 = float(a[i + 1, j]), float(a[i + 1, j + 1])
        if fu >= fv:
            return h00 + fu * (h01 - h00) + fv * (h11 - h01)
        return h00 + fu * (h11 - h10) + fv * (h10 - h00)

    def lowest_under_disc(self, x: float, y: float, radius: float) -> float:
        """A lower bound [m] of the ground under the disc: the lowest sample of its cells.

        Every sample of every cell the disc's bounding box touches (0 where the box
        leaves the grid), so a trunk that reaches down to it never floats.
        """
        c = self.cell
        j0 = math.floor((x - radius - self.origin[0]) / c)
        j1 = math.floor((x + radius - self.origin[0]) / c) + 1
        i0 = math.floor((y - radius - self.origin[1]) / c)
        i1 = math.floor((y + radius - self.origin[1]) / c) + 1
        outside = j0 < 0 or i0 < 0 or j1 > self.cols - 1 or i1 > self.rows - 1
        block = self.heights[max(i0, 0) : min(i1, self.rows - 1) + 1,
                             max(j0, 0) : min(j1, self.cols - 1) + 1]
        low = float(block.min()) if block.size else 0.0
        return min(low, 0.0) if outside else low

    def raised(self, by: float) -> Terrain:
        """This terrain with every sample ``by`` [m] higher (planning's floor above it)."""
        grid = self.elevation + by
        grid.flags.writeable = False
        return Terrain(origin=self.origin, cell=self.cell, elevation=grid)

    def to_dict(self, inline: bool = False) -> dict[str, Any]:
        """The section as a scene file has it (the file's name when it came from one).

        ``inline`` writes the samples themselves whatever their source.
        """
        out: dict[str, Any] = {"origin": list(self.origin), "cell": self.cell}
        if self.elevation_file is not None and not inline:
            out["elevation_file"] = self.elevation_file
            if self.elevation_scale != 1.0:
                out["elevation_scale"] = self.elevation_scale
        else:
            out["elevation"] = self.elevation.tolist()
        return out


def _inline_elevation(raw: Any, path: str) -> np.ndarray:
    """The inline ``elevation`` rows, checked (shape before content, so a huge grid fails fast)."""
    if not isinstance(raw, list) or not raw or not isinstance(raw[0], list):
        raise SceneError(path, f"{fmt(raw)} must be a list of rows (lists of numbers)")
    rows, cols = len(raw), len(raw[0])
    _check_shape(rows, cols, path)
    for i, row in enumerate(raw):
        if not isinstance(row, list):
            raise SceneError(f"{path}[{i}]", f"{fmt(row)} must be a list of numbers")
        if len(row) != cols:
            raise SceneError(
                f"{path}[{i}]", f"has {len(row)} samples, row 0 has {cols} (rows must be equal)"
            )
    grid: np.ndarray | None
    try:
        grid = np.array(raw, dtype=float)
    except (TypeError, ValueError, OverflowError):
        grid = None
    if grid is None or any(type(v) is bool for row in raw for v in row):
        for i, row in enumerate(raw):  # name the sample that is not a number
            for j, value in enumerate(row):
                number(value, f"{path}[{i}][{j}]")
        raise SceneError(path, "must be a list of rows of numbers")  # pragma: no cover
    _check_samples(grid, path, lambda i, j: f"{path}[{i}][{j}]")
    return grid


def _check_shape(rows: int, cols: int, path: str) -> None:
    if rows < 2 or cols < 2:
        raise SceneError(path, f"has {rows} x {cols} samples, at least 2 x 2 are needed")
    if rows * cols > MAX_TERRAIN_SAMPLES:
        raise SceneError(
            path,
            f"has {rows} x {cols} samples, more than the {MAX_TERRAIN_SAMPLES:,} a terrain "
            "may have",
        )
    check_terrain_fits(rows * cols, path)  # before the samples are read or converted


def _check_samples(grid: np.ndarray, path: str, where: Any) -> None:
    finite = np.isfinite(grid)
    if not finite.all():
        i, j = np.argwhere(~finite)[0].tolist()
        raise SceneError(where(i, j), f"{grid[i, j]} must be finite")
    negative = grid < 0.0
    if negative.any():
        i, j = np.argwhere(negative)[0].tolist()
        raise SceneError(where(i, j), f"{float(grid[i, j])} must be >= 0")


def load_elevation_file(file: Path, scale: float, path: str) -> np.ndarray:
    """Samples [m] of a ``.npy`` or 16-bit ``.png`` elevation file, times ``scale``.

    Raises:
        SceneError: Naming ``path`` (the field) for a missing, unreadable or malformed
            file, too many samples, or a non-finite or negative sample.
    """
    name = file.name
    if not file.exists():
        raise SceneError(path, f"{name}: no such file (looked in {file.parent})")
    if file.is_dir():
        raise SceneError(path, f"{name}: is a directory, not an elevation file")
    suffix = file.suffix.lower()
    if suffix == ".npy":
        grid = _load_npy(file, path)
    elif suffix == ".png":
        grid = _load_png(file, path)
    else:
        raise SceneError(path, f"{name}: must be a .npy or a 16-bit .png file")
    grid = grid * scale
    _check_samples(grid, path, lambda i, j: f"{path} ({name}) sample [{i}][{j}]")
    grid.flags.writeable = False
    return grid


def _load_npy(file: Path, path: str) -> np.ndarray:
    name = file.name
    try:
        with file.open("rb") as handle:
            version = np.lib.format.read_magic(handle)
            if version == (1, 0):
                shape, _, dtype = np.lib.format.read_array_header_1_0(handle)
            else:
                shape, _, dtype = np.lib.format.read_array_header_2_0(handle)
    except (OSError, ValueError, EOFError) as err:
        raise SceneError(path, f"{name}: cannot read ({err.__class__.__name__})") from None
    if len(shape) != 2:
        raise SceneError(path, f"{name}: holds an array of shape {shape}, not a 2D grid")
    if not (np.issubdtype(dtype, np.integer) or np.issubdtype(dtype, np.floating)):
        raise SceneError(path, f"{name}: holds {dtype} values, not numbers")
    _check_shape(int(shape[0]), int(shape[1]), f"{path} ({name})")
    try:
        grid = np.load(file, allow_pickle=False)
    except (OSError, ValueError, EOFError) as err:
        raise SceneError(path, f"{name}: cannot read ({err.__class__.__name__})") from None
    return np.asarray(grid, dtype=float)


def _load_png(file: Path, path: str) -> np.ndarray:
    from PIL import Image, UnidentifiedImageError

    name = file.name
    try:
        with Image.open(file) as image:
            width, height = image.size
            _check_shape(height, width, f"{path} ({name})")
            if image.mode not in ("I;16", "I;16B", "I;16L", "I"):
                raise SceneError(
                    path, f"{name}: is a {image.mode} image, not a 16-bit greyscale PNG"
                )
            grid = np.asarray(image, dtype=float)
    except SceneError:
        raise
    except (OSError, UnidentifiedImageError, ValueError) as err:
        raise SceneError(path, f"{name}: cannot read ({err.__class__.__name__})") from None
    return grid.reshape(height, width)


def terrain_from_dict(
    raw: Any,
    bounds: tuple[tuple[float, ...], tuple[float, ...]],
    base_dir: str | os.PathLike[str] | None = None,
    path: str = "terrain",
) -> Terrain:
    """Validate a ``"terrain"`` section against the scene's ``bounds``.

    Args:
        raw: The section's JSON value.
        bounds: The scene's bounds ``((x0, y0, z0), (x1, y1, z1))`` [m].
        base_dir: Where ``elevation_file`` is looked for (the scene file's folder; None:
            the working directory).
        path: The section's field path in error messages.

    Raises:
        SceneError: One line naming the field and the broken rule.
    """
    obj: Mapping[str, Any] = fields(raw, path, TERRAIN_FIELDS)
    if "origin" not in obj:
        raise SceneError(f"{path}.origin", "missing (required)")
    if "cell" not in obj:
        raise SceneError(f"{path}.cell", "missing (required)")
    ox, oy = vector(obj["origin"], f"{path}.origin", 2)
    cell = positive(obj["cell"], f"{path}.cell")
    inline, from_file = "elevation" in obj, "elevation_file" in obj
    if inline == from_file:
        raise SceneError(path, "needs exactly one of elevation or elevation_file")
    scale = positive(obj.get("elevation_scale", 1.0), f"{path}.elevation_scale")
    file_name: str | None = None
    if inline:
        if "elevation_scale" in obj:
            raise SceneError(f"{path}.elevation_scale", "applies to elevation_file only")
        grid = _inline_elevation(obj["elevation"], f"{path}.elevation")
        grid.flags.writeable = False
        where = f"{path}.elevation"
    else:
        file_name = obj["elevation_file"]
        if not isinstance(file_name, str) or not file_name.strip():
            raise SceneError(f"{path}.elevation_file", f"{fmt(file_name)} must be a file name")
        base = Path(base_dir) if base_dir is not None else Path.cwd()
        grid = load_elevation_file(base / file_name, scale, f"{path}.elevation_file")
        where = f"{path}.elevation_file"
    terrain = Terrain(
        origin=(ox, oy), cell=cell, elevation=grid, elevation_file=file_name,
        elevation_scale=scale,
    )
    return check_covers(terrain, bounds, where)


def check_covers(
    terrain: Terrain, bounds: tuple[tuple[float, ...], tuple[float, ...]], where: str
) -> Terrain:
    """``terrain`` if its grid covers the ``x``/``y`` extent of ``bounds``.

    Raises:
        SceneError: Naming ``where`` and the side of the bounds that the grid misses.
    """
    ox, oy = terrain.origin
    lo, hi = bounds
    tol = 1e-9 * max(1.0, abs(ox), abs(oy), abs(terrain.x_max), abs(terrain.y_max))
    sides = (
        ("-x", ox - tol > lo[0], f"x = {ox} > bounds x0 = {lo[0]}"),
        ("+x", terrain.x_max + tol < hi[0], f"x = {terrain.x_max} < bounds x1 = {hi[0]}"),
        ("-y", oy - tol > lo[1], f"y = {oy} > bounds y0 = {lo[1]}"),
        ("+y", terrain.y_max + tol < hi[1], f"y = {terrain.y_max} < bounds y1 = {hi[1]}"),
    )
    for side, short, detail in sides:
        if short:
            raise SceneError(
                where,
                f"the {terrain.rows} x {terrain.cols} grid does not cover the bounds on "
                f"the {side} side (its edge is at {detail})",
            )
    return terrain


# ----------------------------------------------------------------------------------------
# The surface's triangles (shared by the scene's checks and apfsa_mj.geometry.terrain)
# ----------------------------------------------------------------------------------------


def cell_triangles(
    terrain: Terrain, rows: np.ndarray, cols: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertices ``(A, B, C)`` [m] of the two triangles of each cell ``(rows[k], cols[k])``.

    Cell ``(i, j)`` spans ``x_j .. x_{j+1}``, ``y_i .. y_{i+1}``; its triangles are
    ``(i,j), (i,j+1), (i+1,j+1)`` and ``(i,j), (i+1,j+1), (i+1,j)`` (MuJoCo's hfield
    diagonal), in that order: shapes ``(2 K, 3)`` each, the first triangle of every cell
    first.
    """
    h = terrain.heights
    x0, y0, c = terrain.origin[0], terrain.origin[1], terrain.cell
    i = np.asarray(rows, dtype=np.int64)
    j = np.asarray(cols, dtype=np.int64)
    xa, xb = x0 + j * c, x0 + (j + 1) * c
    ya, yb = y0 + i * c, y0 + (i + 1) * c
    p00 = np.stack([xa, ya, h[i, j]], axis=-1)
    p01 = np.stack([xb, ya, h[i, j + 1]], axis=-1)
    p11 = np.stack([xb, yb, h[i + 1, j + 1]], axis=-1)
    p10 = np.stack([xa, yb, h[i + 1, j]], axis=-1)
    a = np.concatenate([p00, p00])
    b = np.concatenate([p01, p11])
    cc = np.concatenate([p11, p10])
    return a, b, cc


def closest_on_triangles(
    p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray
) -> np.ndarray:
    """The closest point of each triangle ``(a[k], b[k], c[k])`` to ``p`` [m] (Ericson, 5.1.5).

    ``p`` is shape (3,) or (K, 3); the triangles (K, 3) each. Returns (K, 3).
    """
    ab = b - a
    ac = c - a
    ap = p - a
    d1 = np.einsum("ij,ij->i", ab, ap)
    d2 = np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3 = np.einsum("ij,ij->i", ab, bp)
    d4 = np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5 = np.einsum("ij,ij->i", ab, cp)
    d6 = np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = 1.0 / (va + vb + vc)
        v_in = vb * denom
        w_in = vc * denom
        out = a + ab * v_in[:, None] + ac * w_in[:, None]
        # Edge BC.
        w_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        on_bc = (va <= 0.0) & (d4 - d3 >= 0.0) & (d5 - d6 >= 0.0)
        out = np.where(on_bc[:, None], b + (c - b) * w_bc[:, None], out)
        # Edge AC.
        w_ac = d2 / (d2 - d6)
        on_ac = (vb <= 0.0) & (d2 >= 0.0) & (d6 <= 0.0)
        out = np.where(on_ac[:, None], a + ac * w_ac[:, None], out)
        # Vertex C.
        out = np.where(((d6 >= 0.0) & (d5 <= d6))[:, None], c, out)
        # Edge AB.
        v_ab = d1 / (d1 - d3)
        on_ab = (vc <= 0.0) & (d1 >= 0.0) & (d3 <= 0.0)
        out = np.where(on_ab[:, None], a + ab * v_ab[:, None], out)
    # Vertices B and A (applied last: Ericson's tests in reverse order, first one wins).
    out = np.where(((d3 >= 0.0) & (d4 <= d3))[:, None], b, out)
    out = np.where(((d1 <= 0.0) & (d2 <= 0.0))[:, None], a, out)
    return out


def cells_near(
    terrain: Terrain, x_lo: float, y_lo: float, x_hi: float, y_hi: float
) -> tuple[np.ndarray, np.ndarray]:
    """Row and column indices of every cell that meets the rectangle (clipped to the grid)."""
    c = terrain.cell
    j0 = max(0, math.floor((x_lo - terrain.origin[0]) / c))
    j1 = min(terrain.cols - 2, math.floor((x_hi - terrain.origin[0]) / c))
    i0 = max(0, math.floor((y_lo - terrain.origin[1]) / c))
    i1 = min(terrain.rows - 2, math.floor((y_hi - terrain.origin[1]) / c))
    if j0 > j1 or i0 > i1:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    ii, jj = np.meshgrid(np.arange(i0, i1 + 1), np.arange(j0, j1 + 1), indexing="ij")
    return ii.ravel(), jj.ravel()


def surface_distance_within(terrain: Terrain, point: np.ndarray, reach: float) -> float:
    """Distance [m] from ``point`` to the surface when below ``reach``, else ``reach``.

    By brute force over the cells within ``reach`` (the scene's own checks; the planners'
    queries go through :mod:`apfsa_mj.geometry.terrain`).
    """
    p = np.asarray(point, dtype=float)
    rows, cols = cells_near(terrain, p[0] - reach, p[1] - reach, p[0] + reach, p[1] + reach)
    if not len(rows):
        return reach
    a, b, c = cell_triangles(terrain, rows, cols)
    q = closest_on_triangles(p, a, b, c)
    return min(float(np.sqrt(((q - p) ** 2).sum(axis=1)).min()), reach)
