"""Clearance of points and segments to a scene, and the box the UAV flies in."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from apfsa_mj.geometry.clearance import (
    flight_box,
    inside_bounds,
    point_clearances,
    segment_mover_clearance,
    segment_static_clearance,
    static_clearance,
)
from apfsa_mj.scene import MovingSphere, Scene, SinusoidMotion
from tests.geometry_cases import (
    HAND_POINTS,
    HAND_SEGMENTS,
    one_tree_scene,
    random_scene,
    ref_point_clearance,
)


@pytest.fixture
def one_tree() -> Scene:
    return one_tree_scene()


@pytest.mark.parametrize("case", sorted(HAND_SEGMENTS))
def test_hand_computed_segment_clearances(one_tree: Scene, case: str) -> None:
    (a, b), clearance = HAND_SEGMENTS[case]
    pa, pb = np.array(a), np.array(b)
    assert segment_static_clearance(one_tree, pa, pb) == pytest.approx(clearance, abs=1e-6)
    assert segment_static_clearance(one_tree, pb, pa) == pytest.approx(clearance, abs=1e-6)


@pytest.mark.parametrize(("point", "clearance"), HAND_POINTS)
def test_hand_computed_point_clearances(
    one_tree: Scene, point: tuple[float, float, float], clearance: float
) -> None:
    p = np.array(point)
    assert static_clearance(one_tree, p)[0] == pytest.approx(clearance, abs=1e-12)


def test_segment_ending_inside_a_tree(one_tree: Scene) -> None:
    a, b = np.array([5.0, 0.0, 5.0]), np.array([0.0, 0.0, 5.0])
    assert segment_static_clearance(one_tree, a, b) == pytest.approx(-1.5, abs=1e-6)


def test_static_clearance_matches_the_reference_on_many_points() -> None:
    rng = np.random.default_rng(9)
    scene = random_scene(rng)
    points = rng.uniform([-1, -1, -1], [41, 41, 11], size=(500, 3))
    ref = [ref_point_clearance(scene, (float(x), float(y), float(z))) for x, y, z in points]
    np.testing.assert_allclose(static_clearance(scene, points), ref, atol=1e-9)


def test_point_clearances_per_obstacle_class() -> None:
    mover = MovingSphere((0.0, -10.0, 5.0), 1.0, SinusoidMotion((1.0, 0.0, 0.0), 4.0, 0.5))
    scene = dataclasses.replace(one_tree_scene(), moving_spheres=(mover,))
    p = np.array([3.0, 0.0, 5.0])
    c = point_clearances(scene, p, t=0.0)
    assert c.trees == pytest.approx(1.5)  # 3 - 1 - 0.5
    assert c.no_fly == pytest.approx(math.dist(p, (0.0, 10.0, 5.0)) - 2.5)
    assert c.movers == pytest.approx(math.dist(p, (0.0, -10.0, 5.0)) - 1.5)
    assert c.ground == pytest.approx(4.5)
    assert c.minimum == min(c.trees, c.no_fly, c.movers)
    # A quarter period later the mover is 4 m along +x, nearer the point.
    later = point_clearances(scene, p, t=math.pi)
    assert later.movers == pytest.approx(math.dist(p, (4.0, -10.0, 5.0)) - 1.5)
    assert point_clearances(scene, p, t=None).movers == math.inf


def test_segment_mover_clearance_is_the_sampled_minimum_in_time() -> None:
    mover = MovingSphere((10.0, 0.0, 5.0), 1.0, SinusoidMotion((0.0, 1.0, 0.0), 5.0, 1.0))
    scene = dataclasses.replace(one_tree_scene(), moving_spheres=(mover,), cylinders=(), spheres=())
    a, b = np.array([10.0, -8.0, 5.0]), np.array([10.0, 8.0, 5.0])
    ts = np.linspace(0.0, 1.0, 20001)
    pts = a + ts[:, None] * (b - a)
    centers = np.array([mover.center_at(2.0 + 4.0 * s) for s in ts])
    dense = float((np.linalg.norm(pts - centers, axis=1) - 1.5).min())
    got = segment_mover_clearance(scene, a, b, 2.0, 6.0)
    # The relative motion is sampled every 5 cm: at most that above the true minimum.
    assert dense - 1e-9 <= got <= dense + 0.05
    assert segment_mover_clearance(one_tree_scene(), a, b, 0.0, 1.0) == math.inf


def test_inside_bounds_includes_the_faces(one_tree: Scene) -> None:
    pts = np.array([[-20.0, 0.0, 0.0], [20.0, 20.0, 20.0], [0.0, 0.0, -1e-9], [21.0, 0, 1]])
    np.testing.assert_array_equal(inside_bounds(one_tree, pts), [True, True, False, False])


def test_flight_box_raises_the_floor_to_the_uav_radius() -> None:
    scene = one_tree_scene()  # start and goal at z = 1, uav_radius 0.5
    lower, upper = flight_box(scene)
    np.testing.assert_array_equal(lower, [-20.0, -20.0, 0.5])
    np.testing.assert_array_equal(upper, scene.upper)
    low_start = dataclasses.replace(scene, start=(-15.0, -15.0, 0.2))
    assert flight_box(low_start)[0][2] == 0.2  # never above the start or the goal
    assert flight_box(scene)[0] is not scene.lower  # a copy
