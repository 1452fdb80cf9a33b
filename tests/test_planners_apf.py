"""Classic APF and APF-SA: the paper's scenarios, SA, budgets, the online stepper."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from apfsa_mj.exceptions import ConfigError
from apfsa_mj.geometry import check_path, flight_box
from apfsa_mj.outcomes import ENERGY_EXCEEDED, REACHED, STEP_BUDGET, STUCK, TEMPERATURE_EXHAUSTED
from apfsa_mj.planners import make_planner
from apfsa_mj.planners.apf import ApfParams, ApfPlanner
from apfsa_mj.planners.apfsa import ApfsaParams, ApfsaPlanner
from apfsa_mj.planners.base import PlanResult
from apfsa_mj.planners.escape import EscapeOutcome, SimulatedAnnealingEscape, metropolis_accept
from apfsa_mj.planners.fields import modified_attraction, modified_repulsion
from apfsa_mj.planners.potential import StepOutput
from apfsa_mj.scenarios import get_scene
from apfsa_mj.scene import Cylinder, EnergyModel, Scene, validated


def assert_collision_free(scene: Scene, result: PlanResult) -> None:
    """Every waypoint and segment against exact geometry, movers at the waypoint times."""
    check = check_path(scene, result.waypoints, result.times)
    assert check.ok, (scene.name, result.seed, check)
    lower, upper = flight_box(scene)
    assert np.all(result.waypoints >= lower) and np.all(result.waypoints <= upper)


def sealed_scene() -> Scene:
    """The goal inside a ring of overlapping trees as tall as the box."""
    goal = (30.0, 30.0, 3.0)
    ring = tuple(
        Cylinder(center=(goal[0] + 3.0 * math.cos(a), goal[1] + 3.0 * math.sin(a)),
                 radius=1.0, height=6.0)
        for a in np.linspace(0.0, 2.0 * math.pi, 12, endpoint=False)
    )
    return validated(Scene(name="sealed", bounds=((0.0, 0.0, 0.0), (40.0, 40.0, 6.0)),
                           uav_radius=0.3, start=(5.0, 8.0, 3.0), goal=goal, cylinders=ring))


# ----------------------------------------------------------------------------------------
# Metropolis rule and the SA escape
# ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("ratio", [0.1, 0.7, 1.5, 3.0])
def test_metropolis_frequency_matches_boltzmann(ratio: float) -> None:
    rng = np.random.default_rng(int(ratio * 100))
    temperature = 7.0
    n = 40_000
    accepted = sum(metropolis_accept(ratio * temperature, temperature, rng) for _ in range(n))
    p = math.exp(-ratio)
    sigma = math.sqrt(p * (1.0 - p) / n)
    assert abs(accepted / n - p) < 4.0 * sigma


def test_metropolis_always_accepts_downhill() -> None:
    rng = np.random.default_rng(0)
    assert all(metropolis_accept(-d, 0.5, rng) for d in np.linspace(0.0, 10.0, 50))
    assert not metropolis_accept(1.0, 0.0, rng)


class _Walls:
    """An escape world where every candidate is inside an obstacle."""

    def energy(self, point: np.ndarray, t: float) -> float:
        return 0.0

    def point_clearance(self, point: np.ndarray, t: float) -> float:
        return -1.0

    def segment_free(self, a: np.ndarray, b: np.ndarray, t_a: float, t_b: float,
                     margin: float) -> bool:
        return False


class _Bowl:
    """An escape world with E = |x|^2 and no obstacles."""

    def energy(self, point: np.ndarray, t: float) -> float:
        return float(point @ point)

    def point_clearance(self, point: np.ndarray, t: float) -> float:
        return 10.0

    def segment_free(self, a: np.ndarray, b: np.ndarray, t_a: float, t_b: float,
                     margin: float) -> bool:
        return True


def test_sa_cools_geometrically_and_gives_up_at_t_min() -> None:
    t0, t_min, alpha, candidates = 50.0, 0.5, 0.9, 4
    sa = SimulatedAnnealingEscape(t0, t_min, alpha, radius=2.0, candidates=candidates)
    outcome = sa.escape(_Walls(), np.zeros(3), 0.0, 1.0, np.random.default_rng(0))
    levels = math.ceil(math.log(t_min / t0) / math.log(alpha))
    assert outcome == EscapeOutcome(None, 0, levels * candidates, levels * candidates,
                                    TEMPERATURE_EXHAUSTED)
    assert sa.temperature == pytest.approx(t0 * alpha**levels)
    assert sa.temperature < t_min <= t0 * alpha ** (levels - 1)


def test_sa_accepts_within_radius_and_cools_once_per_escape() -> None:
    rng = np.random.default_rng(1)
    sa = SimulatedAnnealingEscape(10.0, 0.01, 0.95, radius=1.5, candidates=10)
    start = np.array([3.0, 0.0, 0.0])
    for k in range(1, 20):
        outcome = sa.escape(_Bowl(), start, 0.0, 1.0, rng)
        assert outcome.target is not None and outcome.accepted == 1
        assert np.linalg.norm(outcome.target - start) <= 1.5
        assert sa.temperature == pytest.approx(10.0 * 0.95**k)


# ----------------------------------------------------------------------------------------
# The paper's scenarios
# ----------------------------------------------------------------------------------------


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


def test_apfsa_escapes_the_local_minimum_in_95_of_100_seeds() -> None:
    scene = get_scene("paper-local-minimum")
    planner = make_planner("apfsa", scene)
    results = [planner.plan(seed=s) for s in range(100)]
    assert sum(r.success for r in results) >= 95
    # Every segment of every path goes through check_path. Until the first escape the
    # paths are identical (the RNG is used by SA only), so that common prefix is checked
    # once (check_path costs about 0.5 ms per segment).
    first = results[0]
    common = min(
        int(np.argmax(np.any(r.waypoints[: len(first.waypoints)]
                             != first.waypoints[: len(r.waypoints)], axis=1)))
        for r in results[1:]
    )
    assert 0 < common < len(first.waypoints) - 1
    for r in results:
        np.testing.assert_array_equal(r.waypoints[:common], first.waypoints[:common])
        np.testing.assert_array_equal(r.times[:common], first.times[:common])
    prefix = check_path(scene, first.waypoints[:common], first.times[:common])
    assert prefix.ok, prefix
    for r in results:
        start = common - 1  # the suffix starts with the last common waypoint
        check = check_path(scene, r.waypoints[start:], r.times[start:])
        assert check.ok, (r.seed, check)
        if r.success:
            assert r.sa_escapes >= 1  # the only way past the balance point
            np.testing.assert_array_equal(r.waypoints[-1], scene.goal_array)


def test_unreachable_target_classic_fails_apfsa_reaches() -> None:
    scene = get_scene("paper-unreachable-target")
    classic = make_planner("apf", scene).plan(seed=0)
    assert not classic.success
    assert np.linalg.norm(classic.waypoints[-1] - scene.goal_array) > ApfParams().goal_tolerance
    assert_collision_free(scene, classic)
    for seed in range(5):
        result = make_planner("apfsa", scene).plan(seed=seed)
        assert result.success, result.reason
        assert_collision_free(scene, result)


@pytest.mark.parametrize("name", ["paper-complex", "forest:0", "forest:1", "demo"])
def test_apfsa_reaches_the_goal_collision_free(name: str) -> None:
    scene = get_scene(name)
    for seed in range(2):
        result = make_planner("apfsa", scene).plan(seed=seed)
        assert result.success, (name, seed, result.reason)
        assert_collision_free(scene, result)
        assert result.length_m >= scene.straight_line_length


def test_same_seed_same_path() -> None:
    scene = get_scene("paper-local-minimum")
    first = make_planner("apfsa", scene).plan(seed=4)
    again = make_planner("apfsa", scene).plan(seed=4)
    other = make_planner("apfsa", scene).plan(seed=5)
    np.testing.assert_array_equal(first.waypoints, again.waypoints)
    np.testing.assert_array_equal(first.times, again.times)
    for r in (first, other):  # ``again`` is ``first``
        assert_collision_free(scene, r)
    assert first.waypoints.shape != other.waypoints.shape or not np.array_equal(
        first.waypoints, other.waypoints
    )


# ----------------------------------------------------------------------------------------
# Budgets and termination
# ----------------------------------------------------------------------------------------


def test_energy_budget_stops_the_plan() -> None:
    base = get_scene("paper-unreachable-target")
    w_max = 0.5 * base.straight_line_length * base.energy.w_per_m
    scene = dataclasses.replace(base, energy=EnergyModel(base.energy.w_per_m, w_max))
    result = make_planner("apfsa", scene).plan(seed=0)
    assert not result.success
    assert result.reason == ENERGY_EXCEEDED
    assert result.energy_j <= w_max
    assert_collision_free(scene, result)
    # It stopped within one step of the budget.
    assert result.energy_j > w_max - ApfsaParams().ds * scene.energy.w_per_m


def test_step_budget_stops_the_plan() -> None:
    scene = get_scene("forest:2")
    result = make_planner("apfsa", scene, {"max_steps": 25}).plan(seed=0)
    assert result.reason == STEP_BUDGET and not result.success
    assert len(result.waypoints) == 26
    assert_collision_free(scene, result)


def test_sealed_goal_exhausts_the_temperature() -> None:
    scene = sealed_scene()
    result = make_planner("apfsa", scene, {"t0": 10.0, "t_min": 1.0}).plan(seed=0)
    assert not result.success
    assert result.reason == TEMPERATURE_EXHAUSTED
    assert result.extra["final_temperature"] < 1.0
    assert_collision_free(scene, result)
    assert np.all(np.hypot(*(result.waypoints[:, :2] - scene.goal_array[:2]).T) > 3.0)


# ----------------------------------------------------------------------------------------
# Motion model, diagnostics and the online stepper
# ----------------------------------------------------------------------------------------


def test_motion_model_steps_speed_and_times() -> None:
    scene = get_scene("paper-complex")
    params = ApfsaParams()
    result = ApfsaPlanner(scene, params).plan(seed=1)
    assert result.success
    assert_collision_free(scene, result)
    seg = np.linalg.norm(np.diff(result.waypoints, axis=0), axis=1)
    dt = np.diff(result.times)
    escape = result.diagnostics.escape[:-1]
    regular = ~escape
    regular[-1] = False  # the final leg to the goal is shorter
    assert np.all(seg[regular] <= params.ds + 1e-12)
    assert np.median(seg[regular]) == pytest.approx(params.ds)
    speed = seg / dt
    assert np.all(speed >= scene.speed.min - 1e-9) and np.all(speed <= scene.speed.max + 1e-9)
    # The speed rises with the resultant force.
    force = np.linalg.norm(result.diagnostics.resultant[:-1], axis=1)
    order = np.argsort(force[regular])
    assert np.all(np.diff(speed[regular][order]) >= -1e-9)


def test_diagnostics_describe_every_waypoint() -> None:
    scene = get_scene("paper-complex")
    params = ApfsaParams()
    result = ApfsaPlanner(scene, params).plan(seed=0)
    assert_collision_free(scene, result)
    d = result.diagnostics
    assert d is not None
    n = len(result.waypoints)
    for array in (d.attractive, d.repulsive, d.resultant):
        assert array.shape == (n, 3)
    np.testing.assert_allclose(d.resultant, d.attractive + d.repulsive)
    assert d.temperature.shape == d.escape.shape == d.sa_accepted.shape == (n,)
    assert int(d.escape.sum()) == result.sa_escapes == int(d.sa_accepted.sum())
    assert np.all(np.diff(d.temperature) <= 0.0)
    # Moving spheres repel where they are at each waypoint's time.
    for k in range(0, n, 37):
        x, t = result.waypoints[k], float(result.times[k])
        rep = modified_repulsion(x, scene, t, params.beta, params.rho0, params.mu)
        att = modified_attraction(x, scene.goal_array, params.eta, params.eps, params.ds)
        np.testing.assert_allclose(d.repulsive[k], rep.force, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(d.attractive[k], att.force, rtol=1e-9, atol=1e-9)


def test_plan_is_a_loop_over_the_public_stepper() -> None:
    scene = get_scene("paper-local-minimum")
    planner = ApfsaPlanner(scene)
    plan = planner.plan(seed=2)
    stepper = planner.stepper(seed=2)
    position, t = scene.start_array.copy(), 0.0
    points = [position]
    while True:
        out = stepper.step(position, t)
        assert isinstance(out, StepOutput)
        if not np.array_equal(out.waypoint, position):
            t += float(np.linalg.norm(out.waypoint - position)) / out.speed
            position = out.waypoint
            points.append(position)
        if out.done:
            break
    assert out.status == plan.reason == REACHED
    np.testing.assert_allclose(np.array(points), plan.waypoints, atol=1e-12)
    assert_collision_free(scene, plan)


def test_stepper_steps_from_wherever_the_uav_is() -> None:
    scene = get_scene("paper-complex")
    planner = ApfsaPlanner(scene)
    stepper = planner.stepper(seed=0)
    ds = planner.params.ds
    rng = np.random.default_rng(3)
    for _ in range(20):
        # Teleport: the UAV is not where the last waypoint said.
        p = scene.start_array + rng.uniform(-3.0, 3.0, 3) + np.array([5.0, 5.0, 2.0])
        out = planner.stepper(seed=0).step(p, float(rng.uniform(0.0, 30.0)))
        assert out.status is None
        assert out.waypoint.shape == out.direction.shape == out.resultant.shape == (3,)
        if not out.escape:
            assert np.linalg.norm(out.waypoint - p) == pytest.approx(ds)
            np.testing.assert_allclose(
                out.direction, out.resultant / np.linalg.norm(out.resultant), atol=1e-12
            )
        assert scene.speed.min <= out.speed <= scene.speed.max
        assert np.linalg.norm(out.direction) == pytest.approx(1.0)
    at_goal = stepper.step(scene.goal_array + np.array([0.1, 0.0, 0.0]), 40.0)
    assert at_goal.status == REACHED
    np.testing.assert_array_equal(at_goal.waypoint, scene.goal_array)


def test_online_escape_target_is_held_until_reached() -> None:
    scene = get_scene("paper-local-minimum")
    stepper = ApfsaPlanner(scene).stepper(seed=0)
    p, t = scene.start_array.copy(), 0.0
    out = stepper.step(p, t)
    while not out.escape:
        t += float(np.linalg.norm(out.waypoint - p)) / out.speed
        p = out.waypoint
        out = stepper.step(p, t)
    target = out.waypoint
    assert 0.0 < np.linalg.norm(target - p) <= ApfsaParams().sa_radius
    # Half-way there (online guidance flies to it), the stepper keeps the same target.
    again = stepper.step(p + 0.1 * (target - p), t + 0.1)
    np.testing.assert_array_equal(again.waypoint, target)
    assert again.escape and again.sa_accepted == 0


# ----------------------------------------------------------------------------------------
# Parameters
# ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "bad",
    [{"alpha": 0.85}, {"alpha": 1.0}, {"mu": 0.0}, {"ds": 0.0}, {"rho0": 0.2},
     {"t_min": 200.0}, {"sa_radius": -1.0}, {"window": 1}, {"force_threshold": 1.0}],
)
def test_bad_parameters_are_rejected(bad: dict[str, float]) -> None:
    with pytest.raises(ConfigError):
        make_planner("apfsa", get_scene("paper-local-minimum"), bad)


def test_scene_file_and_caller_overrides_apply() -> None:
    base = get_scene("paper-local-minimum")
    scene = dataclasses.replace(base, planner_overrides={"apfsa": {"eta": 2.0, "ds": 0.5}})
    planner = make_planner("apfsa", scene, {"ds": 0.4})
    assert isinstance(planner, ApfsaPlanner)
    assert planner.params.eta == 2.0 and planner.params.ds == 0.4
    assert isinstance(make_planner("apf", scene), ApfPlanner)
