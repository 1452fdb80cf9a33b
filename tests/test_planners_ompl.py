"""OMPL's planners (RRT, RRT-Connect, RRT*, Informed RRT*, BIT*, AORRTC): seeding,
termination, simplification, exact checks, and AORRTC's crashes kept to a child process."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from apfsa_mj.geometry import check_path
from apfsa_mj.planners import make_planner
from apfsa_mj.planners.ompl_planners import ompl_seed
from tests.planner_cases import (
    assert_search_planner_bends_round_the_trees,
    assert_search_planner_reports_the_sealed_goal,
    assert_valid_result,
    budget_overrides,
    small_scene,
)

OMPL = ("rrt", "rrtstar", "informed_rrtstar", "rrtconnect", "bitstar", "aorrtc")
REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", OMPL)
def test_ompl_planner_finds_a_verified_path(name: str) -> None:
    assert_search_planner_bends_round_the_trees(name)


@pytest.mark.parametrize("name", OMPL)
def test_ompl_planner_reports_sealed_goal_as_failure(name: str) -> None:
    assert_search_planner_reports_the_sealed_goal(name)


def test_ompl_seed_is_never_zero_and_fits_32_bits() -> None:
    assert [ompl_seed(s) for s in (0, 1, 41)] == [1, 2, 42]
    assert ompl_seed(2**32 - 2) == 2**32 - 1
    assert ompl_seed(2**32 - 1) == 1  # wraps round, past 0 (which OMPL ignores)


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
        "import json\n"
        "from tests.planner_cases import small_scene\n"
        "from apfsa_mj.planners import make_planner\n"
        "r = make_planner('rrt', small_scene()).plan(seed=11)\n"
        "print(json.dumps(r.waypoints.tolist()))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
        cwd=REPO,
    )
    there = np.array(json.loads(out.stdout.strip().splitlines()[-1]))
    np.testing.assert_array_equal(here.waypoints, there)


@pytest.mark.parametrize("name", ["rrt", "informed_rrtstar", "rrtconnect", "bitstar", "aorrtc"])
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


@pytest.mark.parametrize("name", ["rrtconnect", "bitstar", "aorrtc"])
def test_new_ompl_planners_are_seeded_like_the_others(name: str) -> None:
    scene = small_scene()
    first = make_planner(name, scene, budget_overrides(name)).plan(seed=3)
    again = make_planner(name, scene, budget_overrides(name)).plan(seed=3)
    assert first.extra["ompl_seed"] == ompl_seed(3)
    np.testing.assert_array_equal(first.waypoints, again.waypoints)
    assert not first.extra["simplified"]  # raw planner quality by default


def test_a_crash_in_the_child_process_is_an_honest_failure(monkeypatch: pytest.MonkeyPatch) -> None:
    import os
    import signal

    from apfsa_mj.planners.ompl_planners import AorrtcPlanner

    def crash(self: AorrtcPlanner, seed: int) -> None:
        os.kill(os.getpid(), signal.SIGSEGV)

    monkeypatch.setattr(AorrtcPlanner, "_plan", crash)
    scene = small_scene()
    result = make_planner("aorrtc", scene, budget_overrides("aorrtc")).plan(seed=0)
    assert result.success is False
    assert "crashed" in result.reason and "SIGSEGV" in result.reason
    assert result.extra["crashed"] == "signal SIGSEGV"
    np.testing.assert_array_equal(result.waypoints, scene.start_array[None, :])


def test_a_path_that_does_not_join_start_and_goal_is_no_success() -> None:
    from apfsa_mj.planners.ompl_planners import _joins

    scene = small_scene()
    s, g = scene.start_array, scene.goal_array
    assert _joins(np.stack([s, g]), s, g)
    assert not _joins(np.stack([g, g]), s, g)  # what OMPL 2.0.1's AORRTC can report
    assert not _joins(s[None, :], s, g)
