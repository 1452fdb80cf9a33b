"""The contract every built-in scene keeps (apfsa_mj.scenarios).

Parameterised over every fixed scenario of :data:`SCENARIOS` and two seeds of every
family of :data:`FAMILIES`, so a new scene or family is held to the same rules.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from apfsa_mj.exceptions import UnknownNameError
from apfsa_mj.geometry import inside_bounds, point_clearances
from apfsa_mj.scenarios import FAMILIES, SCENARIOS, get_scene, resolve_scene, scenario_names
from apfsa_mj.scene import scene_from_dict

BUILTIN = [*SCENARIOS, *(f"{prefix}:{seed}" for prefix in FAMILIES for seed in (0, 1))]


@pytest.mark.parametrize("name", BUILTIN)
def test_a_builtin_scene_is_valid_named_and_reproducible(name: str) -> None:
    scene = get_scene(name)
    assert scene.name == name
    assert scene == get_scene(name)  # built again: the same scene
    assert resolve_scene(name) == scene


@pytest.mark.parametrize("name", BUILTIN)
def test_a_builtin_scene_round_trips_through_json(name: str) -> None:
    scene = get_scene(name)
    text = json.dumps(scene.to_dict())
    assert scene_from_dict(json.loads(text)) == scene


@pytest.mark.parametrize("name", BUILTIN)
def test_start_and_goal_are_inside_the_bounds_and_clear_of_every_obstacle(name: str) -> None:
    scene = get_scene(name)
    for point in (scene.start_array, scene.goal_array):
        assert inside_bounds(scene, point[None, :])[0]
        clear = point_clearances(scene, point, t=0.0)
        assert clear.minimum > 0.0, (name, clear)
    assert scene.straight_line_length > 0.0


@pytest.mark.parametrize("prefix", list(FAMILIES))
def test_seeds_of_a_family_give_different_scenes(prefix: str) -> None:
    a, b = get_scene(f"{prefix}:0"), get_scene(f"{prefix}:1")
    assert a.name != b.name
    assert not np.array_equal(a.cylinder_centers, b.cylinder_centers) or not np.array_equal(
        a.sphere_centers, b.sphere_centers
    )


def test_every_entry_is_listed_and_unknown_names_list_the_known_ones() -> None:
    names = scenario_names()
    assert [n for n in names if ":" not in n] == list(SCENARIOS)
    assert {n.split(":")[0] for n in names if n.endswith(":SEED")} == set(FAMILIES)
    with pytest.raises(UnknownNameError, match=r"unknown scenario 'forst:1' \(known: demo, "):
        get_scene("forst:1")
