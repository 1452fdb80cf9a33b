"""Scene difficulty (apfsa_mj.geometry.difficulty) and the vectorised ray casts under it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from apfsa_mj.geometry.difficulty import (
    narrowest_passage,
    obstacle_density,
    scene_difficulty,
    straight_line_obstruction,
)
from apfsa_mj.geometry.raycast import free_distance, free_distances
from apfsa_mj.scenarios import get_scene
from apfsa_mj.scene import Cylinder, Scene, Sphere, validated

R = 0.3  # the UAV radius of these scenes


def box(cylinders: tuple[Cylinder, ...] = (), spheres: tuple[Sphere, ...] = ()) -> Scene:
    return validated(
        Scene(
            name="box",
            bounds=((0.0, 0.0, 0.0), (40.0, 40.0, 10.0)),
            uav_radius=R,
            start=(5.0, 20.0, 5.0),
            goal=(35.0, 20.0, 5.0),
            cylinders=cylinders,
            spheres=spheres,
        )
    )


def test_straight_line_obstruction_is_the_blocked_fraction() -> None:
    assert straight_line_obstruction(box()) == 0.0
    # A tall tree of radius 1.7 on the line: 2 x (1.7 + 0.3) = 4 m of the 30 m blocked.
    one = box(cylinders=(Cylinder((20.0, 20.0), 1.7, 10.0),))
    assert straight_line_obstruction(one) == pytest.approx(4.0 / 30.0, abs=0.01)
    # A tree beside the line blocks nothing.
    beside = box(cylinders=(Cylinder((20.0, 25.0), 1.7, 10.0),))
    assert straight_line_obstruction(beside) == 0.0


def test_obstacle_density_is_the_inflated_volume_fraction() -> None:
    assert obstacle_density(box()) == 0.0
    sphere = box(spheres=(Sphere((20.0, 10.0, 5.0), 3.7),))  # 4 m once inflated
    lower_z = R  # the flight box's floor
    volume = 40.0 * 40.0 * (10.0 - lower_z)
    want = 4.0 / 3.0 * math.pi * 4.0**3 / volume
    assert obstacle_density(sphere, cell=0.25) == pytest.approx(want, rel=0.05)
    assert obstacle_density(sphere) == pytest.approx(want, rel=0.15)  # 1 m cells


def test_narrowest_passage_is_the_gap_between_two_trees() -> None:
    # Two tall trees 6 m apart (axes), radius 1: the UAV's centre has 6 - 2 (1 + 0.3) m.
    gate = box(cylinders=(Cylinder((20.0, 17.0), 1.0, 10.0), Cylinder((20.0, 23.0), 1.0, 10.0)))
    path = np.array([gate.start, gate.goal])
    assert narrowest_passage(gate, path, step=0.1) == pytest.approx(6.0 - 2 * 1.3, abs=0.02)
    # In the open, the walls of the box (20 m each side) are the passage.
    assert narrowest_passage(box(), path) == pytest.approx(40.0, abs=1e-9)
    assert narrowest_passage(box(), path, cap=5.0) == 10.0
    # A vertical path has no horizontal direction across it.
    assert narrowest_passage(box(), np.array([[5, 5, 2], [5, 5, 8]]), cap=7.0) == 14.0


def test_free_distances_match_the_scalar_ray_cast() -> None:
    rng = np.random.default_rng(0)
    for name in ("paper-complex", "forest:1", "cup:0"):
        scene = get_scene(name)
        origins = rng.uniform(scene.lower, scene.upper, (200, 3))
        directions = rng.normal(size=(200, 3))
        directions[:4] = 0.0  # zero directions give the cap
        directions[4:40, 2] = 0.0  # horizontal rays
        directions[40:60, :2] = 0.0  # vertical ones
        want = [free_distance(scene, o, u, 60.0) for o, u in zip(origins, directions, strict=True)]
        np.testing.assert_allclose(free_distances(scene, origins, directions, 60.0), want,
                                   atol=1e-9)  # fmt: skip


def test_scene_difficulty_of_the_paper_scenes() -> None:
    hard = scene_difficulty(get_scene("paper-local-minimum"))
    assert hard.straight_obstruction > 0.0  # obstacles sit on the start-goal line
    assert 0.0 < hard.obstacle_density < 0.05
    assert "% blocked" in hard.describe() and "obstacle density" in hard.describe()
    assert scene_difficulty(get_scene("paper-complex")).moving_spheres == 4
