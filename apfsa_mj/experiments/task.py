"""One run of a bench: plan, verify the path exactly, optionally fly it; one ``runs.csv`` row.

:class:`TaskRunner` runs :class:`~apfsa_mj.experiments.spec.Task` s on a fixed set of
scenes (in a worker process or in the caller's), keeping one planner per configuration.
A run

1. plans with the task's planner and seed;
2. records the planner's verdict (``success``: the one rule, safe at the path's own
   times, :mod:`apfsa_mj.planners.base`) and checks the path against the static
   obstacles with :func:`apfsa_mj.geometry.check_path` (``path_verified``,
   ``path_clearance_m``): ``static_success`` is the paper's verdict, the goal reached
   clear of the static obstacles with the moving spheres ignored; on a scene with
   moving spheres, such a path is checked against them at its own times
   (``movers_clear``); ``retimed`` says whether velocity tuning changed a static
   planner's times, ``arrival_s`` is the plan's arrival time and ``passage_m`` the
   narrowest passage along a successful path
   (:func:`~apfsa_mj.geometry.difficulty.narrowest_passage`);
3. when the task says so, flies it in MuJoCo (:func:`fly_plan`, the bench's one call
   into the flight layer: the flight columns).

An exception in a run becomes a row whose ``reason`` starts with ``"error:"``.
"""

from __future__ import annotations

import dataclasses
import gc
import math
import traceback
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from apfsa_mj.experiments.spec import Task
from apfsa_mj.experiments.table import ERROR_PREFIX, RUN_COLUMNS, flag_cell, float_cell
from apfsa_mj.geometry import check_path
from apfsa_mj.geometry.difficulty import narrowest_passage
from apfsa_mj.geometry.prepared import prepare
from apfsa_mj.planners import get_spec, make_planner
from apfsa_mj.planners.base import PlanResult
from apfsa_mj.planners.plain_steps import load_plain_steps
from apfsa_mj.scene import Scene

__all__ = ["FlightOutcome", "RunOutput", "TaskRunner", "error_row", "fly_plan"]

RunOutput = tuple[dict[str, str], dict[str, Any] | None]
"""What a run gives: its ``runs.csv`` row and, for a representative run, its path
document (the ``plan`` command's JSON format plus ``scenario``, ``config_hash`` and
``path_verified``)."""


@dataclass(frozen=True)
class FlightOutcome:
    """Result of flying one plan in MuJoCo (the flight columns of ``runs.csv``).

    Attributes:
        reached: Whether the UAV reached the goal.
        collided: Whether any contact sensor fired (trees, ground, movers).
        contacts: Number of contact events.
        no_fly_violations: Number of no-fly-zone entries.
        end_reason: Why the flight ended, after the flight mode (``"track: ..."``,
            ``"guide: ..."``).
        min_clearance_m: Smallest clearance along the flight [m] (``inf`` when none
            was measured).
        flight_time_s: Simulated flight time [s].
        quality: ``metrics.json``'s ``flight_quality`` (accelerations, jerk, body
            rate, motors at a limit, lowest height; :mod:`apfsa_mj.flight.quality`).
        energy_paper_j: The paper's energy of the flight (eq. 5) [J].
        energy_rotor_j: The rotor energy by momentum theory [J].

    """

    reached: bool
    collided: bool
    contacts: int
    no_fly_violations: int
    end_reason: str
    min_clearance_m: float
    flight_time_s: float = 0.0
    quality: Mapping[str, float] = field(default_factory=dict)
    energy_paper_j: float = 0.0
    energy_rotor_j: float = 0.0

    def quality_cells(self) -> dict[str, str]:
        """The flight-quality cells of ``runs.csv``."""
        q = self.quality
        return {
            "flight_time_s": float_cell(self.flight_time_s),
            "ref_accel_p99": float_cell(q.get("reference_accel_p99")),
            "ref_accel_max": float_cell(q.get("reference_accel_max")),
            "flown_accel_p99": float_cell(q.get("flown_accel_p99")),
            "flown_accel_max": float_cell(q.get("flown_accel_max")),
            "ref_jerk_p99": float_cell(q.get("reference_jerk_p99")),
            "flown_jerk_p99": float_cell(q.get("flown_jerk_p99")),
            "body_rate_p99": float_cell(q.get("body_rate_p99")),
            "motor_limit_fraction": float_cell(q.get("motor_limit_fraction")),
            "min_height_m": float_cell(q.get("min_height_m")),
            "energy_paper_j": float_cell(self.energy_paper_j),
            "energy_rotor_j": float_cell(self.energy_rotor_j),
        }


def fly_plan(scene: Scene, task: Task, result: PlanResult) -> FlightOutcome | None:
    """Fly one planned run in MuJoCo with the closed-loop runner (``apfsa_mj.flight``).

    This is the bench's one call into the flight layer, made for every run whose task
    says ``fly``. In ``"track"`` mode the UAV tracks ``result``'s path (a failed plan is
    not flown); in ``"guide"`` mode (reactive planners with ``fly_mode="auto"``) the
    planner guides it online from the measured state, seeded with the run's seed.
    Nothing is written to disk and no video is rendered.

    Args:
        scene: The scene.
        task: The run (planner, seed, overrides, ``fly_mode``).
        result: The offline plan of the run.

    Returns:
        The :class:`FlightOutcome`, or None when there is nothing to fly.

    """
    from apfsa_mj.run.fly import fly
    from apfsa_mj.run.spec import RunSpec

    mode = "guide" if task.fly_mode == "auto" and get_spec(task.planner).reactive else "track"
    if mode == "track" and not result.success:
        return None
    spec = RunSpec.build(
        scene,
        task.planner,
        seed=task.seed,
        planner_overrides=task.overrides,
        flight_overrides={"mode": mode},
    )
    flight = fly(spec, plan=result)
    m = flight.metrics
    clearances = [float(v) for v in m["min_clearance_m"].values() if v is not None]
    return FlightOutcome(
        reached=bool(m["reached"]),
        collided=bool(m["collided"]),
        contacts=int(m["contacts"]["total_events"]),
        no_fly_violations=int(m["no_fly_violations"]["total_events"]),
        end_reason=f"{mode}: {m['end_reason']}",
        min_clearance_m=min(clearances) if clearances else math.inf,
        flight_time_s=float(m["flight_time_s"]),
        quality=dict(m.get("flight_quality", {})),
        energy_paper_j=float(m["energy_paper_j"]),
        energy_rotor_j=float(m["energy_rotor_j"]),
    )


def bench_planning_scene(scene: Scene) -> Scene:
    """The scene the bench's planners plan in: ``scene``, over a terrain raised by the floor.

    A flight over a terrain keeps ``min_agl_m`` (the scene's flight setting) above the
    ground and ends as ``below minimum height`` when it sinks lower; guidance plans on
    the terrain raised by it (:func:`~apfsa_mj.flight.view.terrain_lift`). Every
    planner of the bench sees the same raised terrain, so that a path it plans is one
    its flight can follow and all planners are held to the same rule. Without terrain
    the scene is planned as it is (the paper's setting). The verification
    (:func:`~apfsa_mj.geometry.check_path`) stays on the scene itself.
    """
    if scene.terrain is None:
        return scene
    from apfsa_mj.flight.config import scene_flight_config
    from apfsa_mj.flight.view import terrain_lift

    cached = scene.__dict__.get("_bench_planning_scene")
    if isinstance(cached, Scene):
        return cached
    lift = terrain_lift(scene, scene_flight_config(scene).min_agl_m)
    view = (
        dataclasses.replace(scene, terrain=scene.terrain.raised(lift)) if lift > 0.0 else scene
    )
    scene.__dict__["_bench_planning_scene"] = view
    return view


class TaskRunner:
    """Runs tasks on a fixed set of scenes, keeping one planner per configuration."""

    def __init__(self, scenes: Mapping[str, Scene]) -> None:
        """Keep ``scenes`` (by scenario label); planners are made on first use."""
        self.scenes = dict(scenes)
        self.planners: dict[tuple[str, str, str], Any] = {}
        self.prepared: set[str] = set()  # scenarios whose indexes are built (prepare)

    def run(self, task: Task) -> RunOutput:
        """Plan (and fly) one task; an exception becomes an ``error:`` row."""
        try:
            return self._run(task)
        except Exception as err:
            where = traceback.extract_tb(err.__traceback__)[-1]
            message = (
                f"{type(err).__name__}: {err} ({Path(where.filename).name}:{where.lineno})"
            )
            return error_row(task, self.scenes[task.scenario], message), None

    def _run(self, task: Task) -> RunOutput:
        scene = self.scenes[task.scenario]
        key = (task.scenario, task.planner, task.config_hash)
        planner = self.planners.get(key)
        if planner is None:
            view = bench_planning_scene(scene)
            if task.scenario not in self.prepared:  # shared by all: on no planner's clock
                load_plain_steps()
                prepare(scene)
                if view is not scene:
                    prepare(view)
                self.prepared.add(task.scenario)
            planner = make_planner(task.planner, view, task.overrides)
            self.planners[key] = planner
        # The garbage of earlier tasks (a flight's log, another plan) is collected here,
        # not by a full collection on this planner's clock (~0.1 s with a flown
        # mountain scene in memory, against plans of 0.03-0.05 s).
        gc.collect()
        result: PlanResult = planner.plan(seed=task.seed)
        check = check_path(scene, result.waypoints)
        static_success = check.ok and _reaches(result.waypoints, scene.goal_array)
        movers = (
            check_path(scene, result.waypoints, result.times)
            if scene.moving_spheres and static_success
            else None
        )
        tuning = result.extra.get("velocity_tuning")
        budget = task.budget_s
        if budget is None:
            budget = getattr(planner.params, "time_budget_s", None)
        row = _empty_row(task, scene)
        row.update(
            budget_s=float_cell(budget),
            success=flag_cell(result.success),
            reason=result.reason.replace("\n", " "),
            length_m=float_cell(result.length_m),
            planning_time_s=float_cell(result.planning_time_s),
            energy_j=float_cell(result.energy_j),
            sa_escapes=str(int(result.sa_escapes)),
            waypoints=str(len(result.waypoints)),
            path_verified=flag_cell(check.ok),
            path_clearance_m=float_cell(check.min_clearance),
            static_success=flag_cell(static_success),
            movers_clear="" if movers is None else flag_cell(movers.ok),
            retimed="" if not isinstance(tuning, dict) else flag_cell(bool(tuning["retimed"])),
            arrival_s=float_cell(float(result.times[-1])) if result.success else "",
            passage_m=(
                float_cell(narrowest_passage(scene, result.waypoints)) if result.success else ""
            ),
            reproducible=flag_cell(bool(result.extra.get("reproducible", True))),
        )
        flight = fly_plan(scene, task, result) if task.fly else None
        if flight is not None:
            row.update(
                flown="1",
                reached=flag_cell(flight.reached),
                collided=flag_cell(flight.collided),
                contacts=str(int(flight.contacts)),
                no_fly_violations=str(int(flight.no_fly_violations)),
                end_reason=flight.end_reason.replace("\n", " "),
                min_clearance_m=float_cell(flight.min_clearance_m),
                **flight.quality_cells(),
            )
        path = None
        if task.representative:
            path = {
                "scenario": task.scenario,
                "config_hash": task.config_hash,
                "path_verified": bool(check.ok),
                **result.to_json_dict(),
            }
        return row, path


def error_row(task: Task, scene: Scene, message: str) -> dict[str, str]:
    """The row of a run that ended in an error: reason ``"error: " + message`` (one line).

    Used for an exception inside a run and, by an executor, for a run it could not
    complete (its worker process died every time it was tried).
    """
    row = _empty_row(task, scene)
    row["reason"] = f"{ERROR_PREFIX} {message}".replace("\n", " ")
    return row


def _reaches(waypoints: np.ndarray, goal: np.ndarray) -> bool:
    """Whether a path ends at ``goal`` (to 1e-9 m)."""
    w = np.asarray(waypoints, dtype=float).reshape(-1, 3)
    return len(w) > 0 and bool(np.allclose(w[-1], goal, rtol=0.0, atol=1e-9))


def _empty_row(task: Task, scene: Scene) -> dict[str, str]:
    """The row of ``task`` before it ran: its key, the straight line, zero counts."""
    row = dict.fromkeys(RUN_COLUMNS, "")
    row.update(
        scenario=task.scenario,
        planner=task.planner,
        seed=str(task.seed),
        config_hash=task.config_hash,
        label=task.label,
        budget_s=float_cell(task.budget_s),
        success="0",
        straight_line_m=float_cell(scene.straight_line_length),
        sa_escapes="0",
        waypoints="0",
        path_verified="0",
        static_success="0",
        reproducible="1",
        flown="0",
    )
    return row
