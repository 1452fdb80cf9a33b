"""Offscreen video of a flight: replay the logged states through ``mujoco.Renderer``.

Rendering happens after the flight, from the logged ``qpos`` and mover positions, so
the control loop never waits for the renderer and an interrupted flight can still be
rendered. Frames are written with mediapy, using imageio-ffmpeg's binary when the system
has no ``ffmpeg``.
"""

from __future__ import annotations

import itertools
import os
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from apfsa_mj.config import require
from apfsa_mj.flight.log import FlightLog

CAMERA_LAYOUTS = ("side-by-side", "chase", "overview")


@dataclass(frozen=True)
class VideoConfig:
    """How the video is rendered.

    Attributes:
        width: Width of one camera view [px] (>= 640 for the default 640x480).
        height: Height of one camera view [px].
        fps: Frames per second of the video [1/s]; frames are sampled from the log at
            this rate of simulation time, so the video plays in real time.
        layout: ``"side-by-side"`` (chase camera left, overview right), ``"chase"`` or
            ``"overview"``.
        path_px: Width of the flown path drawn in the overview [px] (the planned path
            is drawn thinner, translucent).
        marker_radius: Radius of the UAV marker drawn in the overview [m].
        max_path_points: Each drawn path is decimated to at most this many points.
    """

    width: int = 640
    height: int = 480
    fps: int = 25
    layout: str = "side-by-side"
    path_px: float = 5.0
    marker_radius: float = 2.0
    max_path_points: int = 80

    def __post_init__(self) -> None:
        require(self.width >= 16 and self.height >= 16, "video: width and height must be >= 16")
        require(1 <= self.fps <= 240, "video: fps must be in [1, 240]")
        require(self.layout in CAMERA_LAYOUTS, f"video: layout must be one of {CAMERA_LAYOUTS}")
        require(self.path_px > 0, "video: path_px must be > 0")
        require(self.max_path_points >= 2, "video: max_path_points must be >= 2")

    @property
    def cameras(self) -> tuple[str, ...]:
        """Camera names (see :mod:`apfsa_mj.constants`) in the order they are tiled."""
        from apfsa_mj.constants import CHASE_CAMERA, OVERVIEW_CAMERA

        if self.layout == "side-by-side":
            return (CHASE_CAMERA, OVERVIEW_CAMERA)
        return (CHASE_CAMERA,) if self.layout == "chase" else (OVERVIEW_CAMERA,)

    @property
    def frame_size(self) -> tuple[int, int]:
        """``(height, width)`` of a video frame [px]."""
        return self.height, self.width * len(self.cameras)


def frame_indices(t: np.ndarray, fps: int) -> np.ndarray:
    """Indices of the log rows shown at ``0, 1/fps, 2/fps, ...`` seconds of sim time."""
    if len(t) == 0:
        return np.zeros(0, dtype=int)
    times = np.arange(t[0], t[-1] + 1e-9, 1.0 / fps)
    return np.clip(np.searchsorted(t, times - 1e-9), 0, len(t) - 1)


def _decimate(points: np.ndarray, max_points: int) -> np.ndarray:
    """At most ``max_points`` of a polyline, first and last kept."""
    if len(points) <= max_points:
        return points
    idx = np.unique(np.linspace(0, len(points) - 1, max_points).round().astype(int))
    return points[idx]


def _add_polyline(scene: object, points: np.ndarray, rgba: np.ndarray, width: float) -> None:
    """Append a polyline to an ``mjvScene`` as line connectors ``width`` pixels wide.

    Lines render about twice as fast as capsules on Mesa's software rasteriser.
    """
    import mujoco

    scn: mujoco.MjvScene = scene
    for a, b in itertools.pairwise(points):
        if scn.ngeom >= scn.maxgeom:
            return
        geom = scn.geoms[scn.ngeom]
        mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_LINE, np.zeros(3), np.zeros(3),
                            np.zeros(9), rgba)
        mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_LINE, width, a, b)
        scn.ngeom += 1


def _add_marker(scene: object, position: np.ndarray, rgba: np.ndarray, radius: float) -> None:
    """Append a sphere marker to an ``mjvScene`` (if there is room)."""
    import mujoco

    scn: mujoco.MjvScene = scene
    if scn.ngeom < scn.maxgeom:
        mujoco.mjv_initGeom(scn.geoms[scn.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE,
                            np.array([radius, 0.0, 0.0]), np.asarray(position, dtype=float),
                            np.eye(3).ravel(), rgba)
        scn.ngeom += 1


def configure_ffmpeg() -> None:
    """Point mediapy at an ffmpeg binary (the system's, else imageio-ffmpeg's)."""
    import mediapy

    if shutil.which("ffmpeg") is None:
        import imageio_ffmpeg

        mediapy.set_ffmpeg(imageio_ffmpeg.get_ffmpeg_exe())


def render_video(
    model: object,
    log: FlightLog,
    path: str | os.PathLike[str],
    config: VideoConfig | None = None,
    mover_mocap_ids: Sequence[int] = (),
    planned_path: np.ndarray | None = None,
    progress: Callable[[int, int], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> Path:
    """Render ``log`` with ``model``'s cameras and write an MP4 (atomically).

    Args:
        model: The ``mujoco.MjModel`` the flight ran in.
        log: The flight (its ``qpos`` and ``mover_positions`` are replayed).
        path: Target ``.mp4`` path.
        config: Video settings.
        mover_mocap_ids: Mocap index of each moving sphere, in scene order.
        planned_path: Planned waypoints (M, 3) [m], drawn in yellow; the path flown so far
            is drawn in blue.
        progress: Called as ``progress(done, total)`` after each frame.
        should_stop: Polled before each frame; when it returns True the video is closed
            with the frames rendered so far (a shorter, valid file).

    Returns:
        The written path.
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    import mediapy
    import mujoco

    from apfsa_mj.constants import OVERVIEW_CAMERA

    cfg = config or VideoConfig()
    configure_ffmpeg()
    m: mujoco.MjModel = model
    data = mujoco.MjData(m)
    rows = frame_indices(log.t, cfg.fps)
    target = Path(path)
    tmp = target.with_name(f".{target.name}.tmp.mp4")
    renderer = mujoco.Renderer(m, height=cfg.height, width=cfg.width)
    planned = (
        _decimate(np.asarray(planned_path, dtype=float), cfg.max_path_points)
        if planned_path is not None and len(planned_path) > 1
        else None
    )
    yellow = np.array([1.0, 0.8, 0.0, 0.8], dtype=np.float32)
    blue = np.array([0.1, 0.45, 1.0, 1.0], dtype=np.float32)
    try:
        with mediapy.VideoWriter(tmp, shape=cfg.frame_size, fps=cfg.fps) as writer:
            for done, row in enumerate(rows, start=1):
                if should_stop is not None and should_stop() and done > 1:
                    break
                data.qpos[:] = log.qpos[row]
                for k, mocap in enumerate(mover_mocap_ids):
                    data.mocap_pos[mocap] = log.mover_positions[row, k]
                mujoco.mj_forward(m, data)
                tiles = []
                flown = _decimate(log.position[: row + 1], cfg.max_path_points)
                for camera in cfg.cameras:
                    renderer.update_scene(data, camera=camera)
                    if camera == OVERVIEW_CAMERA:  # the chase camera flies on the path
                        if planned is not None:
                            _add_polyline(renderer.scene, planned, yellow, 0.6 * cfg.path_px)
                        if len(flown) > 1:
                            _add_polyline(renderer.scene, flown, blue, cfg.path_px)
                        _add_marker(renderer.scene, log.position[row], blue, cfg.marker_radius)
                    tiles.append(renderer.render())
                writer.add_image(np.concatenate(tiles, axis=1))
                if progress is not None:
                    progress(done, len(rows))
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    finally:
        renderer.close()
    os.replace(tmp, target)
    return target
