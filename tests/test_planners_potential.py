"""The shared potential-field stepper: motion model, diagnostics, budgets, ``plan`` as its loop.

APF-SA (:class:`~apfsa_mj.planners.apfsa.ApfsaPlanner`) drives the stepper here; the paper's
scenarios it is judged on are in test_planners_apfsa.py.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from apfsa_mj.outcomes import ENERGY_EXCEEDED, REACHED, STEP_BUDGET
from apfsa_mj.planners import make_planner
from apfsa_mj.planners.apfsa import ApfsaParams, ApfsaPlanner
from apfsa_mj.planners.base import StepOutput
from apfsa_mj.planners.fields import modified_attraction, modified_repulsion
from apfsa_mj.scenarios import get_scene
from apfsa_mj.scene import EnergyModel
from tests.planner_cases import assert_collision_free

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
