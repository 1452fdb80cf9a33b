"""Signed distances of the two shapes: references, gradients, scalar vs vectorised twins."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from apfsa_mj.geometry.primitives import (
    cylinder_distance,
    cylinder_distance_gradient,
    cylinder_distance_gradient_scalar,
    cylinder_distance_local,
    cylinder_distance_scalar,
    pairwise_segment_cylinder_distance,
    segment_cylinder_distance,
    segment_sphere_distance,
    segments_sphere_distance,
    sphere_distance,
    sphere_distance_gradient,
    sphere_distance_gradient_scalar,
    sphere_distance_local,
    sphere_distance_scalar,
)
from apfsa_mj.scene import Cylinder, Sphere
from tests.geometry_cases import ROOT2, random_scene, ref_cylinder_sd, ref_sphere_sd

H = 1e-6  # central-difference step [m]
TREE = Cylinder(center=(1.0, -2.0), radius=1.5, height=4.0)
BALL = Sphere(center=(0.5, 0.5, 3.0), radius=2.0)


def tree_arrays(c: Cylinder = TREE) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return np.array([c.center]), np.array([c.radius]), np.array([c.height])


def random_points(seed: int, n: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    p = rng.uniform(-5.0, 5.0, (n, 3))
    p[:, 2] = rng.uniform(-1.0, 8.0, n)
    return p


def central_difference(f: Callable[[np.ndarray], float], p: np.ndarray) -> np.ndarray:
    grad = np.zeros(3)
    for axis in range(3):
        step = np.zeros(3)
        step[axis] = H
        grad[axis] = (f(p + step) - f(p - step)) / (2.0 * H)
    return grad


def smooth_for_tree(p: np.ndarray) -> bool:
    """Away from the kinks of the tree's distance (axis, rim, the inner medial surface)."""
    x, y, z = p[0] - TREE.center[0], p[1] - TREE.center[1], p[2]
    half = 0.5 * TREE.height
    q_r = float(np.hypot(x, y)) - TREE.radius
    q_z = abs(z - half) - half
    inner_tie = q_r < 0.0 and q_z < 0.0 and abs(q_r - q_z) < 1e-3
    return float(np.hypot(x, y)) > 1e-3 and abs(z - half) > 1e-3 and not inner_tie


# ----------------------------------------------------------------------------------------
# Values against the closest-point references and hand-computed cases
# ----------------------------------------------------------------------------------------


def test_cylinder_distance_matches_the_closest_point_reference() -> None:
    scene = random_scene(np.random.default_rng(0))
    points = np.random.default_rng(1).uniform([-1, -1, -1], [41, 41, 11], (500, 3))
    d = cylinder_distance(
        points, scene.cylinder_centers, scene.cylinder_radii, scene.cylinder_heights
    )
    assert d.shape == (500, len(scene.cylinders))
    ref = [[ref_cylinder_sd(tuple(p), c) for c in scene.cylinders] for p in points]
    np.testing.assert_allclose(d, ref, atol=1e-12)


def test_sphere_distance_matches_the_reference() -> None:
    scene = random_scene(np.random.default_rng(2))
    points = np.random.default_rng(3).uniform([-1, -1, -1], [41, 41, 11], (500, 3))
    d = sphere_distance(points, scene.sphere_centers, scene.sphere_radii)
    ref = [[ref_sphere_sd(tuple(p), s) for s in scene.spheres] for p in points]
    np.testing.assert_allclose(d, ref, atol=1e-12)


@pytest.mark.parametrize(
    ("point", "distance"),
    [
        ((3.0, 0.0, 5.0), 2.0),  # side
        ((0.0, 0.0, 12.0), 2.0),  # top
        ((1.0 + ROOT2, 0.0, 10.0 + ROOT2), 2.0),  # rim
        ((0.0, 0.0, 5.0), -1.0),  # on the axis, inside: the side is nearest
        ((0.0, 0.5, 9.8), -0.2),  # inside, just under the top
        ((0.0, 0.0, -3.0), 3.0),  # below the foot
    ],
)
def test_hand_computed_tree_distances(point: tuple[float, float, float], distance: float) -> None:
    c = Cylinder(center=(0.0, 0.0), radius=1.0, height=10.0)
    x, y, z = point
    assert cylinder_distance(np.array(point), *tree_arrays(c))[0] == pytest.approx(distance)
    assert cylinder_distance_scalar(x, y, z, 1.0, 5.0) == pytest.approx(distance)


# ----------------------------------------------------------------------------------------
# Gradients are the derivatives of the values
# ----------------------------------------------------------------------------------------


def test_cylinder_gradient_is_the_finite_difference_of_the_distance() -> None:
    centers, radii, heights = tree_arrays()
    checked = 0
    for p in random_points(4, 400):
        if not smooth_for_tree(p):
            continue
        d, g = cylinder_distance_gradient(p[None], centers, radii, heights)
        fd = central_difference(
            lambda q: float(cylinder_distance(q, centers, radii, heights)[0]), p
        )
        np.testing.assert_allclose(g[0, 0], fd, atol=1e-6)
        assert np.linalg.norm(g[0, 0]) == pytest.approx(1.0)
        assert d[0, 0] == cylinder_distance(p, centers, radii, heights)[0]
        checked += 1
    assert checked > 300


def test_scalar_cylinder_gradient_is_the_finite_difference_of_the_scalar_distance() -> None:
    cx, cy = TREE.center
    half = 0.5 * TREE.height
    for p in random_points(5, 400):
        if not smooth_for_tree(p):
            continue
        x, y, z = p[0] - cx, p[1] - cy, p[2]
        d, *g = cylinder_distance_gradient_scalar(x, y, z, TREE.radius, half)
        fd = central_difference(
            lambda q: cylinder_distance_scalar(q[0], q[1], q[2], TREE.radius, half),
            np.array([x, y, z]),
        )
        np.testing.assert_allclose(g, fd, atol=1e-6)
        assert d == cylinder_distance_scalar(x, y, z, TREE.radius, half)


def test_sphere_gradients_are_the_finite_differences() -> None:
    centers, radii = np.array([BALL.center]), np.array([BALL.radius])
    for p in random_points(6, 200):
        d, g = sphere_distance_gradient(p[None], centers, radii)
        fd = central_difference(lambda q: float(sphere_distance(q, centers, radii)[0]), p)
        np.testing.assert_allclose(g[0, 0], fd, atol=1e-6)
        assert d[0, 0] == sphere_distance(p, centers, radii)[0]
        rel = p - np.array(BALL.center)
        d_s, *g_s = sphere_distance_gradient_scalar(*rel, BALL.radius)
        fd_s = central_difference(lambda q: sphere_distance_scalar(*q, BALL.radius), rel)
        np.testing.assert_allclose(g_s, fd_s, atol=1e-6)
        assert d_s == sphere_distance_scalar(*rel, BALL.radius)


def test_gradients_at_the_singular_points_are_unit_vectors() -> None:
    centers, radii, heights = tree_arrays()
    on_axis = np.array([[TREE.center[0], TREE.center[1], 2.0]])  # mid-height: side nearest
    _, g = cylinder_distance_gradient(on_axis, centers, radii, heights)
    np.testing.assert_array_equal(g[0, 0], [1.0, 0.0, 0.0])
    assert cylinder_distance_gradient_scalar(0.0, 0.0, 2.0, 1.5, 2.0)[1:] == (1.0, 0.0, 0.0)
    _, g = sphere_distance_gradient(
        np.array([BALL.center]), np.array([BALL.center]), np.array([BALL.radius])
    )
    np.testing.assert_array_equal(g[0, 0], [1.0, 0.0, 0.0])
    assert sphere_distance_gradient_scalar(0.0, 0.0, 0.0, 2.0) == (-2.0, 1.0, 0.0, 0.0)


# ----------------------------------------------------------------------------------------
# Scalar twins agree with the vectorised twins
# ----------------------------------------------------------------------------------------


def test_scalar_distances_match_geometry() -> None:
    rng = np.random.default_rng(2)
    centers = np.array([[1.0, -2.0]])
    for _ in range(300):
        p = rng.uniform(-5.0, 5.0, 3)
        p[2] = rng.uniform(-1.0, 8.0)
        d, g = cylinder_distance_gradient(p[None], centers, np.array([1.5]), np.array([4.0]))
        mine = cylinder_distance_gradient_scalar(p[0] - 1.0, p[1] + 2.0, p[2], 1.5, 2.0)
        np.testing.assert_allclose(mine, [d[0, 0], *g[0, 0]], rtol=1e-12, atol=1e-12)
        d, g = sphere_distance_gradient(p[None], np.array([[0.5, 0.5, 3.0]]), np.array([2.0]))
        mine = sphere_distance_gradient_scalar(p[0] - 0.5, p[1] - 0.5, p[2] - 3.0, 2.0)
        np.testing.assert_allclose(mine, [d[0, 0], *g[0, 0]], rtol=1e-12, atol=1e-12)


def test_scalar_values_match_the_vectorised_values() -> None:
    p = random_points(7, 2000)
    x, y, z = p[:, 0] - TREE.center[0], p[:, 1] - TREE.center[1], p[:, 2]
    half = 0.5 * TREE.height
    vec = cylinder_distance_local(x, y, z, TREE.radius, half)
    np.testing.assert_array_equal(vec, cylinder_distance(p, *tree_arrays())[:, 0])
    scalar = [cylinder_distance_scalar(*q, TREE.radius, half) for q in zip(x, y, z, strict=True)]
    np.testing.assert_allclose(scalar, vec, rtol=1e-15, atol=1e-15)
    rel = p - np.array(BALL.center)
    vec_s = sphere_distance_local(rel[:, 0], rel[:, 1], rel[:, 2], BALL.radius)
    np.testing.assert_array_equal([sphere_distance_scalar(*q, BALL.radius) for q in rel], vec_s)
    np.testing.assert_allclose(
        sphere_distance(p, np.array([BALL.center]), np.array([BALL.radius]))[:, 0],
        vec_s,
        rtol=1e-15,
        atol=1e-15,
    )
    # One set of centres per point (as the moving spheres at each point's own time).
    per_point = np.broadcast_to(np.array([BALL.center]), (len(p), 1, 3))
    np.testing.assert_array_equal(
        sphere_distance(p, per_point, np.array([BALL.radius])),
        sphere_distance(p, np.array([BALL.center]), np.array([BALL.radius])),
    )


# ----------------------------------------------------------------------------------------
# Segment minima
# ----------------------------------------------------------------------------------------


def dense_minimum(
    f: Callable[[np.ndarray], np.ndarray], a: np.ndarray, b: np.ndarray, n: int = 4001
) -> np.ndarray:
    s = np.linspace(0.0, 1.0, n)
    return f(a + s[:, None] * (b - a)).min(axis=0)


@pytest.mark.parametrize("seed", [0, 1])
def test_segment_minima_match_dense_sampling(seed: int) -> None:
    rng = np.random.default_rng(seed)
    scene = random_scene(rng)
    c, rr, hh = scene.cylinder_centers, scene.cylinder_radii, scene.cylinder_heights
    cs, rs = scene.sphere_centers, scene.sphere_radii
    for _ in range(40):
        a = rng.uniform([0, 0, 0], [40, 40, 10])
        b = a + rng.normal(0.0, 5.0, 3)
        length = float(np.linalg.norm(b - a))
        step = length / 4000
        trees = segment_cylinder_distance(a, b, c, rr, hh)
        dense = dense_minimum(lambda q: cylinder_distance(q, c, rr, hh), a, b)
        assert np.all(trees <= dense + 1e-7)
        assert np.all(trees >= dense - step / 2 - 1e-7)
        balls = segment_sphere_distance(a, b, cs, rs)
        dense_s = dense_minimum(lambda q: sphere_distance(q, cs, rs), a, b)
        assert np.all(balls <= dense_s + 1e-12)
        assert np.all(balls >= dense_s - step / 2 - 1e-12)


def test_pairwise_and_many_segment_forms_match_the_one_segment_forms() -> None:
    rng = np.random.default_rng(3)
    scene = random_scene(rng)
    c, rr, hh = scene.cylinder_centers, scene.cylinder_radii, scene.cylinder_heights
    a = rng.uniform([0, 0, 0], [40, 40, 10], (30, 3))
    b = a + rng.normal(0.0, 4.0, (30, 3))
    b[0] = a[0]  # a zero-length segment
    many = segments_sphere_distance(a, b, scene.sphere_centers, scene.sphere_radii)
    for k in range(30):
        one = segment_sphere_distance(a[k], b[k], scene.sphere_centers, scene.sphere_radii)
        np.testing.assert_allclose(many[k], one, atol=1e-12)
    tree = rng.integers(0, len(rr), 30)
    pairs = pairwise_segment_cylinder_distance(a, b - a, c[tree], rr[tree], hh[tree])
    for k in range(30):
        one = segment_cylinder_distance(
            a[k], b[k], c[tree[k]][None], rr[tree[k]][None], hh[tree[k]][None]
        )
        assert pairs[k] == pytest.approx(one[0], abs=2e-7)
    assert len(segment_cylinder_distance(a[0], b[1], c[:0], rr[:0], hh[:0])) == 0
