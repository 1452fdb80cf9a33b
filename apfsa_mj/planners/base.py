"""The one planner interface and the one result type every planner returns."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from apfsa_mj.geometry import path_length
from apfsa_mj.scene import Scene

# Reasons shared by the planners (free text is allowed for anything else).
REACHED = "reached goal"
STUCK = "stuck in local minimum"
ENERGY_EXCEEDED = "energy budget exceeded"
STEP_BUDGET = "step budget exhausted"
TEMPERATURE_EXHAUSTED = "SA temperature exhausted"
NO_PATH = "no path found"
TIME_BUDGET = "time budget exhausted"
BLOCKED = "next step would collide"


@dataclass(frozen=True)
class StepDiagnostics:
    """Per-step record of a potential-field planner, for the logging layer.

    Row ``k`` describes the step that left waypoint ``k``. All force arrays are in the
    planner's force units (gradient of the potential, i.e. potential per metre).

    Attributes:
        attractive: Attractive force, shape (N, 3).
        repulsive: Total repulsive force, shape (N, 3).
        resultant: Resultant force, shape (N, 3).
        temperature: SA temperature after the step, shape (N,).
        sa_accepted: SA candidate moves accepted during the step, shape (N,).
        sa_rejected: SA candidate moves rejected during the step, shape (N,).
        escape: Whether the step was an SA escape move, shape (N,).
    """

    attractive: np.ndarray
    repulsive: np.ndarray
    resultant: np.ndarray
    temperature: np.ndarray
    sa_accepted: np.ndarray
    sa_rejected: np.ndarray
    escape: np.ndarray


@dataclass(frozen=True)
class PlanResult:
    """What every planner returns.

    Attributes:
        planner: Registry name of the planner.
        success: Whether the path reaches the goal.
        reason: Why planning ended (``"reached goal"`` on success).
        waypoints: Path from the start, shape (N, 3) [m]; on failure, the part planned.
        times: Time at each waypoint from the start, shape (N,) [s].
        planning_time_s: Wall-clock planning time [s].
        energy_j: Energy of the path by the paper's model, ``length * w_per_m`` [J].
        sa_escapes: Number of simulated-annealing escapes (0 for non-SA planners).
        seed: Seed the planner ran with.
        diagnostics: Per-step forces and SA state (potential-field planners only).
        extra: Planner-specific figures (e.g. tree size for RRT*).
    """

    planner: str
    success: bool
    reason: str
    waypoints: np.ndarray
    times: np.ndarray
    planning_time_s: float
    energy_j: float
    sa_escapes: int = 0
    seed: int = 0
    diagnostics: StepDiagnostics | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def length_m(self) -> float:
        """Length of the path [m]."""
        return path_length(self.waypoints)

    def to_json_dict(self) -> dict[str, Any]:
        """The ``plan`` command's output format, read by other tools."""
        return {
            "planner": self.planner,
            "success": bool(self.success),
            "reason": self.reason,
            "waypoints": np.asarray(self.waypoints, dtype=float).tolist(),
            "times": np.asarray(self.times, dtype=float).tolist(),
            "length_m": self.length_m,
            "planning_time_s": self.planning_time_s,
            "energy": self.energy_j,
            "sa_escapes": int(self.sa_escapes),
            "seed": int(self.seed),
        }


@runtime_checkable
class Planner(Protocol):
    """A path planner. Construct it from a scene and its parameters; call :meth:`plan`."""

    name: ClassVar[str]

    def plan(self, seed: int = 0) -> PlanResult:
        """Plan from the scene's start to its goal; the same seed gives the same path."""
        ...


def timed_path(waypoints: np.ndarray, speed: float, t0: float = 0.0) -> np.ndarray:
    """Waypoint times for a path flown at constant ``speed`` [m/s] from time ``t0``."""
    w = np.asarray(waypoints, dtype=float)
    if len(w) == 0:
        return np.zeros(0)
    seg = np.linalg.norm(np.diff(w, axis=0), axis=1)
    return t0 + np.concatenate([[0.0], np.cumsum(seg)]) / speed


def static_plan_result(
    planner: str,
    scene: Scene,
    success: bool,
    reason: str,
    waypoints: np.ndarray,
    planning_time_s: float,
    seed: int,
    extra: dict[str, Any],
) -> PlanResult:
    """The result of a planner that does not time its path (grid A*, OMPL's).

    The path is timed as flown at the scene's top speed (:func:`timed_path`) and its
    energy is that of eq. (5).
    """
    return PlanResult(
        planner=planner,
        success=success,
        reason=reason,
        waypoints=waypoints,
        times=timed_path(waypoints, scene.speed.max),
        planning_time_s=planning_time_s,
        energy_j=path_energy(scene, waypoints),
        seed=seed,
        extra=extra,
    )


def path_energy(scene: Scene, waypoints: np.ndarray) -> float:
    """Energy of a path by eq. (5): ``sum(ds * dw)`` [J]."""
    return path_length(waypoints) * scene.energy.w_per_m
