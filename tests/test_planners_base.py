"""The one result type (``PlanResult``) and the timing and energy of a static path."""

from __future__ import annotations

import dataclasses
import json
from typing import Any

import numpy as np
import pytest

from apfsa_mj.outcomes import NO_PATH, REACHED
from apfsa_mj.planners.base import PlanResult, path_energy, static_plan_result, timed_path
from apfsa_mj.scene import EnergyModel, SpeedLimits
from tests.planner_cases import small_scene

# A 3-4-5 triangle's legs and a vertical 12 m: segments of 3, 4 and 12 m, 19 m in all.
PATH = np.array([[0.0, 0.0, 1.0], [3.0, 0.0, 1.0], [3.0, 4.0, 1.0], [3.0, 4.0, 13.0]])


def test_timed_path_flies_each_segment_at_the_constant_speed() -> None:
    np.testing.assert_allclose(timed_path(PATH, 2.0), [0.0, 1.5, 3.5, 9.5])
    np.testing.assert_allclose(timed_path(PATH, 2.0, t0=10.0), [10.0, 11.5, 13.5, 19.5])
    np.testing.assert_array_equal(timed_path(PATH[:1], 2.0), [0.0])
    assert timed_path(np.zeros((0, 3)), 2.0).shape == (0,)


def test_path_energy_is_eq_5_length_times_energy_per_metre() -> None:
    scene = dataclasses.replace(small_scene(), energy=EnergyModel(w_per_m=7.0))
    assert path_energy(scene, PATH) == pytest.approx(19.0 * 7.0)
    assert path_energy(scene, PATH[:1]) == 0.0


def test_static_plan_result_is_timed_at_the_top_speed_with_the_path_energy() -> None:
    scene = dataclasses.replace(
        small_scene(), speed=SpeedLimits(min=1.0, max=4.0), energy=EnergyModel(w_per_m=3.0)
    )
    extra = {"expansions": 12}
    result = static_plan_result("astar", scene, True, REACHED, PATH, 0.25, 7, extra)
    assert (result.planner, result.success, result.reason) == ("astar", True, REACHED)
    np.testing.assert_array_equal(result.waypoints, PATH)
    np.testing.assert_allclose(result.times, [0.0, 0.75, 1.75, 4.75])
    assert result.energy_j == pytest.approx(19.0 * 3.0)
    assert (result.planning_time_s, result.seed, result.extra) == (0.25, 7, extra)
    assert result.sa_escapes == 0 and result.diagnostics is None


def test_plan_result_length_and_json_form() -> None:
    # numpy scalars, as a planner's arithmetic may give them: the JSON form has Python's.
    numpy_false: Any = np.bool_(False)
    numpy_two: Any = np.int64(2)
    numpy_three: Any = np.int64(3)
    result = PlanResult(
        planner="rrt",
        success=numpy_false,
        reason=NO_PATH,
        waypoints=PATH,
        times=timed_path(PATH, 5.0),
        planning_time_s=0.5,
        energy_j=760.0,
        sa_escapes=numpy_two,
        seed=numpy_three,
        extra={"not": "in the json form"},
    )
    assert result.length_m == pytest.approx(19.0)
    d = result.to_json_dict()
    assert d == {
        "planner": "rrt",
        "success": False,
        "reason": NO_PATH,
        "waypoints": PATH.tolist(),
        "times": pytest.approx([0.0, 0.6, 1.4, 3.8]),
        "length_m": pytest.approx(19.0),
        "planning_time_s": 0.5,
        "energy": 760.0,
        "sa_escapes": 2,
        "seed": 3,
    }
    # Plain Python types: json writes it, and reads back the same values.
    assert type(d["success"]) is bool and type(d["sa_escapes"]) is int and type(d["seed"]) is int
    assert json.loads(json.dumps(d)) == d


def test_timed_verdict_turns_a_success_through_a_moving_sphere_into_a_named_failure() -> None:
    import dataclasses

    from apfsa_mj.outcomes import MOVER_IN_THE_WAY
    from apfsa_mj.planners.base import timed_verdict
    from apfsa_mj.scene import MovingSphere, SinusoidMotion

    base = small_scene()
    sweep = MovingSphere((2.0, 16.0, 3.0), 1.0, SinusoidMotion((0.0, 1.0, 0.0), 6.0, 1.0))
    scene = dataclasses.replace(base, cylinders=(), spheres=(), moving_spheres=(sweep,))
    path = np.array([base.start, (2.0, 16.0, 3.0), base.goal])
    # At t = pi the UAV is at the sphere's rest centre, and so is the sphere.
    result = PlanResult("x", True, REACHED, path, np.array([0.0, np.pi, 10.0]), 0.0, 0.0)
    judged = timed_verdict(scene, result)
    assert judged.success is False
    assert judged.reason.startswith(MOVER_IN_THE_WAY) and "moving sphere 0 at t = " in judged.reason
    # At t = pi / 2 the sphere is 6 m away, at the end of its sweep: clear all along.
    clear = dataclasses.replace(result, times=np.array([0.0, np.pi / 2, 10.0]))
    assert timed_verdict(scene, clear) is clear
    failed = dataclasses.replace(result, success=False, reason="stuck in local minimum")
    assert timed_verdict(scene, failed) is failed
    # A static obstacle in the way is named by the exact check.
    blocked = timed_verdict(base, PlanResult("x", True, REACHED, np.array([base.start, base.goal]),
                                              np.array([0.0, 5.2]), 0.0, 0.0))  # fmt: skip
    assert not blocked.success and blocked.reason.startswith("path fails the exact check")
