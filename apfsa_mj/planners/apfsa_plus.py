"""APF-SA+: the paper's APF-SA with an escape that also leaves *wide* traps (beyond the paper).

The fields are the paper's modified fields (eqs. 12-16) and the stepping is that of the
shared :class:`~apfsa_mj.planners.potential.PotentialFieldStepper`; only what happens
when the UAV is trapped changes. Trap detection is the shared one (``|F_s| <
force_threshold |F_att|``, no progress over the window, a reversal, or a blocked step).
Each trap climbs an escape ladder (:mod:`apfsa_mj.planners.escape_plus`):

1. **Annealing with memory.** The trap point joins a tabu list of visited minima. In a new
   basin the paper's simulated annealing runs (Metropolis rule, eq. 17; cooling, eq. 18),
   reheated to ``T0``, with a virtual repulsive hill ``A exp(-|X - m|^2 / (2 sigma^2))``
   added to the energy at every visited minimum ``m``; for the ``k``-th trap in the same
   basin the candidate ball has radius ``min(r_0 g^k, r_max)``. This leaves small minima
   exactly as the paper does (and as cheaply).
2. **Global hint.** After ``local_escapes`` annealing escapes in one basin (the UAV fell
   back into it), the escape asks the scene grid (eq. 2) for a route to the goal: A* on
   a coarse grid of exact cell-centre clearances, first in the horizontal slice at the
   UAV's altitude, then at the goal's, then in 3D (:func:`escape_plus.grid_route`),
   each on the ``hint_cell`` grid and then on the finer ``hint_fine_cell`` one. The
   search runs from the goal, so a goal sealed off is told after exploring its own
   pocket. A search that runs out of ``hint_expansions`` runs once more as weighted A*
   (heuristic times ``hint_greed``): over terrain the best route climbs a ridge the
   octile heuristic does not see, and the optimal search floods the valley before it.
   No route ends the plan with :data:`escape_plus.NO_ROUTE` (honest failure)
   after at most five grid searches (two slices and 3D, each maybe run again; ten for
   the first route of a plan, below). Online, the route starts at the UAV (the shortest
   way on from where it is). In :meth:`ApfsaPlusPlanner.plan` the first route is the
   grid's best route from the *start* (its homotopy class is the one the shortened path
   keeps), joined from the trap point at the route vertex ``p`` minimising
   ``|X_u - p|`` plus the route length beyond ``p`` among those ``X_u`` sees.
3. **Moving sub-goals.** While a route is held the potential field attracts the UAV to
   a carrot ``lookahead`` metres along the route beyond its projection on it (eqs.
   12-16 with the carrot as ``X_g``, the repulsion unchanged), so the UAV still flies
   the field, around obstacles, at the speed the field gives. The route is dropped
   (the goal is the attractor again) once its end is within ``lookahead`` and the goal
   is in sight. When the field is trapped
   or blocked on the way, the escape target is the farthest point up to ``lookahead``
   along the route that the UAV can reach in a straight, exactly checked segment; if
   none, the route is planned again from there (at most ``max_hints`` routes).

Every move (field step or escape) is a segment checked against the exact geometry,
moving spheres included (the shared stepper's ``_segment_ok`` or the escape world's
``segment_free``). Online guidance uses :meth:`ApfsaPlusPlanner.stepper` exactly as
for APF-SA.

:meth:`ApfsaPlusPlanner.plan` loops over the stepper as APF-SA does and then, with
``smooth``, shortens the flown track (:func:`smooth_path`): greedy shortcuts (each kept
waypoint joins the farthest later one it sees, probing from the end of the track back,
since a track doubles back after an escape), pulls of each vertex towards the chord of
its neighbours, and rounds of corner cutting, every new segment tested exactly with
clearance ``smooth_margin``; the result is re-timed with the field's speed law and
verified with :func:`~apfsa_mj.geometry.check_path` (moving spheres at the new times).
A shortened path arrives earlier than the flown track, so a moving sphere the field
dodged may be in its way: with moving spheres, a path that fails is shortened again
with every shortcut also tested in time (:class:`MoverClock`), then with those
shortcuts alone; if none passes, the flown track is returned.
``extra["flown_length_m"]`` keeps the flown length.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np

from apfsa_mj.config import require
from apfsa_mj.geometry import (
    ClearanceIndex,
    check_path,
    clearance_index,
    flight_box,
    path_length,
    path_mover_clearances,
)
from apfsa_mj.geometry.grid import ClearanceGrid, GridLayout, clearance_grid
from apfsa_mj.outcomes import BLOCKED, STEP_BUDGET, STUCK
from apfsa_mj.planners.apfsa import ApfsaParams, ApfsaPlanner
from apfsa_mj.planners.base import PlanResult, path_energy, timed_verdict
from apfsa_mj.planners.escape_plus import (
    HINT_BUDGET,
    NO_ROUTE,
    AdaptiveAnnealingEscape,
    Route,
    RouteSearch,
    grid_route,
)
from apfsa_mj.planners.fields import Evaluation, PotentialField
from apfsa_mj.planners.potential import PotentialFieldStepper, _Raw
from apfsa_mj.planners.shortening import (
    TimedSegmentTest,
    chord_point,
    cut_corners,
    drop_redundant,
    move_towards,
    shortcut,
)
from apfsa_mj.scene import Scene, Vec3

__all__ = [
    "ApfsaPlusParams",
    "ApfsaPlusPlanner",
    "ApfsaPlusStepper",
    "MoverClock",
    "smooth_path",
]

HINTS_EXHAUSTED = "gave up: route budget (max_hints) exhausted"


@dataclass(frozen=True)
class ApfsaPlusParams(ApfsaParams):
    """Parameters of APF-SA+: those of :class:`ApfsaParams` plus the escape ladder's.

    Attributes:
        sa_growth: Growth ``g`` of the SA radius per repeated trap in a basin (>= 1).
        sa_radius_max: Largest SA radius ``r_max`` [m] (>= ``sa_radius``).
        sa_levels: Most temperature levels per annealing escape (>= 1).
        basin_radius: A trap closer than this [m] to an earlier one is in the same basin.
        local_escapes: Annealing escapes per basin before the global hint (>= 0).
        tabu_height: Height ``A`` [pu] of the virtual hill at each visited minimum (>= 0).
        tabu_width: Width ``sigma`` [m] of that hill (> 0).
        hint_cell: Cell edge [m] of the hint grid (> 0).
        hint_fine_cell: Cell edge [m] of a second, finer search when the coarse grid has
            no route (e.g. a gap narrower than its cells); 0 disables it.
        hint_margin: Clearance [m] of free hint cells and of every hint edge (>= 0).
        hint_clearance: Clearance [m] from which a hint edge costs only its length (> 0).
        hint_weight: Extra cost factor of a hint edge with no clearance (>= 0).
        hint_expansions: A* expansions per grid search (>= 1).
        hint_greed: Factor ``w`` on the heuristic of a search run again when one runs
            out of ``hint_expansions`` (weighted A*: a route at most ``w`` times as
            costly as the grid's best, >= 1; 1: no second search). Over terrain the best
            route climbs a ridge the heuristic does not see, and an optimal search floods
            the whole valley below it (on ``mountain:4``, more than 200,000 cells of
            the 3D grid); the inflated heuristic climbs it in a few hundred.
        hint_3d: Search the whole 3D box when the slices have no route.
        lookahead: Distance [m] of the carrot ahead of the UAV along the route (> ds).
        join_candidates: Route vertices tried when joining the first route of a plan
            (the whole path's, from the start) from the trap point (>= 1).
        route_deviation: Farther than this [m] from its route the UAV plans a new one.
        max_hints: Most routes planned in one flight (>= 1).
        smooth: Shorten the flown track in :meth:`ApfsaPlusPlanner.plan`.
        smooth_margin: Clearance [m] every shortened segment keeps (>= 0).
        smooth_sweeps: Sweeps pulling vertices towards their neighbours' chord (>= 0).
        smooth_bisections: Bisection steps of one pull (>= 1).
        smooth_probes: Later waypoints probed, from the end back, for each kept one
            before the greedy shortcut gallops on (>= 1).
        smooth_rounds: Rounds of corner cutting (each vertex replaced by two points on
            its segments), each followed by pull sweeps (>= 0).

    ``MAX_HINT_NODES`` is a limit, not a setting: a hint grid (a slice at the finer
    cell, or the 3D box at ``hint_cell``) of more nodes is refused by
    :meth:`check_scene` before anything is allocated.
    """

    MAX_HINT_NODES: ClassVar[int] = 50_000_000

    sa_growth: float = 1.6
    sa_radius_max: float = 20.0
    sa_levels: int = 10
    basin_radius: float = 10.0
    local_escapes: int = 1
    tabu_height: float = 20.0
    tabu_width: float = 3.0
    hint_cell: float = 2.0
    hint_fine_cell: float = 1.0
    hint_margin: float = 0.1
    hint_clearance: float = 2.0
    hint_weight: float = 0.5
    hint_expansions: int = 200_000
    hint_greed: float = 2.0
    hint_3d: bool = True
    lookahead: float = 6.0
    join_candidates: int = 400
    route_deviation: float = 8.0
    max_hints: int = 20
    smooth: bool = True
    smooth_margin: float = 0.05
    smooth_sweeps: int = 3
    smooth_bisections: int = 8
    smooth_probes: int = 32
    smooth_rounds: int = 2

    def __post_init__(self) -> None:
        """Check every value's range (APF-SA's first)."""
        super().__post_init__()
        require(self.sa_growth >= 1.0, f"sa_growth = {self.sa_growth} must be >= 1")
        require(
            self.sa_radius_max >= self.sa_radius,
            f"sa_radius_max = {self.sa_radius_max} must be >= sa_radius = {self.sa_radius}",
        )
        require(self.sa_levels >= 1, f"sa_levels = {self.sa_levels} must be >= 1")
        require(self.basin_radius > 0.0, f"basin_radius = {self.basin_radius} must be > 0")
        require(self.local_escapes >= 0, f"local_escapes = {self.local_escapes} must be >= 0")
        require(self.tabu_height >= 0.0, f"tabu_height = {self.tabu_height} must be >= 0")
        require(self.tabu_width > 0.0, f"tabu_width = {self.tabu_width} must be > 0")
        require(self.hint_cell > 0.0, f"hint_cell = {self.hint_cell} must be > 0")
        require(self.hint_fine_cell >= 0.0, f"hint_fine_cell = {self.hint_fine_cell} must be >= 0")
        require(self.hint_margin >= 0.0, f"hint_margin = {self.hint_margin} must be >= 0")
        require(self.hint_clearance > 0.0, f"hint_clearance = {self.hint_clearance} must be > 0")
        require(self.hint_weight >= 0.0, f"hint_weight = {self.hint_weight} must be >= 0")
        require(self.hint_expansions >= 1, f"hint_expansions = {self.hint_expansions} must be >= 1")
        require(self.hint_greed >= 1.0, f"hint_greed = {self.hint_greed} must be >= 1")
        require(
            self.lookahead > self.ds, f"lookahead = {self.lookahead} must be > ds = {self.ds}"
        )
        require(self.join_candidates >= 1, f"join_candidates = {self.join_candidates} must be >= 1")
        require(self.route_deviation > 0.0, f"route_deviation = {self.route_deviation} must be > 0")
        require(self.max_hints >= 1, f"max_hints = {self.max_hints} must be >= 1")
        require(self.smooth_margin >= 0.0, f"smooth_margin = {self.smooth_margin} must be >= 0")
        require(self.smooth_sweeps >= 0, f"smooth_sweeps = {self.smooth_sweeps} must be >= 0")
        require(self.smooth_rounds >= 0, f"smooth_rounds = {self.smooth_rounds} must be >= 0")
        require(self.smooth_probes >= 1, f"smooth_probes = {self.smooth_probes} must be >= 1")
        require(
            self.smooth_bisections >= 1,
            f"smooth_bisections = {self.smooth_bisections} must be >= 1",
        )

    def check_scene(self, scene: Scene) -> None:
        """Refuse hint grids of more than ``MAX_HINT_NODES`` nodes over ``scene``.

        Raises:
            ConfigError: Naming the cell, the number of nodes and the limit.
        """
        lower, upper = flight_box(scene)
        sides = upper - lower
        fine = self.hint_fine_cell if 0.0 < self.hint_fine_cell < self.hint_cell else 0.0
        grids = [("hint_cell", self.hint_cell, 2)]
        if fine:
            grids.append(("hint_fine_cell", fine, 2))
        if self.hint_3d:
            grids.append(("hint_cell", self.hint_cell, 3))
        for name, cell, dims in grids:
            nodes = float(np.prod(np.floor(sides[:dims] / cell + 1e-9) + 1.0))
            require(
                nodes <= self.MAX_HINT_NODES,
                f"{name} = {cell} m gives a {dims}D hint grid of {nodes:.3g} nodes over the "
                f"{' x '.join(f'{v:g}' for v in sides)} m flight box; at most "
                f"{self.MAX_HINT_NODES:.0e}: use a coarser cell",
            )


def _scale(v: Vec3, k: float) -> Vec3:
    return (v[0] * k, v[1] * k, v[2] * k)


def _add(a: Vec3, b: Vec3) -> Vec3:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def _norm(a: Vec3) -> float:
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


class ApfsaPlusStepper(PotentialFieldStepper):
    """The shared stepper with the APF-SA+ escape ladder (see the module docstring).

    Args:
        scene: The scene.
        params: APF-SA+ parameters.
        field: The paper's modified field.
        escape: The annealing escape with memory.
        rng: Random generator (used by the annealing only).
        origin: Where the path began [m], for offline planning: the first route is then
            the grid's best route from ``origin`` (the homotopy class of the whole path,
            which the shortening in :meth:`ApfsaPlusPlanner.plan` keeps), joined from
            the UAV. None (online guidance): routes start at the UAV (the shortest way
            on from where it is).

    """

    params: ApfsaPlusParams
    escape_strategy: AdaptiveAnnealingEscape

    def __init__(
        self,
        scene: Scene,
        params: ApfsaPlusParams,
        field: PotentialField,
        escape: AdaptiveAnnealingEscape,
        rng: np.random.Generator,
        origin: Vec3 | None = None,
    ) -> None:
        super().__init__(scene, params, field, escape, rng)
        self.origin = origin
        self.index: ClearanceIndex = clearance_index(scene)
        self.route: Route | None = None
        self.hints = 0
        self.hint_expansions = 0
        self.hint_searches = 0
        self.failure: str | None = None
        self._grids: dict[tuple[float, float | None], ClearanceGrid] = {}

    def _plain_ready(self) -> bool:
        """Plain steps need no held escape target, no route to follow and no failure."""
        return self._pending is None and self.route is None and self.failure is None

    # --- sub-goal field -----------------------------------------------------------------

    def _towards(self, ev: Evaluation, here: Vec3, carrot: Vec3) -> tuple[Vec3, Vec3, float]:
        """``(F_att, F_rep)`` of the field with ``carrot`` as the attractor, and its ``rho``.

        The repulsion's obstacle sums do not depend on the attractor, so they are read
        back from the goal's evaluation: ``F_rep1 = -c1(rho_g) S_g`` and
        ``U_rep = k_u(rho_g) S_u`` with ``(k_u, c1, _) = repulsion_factors(1, rho_g)``.
        """
        field = self.field
        vx, vy, vz = carrot[0] - here[0], carrot[1] - here[1], carrot[2] - here[2]
        rho_c = math.sqrt(vx * vx + vy * vy + vz * vz)
        unit = (vx / rho_c, vy / rho_c, vz / rho_c) if rho_c > 0.0 else (0.0, 0.0, 0.0)
        k_u, c1, _ = field.repulsion_factors(1.0, ev.rho_g)
        s_u = ev.u_rep / k_u if k_u > 0.0 else 0.0
        s_g = _scale(ev.f_rep1, -1.0 / c1) if c1 > 0.0 else (0.0, 0.0, 0.0)
        _, du = field.attraction(rho_c)
        _, c1c, c2c = field.repulsion_factors(s_u, rho_c)
        f_att = _scale(unit, du)
        f_rep = _add(_scale(s_g, -c1c), _scale(unit, c2c))
        return f_att, f_rep, rho_c

    # --- global hint --------------------------------------------------------------------

    def _grid(self, cell: float, z: float | None) -> ClearanceGrid:
        key = (cell, None if z is None else round(z / cell) * cell)
        grid = self._grids.get(key)
        if grid is None:
            cap = max(self.params.hint_clearance, self.params.hint_margin) + cell
            layout = GridLayout.nodes(*flight_box(self.scene), cell, key[1])
            grid = clearance_grid(self.scene, layout, cap)
            self._grids[key] = grid
        return grid

    def _plan_route(self, here: Vec3) -> Route | None:
        """Search the hint grids for a route from ``here`` to the goal (module doc).

        The search runs from the goal towards the UAV, so that a goal sealed off is
        found after exploring its own pocket only. Sets :attr:`failure` when none.
        """
        p = self.params
        self.hints += 1
        if self.hints > p.max_hints:
            self.failure = HINTS_EXHAUSTED
            return None
        goal = np.array(self._goal)
        start = np.array(here)
        cells = [p.hint_cell] + ([p.hint_fine_cell] if 0.0 < p.hint_fine_cell < p.hint_cell
                                 else [])
        layers: list[float | None] = [here[2]]
        if abs(self._goal[2] - here[2]) >= 0.5 * p.hint_cell:
            layers.append(self._goal[2])
        if p.hint_3d:
            layers.append(None)
        reason = NO_ROUTE
        for z in layers:
            for cell in cells:
                if z is None and cell != p.hint_cell:
                    continue  # the 3D search runs on the coarse grid only
                grid = self._grid(cell, z)
                if self.origin is not None and self.hints == 1:
                    whole = self._search(grid, goal, np.array(self.origin))
                    if whole.points is None:
                        if whole.reason == HINT_BUDGET:
                            reason = HINT_BUDGET
                        continue  # the UAV came from the origin: no route from it either
                    joined = self._join(whole.points[::-1], here)
                    if joined is not None:
                        return joined
                search = self._search(grid, goal, start)
                if search.points is not None:
                    return Route(search.points[::-1])
                if search.reason == HINT_BUDGET:
                    reason = HINT_BUDGET
        self.failure = reason
        return None

    def _search(self, grid: ClearanceGrid, start: np.ndarray, goal: np.ndarray) -> RouteSearch:
        """A* on ``grid`` (:func:`grid_route`), run again greedier if it runs out of budget.

        A search that spends ``hint_expansions`` is run once more with the heuristic
        inflated by ``hint_greed`` (when above 1), on the same budget; a search that ends
        otherwise (a route, or none on the grid) is final. Counts both searches.
        """
        p = self.params

        def run(greed: float) -> RouteSearch:
            self.hint_searches += 1
            found = grid_route(
                self.scene, self.index, grid, start, goal, p.hint_margin, p.hint_clearance,
                p.hint_weight, p.hint_expansions, greed,
            )
            self.hint_expansions += found.expansions
            return found

        search = run(1.0)
        if search.reason == HINT_BUDGET and p.hint_greed > 1.0:
            search = run(p.hint_greed)
        return search

    def _join(self, points: np.ndarray, here: Vec3) -> Route | None:
        """The UAV's way onto a route from the origin: ``[here, p_i, ..., goal]``.

        ``p_i`` is the route vertex minimising ``|here - p_i|`` plus the route length
        from ``p_i`` on, among the ``join_candidates`` cheapest ones that ``here`` sees
        in a straight segment with clearance ``hint_margin``; None when it sees none.
        """
        p = self.params
        seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
        remaining = np.concatenate([np.cumsum(seg[::-1])[::-1], [0.0]])
        cost = np.linalg.norm(points - np.array(here), axis=1) + remaining
        for i in np.argsort(cost, kind="stable")[: p.join_candidates]:
            q = points[i]
            if self.index.segment_is_free_xyz(*here, float(q[0]), float(q[1]), float(q[2]),
                                              p.hint_margin):
                return Route(np.vstack([np.array(here), points[i:]]))
        return None

    def _along_route(
        self, route: Route, here: Vec3, ev: Evaluation, t: float, speed: float
    ) -> Vec3 | None:
        """Farthest point up to ``lookahead`` along ``route`` reachable in a free segment."""
        s, _ = route.project(here)
        reach = self.params.lookahead
        while reach >= 0.5 * self.params.ds:
            target = route.point_at(s + reach)
            length = math.dist(here, target)
            if length > 0.0 and self._segment_ok(here, ev, target, t, t + length / speed):
                return target
            reach *= 0.5
        return None

    # --- one step -------------------------------------------------------------------------

    def _advance(self, here: Vec3, t: float) -> _Raw:
        """One step from ``here`` at time ``t`` (module docstring)."""
        params = self.params
        self._record(here)
        ev = self._evaluate(here[0], here[1], here[2], t)
        if self.failure is not None:
            return self._terminal(here, ev, self.failure)
        if self.steps >= params.max_steps:
            return self._terminal(here, ev, STEP_BUDGET)
        self.steps += 1
        f_rep = _add(ev.f_rep1, ev.f_rep2)
        f_res = _add(ev.f_att, f_rep)
        speed = self._speed(_norm(f_res))
        potential = ev.u_att + ev.u_rep
        clearance = min(ev.static_clearance, ev.mover_clearance)
        f_att_used = ev.f_att

        def done(target: Vec3, dt: float, status: str | None, escape: bool = False,
                 accepted: int = 0, rejected: int = 0) -> _Raw:
            return _Raw(target, dt, speed, f_att_used, f_rep, f_res, self.temperature, escape,
                        accepted, rejected, status, potential, clearance)

        # 1. Goal, or an escape target still being flown to.
        early = self._arrive_or_hold(here, ev, speed, t)
        if early is not None:
            return done(*early)

        # Sub-goal: the carrot along the route replaces the goal as the attractor.
        route = self.route
        if route is not None:
            s, deviation = route.project(here)
            if s + params.lookahead >= route.length and self.index.segment_is_free_xyz(
                *here, *self._goal
            ):
                self.route = route = None  # the field takes over: the goal is in sight
            elif deviation > params.route_deviation:
                route = self.route = self._plan_route(here)
                if route is None:
                    return done(here, 0.0, self.failure or STUCK)
                self._samples.clear()
                self._previous = None
            if route is not None:
                carrot = route.point_at(route.progress + params.lookahead)
                f_att_used, f_rep, rho_c = self._towards(ev, here, carrot)
                f_res = _add(f_att_used, f_rep)
                # The speed law sees the force the field would have at the goal's range.
                speed = self._speed(_norm(f_res) * (ev.rho_g / rho_c if rho_c > 0.0 else 1.0))
        force = _norm(f_res)

        # Trap detection and motion (as the shared stepper).
        trapped, blocked, target, dt = self._trap_or_step(here, ev, f_res, f_att_used, speed, t)

        # Escape ladder.
        escape = False
        accepted = rejected = 0
        if trapped or blocked:
            found: Vec3 | None = None
            if route is not None:
                found = self._along_route(route, here, ev, t, speed)
                if found is None:
                    route = self.route = None  # plan a new route from here, below
            if found is None and route is None:
                strategy = self.escape_strategy
                in_basin = strategy.note_trap(np.array(here))
                if in_basin < params.local_escapes:
                    outcome = strategy.escape(self._world, np.array(here), t, speed, self.rng)
                    self.sa_rejected += outcome.rejected
                    rejected = outcome.rejected
                    if outcome.target is not None:
                        found = (float(outcome.target[0]), float(outcome.target[1]),
                                 float(outcome.target[2]))
                        accepted = outcome.accepted
                if found is None:
                    new = self._plan_route(here)
                    if new is None:
                        return done(here, 0.0, self.failure or STUCK, False, 0, rejected)
                    self.route = new
                    found = self._along_route(new, here, ev, t, speed)
            if found is None:  # not even the start of a fresh route (a mover in the way?)
                return done(here, 0.0, BLOCKED, False, 0, rejected)
            target = found
            dt = math.dist(here, target) / speed
            escape = True

        # Energy budget (eq. 5).
        return self._commit(done, here, target, dt, f_res, force, escape, accepted, rejected)


# ----------------------------------------------------------------------------------------
# Shortening the flown track
# ----------------------------------------------------------------------------------------


def _pull(
    pts: list[np.ndarray], index: ClearanceIndex, margin: float, bisections: int
) -> float:
    """Pull each interior vertex towards its neighbours' chord; return the length gained.

    Vertex ``v`` between ``a`` and ``b`` moves towards ``c``, the closest point of the
    chord ``a b``, as far as both new segments stay free
    (:func:`~apfsa_mj.planners.shortening.move_towards`); ``|a - x| + |x - b|`` is
    convex along the move, so it never grows. Vertices whose neighbours see each other
    are then dropped.
    """
    gained = 0.0
    for k in range(1, len(pts) - 1):
        a, v, b = pts[k - 1], pts[k], pts[k + 1]
        before = float(np.linalg.norm(v - a) + np.linalg.norm(b - v))
        best = move_towards(index, a, b, v, chord_point(a, v, b), margin, bisections)
        pts[k] = best
        gained += before - float(np.linalg.norm(best - a) + np.linalg.norm(b - best))
    drop_redundant(pts, index, margin)
    return gained


def smooth_path(
    scene: Scene,
    waypoints: np.ndarray,
    margin: float,
    sweeps: int,
    bisections: int,
    probes: int = 32,
    rounds: int = 2,
    timed: TimedSegmentTest | None = None,
) -> np.ndarray:
    """Shorten a collision-free polyline against the static obstacles (module docstring).

    Args:
        scene: The scene.
        waypoints: The flown track [m], shape (N, 3); its own segments must be free.
        margin: Clearance [m] every new segment keeps.
        sweeps: Most pull sweeps (stopping early when one gains less than 1 mm).
        bisections: Bisection steps of one pull.
        probes: Later waypoints probed from each kept one before galloping (>= 1).
        rounds: Rounds of corner cutting, each followed by pull sweeps (>= 0); a round
            that gains less than 1 mm ends them.
        timed: A test in time the shortcuts must also pass (the moving spheres, see
            :class:`MoverClock`); the pulls and corner cuts after them test the static
            obstacles only, so the caller verifies the result in time.

    Returns:
        The shortened polyline, same first and last point, shape (M, 3), M <= N.

    """
    index = clearance_index(scene)
    w = np.asarray(waypoints, dtype=float)
    if len(w) < 3:
        return w.copy()
    pts = shortcut(w, index, margin, probes, timed)
    for round_no in range(rounds + 1):
        before = path_length(np.array(pts))
        if round_no > 0:
            cut_corners(pts, index, margin, bisections)
        for _ in range(sweeps):
            if _pull(pts, index, margin, bisections) < 1e-3:
                break
        if round_no > 0 and before - path_length(np.array(pts)) < 1e-3:
            break
    return np.array(pts)


class ApfsaPlusPlanner(ApfsaPlanner):
    """APF-SA+: APF-SA whose escape also leaves wide traps (module docstring).

    Args:
        scene: The scene.
        params: Its parameters (defaults when omitted).

    """

    name: ClassVar[str] = "apfsa-plus"
    params: ApfsaPlusParams

    def __init__(self, scene: Scene, params: ApfsaPlusParams | None = None) -> None:
        super().__init__(scene, params if params is not None else ApfsaPlusParams())
        self._last_stepper: ApfsaPlusStepper | None = None
        self._planning = False

    def make_escape(self) -> AdaptiveAnnealingEscape:
        """Return a fresh annealing escape with an empty tabu list."""
        p = self.params
        return AdaptiveAnnealingEscape(
            t0=p.t0, t_min=p.t_min, alpha=p.alpha, radius=p.sa_radius, growth=p.sa_growth,
            radius_max=p.sa_radius_max, candidates=p.sa_candidates, levels=p.sa_levels,
            min_clearance=p.sa_clearance, basin_radius=p.basin_radius,
            tabu_height=p.tabu_height, tabu_width=p.tabu_width,
        )

    def stepper(self, seed: int = 0) -> ApfsaPlusStepper:
        """Return a fresh APF-SA+ stepper for online guidance, its RNG seeded by ``seed``.

        Inside :meth:`plan` the stepper plans its first route for the whole path from
        the scene's start (see :class:`ApfsaPlusStepper`'s ``origin``).
        """
        s = self.scene.start
        origin = (float(s[0]), float(s[1]), float(s[2])) if self._planning else None
        stepper = ApfsaPlusStepper(
            self.scene, self.params, self.make_field(), self.make_escape(),
            np.random.default_rng(seed), origin,
        )
        self._last_stepper = stepper
        return stepper

    def plan(self, seed: int = 0) -> PlanResult:
        """Step until a terminal status, then (with ``smooth``) shorten the flown track.

        The same scene, parameters and seed give the identical path. ``extra`` adds to
        APF-SA's: ``flown_length_m`` (the track before shortening), ``hints`` (routes
        planned), ``hint_searches`` and ``hint_expansions`` (grid A* runs and their
        expansions), ``traps`` (trap points in the tabu list) and, after a success,
        ``smoothed`` (whether the shortened path passed the exact check and is returned).
        """
        started = time.perf_counter()
        self._planning = True
        try:
            # The track, unchecked: a shortened path is checked itself, and the track only
            # when it is what is returned (checking both would check the route twice).
            # Diagnostics only for a track that is returned (built below when it is).
            result = self.track(seed, diagnostics=not self.params.smooth)
        finally:
            self._planning = False
        stepper = self._last_stepper
        if stepper is None:  # pragma: no cover - plan() builds it through stepper()
            raise RuntimeError("the planner's stepper was not built")
        extra = dict(result.extra)
        extra.update(
            flown_length_m=result.length_m,
            hints=stepper.hints,
            hint_searches=stepper.hint_searches,
            hint_expansions=stepper.hint_expansions,
            traps=len(stepper.escape_strategy.minima),
        )
        if not (self.params.smooth and result.success and len(result.waypoints) > 2):
            if result.diagnostics is None:
                result = replace(result, diagnostics=self.last_steps.diagnostics())
            result = timed_verdict(self.scene, result)  # the one rule (planners.base)
            return replace(result, extra=extra, planning_time_s=time.perf_counter() - started)
        short, times = self._shorten(result.waypoints)
        extra["smoothed"] = short is not None
        if short is None or times is None:  # keep the flown track, verified step by step
            result = replace(result, diagnostics=self.last_steps.diagnostics())
            result = timed_verdict(self.scene, result)
            return replace(result, extra=extra, planning_time_s=time.perf_counter() - started)
        return replace(
            result,
            waypoints=short,
            times=times,
            energy_j=path_energy(self.scene, short),
            diagnostics=None,
            extra=extra,
            planning_time_s=time.perf_counter() - started,
        )

    def _shorten(self, track: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None]:
        """The shortened track and its times, or ``(None, None)`` when none passes.

        Tried in order, each re-timed with :meth:`MoverClock.retime` and kept only if
        :func:`check_path` passes it with the moving spheres at the new times: the full
        shortening against the static obstacles; with moving spheres, the same with the
        shortcuts also tested in time (:class:`MoverClock`); then those shortcuts alone.
        """
        p = self.params
        clock = MoverClock(self.scene, self.params, self.make_field(), p.smooth_margin)
        candidates: list[tuple[MoverClock | None, int, int]] = [
            (None, p.smooth_rounds, p.smooth_sweeps)
        ]
        if self.scene.moving_spheres:
            candidates += [(clock, p.smooth_rounds, p.smooth_sweeps), (clock, 0, 0)]
        for timed, rounds, sweeps in candidates:
            if timed is not None:
                timed.reset()
            short = smooth_path(self.scene, track, p.smooth_margin, sweeps,
                                p.smooth_bisections, p.smooth_probes, rounds, timed)
            times = clock.retime(short)
            if check_path(self.scene, short, times).ok:
                return short, times
        return None, None


class MoverClock:
    """The moving spheres as a :class:`~apfsa_mj.planners.shortening.TimedSegmentTest`.

    A shortened path is flown with each segment at the field's speed at its start (eq.
    of the motion model, moving spheres at the current time), so the clock advances by
    ``|b - a| / v(a, t)`` per kept segment; a segment is free when its clearance to the
    moving spheres, flown linearly in that time (:func:`path_mover_clearances`), exceeds
    ``margin``.

    Args:
        scene: The scene.
        params: The planner's parameters (speed law).
        field: The planner's potential field.
        margin: Clearance [m] to the moving spheres beyond ``uav_radius``.

    """

    def __init__(
        self, scene: Scene, params: ApfsaParams, field: PotentialField, margin: float
    ) -> None:
        self.scene = scene
        self.margin = margin
        self.t = 0.0
        self._stepper = PotentialFieldStepper(scene, params, field, None,
                                              np.random.default_rng(0))

    def reset(self) -> None:
        """Set the clock back to the start (t = 0)."""
        self.t = 0.0

    def duration(self, a: np.ndarray, b: np.ndarray, t: float) -> float:
        """Time [s] to fly ``a -> b`` at the field's speed at ``a`` and time ``t``."""
        ev = self._stepper.evaluator.evaluate(float(a[0]), float(a[1]), float(a[2]), t)
        force = _norm(_add(ev.f_att, _add(ev.f_rep1, ev.f_rep2)))
        return float(np.linalg.norm(b - a)) / self._stepper._speed(force)

    def free(self, a: np.ndarray, b: np.ndarray) -> bool:
        """Whether ``a -> b`` flown from the clock's time keeps ``margin`` to every mover."""
        t_b = self.t + self.duration(a, b, self.t)
        clearance = path_mover_clearances(self.scene, np.array([a, b]), np.array([self.t, t_b]))
        return bool(clearance[0] > self.margin)

    def advance(self, a: np.ndarray, b: np.ndarray) -> None:
        """Move the clock on by the time ``a -> b`` takes."""
        self.t += self.duration(a, b, self.t)

    def retime(self, waypoints: np.ndarray) -> np.ndarray:
        """Waypoint times [s], from 0, with each segment flown as :meth:`duration` says."""
        times = [0.0]
        for a, b in itertools.pairwise(waypoints):
            times.append(times[-1] + self.duration(a, b, times[-1]))
        return np.array(times)
