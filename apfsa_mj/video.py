"""Offscreen video of a flight: replay the logged states through ``mujoco.Renderer``.

Rendering happens after the flight, from the logged ``qpos`` and mover positions, so
the control loop never waits for the renderer and an interrupted flight can still be
rendered. Frames are written with mediapy, using imageio-ffmpeg's binary when the system
has no ``ffmpeg``.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from apfsa_mj.config import require
from apfsa_mj.flight_log import FlightLog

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
    """

    width: int = 640
    height: int = 480
    fps: int = 25
    layout: str = "side-by-side"

    def __post_init__(self) -> None:
        require(self.width >= 16 and self.height >= 16, "video: width and height must be >= 16")
        require(1 <= self.fps <= 240, "video: fps must be in [1, 240]")
        require(self.layout in CAMERA_LAYOUTS, f"video: layout must be one of {CAMERA_LAYOUTS}")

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
    progress: Callable[[int, int], None] | None = None,
) -> Path:
    """Render ``log`` with ``model``'s cameras and write an MP4 (atomically).

    Args:
        model: The ``mujoco.MjModel`` the flight ran in.
        log: The flight (its ``qpos`` and ``mover_positions`` are replayed).
        path: Target ``.mp4`` path.
        config: Video settings.
        mover_mocap_ids: Mocap index of each moving sphere, in scene order.
        progress: Called as ``progress(done, total)`` after each frame.

    Returns:
        The written path.
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    import mediapy
    import mujoco

    cfg = config or VideoConfig()
    configure_ffmpeg()
    m: mujoco.MjModel = model  # type: ignore[assignment]
    data = mujoco.MjData(m)
    rows = frame_indices(log.t, cfg.fps)
    target = Path(path)
    tmp = target.with_name(f".{target.name}.tmp.mp4")
    renderer = mujoco.Renderer(m, height=cfg.height, width=cfg.width)
    try:
        with mediapy.VideoWriter(tmp, shape=cfg.frame_size, fps=cfg.fps) as writer:
            for done, row in enumerate(rows, start=1):
                data.qpos[:] = log.qpos[row]
                for k, mocap in enumerate(mover_mocap_ids):
                    data.mocap_pos[mocap] = log.mover_positions[row, k]
                mujoco.mj_forward(m, data)
                tiles = []
                for camera in cfg.cameras:
                    renderer.update_scene(data, camera=camera)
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
