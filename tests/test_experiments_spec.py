"""Tests of apfsa_mj.experiments.spec: the bench configuration, its seeds and overrides."""

from __future__ import annotations

from typing import Any

import pytest

from apfsa_mj.exceptions import ConfigError
from apfsa_mj.experiments.spec import BenchConfig, Task, expand_scenarios


def test_expand_scenarios_ranges_and_duplicates() -> None:
    assert expand_scenarios(["forest:1-3", "demo", "forest:2", "demo"]) == (
        "forest:1", "forest:2", "forest:3", "demo",
    )  # fmt: skip


@pytest.mark.parametrize(("specs", "message"), [([" "], "empty"), (["forest:3-1"], "3 > 1")])
def test_expand_scenarios_refuses_empty_names_and_reversed_ranges(
    specs: list[str], message: str
) -> None:
    with pytest.raises(ConfigError, match=message):
        expand_scenarios(specs)


def test_seedless_planners_run_fewer_seeds_and_the_representative_falls_back() -> None:
    config = BenchConfig(runs=5, seedless_runs=2, representative_seed=3)
    assert config.seeds_for("apfsa") == range(5)
    assert config.seeds_for("astar") == range(2)  # astar is seedless by default
    assert config.representative_for("apfsa") == 3
    assert config.representative_for("astar") == 0  # seed 3 is not run: the smallest
    assert BenchConfig(runs=9, seedless_runs=20).seeds_for("astar") == range(9)
    assert BenchConfig(paths=False).representative_for("apfsa") is None


def test_budget_goes_to_budgeted_planners_and_overrides_come_after_it() -> None:
    config = BenchConfig(
        budget_s=0.5, overrides={"rrt": {"time_budget_s": 2.0, "range_m": 3.0}, "apf": {"eta": 1}}
    )
    assert config.planner_overrides("rrtstar") == {"time_budget_s": 0.5}
    assert config.planner_overrides("rrt") == {"time_budget_s": 2.0, "range_m": 3.0}
    assert config.planner_overrides("apf") == {"eta": 1}
    assert config.planner_overrides("astar") == {}


def test_flown_as_and_workers() -> None:
    assert BenchConfig().flown_as is None
    assert BenchConfig(fly=True, fly_mode="auto").flown_as == "auto"
    assert BenchConfig(jobs=3).workers == 3
    assert BenchConfig(jobs=0).workers >= 1


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"runs": 0}, "runs 0"),
        ({"jobs": -1}, "jobs -1"),
        ({"fly_mode": "guide"}, "fly mode"),
        ({"budget_s": float("inf")}, "budget"),
        ({"seedless_runs": 0}, "seedless_runs"),
        ({"scenarios": ()}, "scenario"),
        ({"planners": ()}, "planner"),
    ],
)
def test_bad_configuration_is_refused(fields: dict[str, Any], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        BenchConfig(**fields)


def test_task_key() -> None:
    task = Task("demo", "apfsa", 4, "abc", {}, representative=False, fly=False)
    assert task.key == ("demo", "apfsa", 4, "abc")
