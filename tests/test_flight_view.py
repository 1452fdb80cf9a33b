"""The planning view (``apfsa_mj.flight.view``): margins, the movers' reach, and what they buy."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from apfsa_mj.flight.config import FlightConfig
from apfsa_mj.flight.view import planning_view
from apfsa_mj.geometry import flight_box
from apfsa_mj.planners import make_planner
from apfsa_mj.run.fly import fly
from apfsa_mj.run.spec import RunSpec
from apfsa_mj.scene import Cylinder, MovingSphere, SinusoidMotion
from tests.flight import corridor

GUIDE = FlightConfig(mode="guide")
TREE = Cylinder(center=(30.0, 10.5), radius=1.5, height=10.0)
MOVER = MovingSphere(
    center=(30.0, 15.0, 5.0),
    radius=1.0,
    motion=SinusoidMotion(direction=(1.0, 0.0, 0.0), amplitude=2.0, omega=0.5),
)


def test_the_margin_inflates_obstacles_and_shrinks_the_bounds_but_keeps_start_and_goal() -> None:
    scene = corridor(start=(5.0, 10.0, 0.5), goal=(59.9, 10.0, 3.0))  # start low, goal near x1
    view = planning_view(scene, FlightConfig(safety_margin_m=1.0, mover_horizon_s=0.0))
    assert view.uav_radius == pytest.approx(scene.uav_radius + 1.0)
    lo, hi = np.array(view.bounds[0]), np.array(view.bounds[1])
    # Shrunk by 1 m, except where the start (z = 0.5) or the goal (x = 59.9) lie nearer.
    np.testing.assert_allclose(lo, [1.0, 1.0, 0.5])
    np.testing.assert_allclose(hi, [59.9, 19.0, 9.0])
    assert view.cylinders == scene.cylinders and view.start == scene.start


def test_no_margin_and_no_floor_leave_the_scene_as_it_is() -> None:
    scene = corridor(cylinders=(TREE,))
    assert planning_view(scene, FlightConfig(safety_margin_m=0.0, min_agl_m=0.0)) is scene


def test_the_floor_is_the_views_floor_and_the_planners_flight_box() -> None:
    scene = corridor(start=(5.0, 10.0, 4.0), goal=(55.0, 10.0, 3.0))
    view = planning_view(scene, FlightConfig(min_agl_m=2.0))
    assert view.floor_m == 2.0 and scene.floor_m == 0.0
    assert flight_box(view)[0][2] == 2.0
    assert flight_box(scene)[0][2] == pytest.approx(scene.uav_radius)
    # A goal below the floor lowers it to the goal's height.
    low_goal = planning_view(dataclasses.replace(scene, goal=(55.0, 10.0, 1.2)),
                             FlightConfig(min_agl_m=2.0))
    assert low_goal.floor_m == 1.2 and flight_box(low_goal)[0][2] == 1.2
    # Every planner keeps to the flight box: A* plans above the floor.
    plan = make_planner("astar", view, None).plan(seed=0)
    assert plan.success and plan.waypoints[:, 2].min() >= 2.0 - 1e-9


def test_movers_are_inflated_by_their_reach_over_the_horizon_or_dropped() -> None:
    scene = corridor(moving_spheres=(MOVER,))
    view = planning_view(scene, FlightConfig(safety_margin_m=0.0, mover_horizon_s=1.5))
    # Reach A |w| tau = 2 * 0.5 * 1.5 m.
    assert view.moving_spheres[0].radius == pytest.approx(1.0 + 1.5)
    assert view.moving_spheres[0].motion == MOVER.motion
    assert scene.moving_spheres[0].radius == 1.0  # the scene itself is untouched
    blind = planning_view(scene, FlightConfig(ignore_movers=True))
    assert blind.moving_spheres == ()


def test_a_larger_safety_margin_gives_a_larger_flown_clearance() -> None:
    scene = corridor(cylinders=(TREE,))
    flown = {}
    for margin in (0.0, 1.0, 2.0):
        m = fly(
            RunSpec.build(scene, "apfsa", flight=dataclasses.replace(GUIDE, safety_margin_m=margin))
        ).metrics
        assert m["reached"], m["end_reason"]
        assert m["configuration"]["flight"]["safety_margin_m"] == margin
        flown[margin] = m["min_clearance_m"]["trees"]
    assert flown[0.0] < flown[1.0] < flown[2.0], flown
    assert flown[1.0] > 0.9 * 1.0 and flown[2.0] > 0.9 * 2.0, flown
    assert all(math.isfinite(v) for v in flown.values())


def test_min_agl_raises_the_terrain_planning_sees_and_the_plans_keep_above_it() -> None:
    from apfsa_mj.geometry import check_path
    from apfsa_mj.geometry.terrain import terrain_index
    from apfsa_mj.planners import make_planner
    from tests.terrain import ridge_scene

    scene = ridge_scene()
    assert planning_view(scene, FlightConfig(min_agl_m=0.0)).terrain is scene.terrain
    view = planning_view(scene, FlightConfig(min_agl_m=2.0))
    assert view.terrain is not None and scene.terrain is not None
    np.testing.assert_allclose(view.terrain.elevation, scene.terrain.elevation + 2.0)
    plan = make_planner("apfsa", view).plan(0)
    assert plan.success
    assert check_path(view, plan.waypoints).ok
    # Every point of the path is at least min_agl_m + the inflated radius above the
    # ground beneath it (the raised surface is a vertical shift).
    w = plan.waypoints
    dense = np.concatenate([w[i] + np.linspace(0, 1, 20)[:, None] * (w[i + 1] - w[i])
                            for i in range(len(w) - 1)])
    agl = dense[:, 2] - scene.terrain.height(dense[:, 0], dense[:, 1])
    assert agl.min() >= 2.0 + view.uav_radius - 1e-6
    # A start lower than the floor lowers it to what keeps the start free.
    low = planning_view(
        ridge_scene(start=[5.0, 20.0, 1.6]), FlightConfig(min_agl_m=5.0)
    )
    index = terrain_index(low)
    assert index is not None
    room = index.point_distance(low.start_array) - low.uav_radius
    assert 1e-3 - 1e-9 <= room < 0.05  # still free, the lift as large as that allows
    assert low.terrain is not None and scene.terrain is not None
    lift = float(low.terrain.elevation[0, 0] - scene.terrain.elevation[0, 0])
    assert 0.5 < lift < 5.0
