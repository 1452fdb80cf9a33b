"""``apfsa-mj fly``: bad input, the summary and files, settings from flags and scene files,
and Ctrl-C / SIGTERM that stop the flight (and the video) but keep readable files."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import mediapy
import numpy as np
import pytest

from apfsa_mj.cli import main
from apfsa_mj.outputs.video import configure_ffmpeg
from apfsa_mj.scene import Cylinder, Scene, validated
from apfsa_mj.sim.rendering import frame_indices
from tests.flight import corridor

RERUN = Path(sys.executable).with_name("rerun")
TREE = Cylinder(center=(30.0, 10.5), radius=1.5, height=10.0)


def strict_json(path: Path) -> Any:
    """Parse ``path`` as JSON that has no NaN or Infinity literals."""

    def reject(token: str) -> None:
        raise ValueError(f"{token} in {path.name}")

    return json.loads(path.read_text(), parse_constant=reject)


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
        (["fly", "--flight-set", "warp=9"], "flight.warp: unknown parameter"),
        (["fly", "--flight-set", "guidance.nope=1"], "flight.guidance.nope: unknown parameter"),
        (["fly", "--flight-set", "gains=1"], "flight.gains: is a group of settings"),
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
    status = main(["fly", str(scene_file), "--planner", "astar", "--out", str(out), "--no-video"])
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
    long = validated(
        Scene(
            name="long",
            bounds=((0.0, 0.0, 0.0), (3000.0, 20.0, 10.0)),
            uav_radius=0.3,
            start=(5.0, 10.0, 3.0),
            goal=(2995.0, 10.0, 3.0),
        )
    )
    scene_file.write_text(json.dumps(long.to_dict()))
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "apfsa_mj",
            "fly",
            str(scene_file),
            "--planner",
            "astar",
            "--out",
            str(out),
            "--timestep",
            "0.001",
            "--video-layout",
            "chase",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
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
    verify = subprocess.run(
        [str(rerun_cli), "rrd", "verify", str(out / "run.rrd")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert verify.returncode == 0
    configure_ffmpeg()
    frames = mediapy.read_video(str(out / "video.mp4"))
    expected = len(frame_indices(np.arange(metrics["control_steps"]) * 0.01, 25))
    assert 0 < len(frames) < expected
    assert "NOT REACHED: interrupted" in stdout


def test_safety_margin_from_the_cli_and_from_the_scene_file(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    data = corridor(cylinders=(TREE,)).to_dict()
    data["flight"] = {"safety_margin_m": 1.5}
    scene_file = tmp_path / "corridor.json"
    scene_file.write_text(json.dumps(data))
    assert main(["fly", str(scene_file), "--out", str(tmp_path / "a"), "--no-video"]) == 0
    assert (
        main(
            [
                "fly",
                str(scene_file),
                "--out",
                str(tmp_path / "b"),
                "--no-video",
                "--safety-margin",
                "0.2",
            ]
        )
        == 0
    )
    capsys.readouterr()
    a = json.loads((tmp_path / "a" / "metrics.json").read_text())
    b = json.loads((tmp_path / "b" / "metrics.json").read_text())
    assert a["configuration"]["flight"]["safety_margin_m"] == 1.5  # the scene's
    assert b["configuration"]["flight"]["safety_margin_m"] == 0.2  # the flag wins
    assert a["min_clearance_m"]["trees"] > 1.5 * 0.9 > b["min_clearance_m"]["trees"]


def test_sigterm_stops_the_flight_and_keeps_readable_files(tmp_path: Path) -> None:
    long = validated(
        Scene(
            name="long",
            bounds=((0.0, 0.0, 0.0), (3000.0, 20.0, 10.0)),
            uav_radius=0.3,
            start=(5.0, 10.0, 3.0),
            goal=(2995.0, 10.0, 3.0),
        )
    )
    scene_file = tmp_path / "long.json"
    scene_file.write_text(json.dumps(long.to_dict()))
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "apfsa_mj",
            "fly",
            str(scene_file),
            "--planner",
            "astar",
            "--out",
            str(out),
            "--timestep",
            "0.001",
            "--video-layout",
            "chase",
            "--video-fps",
            "5",
            "--gust",
            "2",
            "--noise-pos",
            "0.02",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    assert proc.stderr is not None
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if line.lstrip("\r").startswith("[fly]") or not line:
            break
    time.sleep(0.3)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 143, stderr
    assert "Traceback" not in stderr and "SIGTERM received" in stderr
    m = strict_json(out / "metrics.json")
    assert m["end_reason"] == "interrupted"
    assert m["final_distance_to_goal_m"] > 10.0
    assert m["video_note"] is None  # one signal: the video of what ran is complete
    verify = subprocess.run(
        [str(RERUN), "rrd", "verify", str(out / "run.rrd")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert verify.returncode == 0, verify.stderr
    configure_ffmpeg()
    frames = mediapy.read_video(str(out / "video.mp4"))
    assert len(frames) == len(frame_indices(np.arange(m["control_steps"]) * 0.01, 5)) > 1
    assert not list(out.glob(".*tmp*"))
    assert "NOT REACHED: interrupted" in stdout
