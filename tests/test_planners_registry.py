"""The planner registry (``apfsa_mj.planners``) and the contract every registered planner keeps.

The contract tests run over every entry of :data:`~apfsa_mj.planners.PLANNERS`: a planner
that fails to import fails them (nothing is skipped). Each planner plans
:func:`~tests.planner_cases.small_scene` (which every planner solves) and
:func:`~tests.planner_cases.sealed_scene` (which none can) within small budgets.
"""

from __future__ import annotations

import dataclasses
import json
import re
from typing import Any

import numpy as np
import pytest

from apfsa_mj.exceptions import ConfigError, UnknownNameError
from apfsa_mj.geometry import check_path
from apfsa_mj.outcomes import REACHED
from apfsa_mj.planners import (
    PLANNERS,
    Planner,
    ReactivePlanner,
    make_planner,
    make_reactive_planner,
    planner_names,
    require_reactive,
)
from apfsa_mj.planners import resolve_params as resolve
from apfsa_mj.planners.apf import ApfPlanner
from apfsa_mj.planners.apfsa import ApfsaPlanner
from apfsa_mj.planners.base import StepOutput
from apfsa_mj.scenarios import get_scene
from tests.planner_cases import assert_valid_result, budget_overrides, sealed_scene, small_scene

REACTIVE = [name for name, spec in PLANNERS.items() if spec.reactive]


def assert_json_form(result: Any) -> None:
    """``to_json_dict()`` holds the result's figures and round-trips through json."""
    d = result.to_json_dict()
    assert json.loads(json.dumps(d)) == d
    assert d["planner"] == result.planner and d["reason"] == result.reason
    assert d["success"] is bool(result.success) and d["seed"] == result.seed
    assert d["waypoints"] == np.asarray(result.waypoints).tolist()
    assert d["times"] == np.asarray(result.times).tolist()
    assert d["length_m"] == result.length_m and d["energy"] == result.energy_j


# ----------------------------------------------------------------------------------------
# The contract every registered planner keeps
# ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(PLANNERS))
def test_planner_contract(name: str) -> None:
    spec = PLANNERS[name]
    planner_class, params_class = spec.load()  # an ImportError fails the test
    scene = small_scene()
    planner = make_planner(name, scene, budget_overrides(name))
    # The registry's entry is what the planner object reports.
    assert spec.name == name
    assert type(planner) is planner_class
    assert planner.name == name
    assert type(planner.params) is params_class
    assert isinstance(planner, Planner)
    assert isinstance(planner, ReactivePlanner) == spec.reactive
    result = planner.plan(seed=0)
    assert result.success, result.reason
    assert_valid_result(result, scene, name)
    assert result.seed == 0
    assert isinstance(result.success, bool) and isinstance(result.reason, str) and result.reason
    assert_json_form(result)


@pytest.mark.parametrize("name", list(PLANNERS))
def test_planner_contract_on_a_sealed_goal(name: str) -> None:
    scene = sealed_scene()
    result = make_planner(name, scene, budget_overrides(name)).plan(seed=0)
    assert result.success is False
    assert isinstance(result.reason, str) and result.reason and result.reason != REACHED
    assert_valid_result(result, scene, name)
    # Whatever was planned stays outside the ring.
    assert np.all(np.hypot(*(result.waypoints[:, :2] - scene.goal_array[:2]).T) > 3.0)
    assert_json_form(result)


@pytest.mark.parametrize("name", list(PLANNERS))
def test_planner_contract_same_seed_same_path(name: str) -> None:
    scene = small_scene()
    first = make_planner(name, scene, budget_overrides(name)).plan(seed=5)
    again = make_planner(name, scene, budget_overrides(name)).plan(seed=5)
    assert first.seed == again.seed == 5
    # Planners that can tell (OMPL's) report it; with these budgets every one is.
    assert first.extra.get("reproducible", True) is True
    np.testing.assert_array_equal(first.waypoints, again.waypoints)
    np.testing.assert_array_equal(first.times, again.times)
    assert (first.success, first.reason) == (again.success, again.reason)


@pytest.mark.parametrize("name", REACTIVE)
def test_reactive_planner_contract_steps_from_the_start_to_the_goal(name: str) -> None:
    scene = small_scene()
    planner = make_reactive_planner(name, scene, budget_overrides(name))
    stepper = planner.stepper(0)
    assert stepper.escapes == 0
    p, t = scene.start_array.copy(), 0.0
    first = stepper.step(p, t)
    assert isinstance(first, StepOutput) and first.status is None
    gain = np.linalg.norm(scene.goal_array - p) - np.linalg.norm(scene.goal_array - first.waypoint)
    assert gain > 0.5 * planner.params.ds  # towards the goal
    assert scene.speed.min <= first.speed <= scene.speed.max
    out = first
    for _ in range(2000):
        if out.done:
            break
        t += float(np.linalg.norm(out.waypoint - p)) / out.speed
        p = out.waypoint
        out = stepper.step(p, t)
    assert out.status == REACHED
    np.testing.assert_array_equal(out.waypoint, scene.goal_array)


# ----------------------------------------------------------------------------------------
# Reactive planners: the online-guidance extension point
# ----------------------------------------------------------------------------------------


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


@pytest.mark.parametrize("name", REACTIVE)
def test_require_reactive_returns_the_registry_entry(name: str) -> None:
    assert require_reactive(name) is PLANNERS[name]


# ----------------------------------------------------------------------------------------
# Building by name: make_planner, resolve_params, unknown names
# ----------------------------------------------------------------------------------------


def test_every_planner_has_params_and_an_unknown_one_is_named() -> None:
    scene = get_scene("paper-complex")
    for name in ("apfsa", "astar"):
        assert isinstance(make_planner(name, scene), Planner)
    with pytest.raises(UnknownNameError, match="unknown planner 'nope'"):
        make_reactive_planner("nope", scene)


def test_an_unknown_planner_is_named_with_the_known_ones() -> None:
    scene = small_scene()
    message = re.escape(f"unknown planner 'nope' (known: {', '.join(PLANNERS)})")
    for call in (
        lambda: make_planner("nope", scene),
        lambda: resolve("nope"),
        lambda: require_reactive("nope"),
    ):
        with pytest.raises(UnknownNameError, match=message):
            call()
    assert planner_names() == list(PLANNERS)


@pytest.mark.parametrize("name", list(PLANNERS))
def test_resolve_params_are_the_defaults_without_overrides(name: str) -> None:
    defaults = PLANNERS[name].default_params()
    assert resolve(name) == defaults
    assert resolve(name, small_scene()) == defaults
    assert make_planner(name, small_scene()).params == defaults


def test_resolve_params_applies_the_scene_file_then_the_caller() -> None:
    base = small_scene()
    scene = dataclasses.replace(
        base, planner_overrides={"apfsa": {"eta": 2.0, "ds": 0.5}, "astar": {"cell_m": 0.7}}
    )
    params = resolve("apfsa", scene, {"ds": 0.4})
    assert (params.eta, params.ds) == (2.0, 0.4)  # the caller's ds over the scene file's
    assert resolve("apfsa", scene).ds == 0.5
    assert resolve("apfsa", None, {"ds": 0.4}).eta == 1.0  # no scene: no scene overrides
    assert resolve("astar", scene).cell_m == 0.7
    assert resolve("apf", scene) == PLANNERS["apf"].default_params()  # not another's section
    with pytest.raises(ConfigError, match=re.escape("cell_m 0.0 must be > 0")):
        resolve("astar", dataclasses.replace(base, planner_overrides={"astar": {"cell_m": 0.0}}))


def test_scene_file_and_caller_overrides_apply() -> None:
    base = get_scene("paper-local-minimum")
    scene = dataclasses.replace(base, planner_overrides={"apfsa": {"eta": 2.0, "ds": 0.5}})
    planner = make_planner("apfsa", scene, {"ds": 0.4})
    assert isinstance(planner, ApfsaPlanner)
    assert planner.params.eta == 2.0 and planner.params.ds == 0.4
    assert isinstance(make_planner("apf", scene), ApfPlanner)


# ----------------------------------------------------------------------------------------
# Bad parameters of every planner
# ----------------------------------------------------------------------------------------

BAD_PARAMETERS: list[tuple[str, dict[str, Any]]] = [
    ("apf", {"ds": 0.0}),
    ("apf", {"beta": -1.0}),
    ("apf", {"reversal_angle": 90.0}),
    *[
        ("apfsa", bad)
        for bad in (
            {"alpha": 0.85},
            {"alpha": 1.0},
            {"mu": 0.0},
            {"ds": 0.0},
            {"rho0": 0.2},
            {"t_min": 200.0},
            {"sa_radius": -1.0},
            {"window": 1},
            {"force_threshold": 1.0},
        )
    ],
    *[
        ("apfsa-plus", bad)
        for bad in (
            {"sa_growth": 0.5},
            {"sa_radius_max": 1.0},
            {"local_escapes": -1},
            {"hint_cell": 0.0},
            {"lookahead": 0.1},
            {"max_hints": 0},
            {"tabu_width": 0.0},
            {"alpha": 1.0},
        )
    ],
    ("rrt", {"time_budget_s": 0.0}),
    ("rrt", {"goal_bias": 1.5}),
    ("rrtstar", {"rewire_factor": 0.5}),
    ("informed_rrtstar", {"max_iterations": -1}),
    ("rrtconnect", {"range_m": -1.0}),
    ("bitstar", {"samples_per_batch": 0}),
    ("bitstar", {"rewire_factor": 0.5}),
    ("aorrtc", {"time_budget_s": -1.0}),
    ("astar", {"cell_m": 0.0}),
    ("astar", {"margin_m": -0.1}),
    ("rrt", {"no_such_parameter": 1.0}),
]


def test_every_planner_has_bad_parameters_listed() -> None:
    assert {name for name, _ in BAD_PARAMETERS} == set(PLANNERS)


@pytest.mark.parametrize(("name", "bad"), BAD_PARAMETERS)
def test_bad_parameters_are_rejected(name: str, bad: dict[str, Any]) -> None:
    (key,) = bad
    with pytest.raises(ConfigError, match=key):
        make_planner(name, small_scene(), bad)


@pytest.mark.parametrize("name", list(PLANNERS))
def test_an_unknown_parameter_is_named(name: str) -> None:
    message = re.escape(f"planner.{name}.no_such_parameter: unknown parameter")
    with pytest.raises(ConfigError, match=message):
        make_planner(name, small_scene(), {"no_such_parameter": 1.0})


def test_the_anytime_planners_are_the_asymptotically_optimal_ones() -> None:
    from apfsa_mj.planners import anytime_planners

    assert anytime_planners() == ["rrtstar", "informed_rrtstar", "bitstar", "aorrtc"]
    for name in anytime_planners():
        assert "time_budget_s" in {f.name for f in dataclasses.fields(resolve(name))}


@pytest.mark.parametrize("name", list(PLANNERS))
def test_every_planner_keeps_off_the_terrain(name: str) -> None:
    """Over a ridge across the whole box: every path passes the one exact check.

    A* runs without its shortcut pass here (sliding a path along a slope is thousands of
    exact terrain tests, seconds; it is the same checker either way).
    """
    from tests.terrain import ridge_scene

    scene = ridge_scene()
    overrides = budget_overrides(name)
    if name == "astar":
        overrides = {**overrides, "shortcut": False}
    result = make_planner(name, scene, overrides).plan(seed=0)
    if name == "apf":  # the classic field may stop in front of the ridge (its local minimum)
        assert result.success or result.reason.startswith("stuck")
    else:
        assert result.success, result.reason
    if result.success:
        assert_valid_result(result, scene, name)
        check = check_path(scene, result.waypoints)
        assert check.ok and check.min_clearance >= 0.0
        assert result.waypoints[:, 2].max() > 12.0  # over the ridge (it spans the box)
