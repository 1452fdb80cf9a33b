"""``fly``: plan, fly the quadrotor in MuJoCo, and write the run folder.

This is the main job of apfsa-mj. :func:`fly` plans (for the record, and as the path to
track in ``mode="track"``) in the scene as planning sees it
(:func:`~apfsa_mj.flight.view.planning_view`), flies the closed loop
(:class:`~apfsa_mj.flight.loop.Flight`, whose docstring lists the end reasons) and, with
:class:`~apfsa_mj.run.options.OutputOptions`, writes ``metrics.json``,
``trajectory.csv``, ``run.rrd``, ``video.mp4``, ``plan.json`` and ``scene.json``
(:func:`~apfsa_mj.outputs.run_folder.write_outputs`).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from apfsa_mj.flight.config import FlightConfig, check_mode, scene_flight_config
from apfsa_mj.flight.loop import Flight
from apfsa_mj.flight.result import FlightResult
from apfsa_mj.flight.view import planning_view
from apfsa_mj.outputs.run_folder import write_outputs
from apfsa_mj.planners import make_planner
from apfsa_mj.planners.base import PlanResult
from apfsa_mj.run.options import OutputOptions, RunHooks
from apfsa_mj.scene import Scene
from apfsa_mj.sim.divergence import captured_warnings
from apfsa_mj.sim.rendering import VideoConfig


def fly(
    scene: Scene,
    planner: str = "apfsa",
    *,
    seed: int = 0,
    config: FlightConfig | None = None,
    overrides: Mapping[str, Any] | None = None,
    plan: PlanResult | None = None,
    outputs: OutputOptions | None = None,
    hooks: RunHooks | None = None,
) -> FlightResult:
    """Fly ``scene`` with ``planner`` in MuJoCo and measure what happened.

    Args:
        scene: The scene.
        planner: Registered planner name.
        seed: Seed of the planner and of everything random in the run (the gusts and
            the sensor noise of ``scene.disturbances``).
        config: Flight settings; None is ``FlightConfig()`` with the scene's
            ``"flight"`` section applied (:func:`scene_flight_config`). A given config is
            used as it is.
        overrides: Planner parameter overrides.
        plan: A plan computed earlier (skips planning); must be for this scene (and
            its safety margin).
        outputs: The run folder to write (and whether with a video); None writes
            nothing.
        hooks: Progress and stop-request callbacks.

    Returns:
        The :class:`~apfsa_mj.flight.result.FlightResult` (with ``files`` and
        ``out_dir`` filled when a run folder was written).

    Raises:
        UnknownNameError: For an unknown planner.
        ConfigError: For bad settings or overrides, or ``mode="guide"`` with a planner
            that cannot guide online.
    """
    hooks = hooks or RunHooks()
    video_config = outputs.video_config if outputs is not None else VideoConfig()
    with captured_warnings() as warnings:
        cfg = config if config is not None else scene_flight_config(scene)
        check_mode(planner, cfg.mode)
        started = time.perf_counter()
        planning_scene = planning_view(scene, cfg)
        if plan is None:
            plan = make_planner(planner, planning_scene, overrides).plan(seed)
        flight = Flight(
            scene,
            planner,
            plan,
            cfg,
            seed=seed,
            overrides=overrides,
            planning_scene=planning_scene,
            render_size=(video_config.width, video_config.height),
        )
        flight.run(progress=hooks.progress, stop_requests=hooks.stop_requests)
        result = flight.finish(warnings, started=started)
        if outputs is not None:
            write_outputs(
                result,
                scene,
                flight.sim,
                Path(outputs.out_dir),
                video=outputs.video,
                video_config=outputs.video_config,
                video_progress=hooks.video_progress,
                stop_requests=hooks.stop_requests,
            )
    return result
