"""The reactive-planner extension point: ``ReactivePlanner`` and ``make_reactive_planner``."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from apfsa_mj.exceptions import ConfigError, UnknownNameError
from apfsa_mj.planners import (
    PLANNERS,
    Planner,
    ReactivePlanner,
    make_planner,
    make_reactive_planner,
    require_reactive,
)
from apfsa_mj.planners.potential import StepOutput
from apfsa_mj.scenarios import get_scene

REACTIVE = [name for name, spec in PLANNERS.items() if spec.reactive]


def test_apf_apfsa_and_apfsa_plus_are_the_reactive_planners() -> None:
    assert REACTIVE == ["apf", "apfsa", "apfsa-plus"]


@pytest.mark.parametrize("name", REACTIVE)
def test_a_reactive_planner_steps_from_where_the_uav_is(name: str) -> None:
    scene = get_scene("paper-complex")
    planner = make_reactive_planner(name, scene, {"ds": 0.5})
    assert isinstance(planner, ReactivePlanner) and isinstance(planner, Planner)
    assert dataclasses.asdict(planner.params)["ds"] == 0.5
    stepper = planner.stepper(3)
    assert stepper.escapes == 0
    step = stepper.step(scene.start_array, 0.0)
    assert isinstance(step, StepOutput) and step.status is None
    assert np.linalg.norm(step.waypoint - scene.start_array) == pytest.approx(0.5, rel=1e-6)
    # The same seed steps the same way.
    again = make_reactive_planner(name, scene, {"ds": 0.5}).stepper(3).step(scene.start_array, 0.0)
    np.testing.assert_array_equal(again.waypoint, step.waypoint)


@pytest.mark.parametrize("name", [n for n in PLANNERS if n not in REACTIVE])
def test_the_other_planners_cannot_guide_online(name: str) -> None:
    scene = get_scene("paper-complex")
    with pytest.raises(ConfigError, match=f"planner '{name}' cannot guide online"):
        make_reactive_planner(name, scene)
    with pytest.raises(ConfigError, match="use mode 'track'"):
        require_reactive(name)


def test_every_planner_has_params_and_an_unknown_one_is_named() -> None:
    scene = get_scene("paper-complex")
    for name in ("apfsa", "astar"):
        assert isinstance(make_planner(name, scene), Planner)
    with pytest.raises(UnknownNameError, match="unknown planner 'nope'"):
        make_reactive_planner("nope", scene)
