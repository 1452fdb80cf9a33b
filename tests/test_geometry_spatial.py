"""The spatial grid, and that every query through it gives the all-obstacle answer, bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from apfsa_mj.geometry import (
    free_distance,
    nearest_sphere_distance,
    nearest_tree_distance,
    static_clearance,
    static_clearance_within,
)
from apfsa_mj.geometry.paths import path_static_clearances
from apfsa_mj.geometry.primitives import (
    cylinder_distance,
    pairwise_segment_cylinder_distance,
    segments_sphere_distance,
    sphere_distance,
)
from apfsa_mj.geometry.spatial import FootprintGrid, exact_minimum, sphere_grid, tree_grid
from apfsa_mj.planners.fields import FieldEvaluator, ModifiedField
from apfsa_mj.scenarios.forest import ForestConfig, make_forest
from apfsa_mj.scene import Cylinder, Scene


@pytest.fixture(scope="module")
def forest() -> Scene:
    """3,000 trees and 40 no-fly spheres in a 1 km box: big enough that the grid matters."""
    cfg = ForestConfig(
        size=(1000.0, 1000.0, 20.0), goal=(990.0, 990.0, 6.0), trees=3000, no_fly=40
    )
    return make_forest(4, cfg)


def random_points(scene: Scene, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lo = scene.lower - np.array([20.0, 20.0, 0.0])
    hi = scene.upper + np.array([20.0, 20.0, 2.0])
    return rng.uniform(lo, hi, size=(n, 3))


def test_within_and_in_box_find_exactly_or_at_least_the_discs_they_should() -> None:
    rng = np.random.default_rng(0)
    x, y, r = rng.uniform(0, 300, 800), rng.uniform(0, 200, 800), rng.uniform(0.2, 3.0, 800)
    grid = FootprintGrid(x, y, r)
    for _ in range(200):
        qx, qy = rng.uniform(-20, 320), rng.uniform(-20, 220)
        d = float(rng.uniform(0.0, 40.0))
        expect = np.flatnonzero(np.hypot(x - qx, y - qy) - r <= d)
        np.testing.assert_array_equal(grid.within(qx, qy, d), expect)
        lo = np.array([qx, qy]) - rng.uniform(0, 30, 2)
        hi = np.array([qx, qy]) + rng.uniform(0, 30, 2)
        gap = np.hypot(np.maximum(0, np.maximum(lo[0] - x, x - hi[0])),
                       np.maximum(0, np.maximum(lo[1] - y, y - hi[1]))) - r
        found = grid.in_box(lo[0], lo[1], hi[0], hi[1], d)
        assert set(np.flatnonzero(gap <= d).tolist()) <= set(found.tolist())
        assert np.all(np.diff(found) > 0)  # ascending, no repeats
    empty = FootprintGrid(np.zeros(0), np.zeros(0), np.zeros(0))
    assert len(empty.within(0.0, 0.0, 10.0)) == 0 and empty.max_in_disc(5.0) == 0


def test_max_in_disc_bounds_every_query_of_that_radius(forest: Scene) -> None:
    grid = tree_grid(forest)
    for radius in (0.5, 2.5, 8.0):
        bound = grid.max_in_disc(radius)
        assert bound < len(forest.cylinders)
        worst = max(len(grid.within(float(x), float(y), radius))
                    for x, y, _ in random_points(forest, 3000, int(radius * 10)))
        assert worst <= bound


def test_exact_minimum_is_the_minimum_over_every_disc(forest: Scene) -> None:
    points = random_points(forest, 700, 1)
    c, rr, hh = forest.cylinder_centers, forest.cylinder_radii, forest.cylinder_heights
    everything = cylinder_distance(points, c, rr, hh).min(axis=1)

    def evaluate(rows: np.ndarray, trees: np.ndarray) -> np.ndarray:
        return cylinder_distance(points[rows], c[trees], rr[trees], hh[trees]).min(axis=1)

    near = exact_minimum(tree_grid(forest), points[:, :2], points[:, :2], evaluate, radius=2.0)
    np.testing.assert_array_equal(near, everything)
    np.testing.assert_array_equal(nearest_tree_distance(forest, points), everything)
    spheres = sphere_distance(points, forest.sphere_centers, forest.sphere_radii).min(axis=1)
    np.testing.assert_array_equal(nearest_sphere_distance(forest, points), spheres)


def test_the_guidance_ray_and_clearance_equal_the_all_obstacle_values(forest: Scene) -> None:
    rng = np.random.default_rng(2)
    for p in random_points(forest, 400, 3):
        u = rng.normal(size=3)
        u[2] *= 0.2
        for limit in (3.0, 6.55, 40.0):
            full = free_distance(forest, p, u)  # every obstacle (no cap, no grid)
            assert free_distance(forest, p, u, limit) == min(full, limit)
            assert static_clearance_within(forest, p, limit) == min(
                float(static_clearance(forest, p)[0]), limit
            )


def _reference_path_clearances(scene: Scene, w: np.ndarray) -> np.ndarray:
    """The all-tree rule of ``path_static_clearances`` (every tree bounded, then searched)."""
    a, b = w[:-1], w[1:]
    best = segments_sphere_distance(a, b, scene.sphere_centers, scene.sphere_radii).min(axis=1)
    c, rr, hh = scene.cylinder_centers, scene.cylinder_radii, scene.cylinder_heights
    chunk = max(1, 2_000_000 // len(rr))
    for start in range(0, len(a), chunk):
        sa, sb = a[start : start + chunk], b[start : start + chunk]
        lo, hi = np.minimum(sa, sb), np.maximum(sa, sb)
        gx = np.maximum(
            0.0, np.maximum(lo[:, None, 0] - (c[:, 0] + rr), (c[:, 0] - rr) - hi[:, None, 0])
        )
        gy = np.maximum(
            0.0, np.maximum(lo[:, None, 1] - (c[:, 1] + rr), (c[:, 1] - rr) - hi[:, None, 1])
        )
        gz = np.maximum(0.0, lo[:, None, 2] - hh)
        lower = np.sqrt(gx**2 + gy**2 + gz**2)
        upper = np.minimum(cylinder_distance(sa, c, rr, hh), cylinder_distance(sb, c, rr, hh))
        bound = np.maximum(upper.min(axis=1), 0.0) + 1e-9
        seg, tree = np.nonzero(lower <= bound[:, None])
        exact = pairwise_segment_cylinder_distance(
            sa[seg], (sb - sa)[seg], c[tree], rr[tree], hh[tree]
        )
        part = np.full(len(sa), math.inf)
        np.minimum.at(part, seg, exact)
        best[start : start + chunk] = np.minimum(best[start : start + chunk], part)
    return best - scene.uav_radius


def test_path_verification_from_nearby_trees_equals_the_all_tree_rule(forest: Scene) -> None:
    rng = np.random.default_rng(4)
    for _ in range(3):
        steps = rng.normal(scale=2.0, size=(300, 3))
        steps[:, 2] *= 0.1
        w = np.cumsum(np.vstack([rng.uniform([100, 100, 3], [900, 900, 8]), steps]), axis=0)
        np.testing.assert_array_equal(
            path_static_clearances(forest, w), _reference_path_clearances(forest, w)
        )


def test_path_verification_batches_follow_the_path_in_a_large_forest(
    forest: Scene, monkeypatch: pytest.MonkeyPatch
) -> None:
    # 1,200 segments across the whole 3,000-tree forest: a batch of 1,000 would hold
    # every tree, so batches are halved to at most _DIRECT_PAIRS pairs each; the values
    # are the all-tree rule's to the search's tolerance (the batches differ from it).
    from apfsa_mj.geometry import paths

    sizes: list[int] = []
    real = paths.pairwise_segment_cylinder_distance

    def spy(a: np.ndarray, *rest: np.ndarray) -> np.ndarray:
        sizes.append(len(a))
        return real(a, *rest)

    monkeypatch.setattr(paths, "pairwise_segment_cylinder_distance", spy)
    monkeypatch.setattr(paths, "_DIRECT_PAIRS", 200_000)
    rng = np.random.default_rng(5)
    w = rng.uniform([0, 0, 1], [1000, 1000, 10], size=(1201, 3))
    got = path_static_clearances(forest, w)
    assert len(sizes) > 1  # more than one batch
    np.testing.assert_allclose(got, _reference_path_clearances(forest, w), rtol=0, atol=2e-7)


@pytest.mark.parametrize("spheres_direct", [64, 0])
def test_path_verification_of_many_spheres_from_the_sphere_grid_equals_all_pairs(
    forest: Scene, spheres_direct: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    # A scene with more than 64 no-fly spheres (cup:0 has 87, a rescue area hundreds)
    # takes them from the sphere grid near the path: the same values, bit for bit.
    from apfsa_mj.geometry import paths
    from apfsa_mj.scenarios import get_scene

    monkeypatch.setattr(paths, "_DIRECT_SPHERES", spheres_direct)
    cup = get_scene("cup:0")
    assert len(cup.spheres) > 64
    rng = np.random.default_rng(9)
    for scene in (cup, forest):
        lo, hi = scene.lower, scene.upper
        for _ in range(3):
            w = rng.uniform(lo + np.array([0, 0, 1]), hi - np.array([0, 0, 1]), size=(60, 3))
            expect = segments_sphere_distance(
                w[:-1], w[1:], scene.sphere_centers, scene.sphere_radii
            ).min(axis=1)
            if scene.cylinders:
                trees = _reference_path_clearances(scene, w) + scene.uav_radius
                expect = np.minimum(expect, trees)
            got = path_static_clearances(scene, w)
            np.testing.assert_array_equal(got, expect - scene.uav_radius)


def test_field_neighbour_lists_are_those_of_every_obstacle(forest: Scene) -> None:
    field = ModifiedField(eta=1.0, beta=1.0, rho0=5.0, mu=2.0, eps=1.0, ds=0.25)
    ev = FieldEvaluator(forest, field, skin=5.0, reach=0.25, rho_floor=0.01, horizon=10.0)
    limit = ev.cutoff + forest.uav_radius
    c, r = forest.cylinder_centers, forest.cylinder_radii
    for x, y, z in random_points(forest, 200, 5):
        ev._rebuild(float(x), float(y), float(z))
        expect = np.flatnonzero(np.hypot(c[:, 0] - x, c[:, 1] - y) - r < limit)
        assert [t[0:2] for t in ev.cylinders] == [tuple(c[i]) for i in expect]
        gap = sphere_distance(np.array([x, y, z]), forest.sphere_centers, forest.sphere_radii)
        assert len(ev.spheres) == int(np.count_nonzero(gap < limit))
    assert sphere_grid(forest).count == len(forest.spheres)


def test_the_compiled_tree_queries_equal_the_numpy_ones(
    forest: Scene, monkeypatch: pytest.MonkeyPatch
) -> None:
    from apfsa_mj.geometry import compiled

    if compiled.kernels() is None:
        pytest.skip("numba is not installed")
    rng = np.random.default_rng(9)
    points = random_points(forest, 300, 10)
    directions = rng.normal(size=(300, 3))
    with_kernels = [
        (free_distance(forest, p, u, 6.55), static_clearance_within(forest, p, 7.55))
        for p, u in zip(points, directions, strict=True)
    ]
    monkeypatch.setenv("APFSA_MJ_JIT", "0")
    assert compiled.kernels() is None
    numpy_only = [
        (free_distance(forest, p, u, 6.55), static_clearance_within(forest, p, 7.55))
        for p, u in zip(points, directions, strict=True)
    ]
    assert with_kernels == numpy_only


@pytest.mark.parametrize("trees", [1, 7])
def test_the_compiled_queries_hold_for_queries_beside_and_outside_the_grid(
    trees: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Queries whose reach overlaps the grid on one side only, or misses it, in every
    direction (a one-cell grid included): the same answer as numpy, no read outside the
    grid's arrays (a flight of this project once crashed on such a ray)."""
    from apfsa_mj.geometry import compiled

    if compiled.kernels() is None:
        pytest.skip("numba is not installed")
    cylinders = tuple(
        Cylinder(center=(20.0 + 3.0 * k, 20.0 + 2.0 * (k % 3)), radius=1.5, height=12.0)
        for k in range(trees)
    )
    scene = Scene(name="beside", bounds=((0.0, 0.0, 0.0), (50.0, 40.0, 20.0)),
                  uav_radius=0.3, start=(2.0, 2.0, 3.0), goal=(45.0, 35.0, 5.0),
                  cylinders=cylinders)  # fmt: skip
    rng = np.random.default_rng(3)
    points = np.column_stack(
        [rng.uniform(-10.0, 60.0, 400), rng.uniform(-10.0, 50.0, 400), rng.uniform(0, 20, 400)]
    )
    # The ray that crashed: from below-left of a one-cell grid, ending below it in y.
    points[0] = (12.781787347699783, 10.27439494125797, 3.5479456719974642)
    directions = rng.normal(size=(400, 3))
    directions[0] = (0.7928027503497452, 0.6084300177102706, 0.035731115109374746)

    def answers() -> list[tuple[float, float]]:
        return [
            (free_distance(scene, p, u, 6.55), static_clearance_within(scene, p, 8.15))
            for p, u in zip(points, directions, strict=True)
        ]

    with_kernels = answers()
    monkeypatch.setenv("APFSA_MJ_JIT", "0")
    assert compiled.kernels() is None
    assert with_kernels == answers()


@pytest.mark.parametrize("trees", [1, 7, 3000])
def test_the_compiled_nearest_trees_of_many_points_equal_numpy_s(
    forest: Scene, trees: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A flight's clearance series, compiled point by point: the same values as the
    chunks of numpy, for points inside, beside and far outside the grid (a one-cell
    grid included)."""
    from apfsa_mj.geometry import compiled

    if compiled.kernels() is None:
        pytest.skip("numba is not installed")
    scene = forest if trees == 3000 else Scene(
        name="few", bounds=((0.0, 0.0, 0.0), (50.0, 40.0, 20.0)), uav_radius=0.3,
        start=(2.0, 2.0, 3.0), goal=(45.0, 35.0, 5.0),
        cylinders=tuple(Cylinder(center=(20.0 + 3.0 * k, 20.0 + 2.0 * (k % 3)), radius=1.5,
                                 height=12.0) for k in range(trees)),
    )
    points = random_points(scene, 500, 5)
    points[:5] = [[-5000.0, 20.0, 3.0], [1e6, 1e6, 1e3], [20.0, 20.0, 500.0],
                  [20.0, 20.0, 3.0], [-3.0, -3.0, -2.0]]
    c, rr, hh = scene.cylinder_centers, scene.cylinder_radii, scene.cylinder_heights
    with_kernels = nearest_tree_distance(scene, points)
    everything = cylinder_distance(points, c, rr, hh).min(axis=1)
    np.testing.assert_array_equal(with_kernels, everything)
    monkeypatch.setenv("APFSA_MJ_JIT", "0")
    assert compiled.kernels() is None
    np.testing.assert_array_equal(with_kernels, nearest_tree_distance(scene, points))
    np.testing.assert_array_equal(with_kernels, nearest_tree_distance(scene, points, 2.0))


def test_few_spheres_all_pairs_equal_the_sphere_grid_s_minimum(forest: Scene) -> None:
    points = random_points(forest, 5000, 6)  # more than one block of all pairs
    all_pairs = nearest_sphere_distance(forest, points)  # 40 spheres: all pairs
    from_grid = nearest_sphere_distance(forest, points, all_pairs_below=0)
    np.testing.assert_array_equal(all_pairs, from_grid)
    assert np.isfinite(all_pairs).all()
