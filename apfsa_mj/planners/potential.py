"""The stepping logic shared by every potential-field planner (classic APF, APF-SA, ...).

A :class:`PotentialFieldStepper` advances the UAV one fixed step ``ds`` along the
resultant force (eq. 1) from wherever the UAV is, which serves both offline planning
(:meth:`PotentialFieldPlanner.plan` is a loop over it) and online guidance in a closed
loop (call :meth:`PotentialFieldStepper.step` at 25-50 Hz with the measured position).

One step, from position ``X_u`` at time ``t``:

1. Goal: when ``rho_g <= goal_tolerance`` and the straight segment to the goal is free,
   the next waypoint is the goal and the status is ``REACHED``.
2. Forces: ``F_s = F_att + F_rep`` of the planner's field, moving spheres at ``t``.
3. Trap detection: the UAV counts as trapped when ``|F_s| < force_threshold |F_att|``
   (the forces cancel), when over the last ``window`` samples of its track its net
   displacement is below ``min_progress`` times the distance flown (no progress), when
   the next step would reverse the previous one by more than ``reversal_angle``
   (oscillation about a balance point), or when the next step would collide.
4. Escape: a trapped planner with an :class:`~apfsa_mj.planners.escape.EscapeStrategy`
   flies to the point it returns (up to its radius away); one without stops with
   ``STUCK`` (or ``BLOCKED`` when the next step would collide).
5. Motion: otherwise the next waypoint is ``X_u + ds F_s/|F_s|``, clamped into the
   flight box (:func:`~apfsa_mj.geometry.flight_box`: the bounds with the floor at
   ``uav_radius``); the speed is ``v_min + (v_max - v_min) |F_s| / (|F_s| + speed_force_half)``,
   rising with the force within ``scene.speed``; the waypoint's time is
   ``t + |step| / v``.
6. Budgets: a step that would bring the energy of the flown path, eq. (5), above
   ``scene.energy.w_max`` is refused with ``ENERGY_EXCEEDED``; after ``max_steps`` calls
   the status is ``STEP_BUDGET``.

Every accepted segment is collision-free against the exact geometry: it passes either a
rigorous Lipschitz bound (a clearance function with slope at most ``K`` along a segment
has minimum ``>= (c_a + c_b - K) / 2``; ``K`` is the segment length, plus the largest
relative displacement for a moving sphere) or, when the bound is inconclusive, the exact
checks of :mod:`apfsa_mj.geometry` that :func:`~apfsa_mj.geometry.check_path` uses.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import numpy as np

from apfsa_mj.config import require
from apfsa_mj.geometry import (
    clearance_index,
    flight_box,
    segment_is_free,
    segment_mover_clearance,
)
from apfsa_mj.outcomes import BLOCKED, ENERGY_EXCEEDED, REACHED, STEP_BUDGET, STUCK
from apfsa_mj.planners.base import (
    PlanResult,
    StepDiagnostics,
    StepOutput,
    path_energy,
    timed_verdict,
)
from apfsa_mj.planners.escape import EscapeStrategy
from apfsa_mj.planners.fields import (
    ClassicField,
    Evaluation,
    FieldEvaluator,
    ModifiedField,
    PotentialField,
)
from apfsa_mj.planners.plain_steps import (
    PARAMETERS,
    ROW,
    STATE,
    plain_step_kernel,
    read_only,
    read_state,
    set_center,
    write_state,
)
from apfsa_mj.scene import Scene, Vec3

# Numerical slack [m] of the collision checks (a rounding guard, not a tunable).
_BOUND_SLACK = 1e-9




@dataclass(frozen=True)
class PotentialFieldParams:
    """Parameters shared by potential-field planners. Units in brackets.

    Attributes:
        eta: Attractive gain ``eta`` [pu/m^2] (pu: potential units).
        beta: Repulsive gain ``beta`` [pu m^2 for the classic field].
        rho0: Influence distance ``rho0`` of an obstacle [m], measured from its surface
            inflated by ``uav_radius``; > ``ds``.
        ds: Fixed step size ``ds`` [m] (eq. 1).
        goal_tolerance: Distance to the goal [m] from which the goal is flown to directly.
        force_threshold: The UAV is trapped when ``|F_s| < force_threshold |F_att|``
            (dimensionless, in [0, 1)).
        window: Number of track samples of the progress window (>= 2).
        min_progress: The UAV is trapped when, over the window, its net displacement is
            below ``min_progress`` times the distance it flew (dimensionless, in (0, 1)).
        window_spacing: A track sample is taken when the UAV has moved at least this far
            [m] from the previous one (so online calls at 50 Hz do not fill the window).
        reversal_angle: The UAV is trapped (oscillating) when the direction of the next
            step turns by more than this [deg] from the previous step's, in (90, 180];
            180 disables the test.
        max_steps: Step budget: calls of ``step`` before ``STEP_BUDGET`` (in planning one
            per waypoint, 5 km of path at the default ``ds``; online guidance makes one
            call per tick: 400 s at 50 Hz, so a flight raises it to its time limit's
            ticks unless it is set, :func:`apfsa_mj.flight.loop.online_planner`).
        speed_force_half: Resultant force [pu/m] at which the speed is halfway between
            ``scene.speed.min`` and ``scene.speed.max``.
        skin: Skin distance [m] of the obstacle neighbour list.
        rho_floor: Clearances below this [m] are raised to it when computing forces (the
            repulsion is undefined inside an obstacle).
        clearance_horizon: A step reports the UAV's clearance exactly up to
            ``max(rho0, clearance_horizon) + ds`` [m] (and that value beyond), for online
            guidance to brake on.

    """

    eta: float = 1.0
    beta: float = 1.0
    rho0: float = 5.0
    ds: float = 0.25
    goal_tolerance: float = 0.5
    force_threshold: float = 0.05
    window: int = 10
    min_progress: float = 0.25
    window_spacing: float = 0.1
    reversal_angle: float = 165.0
    max_steps: int = 20000

    MAX_STEPS: ClassVar[int] = 10_000_000
    """A limit, not a setting: the largest ``max_steps`` (a run must end)."""
    speed_force_half: float = 10.0
    skin: float = 5.0
    rho_floor: float = 0.01
    clearance_horizon: float = 10.0

    def __post_init__(self) -> None:
        """Check every value's range."""
        require(self.eta > 0.0, f"eta = {self.eta} must be > 0")
        require(self.beta >= 0.0, f"beta = {self.beta} must be >= 0")
        require(self.ds > 0.0, f"ds = {self.ds} must be > 0")
        require(self.rho0 > self.ds, f"rho0 = {self.rho0} must be > ds = {self.ds}")
        require(self.goal_tolerance > 0.0, f"goal_tolerance = {self.goal_tolerance} must be > 0")
        require(
            0.0 <= self.force_threshold < 1.0,
            f"force_threshold = {self.force_threshold} must be in [0, 1)",
        )
        require(self.window >= 2, f"window = {self.window} must be >= 2")
        require(
            0.0 < self.min_progress < 1.0, f"min_progress = {self.min_progress} must be in (0, 1)"
        )
        require(self.window_spacing > 0.0, f"window_spacing = {self.window_spacing} must be > 0")
        require(
            90.0 < self.reversal_angle <= 180.0,
            f"reversal_angle = {self.reversal_angle} must be in (90, 180]",
        )
        require(
            1 <= self.max_steps <= self.MAX_STEPS,
            f"max_steps = {self.max_steps} must be in [1, {self.MAX_STEPS}] (a run must end)",
        )
        require(
            self.speed_force_half > 0.0, f"speed_force_half = {self.speed_force_half} must be > 0"
        )
        require(self.skin > 0.0, f"skin = {self.skin} must be > 0")
        require(
            0.0 < self.rho_floor < self.rho0, f"rho_floor = {self.rho_floor} must be in (0, rho0)"
        )
        require(
            self.clearance_horizon >= 0.0,
            f"clearance_horizon = {self.clearance_horizon} must be >= 0",
        )


class _Raw(NamedTuple):
    """A step in plain floats (the planner's inner loop avoids small arrays)."""

    waypoint: Vec3
    dt: float
    speed: float
    f_att: Vec3
    f_rep: Vec3
    f_res: Vec3
    temperature: float
    escape: bool
    accepted: int
    rejected: int
    status: str | None
    potential: float
    clearance: float


def _dist(a: Vec3, b: Vec3) -> float:
    dx = a[0] - b[0]
    dy = a[1] - b[1]
    dz = a[2] - b[2]
    return math.sqrt(dx * dx + dy * dy + dz * dz)


class _World:
    """Exact scene queries for escape strategies (see ``EscapeWorld``)."""

    def __init__(self, scene: Scene, evaluator: FieldEvaluator) -> None:
        self.scene = scene
        self.evaluator = evaluator
        self.lower, self.upper = flight_box(scene)

    def _inside(self, point: np.ndarray) -> bool:
        return bool(np.all(point >= self.lower) and np.all(point <= self.upper))

    def _eval(self, point: np.ndarray, t: float) -> Evaluation:
        return self.evaluator.evaluate(float(point[0]), float(point[1]), float(point[2]), t)

    def energy(self, point: np.ndarray, t: float) -> float:
        ev = self._eval(point, t)
        return ev.u_att + ev.u_rep

    def point_clearance(self, point: np.ndarray, t: float) -> float:
        if not self._inside(point):
            return -math.inf
        ev = self._eval(point, t)
        return min(ev.static_clearance, ev.mover_clearance)

    def segment_free(
        self, a: np.ndarray, b: np.ndarray, t_a: float, t_b: float, margin: float
    ) -> bool:
        if not (self._inside(a) and self._inside(b)):
            return False
        if not segment_is_free(self.scene, a, b, margin + _BOUND_SLACK):
            return False
        return segment_mover_clearance(self.scene, a, b, t_a, t_b) > margin


class PotentialFieldStepper:
    """One-step-at-a-time potential-field guidance from wherever the UAV is.

    It keeps its own state: the escape strategy (SA temperature), the random generator,
    the progress window, the energy of the track flown so far and the step count. Build
    one with :meth:`PotentialFieldPlanner.stepper`.

    Args:
        scene: The scene.
        params: Shared potential-field parameters.
        field: Classic or modified field.
        escape: Escape strategy, or None to stop when trapped.
        rng: Random generator (used by the escape strategy only).

    """

    def __init__(
        self,
        scene: Scene,
        params: PotentialFieldParams,
        field: PotentialField,
        escape: EscapeStrategy | None,
        rng: np.random.Generator,
    ) -> None:
        self.scene = scene
        self.params = params
        self.field = field
        self.escape_strategy = escape
        self.rng = rng
        self.evaluator = FieldEvaluator(
            scene, field, params.skin, params.ds, params.rho_floor, params.clearance_horizon
        )
        reach = max(params.ds, getattr(escape, "radius", params.ds))
        self._world = _World(
            scene, FieldEvaluator(scene, field, params.skin, reach, params.rho_floor)
        )
        lower, upper = flight_box(scene)
        self._lower: Vec3 = (float(lower[0]), float(lower[1]), float(lower[2]))
        self._index = clearance_index(scene)  # segment checks in plain floats
        self._upper: Vec3 = (float(upper[0]), float(upper[1]), float(upper[2]))
        self._goal: Vec3 = (float(scene.goal[0]), float(scene.goal[1]), float(scene.goal[2]))
        self._v_min = float(scene.speed.min)
        self._v_span = float(scene.speed.max - scene.speed.min)
        self._w_per_m = float(scene.energy.w_per_m)
        self._w_max = float(scene.energy.w_max)
        self._samples: deque[tuple[float, float, float, float]] = deque(maxlen=params.window)
        self._cache: tuple[float, float, float, float, Evaluation] | None = None
        self._last: Vec3 | None = None
        self._pending: Vec3 | None = None
        self._previous: Vec3 | None = None  # unit direction of the last regular step
        self._reversal_cos = math.cos(math.radians(params.reversal_angle))
        self.travelled = 0.0
        self.steps = 0
        self.escapes = 0
        self.sa_accepted = 0
        self.sa_rejected = 0
        self._plain = self._plain_setup()
        self._one_row = np.empty((1, len(ROW)))  # the row of one online plain step

    def _plain_setup(self) -> tuple[Any, ...] | None:
        """The compiled plain steps' kernel and arguments, or None (steps in Python).

        None without the kernel, for a field other than the two of the paper, or over a
        terrain whose index runs without its compiled queries.
        """
        kernel = plain_step_kernel()
        field = self.field
        terrain = self.evaluator.terrain
        if kernel is None or type(field) not in (ClassicField, ModifiedField):
            return None
        assert isinstance(field, (ClassicField, ModifiedField))  # for the type checker
        if terrain is not None and not terrain.compiled:
            return None
        params = self.params
        values = {
            "eta": field.eta, "beta": field.beta, "rho0": field.rho0,
            "modified": 0.0, "mu": 0.0, "eps": 0.0, "ds": 0.0,
            "rho_floor": self.evaluator.rho_floor, "uav_radius": self.evaluator.uav_radius,
            "floor_m": self.evaluator.floor_m, "exact_below": self.evaluator.exact_below,
            "skin": self.evaluator.skin,
            "goal_x": self._goal[0], "goal_y": self._goal[1], "goal_z": self._goal[2],
            "lo_x": self._lower[0], "lo_y": self._lower[1], "lo_z": self._lower[2],
            "hi_x": self._upper[0], "hi_y": self._upper[1], "hi_z": self._upper[2],
            "v_min": self._v_min, "v_span": self._v_span,
            "speed_force_half": params.speed_force_half,
            "force_threshold": params.force_threshold, "reversal_cos": self._reversal_cos,
            "window": params.window, "min_progress": params.min_progress,
            "window_spacing": params.window_spacing, "max_steps": params.max_steps,
            "w_per_m": self._w_per_m, "w_max": self._w_max,
            "goal_tolerance": params.goal_tolerance, "bound_slack": _BOUND_SLACK,
            "step": params.ds,
            "terrain": 0.0, "terrain_x0": 0.0, "terrain_y0": 0.0, "terrain_cell": 0.0,
            "scan_cells": 0.0,
            "center_x": 0.0, "center_y": 0.0, "center_z": 0.0,
        }
        if isinstance(field, ModifiedField):
            values.update(modified=1.0, mu=field.mu, eps=field.eps, ds=field.ds)
        heights = cell_max = np.zeros((2, 2))
        if terrain is not None:
            heights, cell_max = terrain.heights_array, terrain.cell_max
            x0, y0, cell = terrain.grid_origin_cell
            values.update(terrain=1.0, terrain_x0=x0, terrain_y0=y0, terrain_cell=cell,
                          scan_cells=terrain.SCAN_CELLS)
        vector = np.array([float(values[name]) for name in PARAMETERS])  # every slot
        heights, cell_max = read_only(heights), read_only(cell_max)  # one kernel signature
        state = np.zeros(len(STATE))
        samples = np.zeros((params.window, 4))
        return kernel[0], vector, state, samples, heights, cell_max

    def _plain_ready(self) -> bool:
        """Whether the next step may be plain as far as the stepper's own state goes."""
        return self._pending is None

    def plain_run(self, here: Vec3, t: float, rows: np.ndarray) -> int:
        """Take the plain steps from ``here`` at ``t`` compiled, into ``rows``; their number.

        The steps and the stepper's state afterwards are those of as many
        :meth:`_advance` calls (:mod:`apfsa_mj.planners.plain_steps`); 0 when the next
        step is not plain (or nothing is compiled): call :meth:`_advance` for it. Row
        columns: :data:`~apfsa_mj.planners.plain_steps.ROW`.
        """
        plain = self._plain
        ev = self.evaluator
        center = ev.center
        if plain is None or center is None or ev.mover_ids or not self._plain_ready():
            return 0
        kernel, p, state, samples, heights, cell_max = plain
        set_center(p, center)
        window = self._samples
        write_state(state, samples, here, t, self.travelled, self._last, self._previous,
                    self.steps, window)
        n = int(kernel(state, samples, p, ev.cylinder_array, ev.sphere_array, heights,
                       cell_max, rows))
        if n == 0:
            return 0
        self.travelled, self._last, self._previous, self.steps, rows_left = read_state(
            state, samples
        )
        window.clear()
        window.extend(rows_left)
        self._cache = None
        return n

    # --- public API --------------------------------------------------------------------

    @property
    def temperature(self) -> float:
        """Current SA temperature [pu] (0 without an escape strategy)."""
        return float(self.escape_strategy.temperature) if self.escape_strategy else 0.0

    @property
    def energy_used(self) -> float:
        """Energy of the track flown so far by eq. (5) [J]."""
        return self.travelled * self._w_per_m

    def step(self, position: np.ndarray, t: float) -> StepOutput:
        """Advance one step from the UAV's actual ``position`` [m] at time ``t`` [s].

        Returns:
            A :class:`StepOutput`; fly to its ``waypoint`` at its ``speed``. When an escape
            target was returned, later calls keep returning it until the UAV is within
            ``ds`` of it.

        """
        p = np.asarray(position, dtype=float)
        here = (float(p[0]), float(p[1]), float(p[2]))
        row = self._one_row
        if self.plain_run(here, float(t), row) == 1:  # a plain step, compiled
            r = row[0].tolist()
            raw = _Raw((r[0], r[1], r[2]), r[3], r[4], (r[5], r[6], r[7]), (r[8], r[9], r[10]),
                       (r[11], r[12], r[13]), self.temperature, False, 0, 0, None, r[14], r[15])
        else:
            raw = self._advance(here, float(t))
        w = np.array(raw.waypoint)
        offset = w - p
        norm = float(np.linalg.norm(offset))
        return StepOutput(
            waypoint=w,
            direction=offset / norm if norm > 0.0 else np.zeros(3),
            speed=raw.speed,
            attractive=np.array(raw.f_att),
            repulsive=np.array(raw.f_rep),
            resultant=np.array(raw.f_res),
            temperature=raw.temperature,
            escape=raw.escape,
            sa_accepted=raw.accepted,
            sa_rejected=raw.rejected,
            status=raw.status,
            potential=raw.potential,
            clearance=raw.clearance,
        )

    # --- internals ---------------------------------------------------------------------

    def _evaluate(self, x: float, y: float, z: float, t: float) -> Evaluation:
        c = self._cache
        if c is not None and c[0] == x and c[1] == y and c[2] == z and c[3] == t:
            return c[4]
        ev = self.evaluator.evaluate(x, y, z, t)
        self._cache = (x, y, z, t, ev)
        return ev

    def _speed(self, force: float) -> float:
        return self._v_min + self._v_span * force / (force + self.params.speed_force_half)

    def _segment_ok(self, a: Vec3, ev_a: Evaluation, b: Vec3, t_a: float, t_b: float) -> bool:
        """Whether ``a -> b`` (flown from ``t_a`` to ``t_b``) is collision-free and in bounds."""
        lo, hi = self._lower, self._upper
        if not (
            lo[0] <= b[0] <= hi[0] and lo[1] <= b[1] <= hi[1] and lo[2] <= b[2] <= hi[2]
        ):
            return False
        ev_b = self._evaluate(b[0], b[1], b[2], t_b)
        length = _dist(a, b)
        c_a = min(ev_a.static_clearance, ev_a.mover_clearance)
        if c_a <= 0.0:
            # Already inside an inflated obstacle (online tracking error): allow only steps
            # that move out of it.
            return min(ev_b.static_clearance, ev_b.mover_clearance) > c_a
        if ev_b.static_clearance <= 0.0 or ev_b.mover_clearance <= 0.0:
            return False
        if (
            ev_a.static_clearance + ev_b.static_clearance - length <= 2.0 * _BOUND_SLACK
            and not self._index.segment_is_free_xyz(*a, *b, _BOUND_SLACK)
        ):
            return False
        ev = self.evaluator
        for i in ev.mover_ids:
            d_a = ev.mover_clearance(i, a[0], a[1], a[2], t_a)
            d_b = ev.mover_clearance(i, b[0], b[1], b[2], t_b)
            slope = length + ev.mover_speeds[i] * abs(t_b - t_a)
            if d_a + d_b - slope <= 2.0 * _BOUND_SLACK:
                exact = segment_mover_clearance(self.scene, np.array(a), np.array(b), t_a, t_b)
                return exact > 0.0
        return True

    def _trapped_by_window(self) -> bool:
        s = self._samples
        if len(s) < self.params.window:
            return False
        first, last = s[0], s[-1]
        flown = last[3] - first[3]
        if flown <= 0.0:
            return False
        net = _dist((first[0], first[1], first[2]), (last[0], last[1], last[2]))
        return net < self.params.min_progress * flown

    def _record(self, here: Vec3) -> None:
        if self._last is not None:
            self.travelled += _dist(self._last, here)
        self._last = here
        s = self._samples
        if not s or _dist((s[-1][0], s[-1][1], s[-1][2]), here) >= self.params.window_spacing:
            s.append((here[0], here[1], here[2], self.travelled))

    def _trap_or_step(
        self, here: Vec3, ev: Evaluation, f_res: Vec3, f_att: Vec3, speed: float, t: float
    ) -> tuple[bool, bool, Vec3, float]:
        """Trap detection and the fixed-step motion (steps 3 and 5 of the module docstring).

        Trapped: the resultant is below ``force_threshold`` times the attraction
        ``f_att``, the progress window shows no progress, or the direction nearly
        reverses. Otherwise the step of length ``ds`` along ``f_res`` (clamped to the
        flight box) is taken unless its segment is not free (blocked).

        Returns:
            ``(trapped, blocked, target, dt)``: ``target`` is ``here`` when trapped.
        """
        force = _norm(f_res)
        trapped = force == 0.0 or force < self.params.force_threshold * _norm(f_att)
        trapped = trapped or self._trapped_by_window()
        if not trapped and self._previous is not None:
            q = self._previous
            turn = (q[0] * f_res[0] + q[1] * f_res[1] + q[2] * f_res[2]) / force
            trapped = turn < self._reversal_cos
        if trapped:
            return True, False, here, 0.0
        scale = self.params.ds / force
        lo, hi = self._lower, self._upper
        target = (
            min(max(here[0] + scale * f_res[0], lo[0]), hi[0]),
            min(max(here[1] + scale * f_res[1], lo[1]), hi[1]),
            min(max(here[2] + scale * f_res[2], lo[2]), hi[2]),
        )
        length = _dist(here, target)
        dt = length / speed
        blocked = length == 0.0 or not self._segment_ok(here, ev, target, t, t + dt)
        return False, blocked, target, dt

    def _terminal(
        self, here: Vec3, ev: Evaluation | None, status: str, speed: float = 0.0
    ) -> _Raw:
        zero = (0.0, 0.0, 0.0)
        if ev is None:
            return _Raw(here, 0.0, speed, zero, zero, zero, self.temperature, False, 0, 0,
                        status, math.nan, math.nan)
        f_rep = _add(ev.f_rep1, ev.f_rep2)
        return _Raw(here, 0.0, speed, ev.f_att, f_rep, _add(ev.f_att, f_rep), self.temperature,
                    False, 0, 0, status, ev.u_att + ev.u_rep,
                    min(ev.static_clearance, ev.mover_clearance))

    def _arrive_or_hold(
        self, here: Vec3, ev: Evaluation, speed: float, t: float
    ) -> tuple[Vec3, float, str | None, bool] | None:
        """The step's target when it ends at the goal or holds an escape target, else None.

        Within ``goal_tolerance`` of the goal, with the last segment free, the step goes
        to the goal (``REACHED``), or stays (``ENERGY_EXCEEDED``) when that segment
        would break the budget of eq. (5). Otherwise, while an escape target is still
        more than ``ds`` away (online guidance flies to it over several ticks), the
        step holds it. Returns ``(target, dt, status, escape)``.
        """
        if ev.rho_g <= self.params.goal_tolerance:
            dt = ev.rho_g / speed
            if self._segment_ok(here, ev, self._goal, t, t + dt):
                if self.energy_used + ev.rho_g * self._w_per_m > self._w_max:
                    return here, 0.0, ENERGY_EXCEEDED, False
                self._pending = None
                return self._goal, dt, REACHED, False
        if self._pending is not None:
            pending = self._pending
            if _dist(here, pending) > self.params.ds:
                return pending, _dist(here, pending) / speed, None, True
            self._pending = None
        return None

    def _advance(self, here: Vec3, t: float) -> _Raw:
        """One step from ``here`` at time ``t`` (see the module docstring)."""
        params = self.params
        self._record(here)
        ev = self._evaluate(here[0], here[1], here[2], t)
        if self.steps >= params.max_steps:
            return self._terminal(here, ev, STEP_BUDGET)
        self.steps += 1
        f_rep = _add(ev.f_rep1, ev.f_rep2)
        f_res = _add(ev.f_att, f_rep)
        force = _norm(f_res)
        speed = self._speed(force)
        potential = ev.u_att + ev.u_rep
        clearance = min(ev.static_clearance, ev.mover_clearance)

        def done(target: Vec3, dt: float, status: str | None, escape: bool = False,
                 accepted: int = 0, rejected: int = 0) -> _Raw:
            return _Raw(target, dt, speed, ev.f_att, f_rep, f_res, self.temperature, escape,
                        accepted, rejected, status, potential, clearance)

        # 1. Goal, or an escape target still being flown to.
        early = self._arrive_or_hold(here, ev, speed, t)
        if early is not None:
            return done(*early)

        # 3. Trap detection, 5. motion.
        trapped, blocked, target, dt = self._trap_or_step(here, ev, f_res, ev.f_att, speed, t)

        # 4. Escape.
        escape = False
        accepted = rejected = 0
        if trapped or blocked:
            strategy = self.escape_strategy
            if strategy is None:
                return done(here, 0.0, BLOCKED if blocked and not trapped else STUCK)
            outcome = strategy.escape(self._world, np.array(here), t, speed, self.rng)
            self.sa_rejected += outcome.rejected
            if outcome.target is None:
                return done(here, 0.0, outcome.status or STUCK, False, 0, outcome.rejected)
            tx, ty, tz = (float(v) for v in outcome.target)
            target = (tx, ty, tz)
            dt = _dist(here, target) / speed
            escape = True
            accepted, rejected = outcome.accepted, outcome.rejected

        # 6. Energy budget (eq. 5).
        return self._commit(done, here, target, dt, f_res, force, escape, accepted, rejected)

    def _commit(
        self,
        done: Callable[..., _Raw],
        here: Vec3,
        target: Vec3,
        dt: float,
        f_res: Vec3,
        force: float,
        escape: bool,
        accepted: int,
        rejected: int,
    ) -> _Raw:
        """End a step at ``target``, or stay when the move would break the budget (eq. 5).

        An escape move becomes the held target (:meth:`_arrive_or_hold`) and clears the
        trap detector's window; a field move remembers its direction ``f_res / force``
        for the reversal test.
        """
        if self.energy_used + _dist(here, target) * self._w_per_m > self._w_max:
            return done(here, 0.0, ENERGY_EXCEEDED, False, 0, rejected)
        if escape:
            self.escapes += 1
            self.sa_accepted += accepted
            self._samples.clear()
            self._pending = target
            self._previous = None
        else:
            self._previous = (f_res[0] / force, f_res[1] / force, f_res[2] / force)
        return done(target, dt, None, escape, accepted, rejected)


def _add(a: Vec3, b: Vec3) -> Vec3:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def _norm(a: Vec3) -> float:
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


class StepLog:
    """The steps of a stepped track, in order: Python steps as rows, compiled runs as blocks.

    A block holds the rows of :meth:`PotentialFieldStepper.plain_run` (columns
    :data:`~apfsa_mj.planners.plain_steps.ROW`) and the SA temperature they were taken
    at; a plain step is no escape and counts no SA move.
    """

    def __init__(self) -> None:
        self._parts: list[list[_Raw] | tuple[np.ndarray, float]] = []
        self._count = 0

    def __len__(self) -> int:
        return self._count

    def append(self, raw: _Raw) -> None:
        """Add one step taken in Python."""
        last = self._parts[-1] if self._parts else None
        if isinstance(last, list):
            last.append(raw)
        else:
            self._parts.append([raw])
        self._count += 1

    def add_block(self, block: np.ndarray, temperature: float) -> None:
        """Add plain steps taken compiled (a copy of ``block`` is kept)."""
        self._parts.append((block.copy(), temperature))
        self._count += len(block)

    def diagnostics(self) -> StepDiagnostics:
        """The per-step forces, temperature and SA counts, as arrays."""
        cols = {name: k for k, name in enumerate(ROW)}
        f_att, f_rep, f_res, temp, acc, rej, esc = [], [], [], [], [], [], []
        for part in self._parts:
            if isinstance(part, list):
                f_att.append(np.array([r.f_att for r in part]).reshape(-1, 3))
                f_rep.append(np.array([r.f_rep for r in part]).reshape(-1, 3))
                f_res.append(np.array([r.f_res for r in part]).reshape(-1, 3))
                temp.append(np.array([r.temperature for r in part], dtype=float))
                acc.append(np.array([r.accepted for r in part], dtype=int))
                rej.append(np.array([r.rejected for r in part], dtype=int))
                esc.append(np.array([r.escape for r in part], dtype=bool))
            else:
                block, temperature = part
                a = cols["f_att_x"]
                f_att.append(block[:, a : a + 3])
                f_rep.append(block[:, a + 3 : a + 6])
                f_res.append(block[:, a + 6 : a + 9])
                temp.append(np.full(len(block), temperature))
                acc.append(np.zeros(len(block), dtype=int))
                rej.append(np.zeros(len(block), dtype=int))
                esc.append(np.zeros(len(block), dtype=bool))

        def joined(parts: list[np.ndarray], shape: tuple[int, ...], dtype: Any) -> np.ndarray:
            return np.concatenate(parts) if parts else np.zeros(shape, dtype=dtype)

        return StepDiagnostics(
            attractive=joined(f_att, (0, 3), float),
            repulsive=joined(f_rep, (0, 3), float),
            resultant=joined(f_res, (0, 3), float),
            temperature=joined(temp, (0,), float),
            sa_accepted=joined(acc, (0,), int),
            sa_rejected=joined(rej, (0,), int),
            escape=joined(esc, (0,), bool),
        )


class PotentialFieldPlanner:
    """Base of the potential-field planners: ``plan(seed)`` loops over ``stepper(seed)``.

    Subclasses set :attr:`name`, implement :meth:`make_field` and, to escape local minima,
    :meth:`make_escape`.

    Args:
        scene: The scene to plan in.
        params: The planner's parameters.

    """

    name: ClassVar[str] = "potential-field"

    def __init__(self, scene: Scene, params: PotentialFieldParams) -> None:
        self.scene = scene
        self.params = params
        self.last_steps = StepLog()  # the steps of the last track()

    def make_field(self) -> PotentialField:
        """Return the potential field (classic or modified)."""
        raise NotImplementedError

    def make_escape(self) -> EscapeStrategy | None:
        """Return a fresh escape strategy, or None to stop when trapped."""
        return None

    def stepper(self, seed: int = 0) -> PotentialFieldStepper:
        """Return a fresh stepper for online guidance, with its own RNG seeded by ``seed``."""
        return PotentialFieldStepper(
            self.scene,
            self.params,
            self.make_field(),
            self.make_escape(),
            np.random.default_rng(seed),
        )

    def plan(self, seed: int = 0) -> PlanResult:
        """Plan from the scene's start by stepping until a terminal status.

        The same scene, parameters and seed give the identical path. The result follows
        the one rule of success (:func:`~apfsa_mj.planners.base.timed_verdict`): a path
        that reached the goal but fails the check with the moving spheres at its times
        is a failure (the steps are checked as they are taken, so this does not happen
        unless the two checks disagree).
        """
        return timed_verdict(self.scene, self.track(seed))  # the one rule (planners.base)

    def track(self, seed: int = 0, diagnostics: bool = True) -> PlanResult:
        """The stepped track of :meth:`plan`, before the exact check of the whole path.

        For a planner that turns the track into another path and checks that one (APF-SA+
        shortens it); ``planning_time_s`` is the stepping's. With ``diagnostics=False``
        the result has none (a planner that returns another path needs none), and the
        steps are kept in :attr:`last_steps` (:meth:`StepLog.diagnostics`).
        """
        started = time.perf_counter()
        stepper = self.stepper(seed)
        s = self.scene.start
        here: Vec3 = (float(s[0]), float(s[1]), float(s[2]))
        t = 0.0
        points: list[Sequence[float]] = [here]
        times = [0.0]
        rows = StepLog()
        block = np.empty((1024, len(ROW)))
        t_col = ROW.index("t")
        while True:
            # Plain steps compiled while they last (none without the kernel), then one
            # step in Python: the same track either way.
            n = stepper.plain_run(here, t, block)
            while n:
                taken = block[:n]
                rows.add_block(taken, stepper.temperature)
                points.extend(taken[:, 0:3].tolist())
                times.extend(taken[:, t_col].tolist())
                x, y, z = points[-1]
                here, t = (x, y, z), times[-1]
                n = stepper.plain_run(here, t, block) if n == len(block) else 0
            raw = stepper._advance(here, t)
            rows.append(raw)
            if raw.waypoint != here:
                t += raw.dt
                here = raw.waypoint
                points.append(here)
                times.append(t)
            if raw.status is not None:
                break
        if len(rows) < len(points):  # the last step moved (to the goal): describe its end
            rows.append(stepper._terminal(here, stepper._evaluate(*here, t), raw.status or ""))
        waypoints = np.array(points)
        self.last_steps = rows
        status = raw.status or STUCK
        elapsed = time.perf_counter() - started
        result = PlanResult(
            planner=self.name,
            success=status == REACHED,
            reason=status,
            waypoints=waypoints,
            times=np.array(times),
            planning_time_s=elapsed,
            energy_j=path_energy(self.scene, waypoints),
            sa_escapes=stepper.escapes,
            seed=seed,
            diagnostics=rows.diagnostics() if diagnostics else None,
            extra={
                "steps": stepper.steps,
                "sa_accepted": stepper.sa_accepted,
                "sa_rejected": stepper.sa_rejected,
                "final_temperature": stepper.temperature,
                "neighbour_rebuilds": stepper.evaluator.rebuilds,
            },
        )
        return result
