"""Helpers for closed-loop tests: small inline scenes, a straight 'plan', a PD flight loop."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from apfsa_mj.flight.log import FlightLog, FlightRecorder
from apfsa_mj.planners.base import PlanResult, timed_path
from apfsa_mj.scene import Cylinder, MovingSphere, Scene, Sphere, validated
from apfsa_mj.sim.monitor import StepStatus
from apfsa_mj.sim.simulation import Simulation
from controllers.cascaded_pd import CascadedPD, Reference

# Physics steps per controller update: 0.005 s physics, 100 Hz control.
STEPS_PER_CONTROL = 2


def open_scene(
    start: Sequence[float] = (0.0, 0.0, 5.0),
    cylinders: Sequence[Cylinder] = (),
    spheres: Sequence[Sphere] = (),
    movers: Sequence[MovingSphere] = (),
) -> Scene:
    """A validated 100 x 100 x 20 m box centred on the origin."""
    return validated(
        Scene(
            bounds=((-50.0, -50.0, 0.0), (50.0, 50.0, 20.0)),
            uav_radius=0.3,
            start=tuple(start),  # type: ignore[arg-type]
            goal=(40.0, 0.0, 5.0),
            cylinders=tuple(cylinders),
            spheres=tuple(spheres),
            moving_spheres=tuple(movers),
            name="test",
        )
    )


def corridor(**fields: object) -> Scene:
    """A validated 60 m corridor from (5, 10, 3) to (55, 10, 3), with ``fields`` replaced."""
    base: dict[str, object] = {
        "name": "corridor",
        "bounds": ((0.0, 0.0, 0.0), (60.0, 20.0, 10.0)),
        "uav_radius": 0.3,
        "start": (5.0, 10.0, 3.0),
        "goal": (55.0, 10.0, 3.0),
    }
    return validated(Scene(**{**base, **fields}))  # type: ignore[arg-type]


def straight_plan(scene: Scene) -> PlanResult:
    """A 'planner' that flies straight at the goal, whatever is in the way."""
    waypoints = np.array([scene.start, scene.goal])
    return PlanResult(
        planner="straight",
        success=True,
        reason="reached goal",
        waypoints=waypoints,
        times=timed_path(waypoints, scene.speed.max),
        planning_time_s=0.0,
        energy_j=0.0,
    )


@dataclass(frozen=True)
class RecordedRun:
    """A flight written to a run folder (the ``recorded`` fixture of conftest.py)."""

    out: Path
    metrics: dict[str, Any]
    scene: Scene


@dataclass
class FlightRecord:
    """What a flight did, one row per controller update."""

    t: np.ndarray
    position: np.ndarray
    reference: np.ndarray
    ctrl: np.ndarray
    applied_ctrl: np.ndarray
    status: list[StepStatus]


def fly(
    sim: Simulation,
    reference: Callable[[float], Reference],
    duration: float,
    controller: CascadedPD | None = None,
) -> FlightRecord:
    """Fly the PD controller for ``duration`` seconds from the current state."""
    ctl = controller or CascadedPD(sim.vehicle, period_s=STEPS_PER_CONTROL * sim.timestep)
    rows = round(duration / (STEPS_PER_CONTROL * sim.timestep))
    t, pos, ref, ctrl, applied, status = [], [], [], [], [], []
    for _ in range(rows):
        now = sim.time
        target = reference(now)
        u = ctl.update(sim.state(), target)
        sim.set_motors(u)
        t.append(now)
        pos.append(sim.position)
        ref.append(np.asarray(target.position, dtype=float))
        ctrl.append(u)
        applied.append(sim.motors)
        status.append(sim.step(STEPS_PER_CONTROL))
    return FlightRecord(
        np.array(t), np.array(pos), np.array(ref), np.array(ctrl), np.array(applied), status
    )


def line_log(
    sim: Simulation,
    start: Sequence[float],
    velocity: Sequence[float],
    rows: int,
    period_s: float = 0.01,
    guidance_every: int = 4,
    escape_ticks: Sequence[int] = (),
) -> FlightLog:
    """A log of a level flight at constant ``velocity`` [m/s] from ``start`` [m].

    Each row's ``qpos`` is the simulation's hover keyframe moved to the row's position;
    a guidance tick every ``guidance_every`` rows has made-up forces, the ticks listed
    in ``escape_ticks`` started an SA escape.
    """
    recorder = FlightRecorder(nq=sim.model.nq, n_movers=len(sim.scene.moving_spheres))
    p0, v = np.asarray(start, dtype=float), np.asarray(velocity, dtype=float)
    for k in range(rows):
        t = k * period_s
        p = p0 + v * t
        sim.reset(p.tolist())
        if k % guidance_every == 0:
            tick = k // guidance_every
            recorder.guidance_tick(
                t,
                np.array([1.0, 0.0, 0.0]),
                np.array([0.0, 0.5, 0.0]),
                np.array([1.0, 0.5, 0.0]),
                10.0 - tick,
                tick in escape_ticks,
            )
        recorder.control_step(
            t,
            p,
            v,
            (1.0, 0.0, 0.0, 0.0),
            (0.0, 0.0, 0.0),
            sim.motors,
            p,
            v,
            0.0,
            (0, 0, 0, 0, 0),
            sim.mover_positions(),
            sim.qpos(),
        )
    return recorder.finish()


def wide_forest() -> Scene:
    """A 600 m forest of 900 trees: wider than a video's overview span (it follows the UAV)."""
    from apfsa_mj.scenarios.forest import ForestConfig, make_forest

    return make_forest(2, ForestConfig(size=(600.0, 600.0, 20.0), goal=(590.0, 590.0, 6.0),
                                       trees=900, no_fly=0))


DrawnGeom = tuple[int, np.ndarray, np.ndarray, int]  # type, pos, size, dataid


def drawn_obstacles(
    scene: Scene, model: Any, camera: str, config: Any, tiles: Any = None,
    at: Sequence[float] = (300.0, 300.0, 5.0),
) -> tuple[list[DrawnGeom], np.ndarray, float]:
    """What ``draw_obstacles`` adds for ``camera`` of ``model`` (a culled world's, or its
    render model with ``tiles``) with the UAV at ``at``: each geom's type, position,
    size and data id; the camera's position; the pixels across the image per metre at
    1 m from it (``config``: a ``VideoConfig``)."""
    import math

    import mujoco

    from apfsa_mj import constants
    from apfsa_mj.sim.rendering import draw_obstacles

    data = mujoco.MjData(model)
    joint = model.joint(constants.UAV_PREFIX + constants.UAV_FREEJOINT)
    data.qpos[int(joint.qposadr[0]) : int(joint.qposadr[0]) + 3] = at
    mujoco.mj_forward(model, data)
    renderer = mujoco.Renderer(model, height=config.height, width=config.width)
    try:
        renderer.update_scene(data, camera=camera)
        first = renderer.scene.ngeom
        drawn = draw_obstacles(renderer.scene, model, data, scene, camera,
                               config.width / config.height, config, tiles=tiles)
        geoms = [renderer.scene.geoms[g] for g in range(first, renderer.scene.ngeom)]
        found = [(int(g.type), np.array(g.pos), np.array(g.size), int(g.dataid)) for g in geoms]
        assert len(found) == drawn
    finally:
        renderer.close()
    cam = model.camera(camera).id
    fovy = math.radians(float(model.cam_fovy[cam]))
    return found, data.cam_xpos[cam].copy(), config.height / (2.0 * math.tan(0.5 * fovy))
