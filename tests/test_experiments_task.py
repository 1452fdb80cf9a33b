"""Tests of apfsa_mj.experiments.task: one run's row (plan, exact check, movers, flight)."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import apfsa_mj.experiments.task as task_module
from apfsa_mj.cli import main
from apfsa_mj.experiments.spec import Task
from apfsa_mj.experiments.task import TaskRunner
from apfsa_mj.geometry import check_path
from apfsa_mj.planners import make_planner
from apfsa_mj.scenarios import get_scene, resolve_scene
from tests.tiny_bench import read_csv


def test_a_run_row_is_what_the_planner_and_the_exact_check_say() -> None:
    scene = get_scene("paper-local-minimum")
    runner = TaskRunner({"lm": scene})
    row, path = runner.run(Task("lm", "apfsa", 1, "h", {}, representative=True, fly=False))
    result = make_planner("apfsa", scene).plan(seed=1)
    check = check_path(scene, result.waypoints)
    assert (row["scenario"], row["planner"], row["seed"], row["config_hash"]) == (
        "lm", "apfsa", "1", "h",
    )  # fmt: skip
    assert row["success"] == "1" and result.success and row["reason"] == result.reason
    assert row["length_m"] == f"{result.length_m:.6f}"
    assert row["energy_j"] == f"{result.energy_j:.6f}"
    assert row["waypoints"] == str(len(result.waypoints))
    assert row["sa_escapes"] == str(result.sa_escapes) and int(row["sa_escapes"]) > 0
    assert row["straight_line_m"] == f"{scene.straight_line_length:.6f}"
    assert row["path_verified"] == "1" and check.ok
    assert row["path_clearance_m"] == f"{check.min_clearance:.6f}"
    assert row["movers_clear"] == ""  # no moving spheres here
    assert row["flown"] == "0" and row["end_reason"] == ""
    assert path is not None and path["scenario"] == "lm" and path["path_verified"] is True
    assert np.array_equal(np.array(path["waypoints"]), result.waypoints)
    # The planner is made once per configuration and kept.
    runner.run(Task("lm", "apfsa", 2, "h", {}, representative=False, fly=False))
    assert list(runner.planners) == [("lm", "apfsa", "h")]
    _, no_path = runner.run(Task("lm", "apfsa", 2, "h", {}, representative=False, fly=False))
    assert no_path is None


def test_an_exception_becomes_an_error_row(monkeypatch: pytest.MonkeyPatch) -> None:
    def broken(*args: Any, **kwargs: Any) -> Any:
        raise RuntimeError("boom\nsecond line")

    monkeypatch.setattr(task_module, "make_planner", broken)
    scene = get_scene("paper-local-minimum")
    row, path = TaskRunner({"lm": scene}).run(Task("lm", "apfsa", 0, "h", {}, True, False))
    where = r"\(test_experiments_task\.py:\d+\)"  # the line that raised
    assert re.fullmatch(rf"error: RuntimeError: boom second line {where}", row["reason"])
    assert row["success"] == "0" and row["path_verified"] == "0" and row["flown"] == "0"
    assert row["straight_line_m"] == f"{scene.straight_line_length:.6f}"
    assert path is None


def test_movers_clear_tells_which_paths_a_moving_sphere_crosses_in_time(
    tmp_path: Path,
) -> None:
    """A sphere crosses the straight line just when a path flown at top speed passes:
    grid A* (blind to movers) would fly into it at the top speed; velocity tuning times
    its path so that it does not, and APF-SA (which sees the sphere) never does."""
    from apfsa_mj.planners.base import timed_path

    scene_file = tmp_path / "crossing.json"
    scene_file.write_text(json.dumps({
        "name": "crossing", "bounds": [[0, 0, 0], [100, 40, 20]], "uav_radius": 0.3,
        "start": [2, 20, 5], "goal": [98, 20, 5], "cylinders": [], "spheres": [],
        "moving_spheres": [{"center": [50, 20, 5], "radius": 2.0, "motion": {
            "type": "sinusoid", "direction": [0, 1, 0], "amplitude": 4.0, "omega": 0.5,
            "phase": math.pi / 2}}],
    }))  # fmt: skip
    out = tmp_path / "out"
    assert main(["bench", "--scenarios", str(scene_file), "--planners", "apfsa,astar",
                 "--runs", "1", "--jobs", "1", "--out", str(out), "--quiet"]) == 0  # fmt: skip
    rows = {r["planner"]: r for r in read_csv(out / "runs.csv")}
    assert rows["apfsa"]["success"] == "1" and rows["astar"]["success"] == "1"
    scene = resolve_scene(str(scene_file))
    (astar_path,) = (out / "paths").glob("*__astar__0.json")
    path = json.loads(astar_path.read_text())
    waypoints = np.array(path["waypoints"])
    flown = check_path(scene, waypoints, timed_path(waypoints, scene.speed.max))
    assert not flown.ok  # at the top speed, the static path meets the sphere
    assert check_path(scene, waypoints, np.array(path["times"])).ok  # at its own times not
    assert rows["astar"]["movers_clear"] == "1" and rows["astar"]["retimed"] == "1"
    assert rows["astar"]["static_success"] == "1"
    assert float(rows["astar"]["arrival_s"]) > float(rows["astar"]["length_m"]) / 5.0
    assert rows["apfsa"]["movers_clear"] == "1" and rows["apfsa"]["retimed"] == ""
    summary = {s["planner"]: s for s in read_csv(out / "summary.csv")}
    assert float(summary["apfsa"]["movers_clear_rate"]) == 1.0
    assert float(summary["astar"]["movers_clear_rate"]) == 1.0
    assert summary["astar"]["retimed"] == "1"
    assert "| astar | 1 | 100% [21%, 100%] | 100% |" in (out / "summary.md").read_text()


# Small scenes for flown runs: an open one (every planner must arrive, clear of the tree
# and the no-fly sphere), the same with motor 0 at 20 % (the UAV falls: a ground
# contact ends the flight), and one walled off (no plan, so nothing is flown).
OPEN_SCENE: dict[str, Any] = {
    "name": "open", "bounds": [[0, 0, 0], [60, 30, 15]], "uav_radius": 0.3,
    "start": [3, 15, 5], "goal": [55, 15, 5],
    "cylinders": [{"center": [30, 11], "radius": 1.5, "height": 15}],
    "spheres": [{"center": [16, 18, 5], "radius": 2.0}], "moving_spheres": [],
}  # fmt: skip
FLIGHT_SCENES: dict[str, dict[str, Any]] = {
    "open": OPEN_SCENE,
    # No floor: the crippled UAV falls onto the ground (a collision) instead of ending
    # its flight when it sinks below the floor.
    "crippled": {**OPEN_SCENE, "name": "crippled", "flight": {"min_agl_m": 0.0},
                 "disturbances": {"motor_faults": [{"motor": 0, "thrust_scale": 0.2}]}},
    "walled": {**OPEN_SCENE, "name": "walled", "spheres": [],
               "cylinders": [{"center": [30, y], "radius": 1.6, "height": 15}
                             for y in range(0, 31, 3)]},
}  # fmt: skip


def direct_flight(scene_file: Path, planner: str, seed: int, plan: Any) -> dict[str, Any]:
    """The metrics of flying ``plan`` in track mode straight through the flight layer."""
    from apfsa_mj.run.fly import fly
    from apfsa_mj.run.spec import RunSpec

    scene = resolve_scene(str(scene_file))
    # As the bench does: track mode over the scene file's own flight section.
    spec = RunSpec.build(scene, planner, seed=seed, flight_overrides={"mode": "track"})
    return fly(spec, plan=plan).metrics


def test_fly_fills_the_flight_columns(tmp_path: Path) -> None:
    files = {}
    for name, content in FLIGHT_SCENES.items():
        files[name] = tmp_path / f"{name}.json"
        files[name].write_text(json.dumps(content))
    out = tmp_path / "flown"
    argv = ["bench", "--scenarios", ",".join(str(f) for f in files.values()),
            "--planners", "apfsa,astar", "--runs", "1", "--jobs", "1", "--budget", "0.2",
            "--fly", "--quiet", "--no-figures", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    rows = read_csv(out / "runs.csv")
    assert len(rows) == 6
    for row in rows:
        name = Path(row["scenario"]).stem
        if name == "walled":  # nothing to track: not flown, no flight columns
            assert row["success"] == "0" and row["flown"] == "0"
            assert all(row[c] == "" for c in ("reached", "collided", "end_reason"))
            continue
        assert row["flown"] == "1", row
        assert row["reached"] in ("0", "1") and row["collided"] in ("0", "1")
        assert row["end_reason"].startswith("track: ")
        assert int(row["contacts"]) >= 0 and float(row["min_clearance_m"]) > -1.0
        if name == "open":
            assert (row["reached"], row["collided"], row["contacts"]) == ("1", "0", "0"), row
            assert row["end_reason"] == "track: reached goal"
        else:
            assert (row["reached"], row["collided"], row["end_reason"]) == (
                "0", "1", "track: collision",
            ), row  # fmt: skip
            assert int(row["contacts"]) >= 1 and row["no_fly_violations"] == "0"
        # The same plan flown directly gives the same columns.
        scene = resolve_scene(row["scenario"])
        plan = make_planner(row["planner"], scene).plan(seed=int(row["seed"]))
        assert row["length_m"] == f"{plan.length_m:.6f}"  # the plan the bench flew
        m = direct_flight(Path(row["scenario"]), row["planner"], int(row["seed"]), plan)
        assert row["reached"] == ("1" if m["reached"] else "0")
        assert row["collided"] == ("1" if m["collided"] else "0")
        assert row["contacts"] == str(m["contacts"]["total_events"])
        assert row["no_fly_violations"] == str(m["no_fly_violations"]["total_events"])
        assert row["end_reason"] == f"track: {m['end_reason']}"
        clearance = min(v for v in m["min_clearance_m"].values() if v is not None)
        assert clearance > 0.0 and row["min_clearance_m"] == f"{clearance:.6f}"
    summary = read_csv(out / "summary.csv")
    assert len(summary) == 6
    for s in summary:
        name = Path(s["scenario"]).stem
        if name == "walled":
            assert s["flown"] == "0" and s["collision_free_rate"] == ""
            continue
        assert s["flown"] == "1" and s["collision_free_rate"] != ""
        rate = 1.0 if name == "open" else 0.0
        assert float(s["collision_free_rate"]) == float(s["flight_success_rate"]) == rate
    # A flown bench is another configuration than an unflown one.
    unflown = tmp_path / "unflown"
    assert main([*[a for a in argv if a != "--fly"][:-1], str(unflown)]) == 0
    assert {r["config_hash"] for r in rows}.isdisjoint(
        r["config_hash"] for r in read_csv(unflown / "runs.csv")
    )


def test_over_a_terrain_every_planner_plans_above_the_flights_floor() -> None:
    """The bench plans over the terrain raised by the flight's floor (``min_agl_m``), as
    guidance does, so a tracked path does not end its flight below the floor; the
    verification stays on the scene itself. Without terrain the scene is planned as is."""
    from apfsa_mj.experiments.task import bench_planning_scene
    from apfsa_mj.flight.config import scene_flight_config
    from tests.terrain import ridge_scene

    scene = ridge_scene()
    view = bench_planning_scene(scene)
    assert view.terrain is not None and scene.terrain is not None
    lift = float(view.terrain.heights.max() - scene.terrain.heights.max())
    assert lift == pytest.approx(scene_flight_config(scene).min_agl_m)  # the default 2 m
    flat = get_scene("demo")
    assert bench_planning_scene(flat) is flat
    row, path = TaskRunner({"ridge": scene}).run(Task("ridge", "astar", 0, "h", {}, True, False))
    assert row["success"] == "1" and row["path_verified"] == "1"
    assert path is not None
    w = np.array(path["waypoints"])
    s = np.linspace(0.0, 1.0, 50)[:, None, None]
    samples = (w[:-1] + s * (w[1:] - w[:-1])).reshape(-1, 3)
    agl = samples[:, 2] - scene.terrain.height(samples[:, 0], samples[:, 1])
    inner = np.linalg.norm(samples[:, :2] - w[0, :2], axis=1) > 1.0  # past the start
    assert agl[inner].min() >= lift  # the floor held along the whole path


def test_a_scenes_shared_indexes_are_built_before_any_planner_runs_on_it(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The spatial grids and the clearance index, built on first use, are built before
    the first planner of a scene is made, so no planner's time pays for them."""
    from tests.terrain import ridge_scene

    scene = ridge_scene()
    seen: list[set[str]] = []
    real = task_module.make_planner

    def spying(name: str, planning_scene: Any, overrides: Any) -> Any:
        seen.append({key for key in planning_scene.__dict__ if key.startswith("_")})
        return real(name, planning_scene, overrides)

    monkeypatch.setattr(task_module, "make_planner", spying)
    runner = TaskRunner({"ridge": scene})
    row, _ = runner.run(Task("ridge", "apfsa", 0, "h", {}, False, False))
    runner.run(Task("ridge", "rrtconnect", 0, "h", {}, False, False))
    assert row["success"] == "1" and len(seen) == 2
    for keys in seen:
        assert {"_tree_grid", "_sphere_grid", "_clearance_index"} <= keys
    assert scene.terrain is not None and "_index" in scene.terrain.__dict__


def test_preparing_a_scene_changes_no_answer() -> None:
    from apfsa_mj.geometry.prepared import prepare

    scene = get_scene("forest:0")
    fresh = make_planner("apfsa", get_scene("forest:0")).plan(0)
    assert prepare(scene) is scene
    again = make_planner("apfsa", scene).plan(0)
    np.testing.assert_array_equal(again.waypoints, fresh.waypoints)


def test_no_earlier_garbage_is_left_for_a_planners_clock(monkeypatch: pytest.MonkeyPatch) -> None:
    """Garbage in cycles from before a task is collected before its planner starts.

    A full collection with a flown mountain scene in memory takes ~0.1 s, against plans
    of 0.03-0.05 s: left to fall inside a plan, it made that plan's time 3-5x its median.
    """
    import gc
    import weakref

    class Node:
        def __init__(self) -> None:
            self.other: Node = self

    scene = get_scene("paper-local-minimum")
    runner = TaskRunner({"lm": scene})
    runner.run(Task("lm", "apfsa", 0, "h", {}, False, False))  # the planner is kept
    planner = next(iter(runner.planners.values()))
    alive_at_start: list[bool] = []
    real_plan = planner.plan

    def plan(seed: int = 0) -> Any:
        alive_at_start.append(garbage() is not None)
        return real_plan(seed)

    monkeypatch.setattr(planner, "plan", plan)
    was_enabled = gc.isenabled()
    gc.disable()  # so that only the runner can collect the cycle
    try:
        node = Node()
        garbage = weakref.ref(node)
        del node  # unreachable now, but a cycle: only the collector frees it
        assert garbage() is not None
        row, _ = runner.run(Task("lm", "apfsa", 0, "h", {}, False, False))
    finally:
        if was_enabled:
            gc.enable()
    assert row["success"] == "1" and alive_at_start == [False]
