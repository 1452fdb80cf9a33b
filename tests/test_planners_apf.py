"""Classic APF (Khatib), the paper's baseline: no escape, so traps end the plan."""

from __future__ import annotations

import numpy as np

from apfsa_mj.outcomes import STUCK
from apfsa_mj.planners import make_planner
from apfsa_mj.planners.apf import ApfParams, ApfPlanner
from apfsa_mj.planners.fields import ClassicField
from apfsa_mj.scenarios import get_scene
from tests.planner_cases import assert_collision_free


def test_classic_apf_has_the_classic_field_and_no_escape() -> None:
    planner = ApfPlanner(get_scene("paper-local-minimum"), ApfParams(beta=80.0, rho0=4.0))
    assert planner.make_escape() is None
    assert planner.make_field() == ClassicField(eta=1.0, beta=80.0, rho0=4.0)


def test_classic_apf_gets_stuck_in_the_local_minimum() -> None:
    scene = get_scene("paper-local-minimum")
    result = make_planner("apf", scene).plan(seed=0)
    assert not result.success
    assert result.reason == STUCK
    assert result.extra["steps"] < ApfParams().max_steps  # it stops, it does not loop
    # It stopped in front of the sphere on the start-goal line, far from the goal.
    end = result.waypoints[-1]
    assert end[0] < 100.0 - 4.0 and abs(end[1] - 100.0) < 1e-9 and abs(end[2] - 10.0) < 1e-9
    assert np.linalg.norm(end - scene.goal_array) > 80.0
    assert_collision_free(scene, result)


def test_classic_apf_does_not_reach_the_unreachable_target() -> None:
    """The goal lies within ``rho0`` of a no-fly zone: its repulsion outweighs the attraction."""
    scene = get_scene("paper-unreachable-target")
    classic = make_planner("apf", scene).plan(seed=0)
    assert not classic.success
    assert np.linalg.norm(classic.waypoints[-1] - scene.goal_array) > ApfParams().goal_tolerance
    assert_collision_free(scene, classic)
