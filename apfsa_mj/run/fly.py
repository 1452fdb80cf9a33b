"""``fly``: plan, fly the quadrotor in MuJoCo, and write the run folder.

This is the main job of apfsa-mj. :func:`fly` plans (for the record, and as the path to
track in ``mode="track"``) in the scene as planning sees it
(:func:`~apfsa_mj.flight.view.planning_view`), flies the closed loop
(:class:`~apfsa_mj.flight.loop.Flight`, whose docstring lists the end reasons) and, with
:class:`~apfsa_mj.run.options.OutputOptions`, writes ``metrics.json``,
``trajectory.csv``, ``run.rrd``, ``video.mp4``, ``plan.json`` and ``scene.json``
(:func:`~apfsa_mj.outputs.run_folder.write_outputs`) into a run folder it owns from
before the flight to the end (:func:`~apfsa_mj.outputs.run_folder.claim_run_folder`:
locked, written aside and swapped in whole).
"""

from __future__ import annotations

import time
from pathlib import Path

from apfsa_mj.exceptions import OutputError
from apfsa_mj.flight.loop import Flight
from apfsa_mj.flight.result import FlightResult
from apfsa_mj.flight.view import planning_view
from apfsa_mj.outputs.run_folder import RunFolder, claim_run_folder, write_outputs
from apfsa_mj.planners import make_planner
from apfsa_mj.planners.base import PlanResult
from apfsa_mj.run.options import RunHooks
from apfsa_mj.run.spec import RunSpec
from apfsa_mj.sim.divergence import captured_warnings
from apfsa_mj.sim.rendering import VideoConfig


class RunFilesError(OutputError):
    """The flight ran but its run folder could not be written (a full disk, ...).

    The earlier content of the run folder is left as it was and nothing of this run is
    left behind. ``result`` is the flight, so a caller can still report it.
    """

    def __init__(self, message: str, result: FlightResult, errno: int | None = None) -> None:
        super().__init__(message, errno)
        self.result = result


def fly(
    spec: RunSpec,
    *,
    plan: PlanResult | None = None,
    hooks: RunHooks | None = None,
    run_folder: RunFolder | None = None,
) -> FlightResult:
    """Fly the run ``spec`` describes in MuJoCo and measure what happened.

    Args:
        spec: The run (:meth:`RunSpec.build` checks it): scene, planner and its
            overrides, seed, flight settings and the run folder to write.
        plan: A plan computed earlier (skips planning); it must be for this scene as
            planning sees it (:func:`~apfsa_mj.flight.view.planning_view`).
        hooks: Progress and stop-request callbacks.
        run_folder: The run folder of ``spec.outputs``, already claimed by the caller
            (:func:`~apfsa_mj.outputs.run_folder.claim_run_folder`); None claims it
            here, before the flight.

    Returns:
        The :class:`~apfsa_mj.flight.result.FlightResult` (with ``files`` and
        ``out_dir`` filled when a run folder was written).

    Raises:
        OutputError: When the run folder cannot be claimed (before flying: another run
            writes it, it holds other files, it cannot be written).
        RunFilesError: When the flight ran but its files could not be written.
    """
    if spec.outputs is None or run_folder is not None:
        return _fly(spec, plan, hooks or RunHooks(), run_folder)
    with claim_run_folder(Path(spec.outputs.out_dir)) as folder:
        return _fly(spec, plan, hooks or RunHooks(), folder)


def _fly(
    spec: RunSpec, plan: PlanResult | None, hooks: RunHooks, folder: RunFolder | None
) -> FlightResult:
    outputs = spec.outputs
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
        if outputs is not None and folder is not None:
            try:
                write_outputs(
                    result,
                    scene,
                    flight.sim,
                    folder.staging,
                    video=outputs.video,
                    video_config=outputs.video_config,
                    video_progress=hooks.video_progress,
                    stop_requests=hooks.stop_requests,
                    run_id=folder.path.name,
                )
                folder.commit()
            except OutputError as err:
                result.files.clear()
                result.out_dir = None
                reason = str(err).replace(str(folder.staging), str(folder.path))
                raise RunFilesError(
                    f"{reason}; the flight's files were not written and {folder.path} is as "
                    "it was", result, err.errno,
                ) from None
            result.out_dir = folder.path
            for kind, path in list(result.files.items()):
                result.files[kind] = folder.path / path.name
    return result
