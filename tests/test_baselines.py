"""Baseline planners (OMPL RRT / RRT* / Informed RRT*, grid A*) and the planner contract."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from apfsa_mj.exceptions import ConfigError
from apfsa_mj.geometry import check_path, flight_box
from apfsa_mj.outcomes import NO_PATH, REACHED
from apfsa_mj.planners import PLANNERS, make_planner
from apfsa_mj.planners.base import PlanResult
from apfsa_mj.scene import Cylinder, Scene, Sphere, validated

BASELINES = ("rrt", "rrtstar", "informed_rrtstar", "astar")
BUDGET_S = 0.3


def small_scene() -> Scene:
    """30 x 20 x 8 m: full-height trees block the straight line, a no-fly zone beside it."""
    return validated(
        Scene(
            name="small",
            bounds=((0.0, 0.0, 0.0), (30.0, 20.0, 8.0)),
            uav_radius=0.3,
            start=(2.0, 10.0, 3.0),
            goal=(28.0, 10.0, 3.0),
            cylinders=(
                Cylinder(center=(15.0, 10.0), radius=1.5, height=8.0),
                Cylinder(center=(10.0, 7.0), radius=1.0, height=8.0),
                Cylinder(center=(20.0, 13.0), radius=1.0, height=5.0),
            ),
            spheres=(Sphere(center=(15.0, 5.0, 3.0), radius=2.0),),
        )
    )


def sealed_scene() -> Scene:
    """The goal inside a ring of overlapping trees as tall as the box: no path exists."""
    goal = (10.0, 10.0, 3.0)
    ring = tuple(
        Cylinder(
            center=(goal[0] + 3.0 * math.cos(a), goal[1] + 3.0 * math.sin(a)),
            radius=1.0,
            height=6.0,
        )
        for a in np.linspace(0.0, 2.0 * math.pi, 12, endpoint=False)
    )
    return validated(
        Scene(
            name="sealed",
            bounds=((0.0, 0.0, 0.0), (20.0, 20.0, 6.0)),
            uav_radius=0.3,
            start=(2.0, 2.0, 3.0),
            goal=goal,
            cylinders=ring,
        )
    )


def budget_overrides(name: str) -> dict[str, float]:
    """Short time budgets for every planner that has one."""
    params = PLANNERS[name].default_params()
    names = {f.name for f in dataclasses.fields(params)}
    return {"time_budget_s": BUDGET_S} if "time_budget_s" in names else {}


def assert_valid_result(result: PlanResult, scene: Scene, name: str) -> None:
    assert isinstance(result, PlanResult)
    assert result.planner == name
    w = np.asarray(result.waypoints, dtype=float)
    assert w.ndim == 2 and w.shape[1] == 3 and len(w) >= 1
    np.testing.assert_allclose(w[0], scene.start_array, atol=1e-9)
    if result.success:
        np.testing.assert_allclose(w[-1], scene.goal_array, atol=1e-9)
        assert result.reason == REACHED
    t = np.asarray(result.times, dtype=float)
    assert t.shape == (len(w),)
    assert np.all(np.diff(t) >= 0.0)
    check = check_path(scene, w)
    assert check.ok, (name, check)
    assert result.planning_time_s >= 0.0
    assert result.energy_j == pytest.approx(result.length_m * scene.energy.w_per_m)


# ----------------------------------------------------------------------------------------
# Each baseline
# ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", BASELINES)
def test_baseline_finds_a_verified_path(name: str) -> None:
    scene = small_scene()
    result = make_planner(name, scene, budget_overrides(name)).plan(seed=0)
    assert result.success, result.reason
    assert_valid_result(result, scene, name)
    # The straight line is blocked, so the path must bend round the trees.
    assert result.length_m > scene.straight_line_length + 0.1
    assert check_path(scene, np.stack([scene.start_array, scene.goal_array])).ok is False
    # Constant speed scene.speed.max along the path.
    assert result.times[-1] == pytest.approx(result.length_m / scene.speed.max)
    lower, upper = flight_box(scene)
    assert np.all(result.waypoints >= lower - 1e-9) and np.all(result.waypoints <= upper + 1e-9)


@pytest.mark.parametrize("name", BASELINES)
def test_baseline_reports_sealed_goal_as_failure(name: str) -> None:
    scene = sealed_scene()
    result = make_planner(name, scene, budget_overrides(name)).plan(seed=0)
    assert not result.success
    assert result.reason == NO_PATH
    assert_valid_result(result, scene, name)
    # Whatever was planned stays outside the ring.
    assert np.all(np.hypot(*(result.waypoints[:, :2] - scene.goal_array[:2]).T) > 3.0)


# ----------------------------------------------------------------------------------------
# OMPL specifics: seeding scheme, termination, simplification
# ----------------------------------------------------------------------------------------


def test_rrt_same_seed_same_path_in_one_process() -> None:
    scene = small_scene()
    first = make_planner("rrt", scene).plan(seed=7)
    make_planner("rrtstar", scene, {"time_budget_s": 0.05}).plan(seed=1)  # uses OMPL's RNG
    again = make_planner("rrt", scene).plan(seed=7)
    other = make_planner("rrt", scene).plan(seed=8)
    assert first.success and again.success
    assert first.extra["termination"] == "solved" and first.extra["reproducible"]
    np.testing.assert_array_equal(first.waypoints, again.waypoints)
    assert first.waypoints.shape != other.waypoints.shape or not np.array_equal(
        first.waypoints, other.waypoints
    )


def test_rrtstar_iteration_budget_is_reproducible_and_time_budget_is_not() -> None:
    scene = small_scene()
    overrides = {"max_iterations": 300, "time_budget_s": 30.0}
    a = make_planner("rrtstar", scene, overrides).plan(seed=3)
    b = make_planner("rrtstar", scene, overrides).plan(seed=3)
    assert a.extra["termination"] == "iterations" and a.extra["reproducible"]
    assert a.extra["iterations"] == 300
    np.testing.assert_array_equal(a.waypoints, b.waypoints)
    timed = make_planner("rrtstar", scene, {"time_budget_s": 0.1}).plan(seed=3)
    assert timed.extra["termination"] == "time" and not timed.extra["reproducible"]


def test_seeded_rrt_matches_a_fresh_process() -> None:
    scene = small_scene()
    make_planner("informed_rrtstar", scene, {"time_budget_s": 0.05}).plan(seed=0)
    here = make_planner("rrt", scene).plan(seed=11)
    code = (
        "import json, sys\n"
        "sys.path.insert(0, 'tests')\n"
        "from test_baselines import small_scene\n"
        "from apfsa_mj.planners import make_planner\n"
        "r = make_planner('rrt', small_scene()).plan(seed=11)\n"
        "print(json.dumps(r.waypoints.tolist()))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60
    )
    there = np.array(json.loads(out.stdout.strip().splitlines()[-1]))
    np.testing.assert_array_equal(here.waypoints, there)


@pytest.mark.parametrize("name", ["rrt", "informed_rrtstar"])
def test_simplified_path_is_reported_next_to_the_raw_one(name: str) -> None:
    scene = small_scene()
    overrides = {**budget_overrides(name), "simplify": True}
    result = make_planner(name, scene, overrides).plan(seed=2)
    assert result.success
    assert result.extra["simplified"]
    assert result.extra["simplified_length_m"] == pytest.approx(result.length_m)
    assert result.extra["simplified_length_m"] <= result.extra["raw_length_m"] + 1e-9
    assert_valid_result(result, scene, name)
    raw = make_planner(name, scene, budget_overrides(name)).plan(seed=2)
    assert not raw.extra["simplified"] and "simplified_length_m" not in raw.extra
    assert raw.length_m == pytest.approx(raw.extra["raw_length_m"])


def test_ompl_uses_the_exact_motion_validator_and_margin() -> None:
    scene = small_scene()
    result = make_planner("rrt", scene, {"margin_m": 0.5}).plan(seed=4)
    assert result.success
    assert result.extra["motion_checks"] > 0
    assert check_path(scene, result.waypoints, margin=0.5).ok


# ----------------------------------------------------------------------------------------
# A* specifics
# ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(("distance", "radius", "cell"), [(10.0, 1.0, 1.0), (12.0, 3.0, 1.3)])
def test_astar_is_near_optimal_round_one_trunk(distance: float, radius: float, cell: float) -> None:
    """Shortest way past a trunk as tall as the box: two tangents and an arc."""
    scene = validated(
        Scene(
            bounds=((-15.0, -15.0, 0.0), (15.0, 15.0, 6.0)),
            uav_radius=0.3,
            start=(-distance, 0.0, 3.0),
            goal=(distance, 0.0, 3.0),
            cylinders=(Cylinder(center=(0.0, 0.0), radius=radius, height=6.0),),
        )
    )
    big = radius + scene.uav_radius
    arc = math.pi - 2.0 * math.acos(big / distance)
    shortest = 2.0 * math.sqrt(distance**2 - big**2) + big * arc
    result = make_planner("astar", scene, {"cell_m": cell}).plan()
    assert result.success
    assert_valid_result(result, scene, "astar")
    assert shortest - 1e-6 <= result.length_m <= shortest * (1.0 + 1e-4)
    raw = make_planner("astar", scene, {"cell_m": cell, "shortcut": False}).plan()
    assert raw.success and check_path(scene, raw.waypoints).ok
    assert raw.length_m >= result.length_m
    assert raw.length_m == pytest.approx(result.extra["grid_path_length_m"])


def test_astar_grid_follows_eq_2() -> None:
    scene = small_scene()
    result = make_planner("astar", scene, {"cell_m": 0.5}).plan()
    lower, upper = flight_box(scene)
    assert result.extra["grid_shape"] == [int(v) for v in np.floor((upper - lower) / 0.5)]
    assert result.extra["expansions"] > 0


# ----------------------------------------------------------------------------------------
# Parameters
# ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "bad"),
    [
        ("rrt", {"time_budget_s": 0.0}),
        ("rrt", {"goal_bias": 1.5}),
        ("rrtstar", {"rewire_factor": 0.5}),
        ("informed_rrtstar", {"max_iterations": -1}),
        ("astar", {"cell_m": 0.0}),
        ("astar", {"margin_m": -0.1}),
        ("rrt", {"no_such_parameter": 1.0}),
    ],
)
def test_bad_parameters_are_rejected(name: str, bad: dict[str, float]) -> None:
    with pytest.raises(ConfigError):
        make_planner(name, small_scene(), bad)


# ----------------------------------------------------------------------------------------
# The contract every registered planner keeps
# ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(PLANNERS))
def test_planner_contract(name: str) -> None:
    spec = PLANNERS[name]
    try:
        spec.load()
    except ImportError as err:
        if name in BASELINES:
            raise
        pytest.skip(f"{name}: module {spec.module} does not import yet ({err})")
    scene = small_scene()
    planner = make_planner(name, scene, budget_overrides(name))
    assert planner.name == name
    result = planner.plan(seed=0)
    assert_valid_result(result, scene, name)
    assert result.seed == 0
    assert isinstance(result.success, bool) and isinstance(result.reason, str) and result.reason
    json.dumps(result.to_json_dict())
