"""free_distance: how far a ray gets before the UAV's sphere meets an obstacle or a face."""

from __future__ import annotations

import math

import numpy as np
import pytest

from apfsa_mj.geometry.raycast import free_distance
from apfsa_mj.scene import Scene
from tests.geometry_cases import one_tree_scene


@pytest.fixture
def one_tree() -> Scene:
    return one_tree_scene()  # tree r 1, h 10 at the origin; sphere r 2 at (0, 10, 5); R 0.5


@pytest.mark.parametrize(
    ("origin", "direction", "expected"),
    [
        ((-10.0, 0.0, 5.0), (1.0, 0.0, 0.0), 10.0 - 1.5),  # the trunk's side, r + R
        ((0.0, 0.0, 15.0), (0.0, 0.0, -1.0), 15.0 - 10.5),  # the top, h + R
        ((0.0, 20.0, 5.0), (0.0, -2.0, 0.0), 10.0 - 2.5),  # the sphere, inflated exactly
        ((-10.0, -10.0, 5.0), (-1.0, 0.0, 0.0), 10.0),  # the face x = -20 (the centre)
        ((5.0, -5.0, 5.0), (0.0, 0.0, 1.0), 15.0),  # up to the ceiling
    ],
)
def test_hand_computed_rays(
    one_tree: Scene,
    origin: tuple[float, float, float],
    direction: tuple[float, float, float],
    expected: float,
) -> None:
    got = free_distance(one_tree, np.array(origin), np.array(direction))
    assert got == pytest.approx(expected, abs=1e-12)


def test_the_cap_and_a_zero_direction(one_tree: Scene) -> None:
    o = np.array([-10.0, 0.0, 5.0])
    assert free_distance(one_tree, o, np.array([1.0, 0.0, 0.0]), max_distance=3.0) == 3.0
    assert free_distance(one_tree, o, np.zeros(3), max_distance=7.0) == 7.0
    assert free_distance(one_tree, o, np.zeros(3)) == math.inf


def test_inside_an_obstacle_only_heading_in_counts(one_tree: Scene) -> None:
    inside_tree = np.array([1.2, 0.0, 5.0])  # within r + R of the axis
    assert free_distance(one_tree, inside_tree, np.array([-1.0, 0.0, 0.0])) == 0.0
    out = free_distance(one_tree, inside_tree, np.array([1.0, 0.0, 0.0]))
    assert out == pytest.approx(20.0 - 1.2)  # heads out: only the face counts
    inside_sphere = np.array([0.0, 8.0, 5.0])
    assert free_distance(one_tree, inside_sphere, np.array([0.0, 1.0, 0.0])) == 0.0
    assert free_distance(one_tree, inside_sphere, np.array([0.0, -1.0, 0.0])) > 0.0


def test_rays_err_short_of_the_exact_clearance(one_tree: Scene) -> None:
    """Along the ray, every point before the returned distance keeps the UAV clear."""
    from apfsa_mj.geometry.clearance import static_clearance

    rng = np.random.default_rng(0)
    for _ in range(200):
        o = rng.uniform([-19, -19, 1], [19, 19, 19])
        if static_clearance(one_tree, o)[0] <= 0.0:
            continue
        u = rng.normal(size=3)
        s = free_distance(one_tree, o, u)
        pts = o + np.linspace(0.0, s, 200)[:, None] * (u / np.linalg.norm(u))
        assert static_clearance(one_tree, pts).min() >= -1e-9
