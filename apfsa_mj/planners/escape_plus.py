"""Escape machinery of APF-SA+ (:mod:`apfsa_mj.planners.apfsa_plus`): beyond the paper.

Three pieces, used in this order when the potential-field stepper is trapped:

1. :class:`AdaptiveAnnealingEscape`, the paper's simulated annealing (Algorithm 1,
   Metropolis rule eq. 17, cooling eq. 18) with a *memory of visited minima*: every trap
   point is kept in a tabu list; a trap within ``basin_radius`` of an earlier one is the
   same basin, and the ``k``-th trap in a basin draws its candidates in a ball of radius
   ``r_k = min(r_0 g^k, r_max)`` (the radius grows with the time spent trapped). The
   energy of a candidate is the paper's ``E = U_att + U_rep`` plus a virtual repulsive
   hill at every visited minimum ``m``,
   ``U_tabu(X) = A sum_m exp(-|X - m|^2 / (2 sigma^2))``, so that points back in the
   basin are unlikely to be accepted. The temperature is reheated to ``T0`` in every new
   basin and cools by ``alpha`` per level, at most ``levels`` levels per escape.
2. A coarse global hint from the scene grid (:func:`grid_route`): when the local escape
   failed (the UAV is trapped again in the same basin), an A* search on a grid of cell
   centres (the paper's grid model, eq. 2: a :class:`~apfsa_mj.geometry.grid.ClearanceGrid`
   over :meth:`~apfsa_mj.geometry.grid.GridLayout.nodes`) finds a route from the UAV to
   the goal, first in the horizontal slice at the UAV's altitude (``nz = 1``: cheap, and
   exact for full-height trees), then in the slice at the goal's altitude, then in the
   whole 3D box. A cell is free when the exact clearance of its centre is at least ``margin``;
   an edge between free cells is accepted without a test when both end clearances exceed
   ``margin`` by half its length (every point of it is then that close to an end), and
   otherwise tested exactly (:meth:`~apfsa_mj.geometry.ClearanceIndex.segment_is_free_xyz`).
   Its cost is ``length (1 + w max(0, 1 - c / c_pref))`` with ``c`` the smaller end
   clearance, so the route keeps to the middle of gaps where it can; the heuristic is the
   grid's octile distance, admissible for that cost. No route on the grid ends the plan
   honestly with :data:`NO_ROUTE` (for instance a goal sealed off by trees); a search
   that runs out of its expansion budget ends it with :data:`HINT_BUDGET`. With
   ``greed > 1`` the search is weighted A* (the heuristic inflated, each cell expanded
   once): far fewer expansions where the heuristic misses much of the cost, such as a
   ridge to climb over, for a route at most ``greed`` times as costly.
3. :class:`Route`, the hint as moving sub-goals: the attractor of the potential field is
   the point ``lookahead`` metres along the route beyond the UAV's projection on it.

Moving spheres are not part of the grid: the potential field and the exact segment
checks of the stepper deal with them.
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from apfsa_mj.geometry import ClearanceIndex
from apfsa_mj.geometry.grid import ClearanceGrid
from apfsa_mj.planners.escape import EscapeOutcome, EscapeWorld, anneal_level
from apfsa_mj.scene import Scene, Vec3

__all__ = [
    "HINT_BUDGET",
    "NO_ROUTE",
    "AdaptiveAnnealingEscape",
    "Route",
    "RouteSearch",
    "grid_route",
]

NO_ROUTE = "no path found: the goal is unreachable on the hint grid"
HINT_BUDGET = "gave up: hint search budget (hint_expansions) exhausted"

_SQRT2 = math.sqrt(2.0)
_SQRT3 = math.sqrt(3.0)


# ----------------------------------------------------------------------------------------
# Local escape: simulated annealing with growing radius and a tabu list of minima
# ----------------------------------------------------------------------------------------


class AdaptiveAnnealingEscape:
    """Simulated-annealing escape with a tabu list of minima and a growing radius.

    Implements the :class:`~apfsa_mj.planners.escape.EscapeStrategy` protocol. Call
    :meth:`note_trap` with the trap point before :meth:`escape`: it files the point in
    the tabu list, tells how many earlier traps lie in the same basin, and sets the
    radius and (in a new basin) reheats the temperature.

    Args:
        t0: Initial temperature ``T0`` [pu], reheated in every new basin, > 0.
        t_min: Temperature [pu] below which one escape gives up, in ``(0, t0)``.
        alpha: Cooling factor of eq. (18), in ``(0.85, 1)``.
        radius: Radius ``r_0`` [m] of the first escape in a basin.
        growth: Growth ``g`` of the radius per repeated trap in a basin (>= 1).
        radius_max: Largest radius ``r_max`` [m] (also the stepper's reach).
        candidates: Candidates drawn per temperature level (>= 1).
        levels: Most temperature levels per escape (>= 1).
        min_clearance: Clearance [m] a candidate and its segment from the UAV keep.
        basin_radius: Traps closer than this [m] to an earlier one are the same basin.
        tabu_height: Height ``A`` [pu] of the virtual hill at each visited minimum.
        tabu_width: Width ``sigma`` [m] of that hill.

    """

    def __init__(
        self,
        t0: float,
        t_min: float,
        alpha: float,
        radius: float,
        growth: float,
        radius_max: float,
        candidates: int,
        levels: int,
        min_clearance: float,
        basin_radius: float,
        tabu_height: float,
        tabu_width: float,
    ) -> None:
        self.t0 = t0
        self.t_min = t_min
        self.alpha = alpha
        self.radius0 = radius
        self.growth = growth
        self.radius = radius_max  # the stepper sizes its exact-clearance reach from this
        self.candidates = candidates
        self.levels = levels
        self.min_clearance = min_clearance
        self.basin_radius = basin_radius
        self.tabu_height = tabu_height
        self.tabu_width = tabu_width
        self.minima: list[Vec3] = []
        self._temperature = t0
        self._current = radius

    @property
    def temperature(self) -> float:
        """Current temperature ``T`` [pu]."""
        return self._temperature

    @property
    def current_radius(self) -> float:
        """Radius [m] the next escape draws its candidates in."""
        return self._current

    def note_trap(self, position: np.ndarray) -> int:
        """File a trap point; return how many earlier traps lie in its basin.

        Sets the radius ``r_k = min(r_0 g^k, r_max)`` for ``k`` earlier traps in the
        basin and reheats the temperature to ``T0`` when ``k = 0`` (a new basin).
        """
        p = (float(position[0]), float(position[1]), float(position[2]))
        k = sum(1 for m in self.minima if math.dist(m, p) < self.basin_radius)
        self.minima.append(p)
        self._current = min(self.radius0 * self.growth**k, self.radius)
        if k == 0:
            self._temperature = self.t0
        return k

    def tabu(self, point: np.ndarray) -> float:
        """``U_tabu(X) = A sum_m exp(-|X - m|^2 / (2 sigma^2))`` [pu]."""
        if not self.minima:
            return 0.0
        d2 = np.sum((np.asarray(self.minima) - np.asarray(point, dtype=float)) ** 2, axis=1)
        return float(self.tabu_height * np.exp(-d2 / (2.0 * self.tabu_width**2)).sum())

    def escape(
        self,
        world: EscapeWorld,
        position: np.ndarray,
        t: float,
        speed: float,
        rng: np.random.Generator,
    ) -> EscapeOutcome:
        """Run at most ``levels`` temperature levels of Algorithm 1 at the current radius.

        A candidate is drawn uniformly in the ball; it is rejected when outside the box,
        closer than ``min_clearance`` to an obstacle, or when its straight segment from
        the UAV is not free (exact, moving spheres included); otherwise it is accepted by
        :func:`~apfsa_mj.planners.escape.metropolis_accept` with
        ``dE = E(X') + U_tabu(X') - E(X_u) - U_tabu(X_u)``.
        """
        p = np.asarray(position, dtype=float)

        def energy(point: np.ndarray, at: float) -> float:
            return world.energy(point, at) + self.tabu(point)

        e0 = energy(p, t)
        rejected = invalid = 0
        for _ in range(self.levels):
            if self._temperature < self.t_min:
                break
            temperature = self._temperature
            self._temperature = self.alpha * temperature
            candidate, r, i = anneal_level(world, p, t, speed, rng, temperature, self._current,
                                           self.candidates, self.min_clearance, energy, e0)
            rejected += r
            invalid += i
            if candidate is not None:
                return EscapeOutcome(candidate, 1, rejected, invalid)
        return EscapeOutcome(None, 0, rejected, invalid, None)


# ----------------------------------------------------------------------------------------
# Coarse global hint: clearance grid and A*
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RouteSearch:
    """Outcome of :func:`grid_route`.

    Attributes:
        points: Route from the query's start to its goal [m], shape (N, 3), or None.
        reason: Why there is no route (``NO_ROUTE`` or ``HINT_BUDGET``), "" with one.
        expansions: A* expansions.
    """

    points: np.ndarray | None
    reason: str
    expansions: int


def _attach(
    grid: ClearanceGrid,
    clear: list[float],
    stride: tuple[int, int, int],
    index: ClearanceIndex,
    point: Vec3,
    margin: float,
    see: bool,
) -> dict[int, float]:
    """Free cells near ``point`` (padded flat index -> distance), seen from it if ``see``."""
    sy, sz, pz = stride
    nx, ny, nz = grid.shape
    bi, bj, bk = grid.index_of(np.array(point))
    for reach in (1, 2, 3, 5):
        found: dict[int, float] = {}
        krange = range(-reach, reach + 1) if nz > 1 else range(1)
        for di, dj, dk in itertools.product(range(-reach, reach + 1), range(-reach, reach + 1),
                                            krange):
            i, j, k = bi + di, bj + dj, bk + dk
            if not (0 <= i < nx and 0 <= j < ny and 0 <= k < nz):
                continue
            flat = ((i + 1) * sy + (j + 1)) * sz + (k + pz)
            if clear[flat] < margin:
                continue
            c = grid.center(i, j, k)
            if see and not index.segment_is_free_xyz(*point, *c, margin):
                continue
            found[flat] = math.dist(point, c)
        if found:
            return found
    return {}


def grid_route(
    scene: Scene,
    index: ClearanceIndex,
    grid: ClearanceGrid,
    start: np.ndarray,
    goal: np.ndarray,
    margin: float,
    preferred: float,
    weight: float,
    max_expansions: int,
    greed: float = 1.0,
) -> RouteSearch:
    """A* on ``grid`` from ``start`` to ``goal`` (8-connected in a slice, else 26).

    The start joins the nearest free cells it sees (any nearest free cells when its own
    clearance is below ``margin``, e.g. after a tracking error); the goal joins those
    that see it. Cell ``u -> v`` costs ``|uv| (1 + weight max(0, 1 - c / preferred))``
    with ``c = min(c_u, c_v)``; the heuristic is the octile distance to the goal cell.

    Args:
        scene: The scene (for its goal's free test).
        index: The scene's exact clearance index.
        grid: Clearance grid (one slice or the whole box).
        start: Start of the route [m], shape (3,).
        goal: End of the route [m], shape (3,).
        margin: Clearance [m] of free cell centres and of every edge.
        preferred: Clearance [m] from which an edge costs its length only, > 0.
        weight: Extra cost factor of an edge with no clearance, >= 0.
        max_expansions: Budget of expansions.
        greed: Factor on the heuristic (1: optimal routes; above 1, weighted A*: fewer
            expansions for routes at most ``greed`` times as costly). An inflated
            heuristic is inconsistent, so with ``greed > 1`` a cell is expanded at most
            once (the bound still holds without re-expansions); with 1 the heuristic is
            consistent, a cell is expanded again only after a rounding-level improvement
            of its cost, and the search is left as it was.

    Returns:
        A :class:`RouteSearch`; its points are the start, cell centres and the goal.

    """
    del scene
    nx, ny, nz = grid.shape
    pz = 1 if nz > 1 else 0  # a slice is padded in x and y only
    sy, sz = ny + 2, nz + 2 * pz
    stride_i = sy * sz
    padded = np.full((nx + 2, ny + 2, nz + 2 * pz), -math.inf)
    padded[1:-1, 1:-1, pz : pz + nz] = grid.clearance
    clear: list[float] = padded.ravel().tolist()
    cell = grid.cell
    o = grid.origin
    a = (float(start[0]), float(start[1]), float(start[2]))
    b = (float(goal[0]), float(goal[1]), float(goal[2]))
    see_start = index.point_is_free_xyz(*a, margin)
    sources = _attach(grid, clear, (sy, sz, pz), index, a, margin, see_start)
    sinks = _attach(grid, clear, (sy, sz, pz), index, b, margin, True)
    if not sources or not sinks:
        return RouteSearch(None, NO_ROUTE, 0)

    def centre(flat: int) -> Vec3:
        i, rest = divmod(flat, stride_i)
        j, k = divmod(rest, sz)
        return (float(o[0] + (i - 1) * cell), float(o[1] + (j - 1) * cell),
                float(o[2] + (k - pz) * cell))

    # Octile distance (in cells) to the goal point, less the longest goal link, times
    # ``greed`` (1: admissible).
    slack = max(sinks.values()) / cell
    ii, jj, kk = np.meshgrid(
        np.arange(nx + 2) - 1.0, np.arange(ny + 2) - 1.0, np.arange(sz) - float(pz),
        indexing="ij",
    )
    d = np.sort(
        np.stack([np.abs(ii - (b[0] - o[0]) / cell), np.abs(jj - (b[1] - o[1]) / cell),
                  np.abs(kk - (b[2] - o[2]) / cell)]),
        axis=0,
    )
    octile = _SQRT3 * d[0] + _SQRT2 * (d[1] - d[0]) + (d[2] - d[1])
    h: list[float] = (greed * cell * np.maximum(octile - slack, 0.0)).ravel().tolist()
    del ii, jj, kk, d, octile

    offsets: list[tuple[int, float, float]] = []
    krange = (-1, 0, 1) if nz > 1 else (0,)
    for di, dj, dk in itertools.product((-1, 0, 1), (-1, 0, 1), krange):
        if di == dj == dk == 0:
            continue
        length = cell * math.sqrt(di * di + dj * dj + dk * dk)
        offsets.append(((di * sy + dj) * sz + dk, length, 0.5 * length))

    inv_pref = 1.0 / preferred
    n = len(clear)
    g = [math.inf] * n
    parent = [-1] * n
    # Expanded cells, kept only for an inflated heuristic (see ``greed``).
    closed = bytearray(n) if greed > 1.0 else None
    heap: list[tuple[float, float, int]] = []
    for flat, cost in sources.items():
        g[flat] = cost
        heapq.heappush(heap, (cost + h[flat], -cost, flat))
    best_total = math.inf
    best = -1
    expansions = 0
    push = heapq.heappush
    pop = heapq.heappop
    free_xyz = index.segment_is_free_xyz
    while heap:
        f, neg, u = pop(heap)  # ties go to the deeper node
        gu = -neg
        if f >= best_total:
            break
        if gu > g[u]:
            continue  # stale entry
        if closed is not None:
            if closed[u]:
                continue
            closed[u] = 1
        expansions += 1
        if expansions > max_expansions:
            return RouteSearch(None, HINT_BUDGET, expansions)
        if u in sinks and gu + sinks[u] < best_total:
            best_total = gu + sinks[u]
            best = u
        cu = clear[u]
        pu: Vec3 | None = None
        for delta, length, half in offsets:
            v = u + delta
            cv = clear[v]
            if cv < margin:
                continue
            c = cu if cu < cv else cv
            excess = 1.0 - c * inv_pref
            ng = gu + (length + length * weight * excess if excess > 0.0 else length)
            if ng >= g[v] or (closed is not None and closed[v]):
                continue
            if c - half < margin:
                if pu is None:
                    pu = centre(u)
                if not free_xyz(*pu, *centre(v), margin):
                    continue
            g[v] = ng
            parent[v] = u
            push(heap, (ng + h[v], -ng, v))
    if best < 0:
        return RouteSearch(None, NO_ROUTE, expansions)
    chain = [best]
    while parent[chain[-1]] >= 0:
        chain.append(parent[chain[-1]])
    chain.reverse()
    pts = [a, *(centre(flat) for flat in chain), b]
    return RouteSearch(np.array(pts), "", expansions)


# ----------------------------------------------------------------------------------------
# The route as moving sub-goals
# ----------------------------------------------------------------------------------------


class Route:
    """A polyline followed through a carrot ``lookahead`` metres beyond the UAV.

    Args:
        points: The polyline [m], shape (N, 3), N >= 2; it ends at the goal.
        window: Segments searched ahead of the last projection (>= 1).

    """

    def __init__(self, points: np.ndarray, window: int = 8) -> None:
        pts = np.asarray(points, dtype=float)
        self.points = pts
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        self.arc = np.concatenate([[0.0], np.cumsum(seg)])
        self.length = float(self.arc[-1])
        self.window = window
        # Per segment: start (3), direction (3), squared length, arc length at its start.
        self._segs: list[tuple[float, float, float, float, float, float, float, float]] = []
        for a, b, s0 in zip(pts[:-1], pts[1:], self.arc[:-1], strict=True):
            d = b - a
            self._segs.append((float(a[0]), float(a[1]), float(a[2]), float(d[0]),
                               float(d[1]), float(d[2]), float(d @ d), float(s0)))
        self._k = 0  # segment of the last projection (progress only moves ahead)
        self.progress = 0.0

    def project(self, position: Sequence[float]) -> tuple[float, float]:
        """Advance the UAV's projection; return ``(arc length [m], distance [m])``.

        Only the ``window`` segments from the last projection on are searched, so the
        projection does not jump back where the route doubles back on itself.
        """
        px, py, pz = (float(v) for v in position)
        best_d2 = math.inf
        best_s = self.progress
        best_k = self._k
        for k in range(self._k, min(len(self._segs), self._k + self.window)):
            ax, ay, az, dx, dy, dz, l2, s0 = self._segs[k]
            u = 0.0
            if l2 > 0.0:
                u = ((px - ax) * dx + (py - ay) * dy + (pz - az) * dz) / l2
                u = 0.0 if u < 0.0 else (1.0 if u > 1.0 else u)
            ex = px - ax - u * dx
            ey = py - ay - u * dy
            ez = pz - az - u * dz
            d2 = ex * ex + ey * ey + ez * ez
            if d2 < best_d2:
                best_d2 = d2
                best_s = s0 + u * math.sqrt(l2)
                best_k = k
        if best_s >= self.progress:
            self.progress = best_s
            self._k = best_k
        return self.progress, math.sqrt(best_d2)

    def point_at(self, s: float) -> Vec3:
        """Point at arc length ``s`` [m] (clamped to the route)."""
        s = min(max(s, 0.0), self.length)
        k = self._k
        segs = self._segs
        while k + 1 < len(segs) and segs[k + 1][7] <= s:
            k += 1
        while k > 0 and segs[k][7] > s:
            k -= 1
        ax, ay, az, dx, dy, dz, l2, s0 = segs[k]
        u = 0.0 if l2 == 0.0 else min(1.0, (s - s0) / math.sqrt(l2))
        return ax + u * dx, ay + u * dy, az + u * dz
