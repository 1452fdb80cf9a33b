"""Sampling-based baselines from OMPL: RRT, RRT-Connect, RRT*, Informed RRT*, BIT*, AORRTC.

The planners are OMPL's own (``ompl.geometric.RRT``, ``RRTConnect``, ``RRTstar``,
``InformedRRTstar``, ``BITstar``, ``AORRTC`` from the PyPI ``ompl`` 2.x bindings): RRT and
RRT-Connect return the first path found; RRT*, Informed RRT*, BIT* (batch informed trees,
Gammell et al. 2015) and AORRTC (asymptotically optimal RRT-Connect, Wilson et al. 2025)
are anytime planners that keep shortening the path for the whole budget. They run in a
3D real-vector space over the scene's
flight box (:func:`apfsa_mj.geometry.flight_box`). Validity is the project's one exact
checker: states by :meth:`ClearanceIndex.point_is_free_xyz` and motions by a custom OMPL
``MotionValidator`` calling :meth:`ClearanceIndex.segment_is_free_xyz`, so a motion is
accepted only if the whole segment clears every tree and no-fly sphere (inflated by
``uav_radius`` plus ``margin_m``), not just samples along it. Every planner is given
OMPL's ``PathLengthOptimizationObjective`` (the anytime ones minimise it). Moving spheres
are not planned around (these are static planners, as in the paper's comparison): a
solved path is timed afterwards by velocity tuning
(:func:`~apfsa_mj.planners.base.static_plan_result`), and fails when no timing clears
the spheres.

Raw or simplified path
    By default the result is the planner's raw output (the tree path), which is what the
    paper's comparison of path lengths measures. With ``simplify=True`` OMPL's
    ``PathSimplifier`` runs to convergence (``simplifyMax``: shortcutting, B-spline
    smoothing, vertex reduction, all with the same exact checker) and the simplified path
    is returned; ``extra`` reports both lengths either way it ran.

Seeding scheme (reproducibility)
    OMPL draws every random generator's seed from one process-wide seed generator;
    ``ompl.util.RNG.setSeed`` re-seeds that generator (OMPL logs an error if generators
    already exist, because *those* keep their streams). :meth:`plan` therefore calls
    ``RNG.setSeed(seed + 1)`` (OMPL ignores 0) and only then builds a fresh state space,
    samplers, planner and simplifier, so every generator the run uses is derived from
    ``seed``: the same seed gives the same sequence of samples in any process, whatever
    ran before. What can still differ is *where the run stops*: a wall-clock budget cuts
    it after a load-dependent number of iterations. A run is therefore reported as
    reproducible (``extra["reproducible"]``) only when it did not end on the clock: RRT
    returning its first solution, or ``max_iterations`` reached before
    ``time_budget_s``. For reproducible RRT*/Informed RRT* runs set ``max_iterations``
    and a generous time budget. Runs must not overlap in one process (threads): the seed
    generator is shared.

OMPL's own console logging is silenced while a plan runs (and restored afterwards).

AORRTC in a child process
    OMPL 2.0.1's AORRTC can crash the process (a segmentation fault in
    ``AOXRRTConnect::findNeighbour``, which reads past its list of neighbours, seen on
    ``forest:0`` within a few hundred iterations). It therefore plans in a forked child
    process (where ``os.fork`` exists): the result comes back through a pipe, and a
    crash becomes a failed result whose reason names the signal (``extra["crashed"]``),
    so a bench counts it as a failure instead of losing its worker. The fork costs a
    few milliseconds, counted in ``planning_time_s``.
"""

from __future__ import annotations

import functools
import math
import os
import pickle
import signal
import time
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from apfsa_mj.config import require
from apfsa_mj.geometry import ClearanceIndex, check_path, clearance_index, flight_box
from apfsa_mj.outcomes import NO_PATH, REACHED
from apfsa_mj.planners.base import PlanResult, static_plan_result
from apfsa_mj.scene import Scene

__all__ = [
    "AorrtcParams",
    "AorrtcPlanner",
    "BitstarParams",
    "BitstarPlanner",
    "InformedRrtStarPlanner",
    "RrtConnectParams",
    "RrtConnectPlanner",
    "RrtParams",
    "RrtPlanner",
    "RrtStarParams",
    "RrtStarPlanner",
    "ompl_seed",
]


@dataclass(frozen=True)
class RrtParams:
    """Parameters of OMPL's RRT.

    Attributes:
        time_budget_s: Wall-clock planning budget [s], in ``(0, 3600]`` (default 1 s).
        max_iterations: Stop after this many planner iterations [-]; 0 means no limit
            (the time budget alone ends the run). Ending on iterations makes a seeded
            run reproducible.
        range_m: Longest extension per iteration [m]; 0 lets OMPL choose (a fifth of
            the flight box's diagonal).
        goal_bias: Probability of sampling the goal [-], in ``[0, 1]`` (OMPL's default
            0.05).
        margin_m: Clearance required beyond ``uav_radius`` [m], >= 0 (0: the paper's
            inflation by the UAV radius only).
        simplify: Return OMPL's simplified path (see the module docstring) instead of
            the raw planner output.

    """

    time_budget_s: float = 1.0
    max_iterations: int = 0
    range_m: float = 0.0
    goal_bias: float = 0.05
    margin_m: float = 0.0
    simplify: bool = False

    def __post_init__(self) -> None:
        require(
            math.isfinite(self.time_budget_s) and 0.0 < self.time_budget_s <= 3600.0,
            f"time_budget_s {self.time_budget_s} must be in (0, 3600] s",
        )
        require(self.max_iterations >= 0, f"max_iterations {self.max_iterations} must be >= 0")
        require(self.range_m >= 0.0, f"range_m {self.range_m} must be >= 0")
        require(0.0 <= self.goal_bias <= 1.0, f"goal_bias {self.goal_bias} must be in [0, 1]")
        require(self.margin_m >= 0.0, f"margin_m {self.margin_m} must be >= 0")


@dataclass(frozen=True)
class RrtStarParams(RrtParams):
    """Parameters of OMPL's RRT* and Informed RRT* (those of :class:`RrtParams`, plus).

    Attributes:
        rewire_factor: Factor on the rewiring neighbourhood (k-nearest) above the
            theoretical minimum for asymptotic optimality [-], >= 1 (OMPL's default 1.1).

    """

    rewire_factor: float = 1.1

    def __post_init__(self) -> None:
        super().__post_init__()
        require(self.rewire_factor >= 1.0, f"rewire_factor {self.rewire_factor} must be >= 1")


def _check_common(time_budget_s: float, max_iterations: int, margin_m: float) -> None:
    """The checks every OMPL planner's parameters share."""
    require(
        math.isfinite(time_budget_s) and time_budget_s > 0.0,
        f"time_budget_s {time_budget_s} must be > 0",
    )
    require(max_iterations >= 0, f"max_iterations {max_iterations} must be >= 0")
    require(margin_m >= 0.0, f"margin_m {margin_m} must be >= 0")


@dataclass(frozen=True)
class RrtConnectParams:
    """Parameters of OMPL's RRT-Connect.

    Attributes:
        time_budget_s: Wall-clock planning budget [s], > 0 (default 1 s).
        max_iterations: Stop after this many planner iterations [-]; 0 means no limit.
        range_m: Longest extension per iteration [m]; 0 lets OMPL choose.
        margin_m: Clearance required beyond ``uav_radius`` [m], >= 0.
        simplify: Return OMPL's simplified path instead of the raw planner output.

    """

    time_budget_s: float = 1.0
    max_iterations: int = 0
    range_m: float = 0.0
    margin_m: float = 0.0
    simplify: bool = False

    def __post_init__(self) -> None:
        _check_common(self.time_budget_s, self.max_iterations, self.margin_m)
        require(self.range_m >= 0.0, f"range_m {self.range_m} must be >= 0")


@dataclass(frozen=True)
class AorrtcParams(RrtConnectParams):
    """Parameters of OMPL's AORRTC (those of :class:`RrtConnectParams`).

    AORRTC is anytime: it refines its path until ``time_budget_s`` or
    ``max_iterations`` ends the run. ``range_m`` defaults to 2 m: with OMPL's own
    choice (a fifth of the box's diagonal, 57 m in the paper's forests) OMPL 2.0.1's
    AORRTC crashed on every ``forest:0`` run tried (module docstring), with 2 m on
    none of 18 runs over three scenes and two budgets.
    """

    range_m: float = 2.0


@dataclass(frozen=True)
class BitstarParams:
    """Parameters of OMPL's BIT* (batch informed trees).

    Attributes:
        time_budget_s: Wall-clock planning budget [s], > 0 (default 1 s).
        max_iterations: Stop after this many planner iterations [-]; 0 means no limit.
        samples_per_batch: States sampled per batch [-], >= 1 (OMPL's default 100).
        rewire_factor: Factor on the connection radius (or k) above the minimum for
            asymptotic optimality [-], >= 1 (OMPL's default 1.1).
        use_k_nearest: Connect to the k nearest states instead of those within a radius.
        margin_m: Clearance required beyond ``uav_radius`` [m], >= 0.
        simplify: Return OMPL's simplified path instead of the raw planner output.

    """

    time_budget_s: float = 1.0
    max_iterations: int = 0
    samples_per_batch: int = 100
    rewire_factor: float = 1.1
    use_k_nearest: bool = True
    margin_m: float = 0.0
    simplify: bool = False

    def __post_init__(self) -> None:
        _check_common(self.time_budget_s, self.max_iterations, self.margin_m)
        require(
            self.samples_per_batch >= 1,
            f"samples_per_batch {self.samples_per_batch} must be >= 1",
        )
        require(self.rewire_factor >= 1.0, f"rewire_factor {self.rewire_factor} must be >= 1")


OmplParams = RrtParams | RrtConnectParams | BitstarParams
"""The parameters of any of the OMPL planners."""


def ompl_seed(seed: int) -> int:
    """OMPL seed used for ``plan(seed)``: ``seed + 1`` folded into ``[1, 2**32 - 1]``.

    OMPL's seeds are 32-bit unsigned and 0 is ignored, hence the shift.
    """
    return seed % (2**32 - 1) + 1


@functools.cache
def _ompl() -> tuple[Any, Any, Any]:
    """Import OMPL (``base``, ``geometric``, ``util``) on first use."""
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    return ob, og, ou


@functools.cache
def _motion_validator_class() -> type:
    """OMPL ``MotionValidator`` subclass checking whole segments with the exact checker."""
    ob, _, _ = _ompl()
    base: Any = ob.MotionValidator

    class ExactMotionValidator(base):
        """Accept a motion only if the whole straight segment is free (no sampling)."""

        def __init__(self, si: Any, index: ClearanceIndex, margin: float) -> None:
            super().__init__(si)
            self.index = index
            self.margin = margin
            self.calls = 0

        def checkMotion(self, s1: Any, s2: Any) -> bool:  # noqa: N802 (OMPL's name)
            self.calls += 1
            # OMPL requires a Python bool (a numpy bool raises std::bad_cast).
            return bool(
                self.index.segment_is_free_xyz(
                    s1[0], s1[1], s1[2], s2[0], s2[1], s2[2], self.margin
                )
            )

    return ExactMotionValidator


class _OmplPlanner:
    """Common driver of the OMPL planners; subclasses pick the OMPL planner class."""

    name: ClassVar[str] = ""
    ompl_class: ClassVar[str] = ""
    # Whether OMPL's implementation can crash the process (then it plans in a child).
    crash_isolated: ClassVar[bool] = False

    def __init__(self, scene: Scene, params: Any = None) -> None:
        self.scene = scene
        self.params: Any = params if params is not None else self._default_params()

    def _default_params(self) -> OmplParams:
        return RrtParams()

    def _configure(self, planner: Any) -> None:
        p = self.params
        if p.range_m > 0.0:
            planner.setRange(p.range_m)
        planner.setGoalBias(p.goal_bias)

    def plan(self, seed: int = 0) -> PlanResult:
        """Plan from the start to the goal within the budget (:meth:`_plan`).

        A planner whose OMPL implementation can crash the process
        (:attr:`crash_isolated`) plans in a forked child process; a crash there becomes
        a failed result whose reason names the signal.
        """
        if self.crash_isolated and hasattr(os, "fork"):
            return self._plan_in_child(seed)
        return self._plan(seed)

    def _plan_in_child(self, seed: int) -> PlanResult:
        """:meth:`_plan` in a forked child; its result comes back pickled through a pipe."""
        started = time.perf_counter()
        read_end, write_end = os.pipe()
        pid = os.fork()
        if pid == 0:  # the child: plan, send the result, leave without cleanup
            code = 0
            try:
                os.close(read_end)
                try:
                    payload = pickle.dumps(("ok", self._plan(seed)))
                except Exception as err:  # sent to the parent, raised there
                    payload = pickle.dumps(("error", f"{type(err).__name__}: {err}"))
                with os.fdopen(write_end, "wb") as pipe:
                    pipe.write(payload)
            except BaseException:
                code = 1
            os._exit(code)
        os.close(write_end)
        with os.fdopen(read_end, "rb") as pipe:
            payload = pipe.read()
        _, status = os.waitpid(pid, 0)
        if payload and os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0:
            kind, value = pickle.loads(payload)
            if kind == "ok":
                result: PlanResult = value  # pickled by the child above
                return result
            raise RuntimeError(f"{self.name}: {value}")
        if os.WIFSIGNALED(status):
            what = f"signal {signal.Signals(os.WTERMSIG(status)).name}"
        else:
            what = f"exit status {os.WEXITSTATUS(status)}"
        reason = (
            f"OMPL's {self.ompl_class} crashed ({what}; OMPL 2.0.1's AORRTC reads past "
            "its neighbour list in AOXRRTConnect::findNeighbour)"
        )
        start = self.scene.start_array[None, :].copy()
        return static_plan_result(
            self.name,
            self.scene,
            False,
            reason,
            start,
            time.perf_counter() - started,
            seed,
            {"crashed": what, "reproducible": True, "termination": "crash"},
        )

    def _plan(self, seed: int) -> PlanResult:
        """Plan from the start to the goal within the budget, in this process.

        Args:
            seed: Seed of OMPL's random generators (see the module docstring).

        Returns:
            The :class:`PlanResult`; ``success`` only for an exact solution that also
            passes :func:`apfsa_mj.geometry.check_path`. On failure the waypoints are
            OMPL's approximate solution (start towards the goal), if any. ``extra``
            holds ``ompl_status``, ``termination`` (``"solved"``, ``"time"`` or
            ``"iterations"``), ``reproducible``, ``ompl_seed``, ``iterations``,
            ``motion_checks``, ``tree_vertices``, ``raw_length_m``,
            ``raw_waypoint_count``, ``simplified`` and (when simplified)
            ``simplified_length_m``, ``solve_time_s``, ``simplify_time_s`` and
            ``verify_time_s`` (the final exact check, not part of
            ``planning_time_s``).

        """
        ob, og, ou = _ompl()
        p = self.params
        scene = self.scene
        t0 = time.perf_counter()
        previous_level = ou.getLogLevel()
        ou.setLogLevel(ou.LOG_NONE)
        try:
            ou.RNG.setSeed(ompl_seed(seed))
            lower, upper = flight_box(scene)
            space = ob.RealVectorStateSpace(3)
            bounds = ob.RealVectorBounds(3)
            for i in range(3):
                bounds.setLow(i, float(lower[i]))
                bounds.setHigh(i, float(upper[i]))
            space.setBounds(bounds)
            si = ob.SpaceInformation(space)
            index = clearance_index(scene)
            margin = p.margin_m
            lo = [float(v) for v in lower]
            hi = [float(v) for v in upper]

            def state_valid(state: Any) -> bool:
                x, y, z = state[0], state[1], state[2]
                return bool(
                    lo[0] <= x <= hi[0]
                    and lo[1] <= y <= hi[1]
                    and lo[2] <= z <= hi[2]
                    and index.point_is_free_xyz(x, y, z, margin)
                )

            validator = _motion_validator_class()(si, index, margin)
            si.setStateValidityChecker(state_valid)
            si.setMotionValidator(validator)
            si.setup()
            setup = og.SimpleSetup(si)
            start = si.allocState()
            goal = si.allocState()
            for i in range(3):
                start[i] = float(scene.start_array[i])
                goal[i] = float(scene.goal_array[i])
            setup.setStartAndGoalStates(start, goal)
            setup.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))
            planner = getattr(og, self.ompl_class)(si)
            self._configure(planner)
            setup.setPlanner(planner)

            iterations = 0
            ended_by = "solved"
            deadline = time.perf_counter() + p.time_budget_s

            def should_stop() -> bool:
                nonlocal iterations, ended_by
                if p.max_iterations and iterations >= p.max_iterations:
                    ended_by = "iterations"
                    return True
                if time.perf_counter() >= deadline:
                    ended_by = "time"
                    return True
                iterations += 1  # OMPL's planners test the condition once per iteration
                return False

            t_solve = time.perf_counter()
            status = setup.solve(ob.PlannerTerminationCondition(should_stop))
            solve_time = time.perf_counter() - t_solve
            exact = bool(setup.haveExactSolutionPath())
            data = ob.PlannerData(si)
            planner.getPlannerData(data)
            tree_vertices = int(data.numVertices())

            raw = (
                _path_array(setup.getSolutionPath())
                if setup.haveSolutionPath()
                else scene.start_array[None, :].copy()
            )
            waypoints = raw
            extra: dict[str, Any] = {
                "ompl_status": status.asString(),
                "termination": ended_by,
                "reproducible": ended_by != "time",
                "ompl_seed": ompl_seed(seed),
                "iterations": iterations,
                "tree_vertices": tree_vertices,
                "raw_length_m": _length(raw),
                "raw_waypoint_count": len(raw),
                "simplified": False,
                "solve_time_s": solve_time,
                "simplify_time_s": 0.0,
            }
            if p.simplify and exact:
                t_simp = time.perf_counter()
                setup.simplifySolution(0.0)  # 0: simplifyMax, to convergence
                extra["simplify_time_s"] = time.perf_counter() - t_simp
                waypoints = _path_array(setup.getSolutionPath())
                extra["simplified"] = True
                extra["simplified_length_m"] = _length(waypoints)
            extra["motion_checks"] = validator.calls
        finally:
            ou.setLogLevel(previous_level)
        planning_time = time.perf_counter() - t0

        t_verify = time.perf_counter()
        check = check_path(scene, waypoints, margin=0.0)
        extra["verify_time_s"] = time.perf_counter() - t_verify
        extra["min_clearance_m"] = check.min_clearance
        # OMPL's word is not enough (AORRTC can report an exact path [goal, goal], or an
        # approximate one from the goal's tree): what is returned starts at the start.
        exact = exact and _joins(waypoints, scene.start_array, scene.goal_array)
        if not np.allclose(waypoints[0], scene.start_array, rtol=0.0, atol=1e-9):
            waypoints = scene.start_array[None, :].copy()
            check = check_path(scene, waypoints, margin=0.0)
        if exact and check.ok:
            success, reason = True, REACHED
        elif exact:
            success, reason = False, f"path fails the exact check: {check.reason}"
        else:
            success, reason = False, NO_PATH
        return static_plan_result(
            self.name, scene, success, reason, waypoints, planning_time, seed, extra
        )


def _path_array(path: Any) -> np.ndarray:
    """States of an OMPL ``PathGeometric`` as an ``(N, 3)`` array [m]."""
    out = np.empty((path.getStateCount(), 3))
    for i in range(len(out)):
        state = path.getState(i)
        out[i] = (state[0], state[1], state[2])
    return out


def _joins(waypoints: np.ndarray, start: np.ndarray, goal: np.ndarray) -> bool:
    """Whether a path runs from ``start`` to ``goal`` (to 1e-9 m)."""
    return (
        len(waypoints) >= 2
        and bool(np.allclose(waypoints[0], start, rtol=0.0, atol=1e-9))
        and bool(np.allclose(waypoints[-1], goal, rtol=0.0, atol=1e-9))
    )


def _length(waypoints: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(waypoints, axis=0), axis=1).sum())


class RrtPlanner(_OmplPlanner):
    """OMPL's RRT (LaValle): returns the first path found.

    Args:
        scene: The scene.
        params: :class:`RrtParams` (defaults when None).

    """

    name: ClassVar[str] = "rrt"
    ompl_class: ClassVar[str] = "RRT"


class RrtStarPlanner(_OmplPlanner):
    """OMPL's RRT* (Karaman and Frazzoli) minimising path length for the whole budget.

    Args:
        scene: The scene.
        params: :class:`RrtStarParams` (defaults when None).

    """

    name: ClassVar[str] = "rrtstar"
    ompl_class: ClassVar[str] = "RRTstar"

    def _default_params(self) -> OmplParams:
        return RrtStarParams()

    def _configure(self, planner: Any) -> None:
        super()._configure(planner)
        if isinstance(self.params, RrtStarParams):
            planner.setRewireFactor(self.params.rewire_factor)


class InformedRrtStarPlanner(RrtStarPlanner):
    """OMPL's Informed RRT* (Gammell et al.): RRT* sampling the informed ellipsoid.

    Args:
        scene: The scene.
        params: :class:`RrtStarParams` (defaults when None).

    """

    name: ClassVar[str] = "informed_rrtstar"
    ompl_class: ClassVar[str] = "InformedRRTstar"


class RrtConnectPlanner(_OmplPlanner):
    """OMPL's RRT-Connect (Kuffner and LaValle): two trees, returns the first path found.

    Args:
        scene: The scene.
        params: :class:`RrtConnectParams` (defaults when None).

    """

    name: ClassVar[str] = "rrtconnect"
    ompl_class: ClassVar[str] = "RRTConnect"

    def _default_params(self) -> OmplParams:
        return RrtConnectParams()

    def _configure(self, planner: Any) -> None:
        if self.params.range_m > 0.0:
            planner.setRange(self.params.range_m)


class AorrtcPlanner(RrtConnectPlanner):
    """OMPL's AORRTC: asymptotically optimal RRT-Connect, refining for the whole budget.

    Args:
        scene: The scene.
        params: :class:`AorrtcParams` (defaults when None).

    """

    name: ClassVar[str] = "aorrtc"
    ompl_class: ClassVar[str] = "AORRTC"
    # OMPL 2.0.1's AORRTC can read past its neighbour list and crash (segmentation
    # fault in AOXRRTConnect::findNeighbour), so it plans in a forked child process.
    crash_isolated: ClassVar[bool] = True

    def _default_params(self) -> OmplParams:
        return AorrtcParams()


class BitstarPlanner(_OmplPlanner):
    """OMPL's BIT* (Gammell et al.): batches of informed samples searched in order of cost.

    Args:
        scene: The scene.
        params: :class:`BitstarParams` (defaults when None).

    """

    name: ClassVar[str] = "bitstar"
    ompl_class: ClassVar[str] = "BITstar"

    def _default_params(self) -> OmplParams:
        return BitstarParams()

    def _configure(self, planner: Any) -> None:
        p = self.params
        planner.setSamplesPerBatch(p.samples_per_batch)
        planner.setRewireFactor(p.rewire_factor)
        planner.setUseKNearest(p.use_k_nearest)
