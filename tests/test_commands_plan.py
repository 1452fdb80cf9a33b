"""``apfsa-mj plan``: the JSON it writes, and one-line exit-2 errors that write nothing."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from apfsa_mj.cli import main
from apfsa_mj.geometry import check_path
from apfsa_mj.outcomes import REACHED, STUCK
from apfsa_mj.scenarios import get_scene
from apfsa_mj.scene import load_scene

KEYS = {"planner", "success", "reason", "waypoints", "times", "length_m", "planning_time_s",
        "energy", "sa_escapes", "seed", "scene", "params", "extra"}


def run(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    status = main(args)
    out, err = capsys.readouterr()
    return status, out, err


def test_plan_writes_the_documented_json(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "plan.json"
    status, stdout, err = run(
        ["plan", "paper-unreachable-target", "--planner", "apfsa", "--seed", "3", "--out",
         str(out), "--set", "eta=1.5"], capsys)
    assert status == 0, err
    assert err == ""
    assert len(stdout.strip().splitlines()) == 1 and "reached goal" in stdout
    doc = json.loads(out.read_text())
    assert set(doc) >= KEYS
    assert doc["planner"] == "apfsa" and doc["seed"] == 3 and doc["success"] is True
    assert doc["reason"] == REACHED and doc["scene"] == "paper-unreachable-target"
    assert doc["params"]["eta"] == 1.5
    scene = get_scene("paper-unreachable-target")
    w = np.array(doc["waypoints"])
    t = np.array(doc["times"])
    assert w.shape[1] == 3 and t.shape == (len(w),)
    np.testing.assert_allclose(w[0], scene.start_array)
    np.testing.assert_allclose(w[-1], scene.goal_array)
    length = float(np.linalg.norm(np.diff(w, axis=0), axis=1).sum())
    assert doc["length_m"] == pytest.approx(length)
    assert doc["energy"] == pytest.approx(length * scene.energy.w_per_m)
    assert doc["planning_time_s"] > 0.0
    assert check_path(scene, w, t).ok


def test_plan_reads_a_scene_file_and_reports_an_honest_failure(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scene_file = tmp_path / "lm.json"
    assert main(["scene", "export", "paper-local-minimum", "--out", str(scene_file)]) == 0
    capsys.readouterr()
    assert load_scene(scene_file).name == "paper-local-minimum"
    out = tmp_path / "apf.json"
    status, stdout, _ = run(["plan", str(scene_file), "--planner", "apf", "--out", str(out)],
                            capsys)
    assert status == 0
    assert "FAILED" in stdout
    doc = json.loads(out.read_text())
    assert doc["success"] is False and doc["reason"] == STUCK and doc["planner"] == "apf"


def test_plan_same_seed_same_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    docs = []
    for name in ("a.json", "b.json"):
        assert main(["plan", "paper-local-minimum", "--seed", "7", "--out",
                     str(tmp_path / name)]) == 0
        docs.append(json.loads((tmp_path / name).read_text()))
    capsys.readouterr()
    assert docs[0]["waypoints"] == docs[1]["waypoints"]
    assert docs[0]["times"] == docs[1]["times"]
    scene = get_scene("paper-local-minimum")
    assert check_path(scene, np.array(docs[0]["waypoints"]), np.array(docs[0]["times"])).ok


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["paper-complex", "--planner", "nope"], "invalid choice"),
        (["paper-complex", "--seed", "-2"], "--seed"),
        (["paper-complex", "--seed", "one"], "--seed"),
        (["paper-complex", "--out", "{missing}/x.json"], "does not exist"),
        (["{bad}"], "not valid JSON"),
        (["{nofile}"], "no such file"),
        (["no-such-scenario"], "neither a scene file nor a built-in"),
        (["paper-complex", "--set", "alpha=2"], "alpha"),
        (["paper-complex", "--set", "nonsense=1"], "unknown parameter"),
        (["paper-complex", "--set", "eta"], "NAME=VALUE"),
    ],
)
def test_bad_input_exits_2_with_one_line_and_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], message: str
) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    fill = {"missing": str(tmp_path / "missing"), "bad": str(bad),
            "nofile": str(tmp_path / "nofile.json")}
    args = [a.format(**fill) for a in args]
    out = tmp_path / "out.json"
    if "--out" not in args:
        args += ["--out", str(out)]
    before = sorted(p.name for p in tmp_path.iterdir())
    status, stdout, err = run(["plan", *args], capsys)
    assert status == 2
    assert stdout == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert message in lines[0]
    assert "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def corridor_file(tmp_path: Path, motion: dict[str, object]) -> Path:
    """A 60 x 20 x 10 m box with one moving sphere of radius 1.5 m at (30, 10, 5)."""
    file = tmp_path / "corridor.json"
    file.write_text(json.dumps({
        "name": "corridor", "bounds": [[0, 0, 0], [60, 20, 10]], "uav_radius": 0.3,
        "start": [2, 10, 5], "goal": [58, 10, 5], "cylinders": [], "spheres": [],
        "moving_spheres": [{"center": [30, 10, 5], "radius": 1.5,
                            "motion": {"type": "sinusoid", **motion}}],
    }))  # fmt: skip
    return file


def test_plan_json_says_success_only_for_a_path_safe_at_its_own_times(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # Across the line, just when a top-speed flight passes: A* is timed around it.
    crossing = corridor_file(tmp_path, {"direction": [0, 1, 0], "amplitude": 6.0,
                                        "omega": 0.5, "phase": -0.5 * 28.0 / 5.0})  # fmt: skip
    out = tmp_path / "crossing.json"
    status, stdout, _ = run(["plan", str(crossing), "--planner", "astar", "--out", str(out)],
                            capsys)  # fmt: skip
    assert status == 0 and "reached goal (timed around the moving spheres" in stdout
    doc = json.loads(out.read_text())
    scene = load_scene(crossing)
    assert doc["success"] is True and doc["extra"]["velocity_tuning"]["retimed"] is True
    assert check_path(scene, np.array(doc["waypoints"]), np.array(doc["times"])).ok
    # Sliding along the line: no timing avoids it, and the reason names it and when.
    along = corridor_file(tmp_path, {"direction": [1, 0, 0], "amplitude": 3.0, "omega": 0.7})
    out = tmp_path / "along.json"
    status, stdout, _ = run(["plan", str(along), "--planner", "astar", "--out", str(out)],
                            capsys)  # fmt: skip
    assert status == 0 and "FAILED (moving sphere in the way: moving sphere 0 at t = " in stdout
    doc = json.loads(out.read_text())
    assert doc["success"] is False and doc["reason"].startswith("moving sphere in the way")
    scene = load_scene(along)
    assert not check_path(scene, np.array(doc["waypoints"]), np.array(doc["times"])).ok
