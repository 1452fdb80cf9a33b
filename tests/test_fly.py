"""Closed-loop flights: sensor-based end reasons, and every output file read back."""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import mediapy
import numpy as np
import pytest
import rerun.chunk

from apfsa_mj.cli import main
from apfsa_mj.flight.metrics import reproducible_view
from apfsa_mj.flight.runner import FlightConfig, fly
from apfsa_mj.geometry import cylinder_distance, sphere_distance
from apfsa_mj.outputs.video import VideoConfig, configure_ffmpeg, frame_indices
from apfsa_mj.planners.base import PlanResult, timed_path
from apfsa_mj.scene import Cylinder, MovingSphere, Scene, SinusoidMotion, Sphere, validated

TRACK = FlightConfig(mode="track")


def corridor(**fields: object) -> Scene:
    """A 60 m corridor from (5, 10, 3) to (55, 10, 3), with ``fields`` replaced."""
    base: dict[str, object] = {
        "name": "corridor",
        "bounds": ((0.0, 0.0, 0.0), (60.0, 20.0, 10.0)),
        "uav_radius": 0.3,
        "start": (5.0, 10.0, 3.0),
        "goal": (55.0, 10.0, 3.0),
    }
    return validated(Scene(**{**base, **fields}))  # type: ignore[arg-type]


def straight_plan(scene: Scene) -> PlanResult:
    """A 'planner' that flies straight at the goal, whatever is in the way."""
    waypoints = np.array([scene.start, scene.goal])
    return PlanResult(
        planner="straight",
        success=True,
        reason="reached goal",
        waypoints=waypoints,
        times=timed_path(waypoints, scene.speed.max),
        planning_time_s=0.0,
        energy_j=0.0,
    )


def test_flying_straight_at_a_tree_ends_in_a_sensor_collision() -> None:
    scene = corridor(cylinders=(Cylinder(center=(30.0, 10.0), radius=1.0, height=10.0),))
    result = fly(scene, "astar", config=TRACK, plan=straight_plan(scene), video=False)
    m = result.metrics
    assert m["end_reason"] == "collision"
    assert m["collided"] is True
    assert m["contacts"]["trees"] == {"tree_0": 1}
    # The sensor fired when the UAV's bounding sphere reached the trunk: at the last
    # logged state the centre is within the bounding radius of the surface, and until
    # shortly before it was clear.
    log = result.log
    d = cylinder_distance(log.position, scene.cylinder_centers, scene.cylinder_radii,
                          scene.cylinder_heights)[:, 0]
    assert d[-1] < scene.uav_radius
    assert d[-1] > -0.2
    assert np.all(d[:-3] > 0.0)
    # Expected time: 24 m to the trunk surface at <= 5 m/s, from rest.
    assert 24.0 / 5.0 < m["flight_time_s"] < 24.0 / 5.0 + 3.0
    assert log.tree_contact[-1] == 1
    assert log.tree_contact[:-1].sum() == 0


def test_flying_through_a_no_fly_sphere_is_a_violation_not_a_collision() -> None:
    scene = corridor(spheres=(Sphere(center=(30.0, 10.0, 3.0), radius=3.0),))
    result = fly(scene, "astar", config=TRACK, plan=straight_plan(scene), video=False)
    m = result.metrics
    assert m["end_reason"] == "no-fly violation"
    assert m["collided"] is False
    assert m["no_fly_violations"]["spheres"] == {"nofly_0": 1}
    d = sphere_distance(result.log.position, scene.sphere_centers, scene.sphere_radii)[:, 0]
    assert d[-1] < scene.uav_radius  # some UAV geometry is inside the sphere
    assert np.all(d[:-3] > 0.0)


def test_a_clear_corridor_is_flown_to_the_goal() -> None:
    scene = corridor()
    result = fly(scene, "astar", config=TRACK, video=False)
    m = result.metrics
    assert m["reached"], m["end_reason"]
    assert m["collided"] is False
    assert np.linalg.norm(result.log.position[-1] - scene.goal_array) < 1.0
    assert m["flown_length_m"] == pytest.approx(50.0, rel=0.03)


def test_track_mode_refuses_to_fly_without_a_plan() -> None:
    # The goal is sealed by a full-height ring of trees: no planner finds a path.
    ring = tuple(
        Cylinder(center=(45 + 4 * math.cos(a), 10 + 4 * math.sin(a)), radius=0.9, height=10.0)
        for a in np.linspace(0, 2 * math.pi, 16, endpoint=False)
    )
    scene = corridor(cylinders=ring, goal=(45.0, 10.0, 3.0))
    result = fly(scene, "astar", config=TRACK, video=False)
    assert result.metrics["end_reason"].startswith("no plan: ")
    assert not result.metrics["reached"]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict, Scene]:
    scene = corridor(
        cylinders=(Cylinder(center=(20.0, 9.0), radius=1.0, height=6.0),),
        spheres=(Sphere(center=(40.0, 14.0, 4.0), radius=2.0),),
        moving_spheres=(
            MovingSphere(center=(30.0, 3.0, 8.0), radius=1.0,
                         motion=SinusoidMotion(direction=(0.0, 0.0, 1.0), amplitude=1.0,
                                               omega=1.0)),
        ),
    )
    out = tmp_path_factory.mktemp("run") / "corridor-run"
    result = fly(scene, "astar", config=TRACK, out_dir=out,
                 video_config=VideoConfig(fps=10))
    return out, result.metrics, scene


def test_every_output_file_is_written(recorded: tuple[Path, dict, Scene]) -> None:
    out, metrics, _ = recorded
    for name in ("metrics.json", "trajectory.csv", "run.rrd", "video.mp4", "plan.json",
                 "scene.json"):
        assert (out / name).is_file(), name
    assert not list(out.glob(".*tmp*")), "temporary files left behind"
    assert json.loads((out / "metrics.json").read_text()) == json.loads(
        json.dumps(metrics, default=float)
    )
    assert metrics["reached"]


def test_trajectory_csv_has_one_row_per_control_step(recorded: tuple[Path, dict, Scene]) -> None:
    out, metrics, _ = recorded
    with (out / "trajectory.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert list(rows[0])[:4] == ["t", "x", "y", "z"]
    assert len(rows) == metrics["control_steps"]
    t = np.array([float(r["t"]) for r in rows])
    assert np.all(np.diff(t) > 0)
    assert np.allclose(np.diff(t), 0.01, atol=1e-6)  # 100 Hz control
    xyz = np.array([[float(r[k]) for k in "xyz"] for r in rows])
    flown = np.linalg.norm(np.diff(xyz, axis=0), axis=1).sum()
    assert flown == pytest.approx(metrics["flown_length_m"], rel=1e-4)
    for column in ("motor1", "ref_x", "tree_contact", "no_fly_violation", "qw"):
        assert column in rows[0]


def _chunks(path: Path) -> dict[str, list[rerun.chunk.Chunk]]:
    out: dict[str, list[rerun.chunk.Chunk]] = {}
    for chunk in rerun.chunk.RrdReader(str(path)).stream():
        out.setdefault(chunk.entity_path, []).append(chunk)
    return out


def test_recording_holds_the_scene_the_flight_and_the_plots(
    recorded: tuple[Path, dict, Scene],
) -> None:
    out, metrics, scene = recorded
    chunks = _chunks(out / "run.rrd")
    for entity in ("/world/trees", "/world/no_fly", "/world/movers/0/sphere",
                   "/world/planned_path", "/world/uav/body", "/world/bounds"):
        assert entity in chunks and all(c.is_static for c in chunks[entity]), entity
    for entity in ("/world/uav", "/world/movers/0", "/world/flown_path",
                   "/world/forces/attractive", "/world/forces/repulsive",
                   "/world/forces/resultant", "/plots/speed", "/plots/altitude",
                   "/plots/motors", "/plots/clearance_trees", "/plots/energy_paper_j"):
        assert entity in chunks, entity
        assert any("sim_time" in c.timeline_names for c in chunks[entity]), entity
    # The logged poses reproduce the flown length of metrics.json.
    batch = next(c for c in chunks["/world/uav"] if not c.is_static).to_record_batch()
    names = batch.schema.names
    translations = np.array(
        [row[0] for row in batch.column(names.index("Transform3D:translation")).to_pylist()]
    )
    assert len(translations) == metrics["control_steps"]
    flown = np.linalg.norm(np.diff(translations, axis=0), axis=1).sum()
    assert flown == pytest.approx(metrics["flown_length_m"], rel=1e-4)
    trees = chunks["/world/trees"][0].to_record_batch()
    radii = trees.column(trees.schema.names.index("Cylinders3D:radii")).to_pylist()[0]
    assert radii == pytest.approx(list(scene.cylinder_radii))


def test_rerun_cli_verifies_the_recording(recorded: tuple[Path, dict, Scene]) -> None:
    out, _, _ = recorded
    rerun_cli = Path(sys.executable).with_name("rerun")
    proc = subprocess.run([str(rerun_cli), "rrd", "verify", str(out / "run.rrd")],
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr


def test_video_has_the_expected_frames_and_size(recorded: tuple[Path, dict, Scene]) -> None:
    out, metrics, _ = recorded
    configure_ffmpeg()
    video = mediapy.read_video(str(out / "video.mp4"))
    t = np.arange(metrics["control_steps"]) * 0.01
    assert video.shape == (len(frame_indices(t, 10)), 480, 1280, 3)
    assert video.metadata.fps == pytest.approx(10)
    assert video[-1].std() > 10  # a picture, not a blank frame


def test_same_seed_same_metrics() -> None:
    scene = corridor(cylinders=(Cylinder(center=(30.0, 10.5), radius=1.5, height=10.0),))
    a = fly(scene, "astar", config=TRACK, video=False).metrics
    b = fly(scene, "astar", config=TRACK, video=False).metrics
    assert reproducible_view(a) == reproducible_view(b)


# --- CLI ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["fly", "--planner", "nope"], "invalid choice: 'nope'"),
        (["fly", "nowhere-scene"], "neither a scene file nor a built-in scenario"),
        (["fly", "demo", "--scenario", "demo"], "not both"),
        (["fly", "--planner", "astar", "--mode", "guide"], "cannot guide online"),
        (["fly", "--seed", "-1"], "must be >= 0"),
        (["fly", "--set", "eta"], "expected NAME=VALUE"),
        (["fly", "--set", "no_such_param=1"], "unknown parameter"),
        (["fly", "--control-rate-hz", "-5"], "must be a finite number > 0"),
        (["fly", "--control-rate-hz", "33"], "must divide the physics rate"),
        (["fly", "--flight-set", "warp=9"], "unknown flight setting"),
        (["fly", "--out", "{file}"], "is a file"),
        (["fly", "--out", "{file}/sub"], "is a file"),
    ],
)
def test_fly_bad_input_exits_2_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], message: str
) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    args = [a.replace("{file}", str(blocker)) for a in args]
    before = sorted(tmp_path.rglob("*"))
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        status = main(args)
    finally:
        os.chdir(cwd)
    _, err = capsys.readouterr()
    assert status == 2
    assert len(err.strip().splitlines()) == 1, err
    assert message in err
    assert sorted(tmp_path.rglob("*")) == before


def test_fly_command_writes_files_and_summary(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scene_file = tmp_path / "corridor.json"
    scene_file.write_text(json.dumps(corridor().to_dict()))
    out = tmp_path / "run"
    status = main(["fly", str(scene_file), "--planner", "astar", "--out", str(out),
                   "--no-video"])
    stdout, _ = capsys.readouterr()
    assert status == 0
    assert stdout.startswith("REACHED: reached goal")
    assert str(out) in stdout
    assert (out / "metrics.json").is_file()
    assert not (out / "video.mp4").exists()


def _read_until(stream: object, prefix: str, deadline: float) -> None:
    while time.monotonic() < deadline:
        line = stream.readline()  # type: ignore[attr-defined]
        if line.lstrip("\r").startswith(prefix) or not line:
            return


def test_sigint_stops_the_flight_then_the_video_and_keeps_readable_files(
    tmp_path: Path,
) -> None:
    scene_file = tmp_path / "long.json"
    long = validated(Scene(
        name="long", bounds=((0.0, 0.0, 0.0), (3000.0, 20.0, 10.0)), uav_radius=0.3,
        start=(5.0, 10.0, 3.0), goal=(2995.0, 10.0, 3.0),
    ))
    scene_file.write_text(json.dumps(long.to_dict()))
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "apfsa_mj", "fly", str(scene_file), "--planner", "astar",
         "--out", str(out), "--timestep", "0.001", "--video-layout", "chase"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    assert proc.stderr is not None
    deadline = time.monotonic() + 120
    _read_until(proc.stderr, "[fly]", deadline)  # the flight is under way
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)  # first: end the flight, render what ran
    _read_until(proc.stderr, "[video]", deadline)  # the first frame is out
    proc.send_signal(signal.SIGINT)  # second: cut the video short
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["end_reason"] == "interrupted"
    assert metrics["flight_time_s"] > 0
    assert metrics["final_distance_to_goal_m"] > 10.0  # stopped on the way
    assert metrics["video_note"].startswith("video stopped early")
    rerun_cli = Path(sys.executable).with_name("rerun")
    verify = subprocess.run([str(rerun_cli), "rrd", "verify", str(out / "run.rrd")],
                            capture_output=True, text=True, check=False)
    assert verify.returncode == 0
    configure_ffmpeg()
    frames = mediapy.read_video(str(out / "video.mp4"))
    expected = len(frame_indices(np.arange(metrics["control_steps"]) * 0.01, 25))
    assert 0 < len(frames) < expected
    assert "NOT REACHED: interrupted" in stdout
