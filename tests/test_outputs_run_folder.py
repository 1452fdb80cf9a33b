"""The run folder (``apfsa_mj.outputs.run_folder``): every file, listed, none half-written."""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from apfsa_mj.exceptions import OutputError
from apfsa_mj.flight.config import FlightConfig
from apfsa_mj.flight.loop import Flight
from apfsa_mj.flight.result import FlightResult
from apfsa_mj.outputs.run_folder import (
    check_run_folder,
    claim_run_folder,
    time_series,
    write_json,
    write_outputs,
)
from apfsa_mj.scene import Cylinder, Scene
from apfsa_mj.sim.rendering import VideoConfig
from apfsa_mj.sim.simulation import Simulation
from tests.flight import RecordedRun, corridor, straight_plan

RERUN = Path(sys.executable).with_name("rerun")
SMALL_VIDEO = VideoConfig(layout="chase", fps=5, width=64, height=48)


def short_flight(seconds: float = 1.5) -> tuple[FlightResult, Scene, Simulation]:
    """A tracked flight of ``seconds`` down a corridor with a tree to its side."""
    scene = corridor(cylinders=(Cylinder(center=(20.0, 14.0), radius=1.0, height=6.0),))
    config = FlightConfig(mode="track", time_limit_s=seconds)
    flight = Flight(scene, "astar", straight_plan(scene), config)
    flight.run()
    return flight.finish(), scene, flight.sim


def test_every_output_file_is_written(recorded: RecordedRun) -> None:
    out, metrics = recorded.out, recorded.metrics
    for name in (
        "metrics.json",
        "trajectory.csv",
        "run.rrd",
        "video.mp4",
        "plan.json",
        "scene.json",
    ):
        assert (out / name).is_file(), name
    assert not list(out.glob(".*tmp*")), "temporary files left behind"
    assert json.loads((out / "metrics.json").read_text()) == json.loads(
        json.dumps(metrics, default=float)
    )
    assert metrics["reached"]


def test_metrics_json_lists_the_other_files_of_the_folder(recorded: RecordedRun) -> None:
    out = recorded.out
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["files"] == {
        "scene": "scene.json",
        "plan": "plan.json",
        "trajectory": "trajectory.csv",
        "recording": "run.rrd",
        "video": "video.mp4",
    }
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [*metrics["files"].values(), "metrics.json"]
    )
    assert metrics["video_note"] is None
    # What was flown can be read back: the scene and the plan.
    assert json.loads((out / "scene.json").read_text()) == json.loads(
        json.dumps(recorded.scene.to_dict())
    )
    plan = json.loads((out / "plan.json").read_text())
    assert plan["planner"] == "astar" and plan["success"] is True
    assert plan["length_m"] == pytest.approx(metrics["planned_length_m"])


def test_the_result_knows_its_folder_and_files(tmp_path: Path) -> None:
    result, scene, sim = short_flight()
    out = tmp_path / "deep" / "run"
    write_outputs(result, scene, sim, out, video=False)
    assert result.out_dir == out
    assert set(result.files) == {"scene", "plan", "trajectory", "recording", "metrics"}
    assert all(path.parent == out and path.is_file() for path in result.files.values())
    assert not (out / "video.mp4").exists()
    metrics = json.loads((out / "metrics.json").read_text())
    assert "video" not in metrics["files"] and metrics["video_note"] is None


def test_a_failing_video_leaves_no_half_written_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    result, scene, sim = short_flight()

    def failing(*args: Any, **kwargs: Any) -> Iterator[np.ndarray]:
        for _ in range(2):
            yield np.zeros((48, 64, 3), dtype=np.uint8)
        raise RuntimeError("the renderer broke")

    monkeypatch.setattr("apfsa_mj.outputs.run_folder.flight_frames", failing)
    out = tmp_path / "run"
    with pytest.raises(RuntimeError, match="the renderer broke"):
        write_outputs(result, scene, sim, out, video_config=SMALL_VIDEO)
    # metrics.json, written last, is missing: the folder is visibly incomplete; the
    # files written before are whole, and nothing else is there.
    assert sorted(p.name for p in out.iterdir()) == [
        "plan.json",
        "run.rrd",
        "scene.json",
        "trajectory.csv",
    ]
    json.loads((out / "scene.json").read_text())
    json.loads((out / "plan.json").read_text())
    with (out / "trajectory.csv").open() as handle:
        assert len(list(csv.DictReader(handle))) == len(result.log)
    verify = subprocess.run(
        [str(RERUN), "rrd", "verify", str(out / "run.rrd")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert verify.returncode == 0, verify.stderr


def test_a_stop_request_while_rendering_cuts_the_video_short_and_says_so(tmp_path: Path) -> None:
    result, scene, sim = short_flight(3.0)
    requests = [0]
    shown: list[tuple[int, int]] = []

    def video_progress(done: int, total: int) -> None:
        shown.append((done, total))
        if done == 3:
            requests[0] = 1  # the user presses Ctrl-C after the third frame

    out = tmp_path / "run"
    write_outputs(
        result,
        scene,
        sim,
        out,
        video_config=SMALL_VIDEO,
        video_progress=video_progress,
        stop_requests=lambda: requests[0],
    )
    total = shown[0][1]
    assert total == 16 and shown == [(1, total), (2, total), (3, total)]  # 3 s at 5 fps
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["video_note"] == f"video stopped early: 3 of {total} frames"
    assert "video" in metrics["files"]


def test_time_series_holds_the_plots_of_the_recording() -> None:
    result, scene, _ = short_flight()
    series = time_series(scene, result)
    assert set(series) == {
        "speed",
        "altitude",
        "motors",
        "motor_at_limit",
        "energy_j",
        "body_rate",
        "acceleration",
        "jerk",
        "clearance_trees",
        "sa_temperature",
    }
    t, energy = series["energy_j"]  # the paper's energy (eq. 5), the rotor energy beside it
    np.testing.assert_array_equal(t, result.log.t)
    assert energy.shape == (len(t), 2) and np.all(energy[0] == 0.0)
    assert energy[-1, 0] == pytest.approx(result.log.flown_length * scene.energy.w_per_m)
    assert energy[-1, 1] == pytest.approx(result.metrics["energy_rotor_j"])
    assert series["motors"][1].shape == (len(result.log), 4)
    # The commanded and flown acceleration are what metrics.json's flight quality sums up.
    t_accel, accel = series["acceleration"]
    quality = result.metrics["flight_quality"]
    assert accel.shape == (len(result.log) - 1, 2) and len(t_accel) == len(accel)
    assert accel[:, 0].max() == pytest.approx(quality["reference_accel_max"])
    assert accel[:, 1].max() == pytest.approx(quality["flown_accel_max"])
    # The altitude has the flight's floor beside it.
    altitude = series["altitude"][1]
    assert np.all(altitude[:, 1] == result.metrics["floor_m"]) and result.metrics["floor_m"] > 0
    # The SA temperature, one value per guidance tick (0 when tracking a path) ...
    ticks, temperature = series["sa_temperature"]
    np.testing.assert_array_equal(ticks, result.log.guidance_t)
    assert len(ticks) == len(result.log.guidance_t) > 0 and not temperature.any()
    # ... is left out without guidance ticks, as are obstacle classes the scene lacks.
    unguided = dataclasses.replace(
        result, log=dataclasses.replace(result.log, guidance_t=np.zeros(0), temperature=np.zeros(0))
    )
    assert "sa_temperature" not in time_series(scene, unguided)
    assert "clearance_no_fly" not in series and "clearance_movers" not in series


def test_write_json_is_strict_and_takes_numpy_values(tmp_path: Path) -> None:
    path = tmp_path / "x.json"
    write_json(path, {"a": np.arange(3), "b": np.float64(0.5), "c": np.int64(2)})
    assert json.loads(path.read_text()) == {"a": [0, 1, 2], "b": 0.5, "c": 2}
    with pytest.raises(TypeError, match="not JSON serialisable: object"):
        write_json(tmp_path / "y.json", {"a": object()})
    assert not (tmp_path / "y.json").exists()


# --- the run folder as one run's: checked, locked, written aside, replaced whole ----------


def hidden(folder: Path) -> list[str]:
    """The hidden entries of ``folder`` (locks, staging folders, temporaries)."""
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def test_a_claimed_folder_is_written_aside_and_swapped_in_whole(tmp_path: Path) -> None:
    out = tmp_path / "run"
    out.mkdir()
    for name in ("metrics.json", "video.mp4", "trajectory.csv"):
        (out / name).write_text("earlier run")
    with claim_run_folder(out) as folder:
        assert folder.staging.parent == tmp_path and folder.staging.is_dir()
        assert ".run.lock" in hidden(tmp_path)
        (folder.staging / "metrics.json").write_text("this run")
        assert (out / "video.mp4").read_text() == "earlier run"  # untouched until commit
        folder.commit()
    # The rerun wrote no video: the earlier one is gone with the rest of the earlier run.
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json"]
    assert (out / "metrics.json").read_text() == "this run"
    assert hidden(tmp_path) == []


def test_a_run_that_fails_leaves_the_earlier_folder_as_it_was(tmp_path: Path) -> None:
    out = tmp_path / "run"
    out.mkdir()
    (out / "metrics.json").write_text("earlier run")
    with pytest.raises(OutputError, match="No space left"), claim_run_folder(out) as folder:
        (folder.staging / "scene.json").write_text("half of this run")
        raise OutputError("run.rrd: cannot write (No space left on device)")
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json"]
    assert (out / "metrics.json").read_text() == "earlier run"
    assert hidden(tmp_path) == []
    # Parents created for a run that wrote nothing are removed again.
    deep = tmp_path / "a" / "b" / "run"
    with claim_run_folder(deep):
        assert deep.parent.is_dir()
    assert not (tmp_path / "a").exists()


def test_a_second_run_on_a_claimed_folder_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "run"
    with claim_run_folder(out) as folder:
        refused = rf"--out {out}: process {os.getpid()} is writing"
        with pytest.raises(OutputError, match=refused), claim_run_folder(out):
            pass
        (folder.staging / "metrics.json").write_text("{}")
        folder.commit()
    assert (out / "metrics.json").is_file()


def test_what_a_killed_run_left_beside_its_folder_is_cleared(tmp_path: Path) -> None:
    out = tmp_path / "run"
    stale = tmp_path / ".run.partial-killed"
    stale.mkdir()
    (stale / "trajectory.csv").write_text("half")
    (tmp_path / ".run.lock").write_text("99999\n")  # a lock file whose holder is gone
    with claim_run_folder(out) as folder:
        assert not stale.exists()
        folder.commit()
    assert hidden(tmp_path) == []


@pytest.mark.parametrize(
    ("setup", "message"),
    [
        ("symlink", "is a symbolic link"),
        ("file", "is a file, expected a folder"),
        ("foreign", r"holds files that are not a run's \(notes\.txt\)"),
        ("input", "holds the input file"),
        ("cwd", "is the current folder or holds it"),
    ],
)
def test_folders_a_run_must_not_replace_are_refused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, setup: str, message: str
) -> None:
    out = tmp_path / "out"
    inputs: list[Path] = []
    if setup == "symlink":
        (tmp_path / "real").mkdir()
        out.symlink_to(tmp_path / "real")
    elif setup == "file":
        out.write_text("not a folder")
    elif setup == "foreign":
        out.mkdir()
        (out / "notes.txt").write_text("mine")
        (out / "metrics.json").write_text("{}")
    elif setup == "input":
        out.mkdir()
        inputs = [out / "scene.json"]
        inputs[0].write_text("{}")
    else:
        out.mkdir()
        monkeypatch.chdir(out)
    before = sorted(p.name for p in tmp_path.rglob("*"))
    with pytest.raises(OutputError, match=message):
        check_run_folder(out, inputs=inputs)
    with pytest.raises(OutputError, match=message), claim_run_folder(out, inputs=inputs):
        pass
    assert sorted(p.name for p in tmp_path.rglob("*")) == before


def test_a_folder_with_run_file_names_but_no_metrics_is_not_taken_for_a_run(
    tmp_path: Path,
) -> None:
    out = tmp_path / "project"
    out.mkdir()
    (out / "scene.json").write_text("a scene of mine, not a run's")
    with pytest.raises(OutputError, match=r"holds files that are not a run's \(scene\.json\)"):
        check_run_folder(out)
    (out / "metrics.json").write_text("{}")  # now it is a finished run's folder
    assert check_run_folder(out) == out
