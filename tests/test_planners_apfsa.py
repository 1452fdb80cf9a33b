"""APF-SA (Mao et al.) on the paper's scenarios: local minimum, unreachable target, forests."""

from __future__ import annotations

import numpy as np
import pytest

from apfsa_mj.geometry import check_path
from apfsa_mj.outcomes import TEMPERATURE_EXHAUSTED
from apfsa_mj.planners import make_planner
from apfsa_mj.planners.apfsa import ApfsaParams, ApfsaPlanner
from apfsa_mj.planners.escape import SimulatedAnnealingEscape
from apfsa_mj.planners.fields import ModifiedField
from apfsa_mj.scenarios import get_scene
from apfsa_mj.scene import Scene
from tests.planner_cases import assert_collision_free, sealed_ring_scene


def sealed_scene() -> Scene:
    """40 x 40 x 6 m, the goal inside a ring of 12 trees (radius 3 m) as tall as the box."""
    return sealed_ring_scene("sealed", 40.0, 6.0, (5.0, 8.0, 3.0), (30.0, 30.0, 3.0), 3.0, 12)


def test_apfsa_has_the_modified_field_and_the_papers_escape() -> None:
    params = ApfsaParams(mu=2.0, eps=0.5, t0=20.0, sa_radius=3.0, sa_candidates=4)
    planner = ApfsaPlanner(get_scene("paper-local-minimum"), params)
    assert planner.make_field() == ModifiedField(
        eta=1.0, beta=1.0, rho0=5.0, mu=2.0, eps=0.5, ds=0.25
    )
    escape = planner.make_escape()
    assert isinstance(escape, SimulatedAnnealingEscape)
    assert escape.temperature == 20.0 and escape.t_min == 0.01 and escape.alpha == 0.95
    assert (escape.radius, escape.candidates, escape.min_clearance) == (3.0, 4, 0.25)
    assert planner.make_escape() is not escape  # every stepper anneals from t0 again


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
        int(
            np.argmax(
                np.any(
                    r.waypoints[: len(first.waypoints)] != first.waypoints[: len(r.waypoints)],
                    axis=1,
                )
            )
        )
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


def test_apfsa_reaches_the_unreachable_target() -> None:
    """Classic APF does not (test_planners_apf.py): the modified repulsion vanishes there."""
    scene = get_scene("paper-unreachable-target")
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


def test_sealed_goal_exhausts_the_temperature() -> None:
    scene = sealed_scene()
    result = make_planner("apfsa", scene, {"t0": 10.0, "t_min": 1.0}).plan(seed=0)
    assert not result.success
    assert result.reason == TEMPERATURE_EXHAUSTED
    assert result.extra["final_temperature"] < 1.0
    assert_collision_free(scene, result)
    assert np.all(np.hypot(*(result.waypoints[:, :2] - scene.goal_array[:2]).T) > 3.0)
