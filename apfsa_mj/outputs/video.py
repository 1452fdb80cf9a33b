"""Encode a flight's video: frames (from :func:`apfsa_mj.sim.rendering.flight_frames`) to MP4.

Frames are written with mediapy, using imageio-ffmpeg's binary when the system has no
``ffmpeg``, through a temporary file renamed into place: a reader never sees a
half-written video.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from apfsa_mj.exceptions import OutputError
from apfsa_mj.io import os_reason, replace_refusal, short_name


def configure_ffmpeg() -> None:
    """Point mediapy at an ffmpeg binary (the system's, else imageio-ffmpeg's)."""
    import mediapy

    if shutil.which("ffmpeg") is None:
        import imageio_ffmpeg

        mediapy.set_ffmpeg(imageio_ffmpeg.get_ffmpeg_exe())


def write_video(
    frames: Iterable[np.ndarray],
    path: str | os.PathLike[str],
    *,
    shape: tuple[int, int],
    fps: int,
    total: int,
    progress: Callable[[int, int], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> Path:
    """Encode ``frames`` as an MP4 at ``path`` (atomically).

    Frames are taken from ``frames`` one at a time, as they are written, so a lazy
    iterator renders each frame only when it is needed (and none after a stop).

    Args:
        frames: RGB frames, each ``shape + (3,)``, ``uint8``.
        path: Target ``.mp4`` path.
        shape: ``(height, width)`` of a frame [px].
        fps: Frames per second [1/s].
        total: How many frames ``frames`` holds (for ``progress``).
        progress: Called as ``progress(done, total)`` after each frame.
        should_stop: Polled before each frame; when it returns True the video is closed
            with the frames written so far (at least one: a shorter, valid file).

    Returns:
        The written path.

    Raises:
        OutputError: When the video cannot be written (a full disk, ...) or ``path``
            is not a regular file outputs may replace; nothing is left behind.
    """
    import mediapy

    configure_ffmpeg()
    target = Path(path)
    refusal = replace_refusal(target)
    if refusal is not None:
        raise OutputError(f"{target}: {refusal}")
    tmp = target.with_name(f".{short_name(target.name, 200)}.tmp.mp4")
    iterator = iter(frames)
    source_failed = False
    try:
        with mediapy.VideoWriter(tmp, shape=shape, fps=fps) as writer:
            done = 0
            while True:
                done += 1
                if should_stop is not None and should_stop() and done > 1:
                    break
                try:
                    frame = next(iterator, None)
                except BaseException:
                    source_failed = True
                    raise
                if frame is None:
                    break
                writer.add_image(frame)
                if progress is not None:
                    progress(done, total)
    except (RuntimeError, OSError) as err:
        tmp.unlink(missing_ok=True)
        if source_failed or isinstance(err, OutputError):
            raise
        raise OutputError(f"{target}: cannot write the video ({_reason(err)})",
                          getattr(err, "errno", None)) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    try:
        refusal = replace_refusal(target)
        if refusal is not None:
            raise OutputError(f"{target}: {refusal}")
        os.replace(tmp, target)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        if isinstance(err, OutputError):
            raise
        raise OutputError(f"{target}: cannot write ({os_reason(err)})", err.errno) from None
    return target


def _reason(err: BaseException) -> str:
    """One line for an encoder failure: the OS reason when ffmpeg names one."""
    if isinstance(err, OSError) and err.strerror:
        return err.strerror
    text = str(err)
    for known in ("No space left on device", "Disk quota exceeded", "Read-only file system",
                  "Permission denied", "Broken pipe"):
        if known in text:
            return known
    first = text.strip().splitlines()[0] if text.strip() else type(err).__name__
    return first if len(first) <= 120 else first[:117] + "..."


def show_video(path: str | os.PathLike[str]) -> None:
    """Display the video at ``path`` in a notebook (mediapy), at its own frame rate."""
    import mediapy

    configure_ffmpeg()
    mediapy.show_video(mediapy.read_video(str(path)))  # the video's metadata gives its fps
