"""The planner interfaces and the one result type every planner returns.

:class:`Planner` is what every planner is (``plan(seed)``); :class:`ReactivePlanner` is a
planner that can also guide a flight online, one :class:`Stepper` step at a time. The
reasons a plan ends with (``REACHED``, ``STUCK``, ...) are defined, with the flight's end
reasons, in :mod:`apfsa_mj.outcomes`.

The one rule of success
    A result is a success only if its path reaches the goal and
    :func:`apfsa_mj.geometry.check_path` passes it with the moving spheres at the
    result's own ``times``. Planners that ignore the moving spheres (A*, OMPL's) end in
    :func:`static_plan_result`, which times the path by velocity tuning
    (:mod:`apfsa_mj.planners.timing`); the potential-field planners, which step with the
    spheres where they are, end in :func:`timed_verdict`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from apfsa_mj.geometry import check_path, first_mover_conflict, path_length
from apfsa_mj.outcomes import mover_in_the_way
from apfsa_mj.planners.timing import VelocityTuning, tune_velocity
from apfsa_mj.scene import Scene

if TYPE_CHECKING:
    from _typeshed import DataclassInstance


__all__ = [
    "PlanResult",
    "Planner",
    "ReactivePlanner",
    "StepDiagnostics",
    "StepOutput",
    "Stepper",
    "path_energy",
    "static_plan_result",
    "timed_path",
    "timed_verdict",
]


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
        success: Whether the path reaches the goal and passes
            :func:`apfsa_mj.geometry.check_path` with the moving spheres at ``times``
            (the one rule, module docstring).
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

    @property
    def params(self) -> DataclassInstance:
        """The planner's parameters (a frozen dataclass)."""
        ...

    def plan(self, seed: int = 0) -> PlanResult:
        """Plan from the scene's start to its goal; the same seed gives the same path."""
        ...



@dataclass(frozen=True)
class StepOutput:
    """What one call of :meth:`PotentialFieldStepper.step` returns.

    Attributes:
        waypoint: Next point to fly to [m], shape (3,); the current position when the
            status is terminal (except ``REACHED``, where it is the goal).
        direction: Unit vector from the position to ``waypoint`` (zeros if equal).
        speed: Commanded speed [m/s] within ``scene.speed``.
        attractive: ``F_att`` at the position [pu/m], shape (3,).
        repulsive: ``F_rep`` (``F_rep1 + F_rep2``) at the position [pu/m], shape (3,).
        resultant: ``F_s = F_att + F_rep`` [pu/m], shape (3,).
        temperature: SA temperature after the step [pu] (0 without SA).
        escape: Whether ``waypoint`` is an escape target (up to the escape radius away).
        sa_accepted: Candidate moves accepted during this step.
        sa_rejected: Candidate moves rejected during this step.
        status: Terminal reason (``REACHED``, ``STUCK``, ...) or None to go on.
        potential: ``U_att + U_rep`` at the position [pu].
        clearance: Clearance of the position to every obstacle [m], exact up to
            ``max(rho0, clearance_horizon) + ds`` and capped there.

    """

    waypoint: np.ndarray
    direction: np.ndarray
    speed: float
    attractive: np.ndarray
    repulsive: np.ndarray
    resultant: np.ndarray
    temperature: float
    escape: bool
    sa_accepted: int
    sa_rejected: int
    status: str | None
    potential: float
    clearance: float

    @property
    def done(self) -> bool:
        """Whether the stepper has stopped (``status`` is set)."""
        return self.status is not None


class Stepper(Protocol):
    """A reactive planner running online: one step from wherever the UAV is now.

    Attributes:
        escapes: Simulated-annealing escapes started so far (0 without SA).
    """

    escapes: int

    def step(self, position: np.ndarray, t: float) -> StepOutput:
        """The next step from ``position`` [m] at time ``t`` [s] (moving spheres at ``t``)."""
        ...


@runtime_checkable
class ReactivePlanner(Planner, Protocol):
    """A planner that can also guide a flight online (``--mode guide``: APF, APF-SA, ...).

    ``plan(seed)`` steps a :meth:`stepper` from the scene's start to the end; the flight
    calls the stepper itself from the UAV's measured position at each guidance tick.
    """

    def stepper(self, seed: int = 0) -> Stepper:
        """A fresh stepper with its own random generator, seeded by ``seed``."""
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
    tuning: VelocityTuning | None = None,
) -> PlanResult:
    """The result of a planner that plans without the moving spheres (grid A*, OMPL's).

    ``success`` says whether the static path reaches the goal clear of the static
    obstacles. The path is timed as flown at the scene's top speed (:func:`timed_path`);
    on a scene with moving spheres a successful path is then timed again by velocity
    tuning (:func:`~apfsa_mj.planners.timing.tune_velocity`: speeds within
    ``scene.speed``, hovering where needed), which the result keeps when it passes the
    timed check. When no timing clears the spheres, the result fails with
    :func:`~apfsa_mj.outcomes.mover_in_the_way` (the sphere and the time), keeping the
    static path at the top speed. The tuning's time counts in ``planning_time_s``;
    ``extra["velocity_tuning"]`` reports it
    (:meth:`~apfsa_mj.planners.timing.TimingOutcome.summary` plus ``tuning_time_s``).
    The energy is that of eq. (5).
    """
    times = timed_path(waypoints, scene.speed.max)
    if success and scene.moving_spheres:
        started = time.perf_counter()
        timing = tune_velocity(scene, waypoints, tuning)
        elapsed = time.perf_counter() - started
        planning_time_s += elapsed
        extra["velocity_tuning"] = {**timing.summary(), "tuning_time_s": elapsed}
        if timing.ok:
            waypoints, times = timing.waypoints, timing.times
        else:
            success, reason = False, timing.reason
    return PlanResult(
        planner=planner,
        success=success,
        reason=reason,
        waypoints=waypoints,
        times=times,
        planning_time_s=planning_time_s,
        energy_j=path_energy(scene, waypoints),
        seed=seed,
        extra=extra,
    )


def timed_verdict(scene: Scene, result: PlanResult) -> PlanResult:
    """``result`` as the one rule judges it: a success only if it passes the timed check.

    A successful result whose path fails :func:`apfsa_mj.geometry.check_path` with the
    moving spheres at its own times becomes a failure: for a moving sphere, with
    :func:`~apfsa_mj.outcomes.mover_in_the_way` naming the sphere and the time; for a
    static obstacle or the bounds, with the check's reason. Any other result is
    returned as it is (the same object).
    """
    if not result.success:
        return result
    check = check_path(scene, result.waypoints, result.times)
    if check.ok:
        return result
    conflict = first_mover_conflict(scene, result.waypoints, result.times)
    static = check_path(scene, result.waypoints)
    if static.ok and conflict is not None:
        reason = mover_in_the_way(conflict.describe())
    else:
        reason = f"path fails the exact check: {check.reason}"
    return replace(result, success=False, reason=reason)


def path_energy(scene: Scene, waypoints: np.ndarray) -> float:
    """Energy of a path by eq. (5): ``sum(ds * dw)`` [J]."""
    return path_length(waypoints) * scene.energy.w_per_m
