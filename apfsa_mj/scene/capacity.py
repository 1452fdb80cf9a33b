"""Will a scene fit in this machine's memory? Told before the memory is spent.

A flight keeps a few kilobytes per obstacle (the scene's objects and arrays, its spatial
grids and clearance index, the parsed file while it loads), so a scene of tens of
millions of trees cannot run on a machine with a few gigabytes free, and finding out
by swapping or by the kernel's out-of-memory killer is the worst way to learn it.
:func:`check_obstacles_fit` and :func:`check_file_fits` compare a generous estimate with
the memory available now (``MemAvailable`` of ``/proc/meminfo``, and the cgroup's limit
when there is one) and raise :class:`~apfsa_mj.exceptions.SceneError` with one line
when it does not fit. On a system that tells neither, nothing is refused.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

from apfsa_mj.exceptions import SceneError

__all__ = [
    "BYTES_PER_OBSTACLE",
    "BYTES_PER_TERRAIN_SAMPLE",
    "JSON_MEMORY_FACTOR",
    "available_memory",
    "check_file_fits",
    "check_obstacles_fit",
    "check_terrain_fits",
]

BYTES_PER_OBSTACLE = 4096
"""Upper estimate of the memory [bytes] one obstacle takes through a run."""

JSON_MEMORY_FACTOR = 16
"""Upper estimate of the memory a parsed JSON document takes per byte of its text."""

BYTES_PER_TERRAIN_SAMPLE = 512
"""Upper estimate of the memory [bytes] one terrain sample takes through a run.

Measured: a terrain and its :class:`~apfsa_mj.geometry.terrain.TerrainIndex` (per-cell
bounds, slopes and their pyramids) peak at 116 bytes a sample (2000 x 2000 samples,
``ru_maxrss``); a flight also keeps the planning view's raised terrain and its index, and
MuJoCo's hfield, so about 250 bytes, doubled for headroom."""


def available_memory() -> float:
    """Bytes of memory this process can still use, or ``inf`` when the system says not."""
    free = math.inf
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                free = min(free, float(line.split()[1]) * 1024.0)
                break
    except (OSError, ValueError, IndexError):
        pass
    for limit, usage in (
        ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
        ("/sys/fs/cgroup/memory/memory.limit_in_bytes",
         "/sys/fs/cgroup/memory/memory.usage_in_bytes"),
    ):
        try:
            cap = Path(limit).read_text().strip()
            used = Path(usage).read_text().strip()
        except OSError:
            continue
        if cap.isdigit() and used.isdigit():
            free = min(free, float(cap) - float(used))
        break
    return free


def _gb(value: float) -> str:
    return f"{value / 1e9:.1f} GB"


def _check_fits(count: int, noun: str, each: float, whole: str, what: str, file: object) -> None:
    """Raise when ``count`` ``noun`` of ``each`` bytes would not fit in the free memory."""
    need = float(count) * each
    free = available_memory()
    if need > free:
        raise SceneError(
            what,
            f"{count} {noun} need about {_gb(need)} of memory, {_gb(free)} is free on this "
            f"machine: the {whole} is too large",
            file=file,
        )


def check_obstacles_fit(count: int, what: str, file: object = None) -> None:
    """Raise when ``count`` obstacles would not fit in the memory available now.

    Raises:
        SceneError: ``"<what>: 50000000 obstacles need about 204.8 GB, 20.1 GB is free
            on this machine"``.
    """
    _check_fits(count, "obstacles", BYTES_PER_OBSTACLE, "scene", what, file)


def check_terrain_fits(samples: int, what: str, file: object = None) -> None:
    """Raise when a terrain of ``samples`` samples would not fit in the memory available now.

    Raises:
        SceneError: ``"<what>: 16777216 terrain samples need about 8.6 GB of memory, ..."``.
    """
    _check_fits(samples, "terrain samples", BYTES_PER_TERRAIN_SAMPLE, "terrain", what, file)


def check_file_fits(path: str | os.PathLike[str]) -> None:
    """Raise when the scene file at ``path`` would not fit in memory once parsed.

    Raises:
        SceneError: Naming the file, its size and what is free.
    """
    try:
        size = os.path.getsize(path)
    except OSError:
        return  # reading it will say what is wrong
    need = float(size) * JSON_MEMORY_FACTOR
    free = available_memory()
    if need > free:
        raise SceneError(
            "",
            f"{_gb(size)} of JSON needs about {_gb(need)} of memory to load, {_gb(free)} "
            "is free on this machine: the scene is too large",
            file=path,
        )
