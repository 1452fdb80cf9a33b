"""Write the files of a flight into its run folder.

``recordings/<run-id>/`` gets, in this order (each written atomically):

* ``scene.json`` and ``plan.json``: what was flown, to reproduce the run;
* ``trajectory.csv``: one row per control step (``t,x,y,z,...``);
* ``run.rrd``: the Rerun recording;
* ``video.mp4``: the offscreen render (unless disabled or interrupted);
* ``metrics.json``: last, listing the files that were written.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from apfsa_mj.exceptions import ConfigError
from apfsa_mj.flight.metrics import clearance_series
from apfsa_mj.flight.result import FlightResult
from apfsa_mj.io import atomic_write_text
from apfsa_mj.outputs.recording import write_recording
from apfsa_mj.outputs.video import write_video
from apfsa_mj.scene import Scene
from apfsa_mj.sim.rendering import VideoConfig, flight_frames, frame_indices
from apfsa_mj.sim.simulation import Simulation


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def prepare_run_folder(out: Path, option: str = "--out") -> None:
    """Create the run folder ``out`` (and missing parents) and prove it writable.

    Called before a flight, so that an unwritable folder costs nothing.

    Raises:
        ConfigError: When it cannot be created or written (the message names ``option``);
            whatever this call created is removed again.
    """
    created: list[Path] = []
    probe = out
    while not probe.exists() and probe.parent != probe:
        created.append(probe)
        probe = probe.parent
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=".write-test.", dir=out)
        os.close(fd)
        os.unlink(name)
    except OSError as err:
        for folder in created:  # deepest first
            try:
                folder.rmdir()
            except OSError:
                break
        reason = err.strerror or type(err).__name__
        raise ConfigError(f"{option} {out}: cannot write there ({reason})") from None


def write_json(path: Path, data: Any) -> None:
    """Write ``data`` as indented JSON (atomically)."""
    atomic_write_text(path, json.dumps(data, indent=2, default=_json_default) + "\n")


def time_series(scene: Scene, result: FlightResult) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The plots of ``run.rrd``: speed, altitude, clearance, motors, SA temperature, energy."""
    log = result.log
    clear = clearance_series(scene, log)
    step = np.linalg.norm(np.diff(log.position, axis=0), axis=1) if len(log) > 1 else np.zeros(0)
    flown = np.concatenate([[0.0], np.cumsum(step)]) if len(log) else np.zeros(0)
    series: dict[str, tuple[np.ndarray, np.ndarray]] = {
        "speed": (log.t, log.speed),
        "altitude": (log.t, log.position[:, 2]),
        "motors": (log.t, log.motor),
        "energy_paper_j": (log.t, flown * scene.energy.w_per_m),
    }
    if log.agl is not None:
        series["height_above_ground"] = (log.t, log.agl)
    for name, values in clear.items():
        if np.isfinite(values).any():
            series[f"clearance_{name}"] = (log.t, values)
    if len(log.guidance_t):
        series["sa_temperature"] = (log.guidance_t, log.temperature)
    return series


def write_outputs(
    result: FlightResult,
    scene: Scene,
    sim: Simulation,
    out_dir: Path,
    *,
    video: bool = True,
    video_config: VideoConfig | None = None,
    video_progress: Callable[[int, int], None] | None = None,
    stop_requests: Callable[[], int] | None = None,
) -> None:
    """Write every file of the run into ``out_dir`` and fill ``result.files``.

    Args:
        result: The flight (its ``metrics`` get ``files`` and ``video_note``).
        scene: The scene flown.
        sim: The simulation it was flown in (its model renders the video).
        out_dir: The run folder (created with its parents).
        video: Render ``video.mp4``.
        video_config: Video settings.
        video_progress: Called as ``(frames done, frames total)`` while rendering.
        stop_requests: Returns how many times the user asked to stop. When it grows
            while the video renders, the video is closed with the frames rendered so
            far; ``metrics.json`` says so in ``video_note``.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    files = result.files
    files["scene"] = out_dir / "scene.json"
    write_json(files["scene"], scene.to_dict())
    files["plan"] = out_dir / "plan.json"
    write_json(files["plan"], result.plan.to_json_dict())
    files["trajectory"] = out_dir / "trajectory.csv"
    result.log.write_csv(str(files["trajectory"]))
    files["recording"] = write_recording(
        out_dir / "run.rrd",
        scene,
        result.log,
        planned_path=result.plan.waypoints,
        series=time_series(scene, result),
        recording_id=out_dir.name,
    )
    video_note: str | None = None
    if video:
        cfg = video_config or VideoConfig()
        frames = [0, 0]
        requests_before = stop_requests() if stop_requests is not None else 0

        def stop_video() -> bool:
            return stop_requests is not None and stop_requests() > requests_before

        def count(done: int, total: int) -> None:
            frames[:] = [done, total]
            if video_progress is not None:
                video_progress(done, total)

        replay = flight_frames(
            sim.model, result.log, cfg, sim.mover_mocap_ids, result.plan.waypoints, scene=scene
        )
        with contextlib.closing(replay):
            files["video"] = write_video(
                replay,
                out_dir / "video.mp4",
                shape=cfg.frame_size,
                fps=cfg.fps,
                total=len(frame_indices(result.log.t, cfg.fps)),
                progress=count,
                should_stop=stop_video,
            )
        if frames[0] < frames[1]:
            video_note = f"video stopped early: {frames[0]} of {frames[1]} frames"
    result.out_dir = out_dir
    result.metrics["files"] = {kind: path.name for kind, path in files.items()}
    result.metrics["video_note"] = video_note
    files["metrics"] = out_dir / "metrics.json"
    write_json(files["metrics"], result.metrics)
