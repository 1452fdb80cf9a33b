"""Grid A*: the paper's grid method (eq. 2) as a near-optimal, deterministic reference.

The flight box (:func:`apfsa_mj.geometry.flight_box`) is divided into cubic cells of
edge ``dl``, ``N_x = floor(l_x / dl)`` and likewise for ``y`` and ``z`` (eq. 2 of the
paper; the grid is centred in the box when ``l_x`` is not a multiple of ``dl``:
:meth:`~apfsa_mj.geometry.grid.GridLayout.cells`). Nodes are the cell centres; a node is
free when its exact clearance (to trees and no-fly spheres, beyond ``uav_radius``; from
the :class:`~apfsa_mj.geometry.grid.ClearanceGrid`, exact up to
``margin_m + sqrt(3) dl``) is at least ``margin_m``. Each node links to its 26
neighbours. An edge is accepted without a test when both end clearances exceed
``margin_m`` by half its length (every point of it is then within that distance of an
end point); otherwise it is tested exactly with
:meth:`~apfsa_mj.geometry.ClearanceIndex.segment_is_free_xyz`. The start and the goal
join the nearest free nodes by exactly tested segments.

A* runs with the 26-connected grid metric as heuristic (the octile distance generalised
to 3D, made admissible for the final off-grid leg), which is exact in free space, so it
expands little more than the cells along the path. The optimal grid path is then
shortcut (each waypoint joins the farthest later one it can see, by galloping and
bisection) and tightened: each interior vertex is dropped when its neighbours see each
other, or else moved as far towards their chord as the exact checker allows, until a
sweep shortens the path by less than ``tighten_tol_m``. Every segment of the result has
passed the exact test, so the path is valid by construction and close to the shortest
path in continuous space (``extra`` reports the grid path's length as well).

Moving spheres are not planned around. The planner uses no randomness: ``seed`` is only
recorded.
"""

from __future__ import annotations

import heapq
import itertools
import math
import time
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from apfsa_mj.config import require
from apfsa_mj.exceptions import ConfigError
from apfsa_mj.geometry import (
    ClearanceIndex,
    check_path,
    clearance_index,
    flight_box,
    path_length,
)
from apfsa_mj.geometry.grid import ClearanceGrid, GridLayout, clearance_grid
from apfsa_mj.geometry.primitives import GOLDEN
from apfsa_mj.outcomes import NO_PATH, REACHED, TIME_BUDGET
from apfsa_mj.planners.base import PlanResult, static_plan_result
from apfsa_mj.planners.shortening import (
    chord_point,
    cut_corners,
    drop_redundant,
    move_towards,
    shortcut,
)
from apfsa_mj.scene import Scene, Vec3
from apfsa_mj.scene.capacity import available_memory

__all__ = ["AstarParams", "AstarPlanner"]

_SQRT2 = math.sqrt(2.0)
_SQRT3 = math.sqrt(3.0)


@dataclass(frozen=True)
class AstarParams:
    """Parameters of the grid A* planner.

    Attributes:
        cell_m: Cell edge ``dl`` [m] of the occupancy grid (eq. 2), > 0 (default 1 m).
        margin_m: Clearance required beyond ``uav_radius`` [m], >= 0.
        time_budget_s: Wall-clock limit on the search [s], in ``(0, 3600]``; A* is
            complete, this only stops runaway searches on very fine grids.
        shortcut: Shortcut and tighten the grid path against the exact geometry; False
            returns the raw grid path (start, cell centres, goal).
        tighten_sweeps: Most tightening sweeps per refinement round [-], >= 0.
        refine_rounds: Most rounds of halving every segment and tightening again [-],
            >= 0 (0: tighten the shortcut path's vertices only).
        tighten_tol_m: Stop tightening when a sweep shortens the path by less [m], > 0.
        bisection_steps: Bisection steps when moving a vertex towards its chord [-], >= 1.

    ``MAX_CELLS`` is a limit, not a setting: the search holds about 120 bytes per cell,
    so a grid of more cells (a fine ``cell_m`` over a large scene) is refused by
    :meth:`check_scene` before anything is allocated.
    """

    MAX_CELLS: ClassVar[int] = 10_000_000

    cell_m: float = 1.0
    margin_m: float = 0.0
    time_budget_s: float = 60.0
    shortcut: bool = True
    tighten_sweeps: int = 50
    refine_rounds: int = 8
    tighten_tol_m: float = 1e-4
    bisection_steps: int = 12

    def __post_init__(self) -> None:
        require(
            math.isfinite(self.cell_m) and self.cell_m > 0.0, f"cell_m {self.cell_m} must be > 0"
        )
        require(self.margin_m >= 0.0, f"margin_m {self.margin_m} must be >= 0")
        require(
            math.isfinite(self.time_budget_s) and 0.0 < self.time_budget_s <= 3600.0,
            f"time_budget_s {self.time_budget_s} must be in (0, 3600] s",
        )
        require(self.tighten_sweeps >= 0, f"tighten_sweeps {self.tighten_sweeps} must be >= 0")
        require(self.refine_rounds >= 0, f"refine_rounds {self.refine_rounds} must be >= 0")
        require(self.tighten_tol_m > 0.0, f"tighten_tol_m {self.tighten_tol_m} must be > 0")
        require(self.bisection_steps >= 1, f"bisection_steps {self.bisection_steps} must be >= 1")

    def check_scene(self, scene: Scene) -> None:
        """Refuse a grid of more than ``MAX_CELLS`` cells over ``scene``'s flight box.

        Raises:
            ConfigError: Naming ``cell_m``, the number of cells and the limit.
        """
        lower, upper = flight_box(scene)
        counts = np.maximum(1.0, np.floor((upper - lower) / self.cell_m + 1e-9))
        cells = float(np.prod(counts))
        require(
            cells <= self.MAX_CELLS,
            f"cell_m {self.cell_m} m gives {cells:.3g} grid cells over the "
            f"{' x '.join(f'{v:g}' for v in upper - lower)} m flight box; at most "
            f"{self.MAX_CELLS:.0e} (about 1 GB of memory): use a coarser cell_m",
        )


_BYTES_PER_CELL = 160  # clearances, the padded copy, the heuristic list, A*'s bookkeeping


def _check_grid_fits(layout: GridLayout) -> None:
    """Refuse a grid that would not fit in this machine's memory (one line).

    Raises:
        ConfigError: Naming the grid, what it needs and what is free.
    """
    cells = math.prod(layout.shape)
    need = float(cells) * _BYTES_PER_CELL
    free = available_memory()
    if need > free:
        nx, ny, nz = layout.shape
        raise ConfigError(
            f"astar: a {layout.cell:g} m grid of {nx} x {ny} x {nz} cells needs about "
            f"{need / 1e9:.1f} GB of memory, {free / 1e9:.1f} GB is free: the scene is too "
            "large for it (a coarser cell_m, or a sampling planner)"
        )


def _octile(d1: np.ndarray, d2: np.ndarray, d3: np.ndarray) -> np.ndarray:
    """26-connected grid distance (in cells) for absolute offsets, any order."""
    a = np.stack([np.abs(d1), np.abs(d2), np.abs(d3)])
    a.sort(axis=0)
    small, mid, big = a[0], a[1], a[2]
    return _SQRT3 * small + _SQRT2 * (mid - small) + (big - mid)


class AstarPlanner:
    """26-connected A* on the occupancy grid, then shortcut and tightened (module doc).

    Args:
        scene: The scene.
        params: :class:`AstarParams` (defaults when None).

    """

    name: ClassVar[str] = "astar"

    def __init__(self, scene: Scene, params: AstarParams | None = None) -> None:
        self.scene = scene
        self.params = params if params is not None else AstarParams()

    def plan(self, seed: int = 0) -> PlanResult:
        """Plan from the start to the goal.

        Args:
            seed: Recorded only (the planner is deterministic).

        Returns:
            The :class:`PlanResult`; on failure (goal unreachable on the grid, or time
            budget spent) the waypoints are just the start. ``extra`` holds
            ``grid_shape``, ``cell_m``, ``expansions``, ``grid_path_length_m``,
            ``shortcut_length_m``, ``grid_time_s``, ``search_time_s``,
            ``smooth_time_s``, ``verify_time_s`` (not part of ``planning_time_s``) and
            ``min_clearance_m``.

        """
        p = self.params
        scene = self.scene
        t0 = time.perf_counter()
        index = clearance_index(scene)
        # Clearances are needed exactly up to the margin plus a diagonal step (module doc).
        layout = GridLayout.cells(*flight_box(scene), p.cell_m)
        _check_grid_fits(layout)
        grid = clearance_grid(scene, layout, p.margin_m + _SQRT3 * p.cell_m)
        t_grid = time.perf_counter() - t0
        extra: dict[str, Any] = {
            "grid_shape": list(grid.shape),
            "cell_m": grid.cell,
            "grid_time_s": t_grid,
        }
        t_search = time.perf_counter()
        nodes, reason, expansions = self._search(grid, index, t0 + p.time_budget_s)
        extra["search_time_s"] = time.perf_counter() - t_search
        extra["expansions"] = expansions
        start = scene.start_array
        goal = scene.goal_array
        if nodes is None:
            waypoints = start[None, :].copy()
            success = False
        else:
            raw = np.vstack([start, nodes, goal]) if len(nodes) else np.vstack([start, goal])
            extra["grid_path_length_m"] = path_length(raw)
            waypoints = raw
            t_smooth = time.perf_counter()
            if p.shortcut:
                waypoints = np.array(shortcut(raw, index, p.margin_m))
                extra["shortcut_length_m"] = path_length(waypoints)
                waypoints = _tighten(waypoints, index, p)
            extra["smooth_time_s"] = time.perf_counter() - t_smooth
            success = True
        planning_time = time.perf_counter() - t0
        t_verify = time.perf_counter()
        check = check_path(scene, waypoints, margin=0.0)
        extra["verify_time_s"] = time.perf_counter() - t_verify
        extra["min_clearance_m"] = check.min_clearance
        if success and not check.ok:
            success, reason = False, f"path fails the exact check: {check.reason}"
        return static_plan_result(
            self.name, scene, success, reason, waypoints, planning_time, seed, extra
        )

    # ------------------------------------------------------------------------------------

    def _search(
        self, grid: ClearanceGrid, index: ClearanceIndex, deadline: float
    ) -> tuple[np.ndarray | None, str, int]:
        """Run A* over the padded grid; return (cell centres of the path, reason, expansions)."""
        margin = self.params.margin_m
        nx, ny, nz = grid.shape
        sy, sz = ny + 2, nz + 2
        stride_i = sy * sz
        padded = np.full((nx + 2, ny + 2, nz + 2), -np.inf)
        padded[1:-1, 1:-1, 1:-1] = grid.clearance
        clear: list[float] = padded.ravel().tolist()
        cell = grid.cell
        start = self.scene.start_array
        goal = self.scene.goal_array

        def centre(flat: int) -> Vec3:
            i, rest = divmod(flat, stride_i)
            j, k = divmod(rest, sz)
            o = grid.origin
            return (
                float(o[0] + (i - 1) * cell),
                float(o[1] + (j - 1) * cell),
                float(o[2] + (k - 1) * cell),
            )

        def connections(point: np.ndarray) -> dict[int, float]:
            """Free nodes near ``point`` that it sees, with the segment length."""
            base = np.floor((point - grid.origin) / cell).astype(int)
            px, py, pz = (float(v) for v in point)
            for reach in (1, 2, 4):
                found: dict[int, float] = {}
                for di, dj, dk in itertools.product(range(-reach + 1, reach + 1), repeat=3):
                    i, j, k = base[0] + di, base[1] + dj, base[2] + dk
                    if not (0 <= i < nx and 0 <= j < ny and 0 <= k < nz):
                        continue
                    flat = ((i + 1) * sy + (j + 1)) * sz + (k + 1)
                    if clear[flat] < margin:
                        continue
                    x, y, z = centre(flat)
                    if index.segment_is_free_xyz(px, py, pz, x, y, z, margin):
                        found[flat] = math.dist((px, py, pz), (x, y, z))
                if found:
                    return found
            return {}

        sources = connections(start)
        sinks = connections(goal)
        if not sources or not sinks:
            return None, NO_PATH, 0

        # Heuristic: grid distance to the goal point minus the largest excess of the grid
        # metric over the straight final leg, so that it stays admissible and consistent.
        gi = (goal - grid.origin) / cell
        excess = 0.0
        for flat in sinks:
            c = (np.array(centre(flat)) - grid.origin) / cell
            d = c - gi
            excess = max(
                excess, cell * float(_octile(d[0:1], d[1:2], d[2:3])[0]) - sinks[flat]
            )
        ii, jj, kk = np.meshgrid(
            np.arange(-1, nx + 1), np.arange(-1, ny + 1), np.arange(-1, nz + 1), indexing="ij"
        )
        h_grid = cell * _octile(ii - gi[0], jj - gi[1], kk - gi[2]) - excess
        h: list[float] = np.maximum(h_grid, 0.0).ravel().tolist()
        del ii, jj, kk, h_grid

        offsets = []
        for di, dj, dk in itertools.product((-1, 0, 1), repeat=3):
            if di == dj == dk == 0:
                continue
            length = cell * math.sqrt(di * di + dj * dj + dk * dk)
            offsets.append(((di * sy + dj) * sz + dk, length, 0.5 * length))

        n = len(clear)
        g = [math.inf] * n
        parent = [-1] * n
        heap: list[tuple[float, float, float, int]] = []
        for flat, cost in sources.items():
            g[flat] = cost
            heapq.heappush(heap, (cost + h[flat], h[flat], cost, flat))
        best_total = math.inf
        best_node = -1
        expansions = 0
        while heap:
            f, _, gu, u = heapq.heappop(heap)
            if f >= best_total:
                break
            if gu > g[u]:
                continue  # stale entry
            expansions += 1
            if expansions % 4096 == 0 and time.perf_counter() > deadline:
                return None, TIME_BUDGET, expansions
            if u in sinks and gu + sinks[u] < best_total:
                best_total = gu + sinks[u]
                best_node = u
            cu = clear[u]
            pu: Vec3 | None = None
            for delta, length, half in offsets:
                v = u + delta
                cv = clear[v]
                if cv < margin:
                    continue
                ng = gu + length
                if ng >= g[v]:
                    continue
                if cu - half < margin or cv - half < margin:
                    if pu is None:
                        pu = centre(u)
                    if not index.segment_is_free_xyz(*pu, *centre(v), margin):
                        continue
                g[v] = ng
                parent[v] = u
                heapq.heappush(heap, (ng + h[v], h[v], ng, v))
        if best_node < 0:
            return None, NO_PATH, expansions
        chain = [best_node]
        while parent[chain[-1]] >= 0:
            chain.append(parent[chain[-1]])
        chain.reverse()
        return np.array([centre(flat) for flat in chain]), REACHED, expansions


def _line_minimum(a: np.ndarray, b: np.ndarray, v: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Point of segment ``v -> target`` minimising ``|a - x| + |x - b|`` (convex: golden)."""
    e = target - v

    def f(t: float) -> float:
        x = v + t * e
        return float(np.linalg.norm(a - x) + np.linalg.norm(x - b))

    lo, hi = 0.0, 1.0
    c, d = hi - GOLDEN * hi, GOLDEN * hi
    fc, fd = f(c), f(d)
    for _ in range(40):
        if fc < fd:
            hi, d, fd = d, c, fc
            c = hi - GOLDEN * (hi - lo)
            fc = f(c)
        else:
            lo, c, fc = c, d, fd
            d = lo + GOLDEN * (hi - lo)
            fd = f(d)
    t = 0.5 * (lo + hi)
    return v + (1.0 if f(1.0) <= f(t) else t) * e


def _sweep(pts: list[np.ndarray], index: ClearanceIndex, p: AstarParams) -> None:
    """Make one pass over the interior vertices, never lengthening the path.

    Each vertex ``v`` between ``a`` and ``b`` is pulled towards the closest point ``c``
    of the chord ``a b`` (``|a - x| + |x - b|`` is convex along that line and smallest
    at ``c``), then towards ``c``'s height alone and towards its horizontal position
    alone (so a vertex touching a trunk can still level out, and one touching a crown
    can still move sideways), each time to the shortest point of that line. Every move
    goes as far as the exact checker allows.
    """
    for k in range(1, len(pts) - 1):
        a, v, b = pts[k - 1], pts[k], pts[k + 1]
        c = chord_point(a, v, b)
        v = move_towards(index, a, b, v, c, p.margin_m, p.bisection_steps)
        for target in (np.array([v[0], v[1], c[2]]), np.array([c[0], c[1], v[2]])):
            if np.allclose(target, v, rtol=0.0, atol=1e-12):
                continue
            v = move_towards(index, a, b, v, _line_minimum(a, b, v, target), p.margin_m,
                             p.bisection_steps)
        pts[k] = v


def _tighten(path: np.ndarray, index: ClearanceIndex, p: AstarParams) -> np.ndarray:
    """Tighten the shortcut path towards the taut (shortest) one in its homotopy class.

    Each round sweeps (:func:`_sweep`) until a sweep gains less than ``tighten_tol_m``
    and drops redundant vertices; the next round first cuts every corner
    (:func:`~apfsa_mj.planners.shortening.cut_corners`), which doubles the vertices
    where the path wraps an obstacle (around a trunk the polyline then approaches the
    arc, its excess falling about fourfold per round). Rounds stop when one shortens the
    path by less than ``tighten_tol_m``.
    """
    pts = [np.asarray(v, dtype=float) for v in path]
    for round_no in range(p.refine_rounds + 1):
        round_start = path_length(np.array(pts))
        if round_no > 0:
            cut_corners(pts, index, p.margin_m, p.bisection_steps)
        for _ in range(p.tighten_sweeps):
            before = path_length(np.array(pts))
            _sweep(pts, index, p)
            if before - path_length(np.array(pts)) < p.tighten_tol_m:
                break
        drop_redundant(pts, index, p.margin_m)
        if round_no > 0 and round_start - path_length(np.array(pts)) < p.tighten_tol_m:
            break
    return np.array(pts)
