"""Scenes and checks shared by the planners' tests (tests/test_planners_*.py).

``small_scene`` is solved by every registered planner (the registry contract plans on
it); ``sealed_ring_scene`` puts the goal inside a closed ring of trees (no path exists).
The ``assert_*`` helpers check a :class:`~apfsa_mj.planners.base.PlanResult` against the
exact geometry of :mod:`apfsa_mj.geometry`.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import Any

import numpy as np
import pytest

from apfsa_mj.geometry import check_path, flight_box
from apfsa_mj.outcomes import NO_PATH, REACHED
from apfsa_mj.planners import PLANNERS, make_planner
from apfsa_mj.planners.base import PlanResult
from apfsa_mj.scene import Cylinder, Scene, Sphere, Vec3, validated

# Iteration budget of OMPL's planners in the tests (plenty for the small scenes).
OMPL_ITERATIONS = 300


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


def sealed_ring_scene(
    name: str,
    extent: float,
    height: float,
    start: Vec3,
    goal: Vec3,
    ring_radius: float,
    trees: int,
) -> Scene:
    """The goal inside a ring of overlapping trees as tall as the box: no path exists.

    Args:
        name: Scene name.
        extent: Side [m] of the square box (``x`` and ``y`` from 0).
        height: Height [m] of the box and of every tree.
        start: Start [m], outside the ring.
        goal: Goal [m], the ring's centre.
        ring_radius: Distance [m] from the goal to every tree's axis.
        trees: Number of trees (radius 1 m), evenly spread; enough that they overlap.
    """
    ring = tuple(
        Cylinder(
            center=(goal[0] + ring_radius * math.cos(a), goal[1] + ring_radius * math.sin(a)),
            radius=1.0,
            height=height,
        )
        for a in np.linspace(0.0, 2.0 * math.pi, trees, endpoint=False)
    )
    return validated(
        Scene(
            name=name,
            bounds=((0.0, 0.0, 0.0), (extent, extent, height)),
            uav_radius=0.3,
            start=start,
            goal=goal,
            cylinders=ring,
        )
    )


def sealed_scene() -> Scene:
    """20 x 20 x 6 m, the goal inside a ring of 12 trees (radius 3 m): no path exists."""
    return sealed_ring_scene("sealed", 20.0, 6.0, (2.0, 2.0, 3.0), (10.0, 10.0, 3.0), 3.0, 12)


def ring_scene() -> Scene:
    """120 x 120 x 20 m, the goal inside a ring of 16 trees (radius 4 m): sealed off."""
    return sealed_ring_scene(
        "sealed-ring", 120.0, 20.0, (10.0, 12.0, 6.0), (90.0, 90.0, 6.0), 4.0, 16
    )


def budget_overrides(name: str) -> dict[str, Any]:
    """Budgets that keep a planner's test fast and its result reproducible.

    OMPL's planners end on an iteration budget (a time budget would make a run depend on
    the machine's load; the 30 s one only guards); the others' defaults are fast on the
    tests' small scenes (A*'s time budget only stops runaway searches).
    """
    params = PLANNERS[name].default_params()
    names = {f.name for f in dataclasses.fields(params)}
    if "max_iterations" in names:
        return {"max_iterations": OMPL_ITERATIONS, "time_budget_s": 30.0}
    return {}


def assert_collision_free(scene: Scene, result: PlanResult) -> None:
    """Every waypoint and segment against exact geometry, movers at the waypoint times."""
    check = check_path(scene, result.waypoints, result.times)
    assert check.ok, (scene.name, result.seed, check)
    lower, upper = flight_box(scene)
    assert np.all(result.waypoints >= lower) and np.all(result.waypoints <= upper)


def assert_verified(scene: Scene, result: PlanResult) -> None:
    """:func:`assert_collision_free`, and the path starts exactly at the scene's start."""
    assert_collision_free(scene, result)
    np.testing.assert_array_equal(result.waypoints[0], scene.start_array)


def assert_valid_result(result: PlanResult, scene: Scene, name: str) -> None:
    """What every planner's result promises (the registry contract's checks).

    Waypoints from the start (and, on success, to the goal, with reason ``REACHED``),
    times from 0 rising strictly, the path free of the static obstacles, the length the
    sum of the segments and the energy that of eq. (5).
    """
    assert isinstance(result, PlanResult)
    assert result.planner == name
    w = np.asarray(result.waypoints, dtype=float)
    assert w.ndim == 2 and w.shape[1] == 3 and len(w) >= 1
    np.testing.assert_allclose(w[0], scene.start_array, atol=1e-9)
    if result.success:
        np.testing.assert_allclose(w[-1], scene.goal_array, atol=1e-9)
        assert result.reason == REACHED
    else:
        assert isinstance(result.reason, str) and result.reason and result.reason != REACHED
    t = np.asarray(result.times, dtype=float)
    assert t.shape == (len(w),)
    assert t[0] == 0.0
    assert np.all(np.diff(t) > 0.0)
    check = check_path(scene, w)
    assert check.ok, (name, check)
    assert result.planning_time_s >= 0.0
    segments = [math.dist(a, b) for a, b in itertools.pairwise(w)]
    assert result.length_m == pytest.approx(math.fsum(segments), rel=1e-12, abs=1e-12)
    assert result.energy_j == pytest.approx(result.length_m * scene.energy.w_per_m)


def assert_search_planner_bends_round_the_trees(name: str) -> None:
    """A search planner (A*, OMPL's) on :func:`small_scene`: a verified path round the
    trees that block the straight line, timed at the top speed, inside the flight box."""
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


def assert_search_planner_reports_the_sealed_goal(name: str) -> None:
    """A search planner on :func:`sealed_scene`: ``NO_PATH``, and nothing inside the ring."""
    scene = sealed_scene()
    result = make_planner(name, scene, budget_overrides(name)).plan(seed=0)
    assert not result.success
    assert result.reason == NO_PATH
    assert_valid_result(result, scene, name)
    # Whatever was planned stays outside the ring.
    assert np.all(np.hypot(*(result.waypoints[:, :2] - scene.goal_array[:2]).T) > 3.0)
