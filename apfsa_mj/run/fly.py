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
from pathlib import Path

from apfsa_mj.flight.loop import Flight
from apfsa_mj.flight.result import FlightResult
from apfsa_mj.flight.view import planning_view
from apfsa_mj.outputs.run_folder import prepare_run_folder, write_outputs
from apfsa_mj.planners import make_planner
from apfsa_mj.planners.base import PlanResult
from apfsa_mj.run.options import RunHooks
from apfsa_mj.run.spec import RunSpec
from apfsa_mj.sim.divergence import captured_warnings
from apfsa_mj.sim.rendering import VideoConfig


def fly(
    spec: RunSpec, *, plan: PlanResult | None = None, hooks: RunHooks | None = None
) -> FlightResult:
    """Fly the run ``spec`` describes in MuJoCo and measure what happened.

    Args:
        spec: The run (:meth:`RunSpec.build` checks it): scene, planner and its
            overrides, seed, flight settings and the run folder to write.
        plan: A plan computed earlier (skips planning); it must be for this scene as
            planning sees it (:func:`~apfsa_mj.flight.view.planning_view`).
        hooks: Progress and stop-request callbacks.

    Returns:
        The :class:`~apfsa_mj.flight.result.FlightResult` (with ``files`` and
        ``out_dir`` filled when a run folder was written).

    Raises:
        ConfigError: When the run folder cannot be created or written (before flying).
    """
    hooks = hooks or RunHooks()
    outputs = spec.outputs
    if outputs is not None:
        prepare_run_folder(Path(outputs.out_dir))
    video_config = outputs.video_config if outputs is not None else VideoConfig()
    scene, cfg, overrides = spec.scene, spec.flight, dict(spec.planner_overrides)
    with captured_warnings() as warnings:
        started = time.perf_counter()
        planning_scene = planning_view(scene, cfg)
        if plan is None:
            plan = make_planner(spec.planner, planning_scene, overrides).plan(spec.seed)
        flight = Flight(
            scene,
            spec.planner,
            plan,
            cfg,
            seed=spec.seed,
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
