"""APF-SA+ (``apfsa-plus``): wide traps left, honest failure, online guidance, the pieces."""

from __future__ import annotations

import math

import numpy as np
import pytest

from apfsa_mj.exceptions import ConfigError
from apfsa_mj.flight.config import FlightConfig
from apfsa_mj.geometry import (
    check_path,
    clearance_index,
    flight_box,
    path_length,
    path_mover_clearances,
    segment_is_free,
)
from apfsa_mj.geometry.grid import ClearanceGrid, GridLayout, clearance_grid
from apfsa_mj.outcomes import REACHED
from apfsa_mj.planners import PLANNERS, make_planner
from apfsa_mj.planners.apfsa import ApfsaPlanner, SimulatedAnnealingEscape
from apfsa_mj.planners.apfsa_plus import (
    ApfsaPlusParams,
    ApfsaPlusPlanner,
    ApfsaPlusStepper,
    MoverClock,
)
from apfsa_mj.planners.base import PlanResult
from apfsa_mj.planners.escape_plus import (
    NO_ROUTE,
    AdaptiveAnnealingEscape,
    Route,
    grid_route,
)
from apfsa_mj.planners.fields import total_potential
from apfsa_mj.planners.potential import StepOutput
from apfsa_mj.planners.shortening import shortcut
from apfsa_mj.run.fly import fly
from apfsa_mj.run.spec import RunSpec
from apfsa_mj.scenarios import get_scene
from apfsa_mj.scene import Cylinder, MovingSphere, Scene, SinusoidMotion, Sphere, validated

TRAPS = ("wall", "wall-gap", "cup", "gauntlet", "dense")


def hint_grid(scene: Scene, cell: float, cap: float, z_slice: float) -> ClearanceGrid:
    """The hint grid APF-SA+ searches: one layer of the flight box at ``z_slice``."""
    return clearance_grid(scene, GridLayout.nodes(*flight_box(scene), cell, z_slice), cap)


def assert_verified(scene: Scene, result: PlanResult) -> None:
    """Every waypoint and segment against exact geometry, movers at the waypoint times."""
    check = check_path(scene, result.waypoints, result.times)
    assert check.ok, (scene.name, result.seed, check)
    lower, upper = flight_box(scene)
    assert np.all(result.waypoints >= lower) and np.all(result.waypoints <= upper)
    np.testing.assert_array_equal(result.waypoints[0], scene.start_array)


def ring_scene() -> Scene:
    """The goal inside a ring of overlapping trees as tall as the box: sealed off."""
    goal = (90.0, 90.0, 6.0)
    ring = tuple(
        Cylinder(center=(goal[0] + 4.0 * math.cos(a), goal[1] + 4.0 * math.sin(a)),
                 radius=1.0, height=20.0)
        for a in np.linspace(0.0, 2.0 * math.pi, 16, endpoint=False)
    )
    return validated(Scene(name="sealed-ring", bounds=((0.0, 0.0, 0.0), (120.0, 120.0, 20.0)),
                           uav_radius=0.3, start=(10.0, 12.0, 6.0), goal=goal, cylinders=ring))


def shell_scene() -> Scene:
    """The goal inside a closed shell of overlapping no-fly spheres, clear of the ground and
    the ceiling (a 2D slice does not tell it is sealed, the 3D grid does)."""
    centre = np.array([90.0, 90.0, 10.0])
    n = 90
    k = np.arange(n) + 0.5
    polar = np.arccos(1.0 - 2.0 * k / n)
    azimuth = math.pi * (1.0 + math.sqrt(5.0)) * k
    dirs = np.stack([np.cos(azimuth) * np.sin(polar), np.sin(azimuth) * np.sin(polar),
                     np.cos(polar)], axis=1)
    spheres = tuple(Sphere(center=tuple(float(v) for v in centre + 6.0 * d), radius=2.0)
                    for d in dirs)
    return validated(Scene(name="sealed-shell", bounds=((0.0, 0.0, 0.0), (120.0, 120.0, 20.0)),
                           uav_radius=0.3, start=(10.0, 12.0, 10.0),
                           goal=tuple(float(v) for v in centre),  # type: ignore[arg-type]
                           spheres=spheres))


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


@pytest.mark.parametrize(
    "bad",
    [{"sa_growth": 0.5}, {"sa_radius_max": 1.0}, {"local_escapes": -1}, {"hint_cell": 0.0},
     {"lookahead": 0.1}, {"max_hints": 0}, {"tabu_width": 0.0}, {"alpha": 1.0}],
)
def test_bad_parameters_are_rejected(bad: dict[str, float]) -> None:
    with pytest.raises(ConfigError):
        make_planner("apfsa-plus", get_scene("wall:0"), bad)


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
        assert np.all(jumps <= max(ApfsaPlusParams().lookahead,
                                   ApfsaPlusParams().sa_radius_max) + 1e-9)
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


def test_shortening_keeps_forests_near_the_grid_reference() -> None:
    scene = get_scene("forest:0")
    plus = make_planner("apfsa-plus", scene).plan(seed=0)
    paper = make_planner("apfsa", scene).plan(seed=0)
    assert plus.success and paper.success
    assert_verified(scene, plus)
    assert plus.length_m <= paper.length_m
    assert plus.length_m < 1.005 * scene.straight_line_length


def test_shortening_with_moving_spheres_is_verified_at_the_new_times() -> None:
    """paper-complex has moving spheres: the shortened path arrives earlier than the
    flown track, so its shortcuts are tested in time, and it is kept only if it is free
    of the movers at its own (new) waypoint times."""
    scene = get_scene("paper-complex")
    assert scene.moving_spheres
    plus = make_planner("apfsa-plus", scene).plan(seed=0)
    assert plus.success and plus.extra["smoothed"]
    assert_verified(scene, plus)
    assert plus.length_m < plus.extra["flown_length_m"] - 1.0
    assert plus.length_m < 1.01 * scene.straight_line_length


def crossing_scene(phase: float) -> Scene:
    """One sphere sweeping across the straight line x = 50 (period 2 pi / 0.5 s)."""
    mover = MovingSphere(center=(50.0, 20.0, 5.0), radius=2.0, motion=SinusoidMotion(
        direction=(0.0, 1.0, 0.0), amplitude=4.0, omega=0.5, phase=phase))
    return validated(Scene(name="crossing", bounds=((0.0, 0.0, 0.0), (100.0, 40.0, 20.0)),
                           uav_radius=0.3, start=(2.0, 20.0, 5.0), goal=(98.0, 20.0, 5.0),
                           moving_spheres=(mover,)))


def test_mover_clock_tells_a_crossing_sphere_by_the_time_the_uav_gets_there() -> None:
    a, b = np.array([2.0, 20.0, 5.0]), np.array([98.0, 20.0, 5.0])
    verdicts = set()
    for phase in np.linspace(0.0, 2.0 * math.pi, 9):
        scene = crossing_scene(float(phase))
        clock = MoverClock(scene, ApfsaPlusParams(), ApfsaPlusPlanner(scene).make_field(), 0.05)
        t_b = clock.duration(a, b, 0.0)
        assert 96.0 / scene.speed.max <= t_b <= 96.0 / scene.speed.min
        flown = check_path(scene, np.array([a, b]), np.array([0.0, t_b]), margin=0.05)
        assert clock.free(a, b) == flown.ok
        verdicts.add(flown.ok)
        clock.advance(a, b)
        assert clock.t == pytest.approx(t_b)
    assert verdicts == {True, False}  # the phase decides, not the geometry alone


def test_timed_shortcut_keeps_only_segments_free_of_the_mover_in_time() -> None:
    """A track that hops over the sphere's plane: the static shortcut is the straight
    line whatever the phase; the timed one keeps it only when the sphere is elsewhere
    at the time, and every segment it adds is free of the sphere when it is flown."""
    differed = False
    for phase in np.linspace(0.0, 2.0 * math.pi, 9):
        scene = crossing_scene(float(phase))
        track = np.linspace(scene.start_array, scene.goal_array, 97)
        track[40:57, 2] += np.concatenate([np.linspace(0, 8, 9), np.linspace(8, 0, 9)[1:]])
        clock = MoverClock(scene, ApfsaPlusParams(), ApfsaPlusPlanner(scene).make_field(), 0.05)
        index = clearance_index(scene)
        assert len(shortcut(track, index, 0.05, 32)) == 2
        timed = np.array(shortcut(track, index, 0.05, 32, clock))
        times = clock.retime(timed)
        rows = [int(np.flatnonzero((track == p).all(axis=1))[0]) for p in timed]
        for k in range(len(timed) - 1):
            if rows[k + 1] - rows[k] > 1:  # a new segment, not a step of the track
                gap = path_mover_clearances(scene, timed[k : k + 2], times[k : k + 2])
                assert gap[0] > 0.05
        differed |= len(timed) > 2
        assert path_length(timed) <= path_length(track)
    assert differed  # some phase puts the sphere on the straight line in time


# ----------------------------------------------------------------------------------------
# Honest failure
# ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("make_scene", [ring_scene, shell_scene])
def test_sealed_goal_ends_in_bounded_steps_with_the_reason(make_scene: object) -> None:
    scene = make_scene()  # type: ignore[operator]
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


# ----------------------------------------------------------------------------------------
# The pieces
# ----------------------------------------------------------------------------------------


def test_annealing_radius_grows_in_a_basin_and_reheats_in_a_new_one() -> None:
    escape = AdaptiveAnnealingEscape(
        t0=10.0, t_min=0.01, alpha=0.9, radius=2.0, growth=2.0, radius_max=10.0,
        candidates=5, levels=3, min_clearance=0.0, basin_radius=5.0, tabu_height=7.0,
        tabu_width=2.0,
    )
    here = np.array([50.0, 50.0, 5.0])
    radii = []
    for k in range(4):
        assert escape.note_trap(here + 0.5 * k) == k
        radii.append(escape.current_radius)
    assert radii == [2.0, 4.0, 8.0, 10.0]
    # Tabu hills: A exp(-d^2 / (2 sigma^2)) summed over the visited minima.
    point = here + np.array([1.0, 0.0, 0.0])
    minima = np.array(escape.minima)
    expected = 7.0 * np.exp(-np.sum((minima - point) ** 2, axis=1) / 8.0).sum()
    assert escape.tabu(point) == pytest.approx(expected)
    escape._temperature = 0.5
    assert escape.note_trap(here + 30.0) == 0  # a new basin
    assert escape.temperature == 10.0 and escape.current_radius == 2.0


def test_annealing_candidates_lie_in_the_current_ball_and_see_the_uav() -> None:
    scene = get_scene("paper-local-minimum")
    planner = make_planner("apfsa-plus", scene)
    stepper = planner.stepper(seed=0)
    strategy = stepper.escape_strategy
    here = np.array([92.0, 100.0, 10.0])  # in front of the sphere, on the line
    rng = np.random.default_rng(5)
    for k in range(3):
        strategy.note_trap(here)
        out = strategy.escape(stepper._world, here, 0.0, 2.0, rng)
        assert out.target is not None
        assert np.linalg.norm(out.target - here) <= strategy.current_radius
        assert segment_is_free(scene, here, out.target, planner.params.sa_clearance)
        assert strategy.current_radius == min(5.0 * 1.6 ** k, 20.0)
    # The energy is the paper's plus the tabu hills.
    e = total_potential(planner.make_field(), scene, here, 0.0, planner.params.rho_floor)
    assert stepper._world.energy(here, 0.0) == pytest.approx(e, rel=1e-9)


def test_grid_route_finds_a_gap_and_reports_a_sealed_goal() -> None:
    scene = get_scene("wall-gap:0")
    index = clearance_index(scene)
    grid = hint_grid(scene, 2.0, 4.0, scene.start[2])
    found = grid_route(scene, index, grid, scene.goal_array, scene.start_array, 0.1, 2.0, 0.5,
                       100_000)
    assert found.points is not None and check_path(scene, found.points).ok
    sealed = ring_scene()
    grid = hint_grid(sealed, 2.0, 4.0, 6.0)
    none = grid_route(sealed, clearance_index(sealed), grid, sealed.goal_array,
                      sealed.start_array, 0.1, 2.0, 0.5, 100_000)
    assert none.points is None and none.reason == NO_ROUTE
    assert none.expansions < 50  # searched from the goal: only its pocket


def test_route_projection_only_moves_ahead() -> None:
    route = Route(np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [10.0, 10.0, 0.0]]))
    assert route.length == pytest.approx(20.0)
    s, d = route.project((4.0, 1.0, 0.0))
    assert s == pytest.approx(4.0) and d == pytest.approx(1.0)
    s, _ = route.project((1.0, 0.0, 0.0))  # behind: the progress stays
    assert s == pytest.approx(4.0)
    assert route.point_at(14.0) == pytest.approx((10.0, 4.0, 0.0))
    assert route.point_at(99.0) == pytest.approx((10.0, 10.0, 0.0))
