"""Grid A* (26-connected, on the eq. 2 grid), shortcut and tightened: the near-optimal reference."""

from __future__ import annotations

import math

import numpy as np
import pytest

from apfsa_mj.geometry import check_path, flight_box
from apfsa_mj.planners import make_planner
from apfsa_mj.scene import Cylinder, Scene, validated
from tests.planner_cases import (
    assert_search_planner_bends_round_the_trees,
    assert_search_planner_reports_the_sealed_goal,
    assert_valid_result,
    small_scene,
)


def test_astar_finds_a_verified_path() -> None:
    assert_search_planner_bends_round_the_trees("astar")


def test_astar_reports_sealed_goal_as_failure() -> None:
    assert_search_planner_reports_the_sealed_goal("astar")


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


def test_astar_keeps_the_margin() -> None:
    scene = small_scene()
    result = make_planner("astar", scene, {"margin_m": 0.5}).plan()
    assert result.success
    assert check_path(scene, result.waypoints, margin=0.5).ok
    assert result.extra["min_clearance_m"] >= 0.5 - 1e-9


def test_a_grid_too_large_for_the_free_memory_is_one_config_error(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import apfsa_mj.planners.astar as astar_module
    from apfsa_mj.exceptions import ConfigError
    from apfsa_mj.scenarios import get_scene

    monkeypatch.setattr(astar_module, "available_memory", lambda: 1e6)
    with pytest.raises(ConfigError, match=r"astar: a 1 m grid of .* cells needs about .* free"):
        make_planner("astar", get_scene("forest:0")).plan(0)
