"""Exact clearance to the terrain: points, segments, rays, and the one validity checker."""

from __future__ import annotations

import math

import numpy as np
import pytest

from apfsa_mj.geometry import (
    check_path,
    clearance_index,
    free_distance,
    point_clearances,
    segment_static_clearance,
    static_clearance,
    static_clearance_within,
)
from apfsa_mj.geometry.grid import GridLayout, clearance_grid
from apfsa_mj.geometry.terrain import TerrainIndex, terrain_index
from apfsa_mj.scene.terrain import (
    Terrain,
    cell_triangles,
    cells_near,
    closest_on_triangles,
    surface_distance_within,
)
from tests.terrain import ridge_scene


def _terrain(seed: int = 0) -> Terrain:
    rng = np.random.default_rng(seed)
    return Terrain(origin=(-5.0, 3.0), cell=2.0, elevation=np.abs(rng.normal(size=(12, 15))) * 3)


def _dense_surface(t: Terrain, n: int = 400) -> np.ndarray:
    """Points sampled densely on the triangulated surface."""
    xs = np.linspace(t.origin[0], t.x_max, n)
    ys = np.linspace(t.origin[1], t.y_max, n)
    gx, gy = np.meshgrid(xs, ys)
    return np.column_stack([gx.ravel(), gy.ravel(), t.height(gx.ravel(), gy.ravel())])


def test_point_distance_is_the_distance_to_the_triangles_signed_below() -> None:
    t = _terrain()
    index = TerrainIndex(t)
    rng = np.random.default_rng(1)
    surface = _dense_surface(t)
    for _ in range(200):
        p = np.array([rng.uniform(-4, 22), rng.uniform(4, 24), rng.uniform(-1, 12)])
        d = index.point_distance(p)
        brute = surface_distance_within(t, p, 100.0)  # every triangle
        assert abs(abs(d) - brute) < 1e-9
        assert (d < 0) == (p[2] < t.height_at(p[0], p[1]))
        # No sample of the surface is closer than the exact distance (it is a minimum).
        assert np.sqrt(((surface - p) ** 2).sum(axis=1)).min() >= abs(d) - 1e-9


def test_the_gradient_points_from_the_closest_surface_point() -> None:
    index = TerrainIndex(_terrain())
    rng = np.random.default_rng(2)
    for _ in range(50):
        p = np.array([rng.uniform(0, 18), rng.uniform(6, 22), rng.uniform(2, 10)])
        d, g = index.point_distance_gradient(p)
        assert np.linalg.norm(g) == pytest.approx(1.0)
        # Moving along the gradient by e increases the distance by e (to first order).
        e = 1e-4
        assert index.point_distance(p + e * g) - d == pytest.approx(e, rel=1e-3)


def _brute_distances(t: Terrain, points: np.ndarray) -> np.ndarray:
    """Unsigned distance of each point to every triangle of ``t`` (vectorised brute force)."""
    rows, cols = cells_near(t, -1e9, -1e9, 1e9, 1e9)
    a, b, c = cell_triangles(t, rows, cols)
    n, k = len(points), len(a)
    p = np.repeat(points, k, axis=0)
    q = closest_on_triangles(p, np.tile(a, (n, 1)), np.tile(b, (n, 1)), np.tile(c, (n, 1)))
    result: np.ndarray = np.sqrt(((q - p) ** 2).sum(axis=1)).reshape(n, k).min(axis=1)
    return result


def test_segment_distance_agrees_with_dense_sampling() -> None:
    t = _terrain()
    index = TerrainIndex(t)
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(30):
        a = np.array([rng.uniform(-3, 21), rng.uniform(4, 24), rng.uniform(2, 12)])
        b = a + rng.normal(size=3) * 5.0
        d = index.segment_distance(a, b)
        s = np.linspace(0.0, 1.0, 1001)
        pts = a + s[:, None] * (b - a)
        below = pts[:, 2] < t.height(pts[:, 0], pts[:, 1])
        sampled = -1.0 if below.any() else float(_brute_distances(t, pts).min())
        step = float(np.linalg.norm(b - a)) / 1000
        if sampled > 0.0:
            assert d > 0.0
            assert d <= sampled + 1e-9  # the exact minimum is below every sample ...
            assert d >= sampled - step  # ... and within the sample spacing of them
            checked += 1
        else:
            assert d < 0.0  # a segment that dips below the surface is negative
    assert checked > 10


def test_horizon_caps_the_value_and_is_exact_below_it() -> None:
    index = TerrainIndex(_terrain())
    rng = np.random.default_rng(4)
    for _ in range(100):
        a = np.array([rng.uniform(-3, 21), rng.uniform(4, 24), rng.uniform(0, 12)])
        b = a + rng.normal(size=3) * 4.0
        exact = index.segment_distance(a, b)
        for horizon in (0.5, 2.0, 5.0):
            capped = index.segment_distance(a, b, horizon)
            assert capped == pytest.approx(min(exact, horizon), abs=1e-12)
            assert index.segment_is_free(a, b, horizon) == (exact >= horizon)
        p_exact = index.point_distance(a)
        assert index.point_distance(a, 1.0) == pytest.approx(min(p_exact, 1.0), abs=1e-12)


def test_a_large_terrain_answers_far_queries_from_its_pyramid() -> None:
    rng = np.random.default_rng(5)
    big = Terrain(origin=(0.0, 0.0), cell=1.0, elevation=rng.random((1000, 1000)) * 5.0)
    index = TerrainIndex(big)
    assert index.max_height(0, 0, 999, 999) == pytest.approx(big.heights.max())
    # Exactly the highest sample of the cells a rectangle meets, or a bound above it.
    block = big.heights[100:141, 200:231].max()
    assert block <= index.max_height(200.2, 100.2, 229.8, 139.8) <= big.heights.max()
    assert index.max_height(200.2, 100.2, 200.4, 100.4) == pytest.approx(
        big.heights[100:102, 200:202].max()
    )
    # A segment high above is free without touching a triangle; one low down is exact.
    assert index.segment_is_free(np.array([10.0, 10, 9]), np.array([900.0, 800, 9]), 1.0)
    a, b = np.array([10.0, 10, 5.5]), np.array([12.0, 11, 5.5])
    assert index.segment_distance(a, b) == pytest.approx(
        min(index.point_distance(a + s * (b - a)) for s in np.linspace(0, 1, 2001)), abs=2e-3
    )


def test_the_validity_checker_counts_the_terrain_as_a_static_obstacle() -> None:
    scene = ridge_scene()
    ridge = terrain_index(scene)
    assert ridge is not None
    a, b = scene.start_array, scene.goal_array  # the straight line goes through the ridge
    assert segment_static_clearance(scene, a, b) < 0.0
    assert not check_path(scene, np.array([a, b])).ok
    over = np.array([a, [30.0, 20.0, 20.0], b])
    check = check_path(scene, over)
    assert check.ok
    expected = min(ridge.segment_distance(over[0], over[1]),
                   ridge.segment_distance(over[1], over[2])) - scene.uav_radius
    assert check.min_clearance == pytest.approx(expected)
    index = clearance_index(scene)
    assert not index.segment_is_free(a, b)
    assert index.segment_is_free(over[0], over[1]) and index.segment_is_free(over[1], over[2])
    p = np.array([30.0, 20.0, 14.0])
    c = point_clearances(scene, p)
    assert c.terrain == pytest.approx(ridge.point_distance(p) - scene.uav_radius)
    assert c.minimum == c.terrain
    assert static_clearance(scene, p[None])[0] == pytest.approx(c.terrain)
    assert static_clearance_within(scene, p, 50.0) == pytest.approx(c.terrain)
    assert static_clearance_within(scene, p, 0.5) == 0.5
    assert index.point_is_free(p, c.terrain - 1e-6) and not index.point_is_free(p, c.terrain + 1e-6)


def test_free_distance_stops_short_of_the_inflated_surface() -> None:
    scene = ridge_scene()
    ridge = terrain_index(scene)
    assert ridge is not None
    o = scene.start_array
    u = np.array([1.0, 0.0, 0.0])
    d = free_distance(scene, o, u, 100.0)
    s = np.linspace(0.0, d, 400)
    clear = np.array([ridge.point_distance(o + si * u) for si in s]) - scene.uav_radius
    assert clear.min() >= 0.0  # free all the way ...
    assert ridge.point_distance(o + (d + 0.01) * u) - scene.uav_radius < 0.01  # ... to the end
    assert free_distance(scene, o, np.array([0.0, 0.0, 1.0]), 10.0) == pytest.approx(10.0)


def test_the_grid_takes_a_lower_bound_of_the_terrain_clearance() -> None:
    scene = ridge_scene()
    ridge = terrain_index(scene)
    assert ridge is not None
    layout = GridLayout.cells(scene.lower, scene.upper, 2.0)
    grid = clearance_grid(scene, layout, 3.0)
    rng = np.random.default_rng(6)
    nx, ny, nz = grid.shape
    for _ in range(300):
        i, j, k = int(rng.integers(nx)), int(rng.integers(ny)), int(rng.integers(nz))
        centre = np.array(grid.center(i, j, k))
        exact = min(ridge.point_distance(centre) - scene.uav_radius, 3.0)
        assert grid.clearance[i, j, k] <= exact + 1e-9
    # High above the ridge the cells are free to the cap.
    top = grid.index_of(np.array([30.0, 20.0, 29.0]))
    assert grid.clearance[top] == 3.0


def test_off_the_grid_there_is_no_terrain_but_its_edge() -> None:
    index = TerrainIndex(_terrain())
    far = np.array([200.0, 200.0, 1.0])
    assert index.point_distance(far) > 150.0
    assert math.isfinite(index.point_distance(far))


def test_the_compiled_kernels_agree_with_the_numpy_reference(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import apfsa_mj.geometry.terrain as terrain_module
    from apfsa_mj.geometry.terrain_kernels import terrain_kernels

    if terrain_kernels() is None:
        pytest.skip("numba is not installed or APFSA_MJ_JIT=0")
    index = TerrainIndex(_terrain(7))
    rng = np.random.default_rng(8)
    points = np.column_stack([rng.uniform(-4, 22, 300), rng.uniform(4, 24, 300),
                              rng.uniform(-1, 12, 300)])
    ends = points + rng.normal(size=(300, 3)) * 3.0
    compiled = [(index.point_distance_gradient(p, 4.0), index.segment_distance(p, q))
                for p, q in zip(points, ends, strict=True)]
    monkeypatch.setattr(terrain_module, "terrain_kernels", lambda: None)
    index = TerrainIndex(_terrain(7))  # built without the kernels: the numpy form
    for (p, q), ((d, g), s) in zip(zip(points, ends, strict=True), compiled, strict=True):
        d_ref, g_ref = index.point_distance_gradient(p, 4.0)
        assert d == pytest.approx(d_ref, abs=1e-12)
        np.testing.assert_allclose(g, g_ref, atol=1e-9)
        assert s == pytest.approx(index.segment_distance(p, q), abs=1e-12)


@pytest.mark.parametrize("horizon", [0.7, 4.0, math.inf])
def test_the_compiled_point_and_ray_queries_agree_with_the_numpy_reference(
    horizon: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The whole point query (vertical bound, sign, gradient) and the sphere tracing,
    compiled, against the numpy form: on, beside and below the grid, and with a reach
    too wide to scan (which falls back to the pyramid's path)."""
    import apfsa_mj.geometry.terrain as terrain_module
    from apfsa_mj.geometry.terrain_kernels import terrain_kernels

    if terrain_kernels() is None:
        pytest.skip("numba is not installed or APFSA_MJ_JIT=0")
    index = TerrainIndex(_terrain(11))
    rng = np.random.default_rng(12)
    n = 400
    points = np.column_stack([rng.uniform(-12, 30, n), rng.uniform(-4, 32, n),
                              rng.uniform(-2, 14, n)])
    rays = rng.normal(size=(n, 3))
    rays /= np.linalg.norm(rays, axis=1)[:, None]
    reach = 20.0 if math.isfinite(horizon) else 60.0
    # Segments short and long (up to ~40 m, several cells), on, beside and off the grid.
    ends = points + rays * rng.choice([0.1, 2.0, 9.0, 40.0], size=n)[:, None]
    queries = [(index.point_distance_gradient(p, horizon),
                index.free_distance(p, u, 0.3, reach), index.segment_distance(p, q, horizon))
               for p, u, q in zip(points, rays, ends, strict=True)]
    clear = 0.3 if math.isfinite(horizon) else 1.5
    tests = [(index.point_is_free_xyz(*p.tolist(), clear),
              index.segment_is_free_xyz(*p.tolist(), *q.tolist(), clear))
             for p, q in zip(points, ends, strict=True)]
    wide = TerrainIndex(_terrain(11))
    wide.SCAN_CELLS = 1  # every reach is too wide to scan: the pyramid's path
    assert [wide.point_distance(p, horizon) for p in points] == pytest.approx(
        [d for (d, _), _, _ in queries], abs=1e-12
    )
    assert [wide.segment_distance(p, q, horizon) for p, q in zip(points, ends, strict=True)] == (
        pytest.approx([s for _, _, s in queries], abs=1e-12)
    )
    monkeypatch.setattr(terrain_module, "terrain_kernels", lambda: None)
    index = TerrainIndex(_terrain(11))  # built without the kernels: the numpy form
    assert index._kernels is None
    below = 0
    for p, u, q, ((d, g), free, seg) in zip(points, rays, ends, queries, strict=True):
        d_ref, g_ref = index.point_distance_gradient(p, horizon)
        assert d == pytest.approx(d_ref, abs=1e-12)
        np.testing.assert_allclose(g, g_ref, atol=1e-9)
        assert free == pytest.approx(index.free_distance(p, u, 0.3, reach), abs=1e-9)
        assert seg == pytest.approx(index.segment_distance(p, q, horizon), abs=1e-12)
        below += d < 0
    reference = [(index.point_is_free_xyz(*p.tolist(), clear),
                  index.segment_is_free_xyz(*p.tolist(), *q.tolist(), clear))
                 for p, q in zip(points, ends, strict=True)]
    assert tests == reference
    assert 20 < sum(free for free, _ in tests) < len(tests) - 20  # both answers asked
    assert below > 10  # the queries below the surface were asked too


def test_the_compiled_height_is_the_terrains_to_the_bit() -> None:
    from apfsa_mj.geometry.terrain_kernels import terrain_kernels

    if terrain_kernels() is None:
        pytest.skip("numba is not installed or APFSA_MJ_JIT=0")
    t = _terrain(13)
    index = TerrainIndex(t)
    rng = np.random.default_rng(14)
    xy = np.column_stack([rng.uniform(-8, 27, 2000), rng.uniform(0, 30, 2000)])
    xy[:50] = np.column_stack([t.origin[0] + 2.0 * rng.integers(0, 15, 50),
                               t.origin[1] + 2.0 * rng.integers(0, 12, 50)])  # on samples
    heights = [index.height(x, y) for x, y in xy.tolist()]
    assert heights == [t.height_at(x, y) for x, y in xy.tolist()]
    assert heights.count(0.0) > 100  # off the grid too
