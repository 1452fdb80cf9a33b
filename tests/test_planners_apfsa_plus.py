"""APF-SA+ (``apfsa-plus``): wide traps left, honest failure, online guidance.

The pieces of its escape are tested in test_planners_escape_plus.py, the shortening of
its flown track (``smooth_path``, ``MoverClock``) in test_planners_shortening.py.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from apfsa_mj.flight.config import FlightConfig
from apfsa_mj.geometry import check_path, segment_is_free
from apfsa_mj.outcomes import REACHED
from apfsa_mj.planners import PLANNERS, make_planner
from apfsa_mj.planners.apfsa import ApfsaPlanner, SimulatedAnnealingEscape
from apfsa_mj.planners.apfsa_plus import ApfsaPlusParams, ApfsaPlusPlanner, ApfsaPlusStepper
from apfsa_mj.planners.base import StepOutput
from apfsa_mj.planners.escape_plus import HINT_BUDGET, NO_ROUTE
from apfsa_mj.run.fly import fly
from apfsa_mj.run.spec import RunSpec
from apfsa_mj.scenarios import get_scene
from apfsa_mj.scene import Scene, Sphere, validated
from tests.planner_cases import assert_verified, ring_scene
from tests.terrain import ridge_scene

TRAPS = ("wall", "wall-gap", "cup", "gauntlet", "dense")


def shell_scene() -> Scene:
    """The goal inside a closed shell of overlapping no-fly spheres, clear of the ground and
    the ceiling (a 2D slice does not tell it is sealed, the 3D grid does)."""
    centre = np.array([90.0, 90.0, 10.0])
    n = 90
    k = np.arange(n) + 0.5
    polar = np.arccos(1.0 - 2.0 * k / n)
    azimuth = math.pi * (1.0 + math.sqrt(5.0)) * k
    dirs = np.stack(
        [np.cos(azimuth) * np.sin(polar), np.sin(azimuth) * np.sin(polar), np.cos(polar)], axis=1
    )
    spheres = tuple(
        Sphere(center=tuple(float(v) for v in centre + 6.0 * d), radius=2.0) for d in dirs
    )
    goal = (float(centre[0]), float(centre[1]), float(centre[2]))
    return validated(
        Scene(
            name="sealed-shell",
            bounds=((0.0, 0.0, 0.0), (120.0, 120.0, 20.0)),
            uav_radius=0.3,
            start=(10.0, 12.0, 10.0),
            goal=goal,
            spheres=spheres,
        )
    )


# ----------------------------------------------------------------------------------------
# Registry: a named variant beside the paper's algorithm
# ----------------------------------------------------------------------------------------


def test_registered_as_a_reactive_variant_and_the_paper_variant_is_unchanged() -> None:
    spec = PLANNERS["apfsa-plus"]
    assert spec.reactive
    assert spec.load() == (ApfsaPlusPlanner, ApfsaPlusParams)
    scene = get_scene("paper-local-minimum")
    paper = make_planner("apfsa", scene)
    assert type(paper) is ApfsaPlanner
    assert isinstance(paper.make_escape(), SimulatedAnnealingEscape)
    plus = make_planner("apfsa-plus", scene, {"lookahead": 8.0})
    assert isinstance(plus, ApfsaPlusPlanner) and plus.params.lookahead == 8.0
    assert isinstance(plus.stepper(0), ApfsaPlusStepper)


# ----------------------------------------------------------------------------------------
# Wide traps
# ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("family", TRAPS)
def test_reaches_the_goal_on_95_percent_of_20_trap_scenes_with_verified_paths(
    family: str,
) -> None:
    reached = 0
    for seed in range(20):
        scene = get_scene(f"{family}:{seed}")
        result = make_planner("apfsa-plus", scene).plan(seed=0)
        assert_verified(scene, result)
        if result.success:
            reached += 1
            assert result.reason == REACHED
            np.testing.assert_array_equal(result.waypoints[-1], scene.goal_array)
            assert result.length_m >= scene.straight_line_length - 1e-9
            assert result.length_m <= result.extra["flown_length_m"] + 1e-9
    assert reached >= 19, (family, reached)


def test_the_paper_escape_does_not_leave_these_traps() -> None:
    """The reason for the variant: the paper's APF-SA gives up in the cups and gauntlets."""
    for name in ("cup:0", "cup:1", "gauntlet:0", "gauntlet:1"):
        scene = get_scene(name)
        assert not make_planner("apfsa", scene).plan(seed=0).success, name
        assert make_planner("apfsa-plus", scene).plan(seed=0).success, name


def test_flown_track_is_verified_and_escapes_are_exactly_checked_segments() -> None:
    """Without shortening, the path is the flown track: field steps and every escape move
    (annealing jumps, moves along the route) are checked segments of it."""
    for name in ("wall:1", "wall-gap:1", "cup:2", "gauntlet:2", "dense:2"):
        scene = get_scene(name)
        result = make_planner("apfsa-plus", scene, {"smooth": False}).plan(seed=0)
        assert result.success, (name, result.reason)
        assert_verified(scene, result)
        d = result.diagnostics
        assert d is not None and int(d.escape.sum()) == result.sa_escapes >= 1
        seg = np.linalg.norm(np.diff(result.waypoints, axis=0), axis=1)
        jumps = seg[d.escape[:-1]]
        assert np.all(
            jumps <= max(ApfsaPlusParams().lookahead, ApfsaPlusParams().sa_radius_max) + 1e-9
        )
        assert result.extra["hints"] >= 1  # a wide trap needs the global hint


def test_a_small_local_minimum_is_left_by_annealing_alone() -> None:
    scene = get_scene("paper-local-minimum")
    for seed in range(10):
        result = make_planner("apfsa-plus", scene).plan(seed=seed)
        assert result.success, result.reason
        assert_verified(scene, result)
        assert result.sa_escapes >= 1 and result.extra["hints"] == 0


def test_same_seed_same_path() -> None:
    scene = get_scene("wall:2")
    a = make_planner("apfsa-plus", scene).plan(seed=3)
    b = make_planner("apfsa-plus", scene).plan(seed=3)
    np.testing.assert_array_equal(a.waypoints, b.waypoints)
    np.testing.assert_array_equal(a.times, b.times)


# ----------------------------------------------------------------------------------------
# Honest failure
# ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("make_scene", [ring_scene, shell_scene])
def test_sealed_goal_ends_in_bounded_steps_with_the_reason(
    make_scene: Callable[[], Scene],
) -> None:
    scene = make_scene()
    params = ApfsaPlusParams()
    result = make_planner("apfsa-plus", scene).plan(seed=0)
    assert not result.success
    assert result.reason == NO_ROUTE
    # Bounded: one route request, a handful of grid searches, far fewer steps than budget.
    assert result.extra["hints"] == 1
    assert 1 <= result.extra["hint_searches"] <= 5
    assert result.extra["steps"] < params.max_steps // 4
    assert_verified(scene, result)  # the part flown never crosses an obstacle
    far = np.linalg.norm(result.waypoints - scene.goal_array, axis=1)
    assert np.all(far > 4.0)


def test_sealed_goal_stops_the_online_stepper() -> None:
    scene = ring_scene()
    stepper = make_planner("apfsa-plus", scene).stepper(seed=1)
    p, t = scene.start_array.copy(), 0.0
    for calls in range(1, 5001):  # noqa: B007
        out = stepper.step(p, t)
        if out.done:
            break
        t += float(np.linalg.norm(out.waypoint - p)) / out.speed
        p = out.waypoint
    assert out.status == NO_ROUTE
    assert calls < 5000
    again = stepper.step(p, t + 1.0)  # it stays stopped, with the reason
    assert again.status == NO_ROUTE and np.array_equal(again.waypoint, p)


def test_a_hint_search_out_of_budget_runs_again_greedier_and_crosses_a_ridge() -> None:
    # The ridge blocks the slice at the UAV's (and the goal's) altitude; the optimal 3D
    # search floods the valley before the ridge and spends its budget (as on mountain:4
    # before hint_greed); the weighted one climbs it.
    scene = ridge_scene()
    here = tuple(scene.start)
    settings = {"hint_expansions": 300}
    stuck = make_planner("apfsa-plus", scene, {**settings, "hint_greed": 1.0}).stepper(0)
    assert stuck._plan_route(here) is None and stuck.failure == HINT_BUDGET
    stepper = make_planner("apfsa-plus", scene, settings).stepper(0)
    route = stepper._plan_route(here)
    assert route is not None and stepper.failure is None
    assert stepper.hint_searches > stuck.hint_searches  # the searches run again
    assert np.array_equal(route.points[0], here) and np.array_equal(route.points[-1], scene.goal)
    assert check_path(scene, route.points).ok


# ----------------------------------------------------------------------------------------
# Online guidance
# ----------------------------------------------------------------------------------------


def test_online_stepper_holds_escape_targets_and_steps_from_the_measured_position() -> None:
    scene = get_scene("wall:0")
    stepper = make_planner("apfsa-plus", scene).stepper(seed=0)
    p, t = scene.start_array.copy(), 0.0
    out = stepper.step(p, t)
    while not out.escape:
        assert isinstance(out, StepOutput) and out.status is None
        t += float(np.linalg.norm(out.waypoint - p)) / out.speed
        p = out.waypoint
        out = stepper.step(p, t)
    target = out.waypoint
    assert segment_is_free(scene, p, target)
    again = stepper.step(p + 0.3 * (target - p), t + 0.5)
    np.testing.assert_array_equal(again.waypoint, target)
    assert again.escape and scene.speed.min <= again.speed <= scene.speed.max


def test_guides_the_uav_through_a_wall_trap_without_contacts() -> None:
    scene = get_scene("wall:0")
    m = fly(RunSpec.build(scene, "apfsa-plus", flight=FlightConfig(mode="guide"))).metrics
    assert m["reached"], m["end_reason"]
    assert m["contacts"]["total_events"] == 0
    assert m["no_fly_violations"]["total_events"] == 0
    assert m["out_of_bounds_events"] == 0
    assert m["sa_escapes"] >= 1  # it was trapped, and escaped online


def test_the_flown_track_comes_with_its_step_diagnostics_and_a_shortened_path_without() -> None:
    """Diagnostics (forces, temperature per step) describe the stepped track: they come
    with it when it is the result (``smooth=False``), and are not built for a shortened
    path, which has none."""
    scene = get_scene("paper-local-minimum")
    track = make_planner("apfsa-plus", scene, {"smooth": False}).plan(0)
    assert track.success and track.diagnostics is not None
    assert len(track.diagnostics.resultant) >= len(track.waypoints) - 1
    assert np.isfinite(track.diagnostics.attractive).all()
    short = make_planner("apfsa-plus", scene).plan(0)
    assert short.success and short.extra["smoothed"] and short.diagnostics is None
