"""The one rule of success, over generated scenes with moving spheres, for every planner.

No planner's result (and so no ``plan`` output, which is ``to_json_dict``) says success
for a path that fails :func:`apfsa_mj.geometry.check_path` with the moving spheres at
the result's own times; and a failure caused by a moving sphere names the sphere and a
time.
"""

from __future__ import annotations

import re

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from apfsa_mj.geometry import check_path
from apfsa_mj.outcomes import MOVER_IN_THE_WAY
from apfsa_mj.planners import PLANNERS, make_planner
from apfsa_mj.scene import Cylinder, MovingSphere, Scene, SinusoidMotion, validated
from tests.planner_cases import budget_overrides


@st.composite
def mover_scenes(draw: st.DrawFn) -> Scene:
    """A 40 x 20 x 8 m box, a tree or two, and 1-3 spheres sweeping across the route."""
    movers = []
    for _ in range(draw(st.integers(1, 3))):
        x = draw(st.floats(8.0, 32.0))
        radius = draw(st.floats(0.8, 2.0))
        direction = draw(st.sampled_from([(0.0, 1.0, 0.0), (1.0, 1.0, 0.0), (0.0, 0.0, 1.0)]))
        amplitude = draw(st.floats(1.0, 6.0))
        omega = draw(st.floats(0.2, 1.2))
        phase = draw(st.floats(0.0, 6.28))
        z = 4.0 if direction[2] == 0.0 else draw(st.floats(3.0, 5.0))
        movers.append(
            MovingSphere((x, 10.0 + draw(st.floats(-2.0, 2.0)), z), radius,
                         SinusoidMotion(direction, amplitude, omega, phase))
        )  # fmt: skip
    trees = tuple(
        Cylinder((draw(st.floats(12.0, 28.0)), draw(st.floats(4.0, 16.0))), 1.0, 8.0)
        for _ in range(draw(st.integers(0, 2)))
    )
    return validated(
        Scene(
            name="generated",
            bounds=((0.0, 0.0, 0.0), (40.0, 20.0, 8.0)),
            uav_radius=0.3,
            start=(2.0, 10.0, 4.0),
            goal=(38.0, 10.0, 4.0),
            cylinders=tuple(t for t in trees if abs(t.center[1] - 10.0) > 0.0),
            moving_spheres=tuple(movers),
        )
    )


@settings(
    max_examples=6,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)
@given(scene=mover_scenes())
def test_no_planner_says_success_for_a_path_failing_the_timed_check(scene: Scene) -> None:
    start_free = check_path(scene, scene.start_array[None, :]).ok
    goal_free = check_path(scene, scene.goal_array[None, :]).ok
    if not (start_free and goal_free):
        return  # a tree drawn over the start or the goal: not a scene
    for name in PLANNERS:
        result = make_planner(name, scene, budget_overrides(name)).plan(seed=0)
        document = result.to_json_dict()
        timed = check_path(scene, result.waypoints, result.times)
        if document["success"]:
            assert timed.ok, (name, timed.reason)
            np.testing.assert_allclose(result.waypoints[-1], scene.goal_array, atol=1e-9)
        elif result.reason.startswith(MOVER_IN_THE_WAY):
            assert re.search(r"moving sphere \d+ at t = \d+\.\d+ s", result.reason), (
                name,
                result.reason,
            )
