"""What :func:`apfsa_mj.run.fly.fly` is told besides the scene, the planner and the flight.

* :class:`OutputOptions`: where the run folder goes and whether it gets a video;
* :class:`RunHooks`: the caller's callbacks (progress lines, stop requests).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field

from apfsa_mj.flight.result import Progress
from apfsa_mj.sim.rendering import VideoConfig


@dataclass(frozen=True)
class OutputOptions:
    """The run folder of a flight.

    Attributes:
        out_dir: Folder to write the run's files into (created with its parents):
            ``metrics.json``, ``trajectory.csv``, ``run.rrd``, ``video.mp4``,
            ``plan.json``, ``scene.json`` (see :mod:`apfsa_mj.outputs.run_folder`).
        video: Render ``video.mp4``.
        video_config: Video settings (camera layout, size, fps).
    """

    out_dir: str | os.PathLike[str]
    video: bool = True
    video_config: VideoConfig = field(default_factory=VideoConfig)


@dataclass(frozen=True)
class RunHooks:
    """Callbacks into the caller while a run goes on (all optional).

    Attributes:
        progress: Called with a :class:`~apfsa_mj.flight.result.Progress` now and then
            during the flight.
        stop_requests: Returns how many times the user asked to stop (Ctrl-C,
            SIGTERM); polled at least once per guidance period (every control step in
            Python, after every compiled run of them). The first request ends the flight as
            ``interrupted`` and the files of what ran are still written; a further
            request while the video renders closes it with the frames so far.
        video_progress: Called as ``(frames done, frames total)`` while rendering.
    """

    progress: Callable[[Progress], None] | None = None
    stop_requests: Callable[[], int] | None = None
    video_progress: Callable[[int, int], None] | None = None
