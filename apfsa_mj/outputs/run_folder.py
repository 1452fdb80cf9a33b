"""Write the files of a flight into its run folder, owned by one run and replaced whole.

``recordings/<run-id>/`` gets, in this order (each written atomically):

* ``scene.json`` and ``plan.json``: what was flown, to reproduce the run;
* ``trajectory.csv``: one row per control step (``t,x,y,z,...``);
* ``run.rrd``: the Rerun recording;
* ``video.mp4``: the offscreen render (unless disabled or interrupted);
* ``metrics.json``: last, listing the files that were written.

:func:`claim_run_folder` makes the folder one run's, from before the flight to the end:

* **Checked first** (:func:`check_run_folder`): ``--out`` must not be a symbolic link or
  a file, must not hold the run's input (the scene file), and, when it exists, must be
  empty or an earlier run's folder (its ``metrics.json`` and only run files): a folder
  of other files is never replaced.
* **Locked**: a lock file beside it (``.<name>.lock``, :func:`apfsa_mj.io.exclusive_lock`)
  is held while the run goes on, so a second run on the same folder gets one line
  saying so instead of mixing its files with the first's.
* **Written aside, then swapped in whole**: the files are written into a hidden folder
  beside it (``.<name>.partial-*``); :meth:`RunFolder.commit` then moves the earlier
  folder aside, renames the new one into place and deletes the earlier one. A rerun
  therefore leaves no stale file of an earlier run (a ``video.mp4`` after
  ``--no-video``), and a run that fails to write (a full disk) leaves the earlier
  folder as it was and no temporary file.
"""

from __future__ import annotations

import contextlib
import glob
import json
import os
import re
import shutil
import stat
import tempfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from apfsa_mj.exceptions import OutputError
from apfsa_mj.flight.metrics import clearance_series
from apfsa_mj.flight.quality import derivative_norms
from apfsa_mj.flight.result import FlightResult
from apfsa_mj.io import atomic_write_text, exclusive_lock, os_reason, short_name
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


# What a run folder holds (a file format, not a tunable).
RUN_FILES = ("scene.json", "plan.json", "trajectory.csv", "run.rrd", "video.mp4", "metrics.json")
# Temporary files earlier versions left in a run folder when they were killed.
_LEFTOVER = re.compile(r"^\..+\.tmp(\.mp4)?$|^\.write-test\..+$")
# Longest name kept for the hidden files beside a run folder (the lock, the staging).
_SHORT = 200


def _folder_kind(path: Path) -> str | None:
    """Why ``path`` cannot be a run folder as it is (None when it can, or is absent)."""
    try:
        info = os.lstat(path)
    except FileNotFoundError:
        return None
    except OSError as err:
        return f"cannot be inspected ({os_reason(err)})"
    if stat.S_ISLNK(info.st_mode):
        return "is a symbolic link; a run folder is never one (name the folder it points to)"
    if not stat.S_ISDIR(info.st_mode):
        return "is a file, expected a folder"
    return None


def _foreign_entries(path: Path) -> list[str]:
    """Entries of the folder ``path`` that are not an earlier run's files."""
    try:
        names = sorted(os.listdir(path))
    except OSError as err:
        return [f"(cannot be listed: {os_reason(err)})"]
    if not names:
        return []
    known = set(RUN_FILES)
    foreign = [n for n in names if n not in known and not _LEFTOVER.match(n)]
    if not foreign and "metrics.json" not in names:
        # No metrics.json: not a finished run's folder (a user's own scene.json, say).
        foreign = [n for n in names if not _LEFTOVER.match(n)] or names
    return foreign


def check_run_folder(
    out: str | os.PathLike[str],
    option: str = "--out",
    inputs: Sequence[str | os.PathLike[str]] = (),
) -> Path:
    """Check that ``out`` may become (or be replaced by) a run folder; create nothing.

    Args:
        out: The run folder.
        option: The option that named it, for the messages.
        inputs: Files the run reads (the scene file): the folder must not hold them,
            since replacing the folder would delete them.

    Returns:
        ``out`` as a Path.

    Raises:
        OutputError: For a symbolic link or a file; a folder that holds an input, or
            other files than an earlier run's; the current folder or one above it.
    """
    path = Path(out)
    label = f"{option} {out}"
    reason = _folder_kind(path)
    if reason is not None:
        raise OutputError(f"{label}: {reason}")
    absolute = Path(os.path.abspath(path))
    if absolute.parent == absolute:
        raise OutputError(f"{label}: is the root folder; choose a folder for the run")
    here = Path(os.path.abspath(os.curdir))
    if absolute == here or absolute in here.parents:
        raise OutputError(f"{label}: is the current folder or holds it; choose a new folder "
                          "for the run")
    for item in inputs:
        source = Path(os.path.abspath(item))
        if absolute == source or absolute in source.parents:
            raise OutputError(f"{label}: holds the input file {item}; a rerun replaces the "
                              "whole folder, so choose another --out")
    if path.is_dir():
        foreign = _foreign_entries(path)
        if foreign:
            shown = ", ".join(foreign[:5]) + (", ..." if len(foreign) > 5 else "")
            raise OutputError(
                f"{label}: holds files that are not a run's ({shown}); a run replaces its "
                "folder whole, so choose an empty or new folder"
            )
    return path


class RunFolder:
    """A run folder claimed by this process (build it with :func:`claim_run_folder`).

    Attributes:
        path: The run folder (replaced by :meth:`commit`).
        staging: The hidden folder beside it that the files are written into.
        committed: Whether :meth:`commit` has swapped the files in.
    """

    def __init__(self, path: Path, staging: Path) -> None:
        self.path = path
        self.staging = staging
        self.committed = False

    def commit(self) -> None:
        """Replace the run folder with the staging folder, as a whole.

        The earlier folder (if any) is renamed aside first, then the new one into its
        place, then the earlier one is deleted; should the second rename fail, the
        earlier folder is put back.

        Raises:
            OutputError: When a rename fails (the earlier folder is left in place).
        """
        path, parent = self.path, self.path.parent
        short = short_name(path.name, _SHORT)
        trash: Path | None = None
        try:
            if os.path.lexists(path):
                trash = Path(tempfile.mkdtemp(prefix=f".{short}.old-", dir=parent))
                os.rename(path, trash)  # replaces the empty trash folder
            try:
                os.rename(self.staging, path)
            except OSError:
                if trash is not None:
                    os.rename(trash, path)
                    trash = None
                raise
        except OSError as err:
            if trash is not None:
                shutil.rmtree(trash, ignore_errors=True)
            raise OutputError(f"{path}: cannot put the run folder in place ({os_reason(err)})",
                              err.errno) from None
        self.committed = True
        if trash is not None:
            shutil.rmtree(trash, ignore_errors=True)

    def discard(self) -> None:
        """Delete the staging folder (what this run wrote and did not commit)."""
        if not self.committed:
            shutil.rmtree(self.staging, ignore_errors=True)


@contextlib.contextmanager
def claim_run_folder(
    out: str | os.PathLike[str],
    option: str = "--out",
    inputs: Sequence[str | os.PathLike[str]] = (),
) -> Iterator[RunFolder]:
    """Own the run folder ``out`` for the block (see the module docstring).

    Checks it (:func:`check_run_folder`), creates its missing parents, takes its lock,
    checks it again, and makes the staging folder beside it (which also proves the
    place writable). At the end of the block whatever was not committed is deleted,
    parents this call created are removed again when they stayed empty, and the lock
    is released.

    Raises:
        OutputError: As :func:`check_run_folder`; when another process holds the lock;
            when the folder cannot be created or written (the message names
            ``option``).
    """
    path = check_run_folder(out, option, inputs)
    label = f"{option} {out}"
    created: list[Path] = []
    probe = Path(os.path.abspath(path)).parent
    while not probe.exists() and probe.parent != probe:
        created.append(probe)
        probe = probe.parent
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        _remove_empty(created)
        raise OutputError(f"{label}: cannot write there ({os_reason(err)})", err.errno) from None
    short = short_name(path.name, _SHORT)
    folder: RunFolder | None = None
    try:
        with exclusive_lock(path.parent / f".{short}.lock", label):
            check_run_folder(out, option, inputs)  # again, now that no one else can write
            _remove_stale(path.parent, short)
            try:
                staging = Path(tempfile.mkdtemp(prefix=f".{short}.partial-", dir=path.parent))
                os.chmod(staging, 0o777 & ~_umask())  # as mkdir would make it
            except OSError as err:
                raise OutputError(f"{label}: cannot write there ({os_reason(err)})",
                                  err.errno) from None
            folder = RunFolder(path, staging)
            try:
                yield folder
            finally:
                folder.discard()
    finally:
        if folder is None or not folder.committed:
            _remove_empty(created)


def _umask() -> int:
    """The process's file-creation mask (read without changing it for long)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _remove_stale(parent: Path, short: str) -> None:
    """Delete staging and aside folders of this name that a killed run left behind."""
    for prefix in (f".{short}.partial-", f".{short}.old-"):
        for stale in parent.glob(glob.escape(prefix) + "*"):
            if stale.is_dir() and not stale.is_symlink():
                shutil.rmtree(stale, ignore_errors=True)


def _remove_empty(folders: list[Path]) -> None:
    """Remove ``folders`` (deepest first) while they are empty."""
    for folder in folders:
        try:
            folder.rmdir()
        except OSError:
            break


def prepare_output_folder(out: Path, option: str = "--out") -> None:
    """Create the folder ``out`` (and missing parents) and prove it writable.

    For a folder that collects runs (an environment's ``record_dir``, the episodes of
    ``evaluate-policy``), called before the first one, so that an unwritable folder
    costs nothing; a single run's folder is claimed instead (:func:`claim_run_folder`).

    Raises:
        OutputError: When it cannot be created or written (the message names
            ``option``); whatever this call created is removed again.
    """
    created: list[Path] = []
    probe = Path(os.path.abspath(out))
    while not probe.exists() and probe.parent != probe:
        created.append(probe)
        probe = probe.parent
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=".write-test.", dir=out)
        os.close(fd)
        os.unlink(name)
    except OSError as err:
        _remove_empty(created)
        raise OutputError(f"{option} {out}: cannot write there ({os_reason(err)})",
                          err.errno) from None  # fmt: skip


def write_json(path: Path, data: Any) -> None:
    """Write ``data`` as indented JSON (atomically)."""
    atomic_write_text(path, json.dumps(data, indent=2, default=_json_default) + "\n")


def time_series(scene: Scene, result: FlightResult) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The plots of ``run.rrd``.

    Speed; altitude (with the flight's floor beside it when it has one); clearance per
    obstacle class; motors, and whether one is at a limit; the commanded (reference)
    and flown acceleration and jerk (:func:`apfsa_mj.flight.quality.derivative_norms`);
    the body rate; the SA temperature; the paper's energy (eq. 5) and, beside it, the
    rotor energy.
    """
    log = result.log
    clear = clearance_series(scene, log)
    step = np.linalg.norm(np.diff(log.position, axis=0), axis=1) if len(log) > 1 else np.zeros(0)
    flown = np.concatenate([[0.0], np.cumsum(step)]) if len(log) else np.zeros(0)
    altitude = log.position[:, 2]
    floor = float(result.metrics.get("floor_m") or 0.0)
    paper = flown * scene.energy.w_per_m
    energy = paper
    if result.rotor_power_w is not None and len(log):
        power = np.asarray(result.rotor_power_w, dtype=float)
        rotor = np.concatenate([[0.0], np.cumsum(0.5 * (power[1:] + power[:-1]) * np.diff(log.t))])
        energy = np.column_stack([paper, rotor])
    series: dict[str, tuple[np.ndarray, np.ndarray]] = {
        "speed": (log.t, log.speed),
        "altitude": (log.t, np.column_stack([altitude, np.full(len(log), floor)])
                     if floor > 0 else altitude),
        "motors": (log.t, log.motor),
        "energy_j": (log.t, energy),
        "body_rate": (log.t, np.linalg.norm(log.angular_velocity, axis=1)),
    }
    if log.agl is not None:
        series["height_above_ground"] = (log.t, log.agl)
    if len(log) > 2 and np.all(np.diff(log.t) > 0):
        ref_accel, ref_jerk = derivative_norms(log.t, log.ref_velocity)
        accel, jerk = derivative_norms(log.t, log.velocity)
        series["acceleration"] = (log.t[1:], np.column_stack([ref_accel, accel]))
        series["jerk"] = (log.t[1:-1], np.column_stack([ref_jerk, jerk]))
    if result.motor_limits is not None and len(log):
        low, high = result.motor_limits
        at_limit = np.any((log.motor <= low + 1e-6) | (log.motor >= high - 1e-6), axis=1)
        series["motor_at_limit"] = (log.t, at_limit.astype(float))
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
    run_id: str | None = None,
) -> None:
    """Write every file of the run into ``out_dir`` and fill ``result.files``.

    This writes into ``out_dir`` directly; :func:`apfsa_mj.run.fly.fly` gives it the
    staging folder of a claimed run folder (:func:`claim_run_folder`) and commits it.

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
        run_id: Name of the run (the Rerun recording id); default ``out_dir``'s name.

    Raises:
        OutputError: When a file cannot be written (a full disk, ...); the files
            written before it are whole, the failed one and its temporary are absent.
    """
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutputError(f"{out_dir}: cannot write there ({os_reason(err)})", err.errno) from None
    files = result.files
    files["scene"] = out_dir / "scene.json"
    write_json(files["scene"], scene.to_dict(inline_terrain=True))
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
        recording_id=run_id or out_dir.name,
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
            sim.model, result.log, cfg, sim.mover_mocap_ids, result.plan.waypoints, scene=scene,
            spec=sim.world.spec,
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
