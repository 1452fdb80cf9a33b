"""APF-SA+'s escape ladder: annealing with a tabu list, the grid-route hint, the route."""

from __future__ import annotations

import numpy as np
import pytest

from apfsa_mj.geometry import check_path, clearance_index, flight_box, segment_is_free
from apfsa_mj.geometry.grid import ClearanceGrid, GridLayout, clearance_grid
from apfsa_mj.planners import make_planner
from apfsa_mj.planners.escape_plus import (
    HINT_BUDGET,
    NO_ROUTE,
    AdaptiveAnnealingEscape,
    Route,
    grid_route,
)
from apfsa_mj.planners.fields import total_potential
from apfsa_mj.scenarios import get_scene
from apfsa_mj.scene import Scene
from tests.planner_cases import ring_scene
from tests.terrain import ridge_scene


def hint_grid(scene: Scene, cell: float, cap: float, z_slice: float) -> ClearanceGrid:
    """The hint grid APF-SA+ searches: one layer of the flight box at ``z_slice``."""
    return clearance_grid(scene, GridLayout.nodes(*flight_box(scene), cell, z_slice), cap)


# ----------------------------------------------------------------------------------------
# Annealing with a tabu list of minima
# ----------------------------------------------------------------------------------------


def test_annealing_radius_grows_in_a_basin_and_reheats_in_a_new_one() -> None:
    escape = AdaptiveAnnealingEscape(
        t0=10.0,
        t_min=0.01,
        alpha=0.9,
        radius=2.0,
        growth=2.0,
        radius_max=10.0,
        candidates=5,
        levels=3,
        min_clearance=0.0,
        basin_radius=5.0,
        tabu_height=7.0,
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
        assert strategy.current_radius == min(5.0 * 1.6**k, 20.0)
    # The energy is the paper's plus the tabu hills.
    e = total_potential(planner.make_field(), scene, here, 0.0, planner.params.rho_floor)
    assert stepper._world.energy(here, 0.0) == pytest.approx(e, rel=1e-9)


# ----------------------------------------------------------------------------------------
# The global hint and the route
# ----------------------------------------------------------------------------------------


def test_grid_route_finds_a_gap_and_reports_a_sealed_goal() -> None:
    scene = get_scene("wall-gap:0")
    index = clearance_index(scene)
    grid = hint_grid(scene, 2.0, 4.0, scene.start[2])
    found = grid_route(
        scene, index, grid, scene.goal_array, scene.start_array, 0.1, 2.0, 0.5, 100_000
    )
    assert found.points is not None and check_path(scene, found.points).ok
    sealed = ring_scene()
    grid = hint_grid(sealed, 2.0, 4.0, 6.0)
    none = grid_route(
        sealed,
        clearance_index(sealed),
        grid,
        sealed.goal_array,
        sealed.start_array,
        0.1,
        2.0,
        0.5,
        100_000,
    )
    assert none.points is None and none.reason == NO_ROUTE
    assert none.expansions < 50  # searched from the goal: only its pocket


def test_grid_route_gives_up_when_its_expansion_budget_is_spent() -> None:
    scene = get_scene("wall-gap:0")
    index = clearance_index(scene)
    grid = hint_grid(scene, 2.0, 4.0, scene.start[2])
    found = grid_route(
        scene, index, grid, scene.goal_array, scene.start_array, 0.1, 2.0, 0.5, 100_000
    )
    assert found.points is not None and found.reason == ""
    spent = grid_route(
        scene,
        index,
        grid,
        scene.goal_array,
        scene.start_array,
        0.1,
        2.0,
        0.5,
        found.expansions // 2,
    )
    assert spent.points is None and spent.reason == HINT_BUDGET
    assert spent.expansions == found.expansions // 2 + 1


def test_weighted_grid_route_climbs_a_ridge_on_a_budget_the_optimal_search_spends() -> None:
    # Over terrain the best route climbs a ridge the octile heuristic does not see: the
    # optimal search floods the valley before it (about 4,000 cells of this 1 m grid),
    # the heuristic inflated twofold climbs it in about 160.
    scene = ridge_scene()
    index = clearance_index(scene)
    grid = clearance_grid(scene, GridLayout.nodes(*flight_box(scene), 1.0), 3.0)
    args = (scene, index, grid, scene.goal_array, scene.start_array, 0.1, 2.0, 0.5, 1_000)
    optimal = grid_route(*args)
    assert optimal.points is None and optimal.reason == HINT_BUDGET
    weighted = grid_route(*args, greed=2.0)
    assert weighted.points is not None and weighted.reason == ""
    assert weighted.expansions <= 1_000
    assert check_path(scene, weighted.points).ok
    assert weighted.points[:, 2].max() > 12.0  # over the ridge, not through it


def test_weighted_grid_route_expands_each_cell_at_most_once() -> None:
    # The sealed goal: every cell outside the ring is expanded before NO_ROUTE. The
    # inflated heuristic is inconsistent; re-expanding improved cells would cost several
    # times the optimal search's expansions.
    sealed = ring_scene()
    index = clearance_index(sealed)
    grid = hint_grid(sealed, 2.0, 4.0, 6.0)
    args = (sealed, index, grid, sealed.start_array, sealed.goal_array, 0.1, 2.0, 0.5, 100_000)
    optimal = grid_route(*args)
    weighted = grid_route(*args, greed=3.0)
    assert optimal.reason == weighted.reason == NO_ROUTE
    assert weighted.expansions <= optimal.expansions


def test_route_projection_only_moves_ahead() -> None:
    route = Route(np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [10.0, 10.0, 0.0]]))
    assert route.length == pytest.approx(20.0)
    s, d = route.project((4.0, 1.0, 0.0))
    assert s == pytest.approx(4.0) and d == pytest.approx(1.0)
    s, _ = route.project((1.0, 0.0, 0.0))  # behind: the progress stays
    assert s == pytest.approx(4.0)
    assert route.point_at(14.0) == pytest.approx((10.0, 4.0, 0.0))
    assert route.point_at(99.0) == pytest.approx((10.0, 10.0, 0.0))
