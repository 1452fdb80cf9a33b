"""The numbers of a flight: what ``metrics.json`` holds, computed from the flight log.

Contact and no-fly counts come from MuJoCo's sensors (through the simulation's
per-obstacle counters); clearances are the exact geometric clearance of the logged UAV
centre (minus ``uav_radius``) to each obstacle class, the moving spheres taken at their
logged positions.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from apfsa_mj.flight.config import FlightConfig
from apfsa_mj.flight.log import FlightLog
from apfsa_mj.flight.quality import FlightQuality
from apfsa_mj.geometry import (
    nearest_sphere_distance,
    nearest_tree_distance,
    sphere_distance,
)
from apfsa_mj.geometry.terrain import terrain_index
from apfsa_mj.outcomes import REACHED
from apfsa_mj.planners import PLANNERS, resolve_params
from apfsa_mj.planners.base import PlanResult
from apfsa_mj.scene import Scene
from apfsa_mj.version import __version__

# Keys of metrics.json that depend on the wall clock (everything else is reproducible).
WALL_CLOCK_KEYS = ("wall_time_s", "loop_wall_time_s", "real_time_factor", "planning_time_s")


def clearance_series(
    scene: Scene, log: FlightLog, terrain_horizon: float = 50.0
) -> dict[str, np.ndarray]:
    """Per-row clearance of the UAV to each obstacle class [m] (``inf`` for empty classes).

    With terrain also ``"terrain"``: the exact clearance to its surface, capped at
    ``terrain_horizon`` [m] (exact below it; the rows higher up cost one bound each).

    Returns:
        ``{"trees", "no_fly", "movers"}`` (and ``"terrain"``) -> arrays of shape (N,).
    """
    p = log.position
    r = scene.uav_radius
    n = len(p)
    out = {name: np.full(n, math.inf) for name in ("trees", "no_fly", "movers")}
    if n == 0:
        return out
    # From the obstacles near each stretch of the flight (exactly the all-obstacle
    # minima), so a long flight through a big forest costs what its length does.
    if scene.cylinders:
        out["trees"] = nearest_tree_distance(scene, p) - r
    if scene.spheres:
        out["no_fly"] = nearest_sphere_distance(scene, p) - r
    if scene.moving_spheres:
        # Each row against the movers where they were at that row's time.
        d = sphere_distance(p, log.mover_positions, scene.mover_radii)
        out["movers"] = d.min(axis=1) - r
    index = terrain_index(scene)
    if index is not None:
        out["terrain"] = index.points_distance(p, terrain_horizon + r) - r
    return out


def _finite_or_none(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def _nonzero(prefix: str, values: np.ndarray) -> dict[str, int]:
    return {f"{prefix}{i}": int(v) for i, v in enumerate(values) if v}


def flight_metrics(
    *,
    scene: Scene,
    log: FlightLog,
    plan: PlanResult,
    planner: str,
    seed: int,
    config: FlightConfig,
    end_reason: str | None,
    counts: Any,
    rotor_power_w: np.ndarray,
    divergence: str,
    sa_escapes: int,
    loop_wall_s: float,
    total_wall_s: float,
    overrides: dict[str, Any],
    disturbance_effects: dict[str, Any] | None = None,
    quality: FlightQuality | None = None,
) -> dict[str, Any]:
    """Assemble ``metrics.json``.

    Args:
        scene: The scene flown.
        log: The flight log.
        plan: The planner's offline result.
        planner: Planner name; a name the registry does not have (a policy flying
            through :mod:`apfsa_mj.envs`) is reported with ``planner_params`` None.
        seed: Seed of the run.
        config: The flight's settings.
        end_reason: Why the run ended.
        counts: The simulation's :class:`~apfsa_mj.sim.simulation.ViolationCounts`.
        rotor_power_w: Estimated rotor power per control row [W].
        divergence: The simulation's divergence message ("" if none).
        sa_escapes: SA escapes started by the online guidance.
        loop_wall_s: Wall time of the control loop [s].
        total_wall_s: Wall time of planning plus flight [s].
        overrides: Planner overrides given by the caller.
        disturbance_effects: What the disturbances did (largest wind force, mean air
            speed, RMS position error seen, nominal and true mass), reported as
            ``disturbances``; the configured disturbances (``scene.disturbances``) are
            reported in ``configuration.disturbances``.
        quality: The flight-quality figures (:mod:`apfsa_mj.flight.quality`), reported
            as ``flight_quality`` beside the flight's ``floor_m``; None leaves both out.

    Returns:
        A JSON-ready dict.
    """
    clear = clearance_series(scene, log)
    t = log.t
    sim_time = float(t[-1] - t[0]) if len(t) else 0.0
    flown = log.flown_length
    rotor_energy = float(np.trapezoid(rotor_power_w, t)) if len(t) > 1 else 0.0
    tree_events = counts.tree_events
    mover_events = counts.mover_events
    collided = bool(counts.collision_events > 0)
    params = resolve_params(planner, scene, overrides) if planner in PLANNERS else None
    return {
        "reached": end_reason == REACHED,
        "end_reason": end_reason,
        "collided": collided,
        "contacts": {
            "total_events": int(counts.collision_events),
            "trees": _nonzero("tree_", tree_events),
            "ground": int(counts.ground_events),
            "movers": _nonzero("mover_", mover_events),
            "tree_steps": int(counts.tree_steps.sum()),
            "ground_steps": int(counts.ground_steps),
            "mover_steps": int(counts.mover_steps.sum()),
            **({} if scene.terrain is None else {
                "terrain": int(counts.terrain_events),
                "terrain_steps": int(counts.terrain_steps),
            }),
        },
        "no_fly_violations": {
            "total_events": int(counts.no_fly_events.sum()),
            "spheres": _nonzero("nofly_", counts.no_fly_events),
            "steps": int(counts.no_fly_steps.sum()),
        },
        "out_of_bounds_events": int(counts.out_of_bounds_events),
        "min_clearance_m": {
            name: _finite_or_none(float(values.min()) if len(values) else math.inf)
            for name, values in clear.items()
        },
        "min_altitude_m": float(log.position[:, 2].min()) if len(t) else None,
        **({} if log.agl is None else {
            "min_height_above_ground_m": float(log.agl.min()) if len(t) else None,
        }),
        "planned_length_m": plan.length_m,
        "plan_success": bool(plan.success),
        "plan_reason": plan.reason,
        "planning_time_s": plan.planning_time_s,
        "flown_length_m": flown,
        "straight_line_m": scene.straight_line_length,
        "flight_time_s": sim_time,
        "final_distance_to_goal_m": (
            float(np.linalg.norm(log.position[-1] - scene.goal_array)) if len(t) else None
        ),
        "energy_paper_j": flown * scene.energy.w_per_m,
        "energy_budget_j": scene.energy.w_max,
        "energy_rotor_j": rotor_energy,
        **({} if quality is None else {
            "floor_m": config.floor(scene),
            "flight_quality": quality.to_dict(),
        }),
        "sa_escapes": int(sa_escapes),
        "plan_sa_escapes": int(plan.sa_escapes),
        "sim_time_s": sim_time,
        "wall_time_s": total_wall_s,
        "loop_wall_time_s": loop_wall_s,
        "real_time_factor": sim_time / loop_wall_s if loop_wall_s > 0 else None,
        "control_steps": len(t),
        "divergence": divergence or None,
        "disturbances": {
            "summary": scene.disturbances.describe(),
            **(disturbance_effects or {}),
        },
        "seed": int(seed),
        "scene": scene.name,
        "planner": planner,
        "configuration": {
            "flight": dataclasses.asdict(config),
            "planner_params": dataclasses.asdict(params) if params is not None else None,
            "planner_overrides": overrides,
            "disturbances": scene.disturbances.to_dict(),
        },
        "versions": _versions(),
    }


def _versions() -> dict[str, str]:
    from apfsa_mj.sim import mujoco_version

    return {"apfsa_mj": __version__, "mujoco": mujoco_version(), "numpy": np.__version__}


def reproducible_view(metrics: dict[str, Any]) -> dict[str, Any]:
    """``metrics`` without the wall-clock fields, for comparing two runs."""
    return {k: v for k, v in metrics.items() if k not in WALL_CLOCK_KEYS}
