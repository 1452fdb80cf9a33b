"""The scene dataclasses: numpy views, derived sizes, the file dict, the safety margin."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from apfsa_mj.scene import Scene, scene_from_dict, with_margin
from tests.test_scene_parse import VALID


@pytest.fixture
def scene() -> Scene:
    return scene_from_dict(copy.deepcopy(VALID))


def test_numpy_views_follow_the_obstacles(scene: Scene) -> None:
    np.testing.assert_array_equal(scene.lower, [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(scene.upper, [50.0, 40.0, 20.0])
    np.testing.assert_array_equal(scene.start_array, scene.start)
    np.testing.assert_array_equal(scene.goal_array, scene.goal)
    np.testing.assert_array_equal(scene.cylinder_centers, [[20.0, 20.0]])
    np.testing.assert_array_equal(scene.cylinder_radii, [1.5])
    np.testing.assert_array_equal(scene.cylinder_heights, [12.0])
    np.testing.assert_array_equal(scene.sphere_centers, [[30.0, 10.0, 8.0]])
    np.testing.assert_array_equal(scene.sphere_radii, [3.0])
    np.testing.assert_array_equal(scene.mover_rest_centers, [[10.0, 30.0, 6.0]])
    np.testing.assert_array_equal(scene.mover_radii, [1.0])
    np.testing.assert_array_equal(
        scene.mover_centers(0.0)[0], scene.moving_spheres[0].center_at(0.0)
    )


def test_empty_obstacle_views_keep_their_shapes() -> None:
    empty = Scene(
        bounds=((0.0, 0.0, 0.0), (1.0, 1.0, 1.0)),
        uav_radius=0.1,
        start=(0.2, 0.2, 0.2),
        goal=(0.8, 0.8, 0.8),
    )
    assert empty.cylinder_centers.shape == (0, 2)
    assert empty.sphere_centers.shape == (0, 3)
    assert empty.mover_centers(3.0).shape == (0, 3)
    assert empty.mover_velocities(3.0).shape == (0, 3)
    assert empty.obstacle_count == 0


def test_derived_sizes(scene: Scene) -> None:
    np.testing.assert_array_equal(scene.size, [50.0, 40.0, 20.0])
    assert scene.straight_line_length == pytest.approx(math.dist(scene.start, scene.goal))
    assert scene.obstacle_count == 3


def test_to_dict_is_the_file_format(scene: Scene) -> None:
    data = scene.to_dict()
    assert scene_from_dict(data) == scene
    assert data["moving_spheres"][0]["motion"] == {**VALID["moving_spheres"][0]["motion"]}
    assert "planner" not in data and "flight" not in data and "disturbances" not in data


def test_with_margin_inflates_by_the_margin_only(scene: Scene) -> None:
    assert with_margin(scene, 0.0) is scene
    wider = with_margin(scene, 0.4)
    assert wider.uav_radius == pytest.approx(scene.uav_radius + 0.4)
    assert wider.cylinders == scene.cylinders and wider.bounds == scene.bounds


def test_the_swept_segment_of_a_mover(scene: Scene) -> None:
    mover = scene.moving_spheres[0]  # rest (10, 30, 6), amplitude 4 along +y
    a, b = mover.swept_segment()
    np.testing.assert_allclose(a, [10.0, 26.0, 6.0])
    np.testing.assert_allclose(b, [10.0, 34.0, 6.0])
