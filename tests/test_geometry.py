"""Exact clearance checker: fast boolean tests against references and hand-computed cases."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from apfsa_mj import geometry as g
from apfsa_mj.scene import Cylinder, Scene, Sphere

ROOT2 = math.sqrt(2.0)


# ----------------------------------------------------------------------------------------
# Plain-Python reference: closest point construction, independent of geometry.py's formula
# ----------------------------------------------------------------------------------------


def ref_cylinder_sd(p: tuple[float, float, float], c: Cylinder) -> float:
    x, y, z = p[0] - c.center[0], p[1] - c.center[1], p[2]
    radial = math.hypot(x, y)
    inside = radial <= c.radius and 0.0 <= z <= c.height
    if inside:
        return -min(c.radius - radial, z, c.height - z)
    scale = min(1.0, c.radius / radial) if radial > 0.0 else 0.0
    qx, qy, qz = x * scale, y * scale, min(max(z, 0.0), c.height)
    return math.dist((x, y, z), (qx, qy, qz))


def ref_sphere_sd(p: tuple[float, float, float], s: Sphere) -> float:
    return math.dist(p, s.center) - s.radius


def ref_point_clearance(scene: Scene, p: tuple[float, float, float]) -> float:
    d = [ref_cylinder_sd(p, c) for c in scene.cylinders]
    d += [ref_sphere_sd(p, s) for s in scene.spheres]
    return min(d, default=math.inf) - scene.uav_radius


def ref_segment_clearance(scene: Scene, a: np.ndarray, b: np.ndarray, n: int) -> float:
    """Minimum over ``n`` evenly spaced samples (an upper bound of the true minimum)."""
    best = math.inf
    for k in range(n):
        t = k / (n - 1)
        p = (
            float(a[0] + t * (b[0] - a[0])),
            float(a[1] + t * (b[1] - a[1])),
            float(a[2] + t * (b[2] - a[2])),
        )
        best = min(best, ref_point_clearance(scene, p))
    return best


def random_scene(rng: np.random.Generator, trees: int = 12, spheres: int = 3) -> Scene:
    cyl = tuple(
        Cylinder(
            center=(float(rng.uniform(2, 38)), float(rng.uniform(2, 38))),
            radius=float(rng.uniform(0.3, 2.0)),
            height=float(rng.uniform(2.0, 9.0)),
        )
        for _ in range(trees)
    )
    sph = tuple(
        Sphere(
            center=(float(rng.uniform(5, 35)), float(rng.uniform(5, 35)), float(rng.uniform(2, 8))),
            radius=float(rng.uniform(0.5, 3.0)),
        )
        for _ in range(spheres)
    )
    return Scene(
        bounds=((0.0, 0.0, 0.0), (40.0, 40.0, 10.0)),
        uav_radius=0.3,
        start=(0.5, 0.5, 0.5),
        goal=(39.5, 39.5, 9.5),
        cylinders=cyl,
        spheres=sph,
    )


def near_obstacle_segments(
    rng: np.random.Generator, scene: Scene, n: int
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Segments aimed close to obstacles (sides, tops, rims) plus uniformly random ones."""
    out = []
    for k in range(n):
        if k % 3 == 0:
            a = rng.uniform([-2, -2, -1], [42, 42, 11])
            b = rng.uniform([-2, -2, -1], [42, 42, 11])
        else:
            c = scene.cylinders[int(rng.integers(len(scene.cylinders)))]
            target = np.array(
                [
                    c.center[0] + rng.normal(0, c.radius + 0.6),
                    c.center[1] + rng.normal(0, c.radius + 0.6),
                    c.height + rng.normal(0, 1.0) if k % 3 == 1 else rng.uniform(0, c.height),
                ]
            )
            u = rng.normal(size=3)
            u /= np.linalg.norm(u)
            half = rng.uniform(0.01, 8.0)
            s = rng.uniform(-1.0, 1.0)
            a = target + (s - 1.0) * half * u
            b = target + (s + 1.0) * half * u
        out.append((a, b))
    return out


# ----------------------------------------------------------------------------------------
# Fast tests vs references
# ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("margin", [0.0, 0.4, -0.2, 2.5])
def test_segment_is_free_agrees_with_dense_sampling(seed: int, margin: float) -> None:
    rng = np.random.default_rng(seed)
    scene = random_scene(rng)
    index = g.ClearanceIndex(scene, pad=1.0)  # margin 2.5 exercises the no-grid fallback
    n = 401
    decided_free = decided_blocked = 0
    for a, b in near_obstacle_segments(rng, scene, 90):
        fast = index.segment_is_free(a, b, margin)
        dense = ref_segment_clearance(scene, a, b, n)
        step = float(np.linalg.norm(b - a)) / (n - 1)
        if fast:
            # True means the true minimum clears the margin; samples can only be higher.
            assert dense >= margin - 1e-9, (a, b, dense)
            decided_free += 1
        else:
            # False means the true minimum (within step / 2 of the samples') is below it.
            assert dense < margin + step / 2 + 1e-9, (a, b, dense)
            decided_blocked += 1
    assert decided_free > 5 and decided_blocked > 5


@pytest.mark.parametrize("seed", [3, 4])
def test_segment_is_free_agrees_with_segment_static_clearance(seed: int) -> None:
    rng = np.random.default_rng(seed)
    scene = random_scene(rng)
    index = g.ClearanceIndex(scene)
    for a, b in near_obstacle_segments(rng, scene, 150):
        exact = g.segment_static_clearance(scene, a, b)
        for margin in (0.0, 0.25):
            if abs(exact - margin) > 1e-6:
                assert index.segment_is_free(a, b, margin) == (exact >= margin), (a, b, exact)


def test_grid_and_brute_force_give_the_same_answers() -> None:
    rng = np.random.default_rng(5)
    scene = random_scene(rng, trees=30, spheres=5)
    fine = g.ClearanceIndex(scene, cell_size=1.5)
    coarse = g.ClearanceIndex(scene, cell_size=1e4)  # one cell holds everything
    assert fine._nx > 10 and coarse._nx == 1
    for a, b in near_obstacle_segments(rng, scene, 300):
        assert fine.segment_is_free(a, b) == coarse.segment_is_free(a, b), (a, b)
    # Axis-aligned and grid-corner-crossing segments exercise the traversal's edge cases.
    for a, b in [
        ((0.0, 0.0, 1.0), (40.0, 40.0, 1.0)),
        ((0.0, 20.0, 1.0), (40.0, 20.0, 1.0)),
        ((20.0, 0.0, 1.0), (20.0, 40.0, 1.0)),
        ((40.0, 40.0, 3.0), (0.0, 0.0, 3.0)),
        ((-50.0, 10.0, 1.0), (90.0, 12.0, 1.0)),
    ]:
        pa, pb = np.array(a), np.array(b)
        assert fine.segment_is_free(pa, pb) == coarse.segment_is_free(pa, pb)
        assert fine.segment_is_free(pa, pb) == (g.segment_static_clearance(scene, pa, pb) >= 0.0)


@pytest.mark.parametrize("seed", [6, 7])
def test_point_is_free_agrees_with_reference(seed: int) -> None:
    rng = np.random.default_rng(seed)
    scene = random_scene(rng)
    points = rng.uniform([-1, -1, -1], [41, 41, 11], size=(2000, 3))
    for p in points:
        ref = ref_point_clearance(scene, (float(p[0]), float(p[1]), float(p[2])))
        for margin in (0.0, 0.5, 3.0):
            if abs(ref - margin) > 1e-9:
                assert g.point_is_free(scene, p, margin) == (ref >= margin), (p, ref)
        assert g.static_clearance(scene, p)[0] == pytest.approx(ref, abs=1e-9)


def test_empty_scene_is_free_everywhere() -> None:
    scene = Scene(
        bounds=((0.0, 0.0, 0.0), (10.0, 10.0, 10.0)),
        uav_radius=0.3,
        start=(1.0, 1.0, 1.0),
        goal=(9.0, 9.0, 9.0),
    )
    assert g.segment_is_free(scene, np.zeros(3), np.full(3, 10.0))
    assert g.point_is_free(scene, np.full(3, 5.0), margin=100.0)


# ----------------------------------------------------------------------------------------
# Hand-computed cases: one tree of radius 1 and height 10 at the origin, one sphere
# ----------------------------------------------------------------------------------------


@pytest.fixture
def one_tree() -> Scene:
    return Scene(
        bounds=((-20.0, -20.0, 0.0), (20.0, 20.0, 20.0)),
        uav_radius=0.5,
        start=(-15.0, -15.0, 1.0),
        goal=(15.0, 15.0, 1.0),
        cylinders=(Cylinder(center=(0.0, 0.0), radius=1.0, height=10.0),),
        spheres=(Sphere(center=(0.0, 10.0, 5.0), radius=2.0),),
    )


# (segment, clearance = distance to the surface minus uav_radius 0.5)
HAND_CASES = {
    # passes the side at horizontal distance 3 from the axis: 3 - 1 - 0.5
    "side": (((3.0, -5.0, 5.0), (3.0, 5.0, 5.0)), 1.5),
    # passes over the top, 2 m above it: 12 - 10 - 0.5
    "top": (((-5.0, 0.0, 12.0), (5.0, 0.0, 12.0)), 1.5),
    # descends along x + z = 11 + 2 sqrt(2) past the rim (1, 10): its distance to the
    # rim is 2; the closest point (1 + sqrt 2, 10 + sqrt 2) lies in the rim's corner region
    "corner": (
        (
            (1.0 + ROOT2 - 3.0, 0.0, 10.0 + ROOT2 + 3.0),
            (1.0 + ROOT2 + 3.0, 0.0, 10.0 + ROOT2 - 3.0),
        ),
        1.5,
    ),
    # passes the sphere (centre (0, 10, 5), radius 2) at distance 3 from the centre
    "sphere": (((-5.0, 13.0, 5.0), (5.0, 13.0, 5.0)), 0.5),
}


@pytest.mark.parametrize("case", sorted(HAND_CASES))
def test_hand_computed_segment_clearances(one_tree: Scene, case: str) -> None:
    (a, b), clearance = HAND_CASES[case]
    pa, pb = np.array(a), np.array(b)
    assert g.segment_static_clearance(one_tree, pa, pb) == pytest.approx(clearance, abs=1e-6)
    assert g.segment_is_free(one_tree, pa, pb, margin=clearance - 1e-6)
    assert not g.segment_is_free(one_tree, pa, pb, margin=clearance + 1e-6)
    # Reversed direction, same answer.
    assert g.segment_is_free(one_tree, pb, pa, margin=clearance - 1e-6)
    assert not g.segment_is_free(one_tree, pb, pa, margin=clearance + 1e-6)


@pytest.mark.parametrize(
    ("point", "clearance"),
    [
        ((3.0, 0.0, 5.0), 1.5),  # side
        ((0.0, 0.0, 12.0), 1.5),  # top
        ((1.0 + ROOT2, 0.0, 10.0 + ROOT2), 1.5),  # corner (rim)
        ((0.0, 0.0, 5.0), -1.5),  # on the axis, inside: -(1 + 0.5)
        ((0.0, 13.0, 5.0), 0.5),  # sphere
    ],
)
def test_hand_computed_point_clearances(
    one_tree: Scene, point: tuple[float, float, float], clearance: float
) -> None:
    p = np.array(point)
    assert g.static_clearance(one_tree, p)[0] == pytest.approx(clearance, abs=1e-12)
    assert g.point_is_free(one_tree, p, margin=clearance - 1e-9)
    assert not g.point_is_free(one_tree, p, margin=clearance + 1e-9)


def test_segment_ending_inside_a_tree(one_tree: Scene) -> None:
    a, b = np.array([5.0, 0.0, 5.0]), np.array([0.0, 0.0, 5.0])
    assert g.segment_static_clearance(one_tree, a, b) == pytest.approx(-1.5, abs=1e-6)
    assert not g.segment_is_free(one_tree, a, b)


def test_check_path_catches_a_segment_through_a_tree(one_tree: Scene) -> None:
    left, right = np.array([-5.0, 0.0, 5.0]), np.array([5.0, 0.0, 5.0])
    assert g.point_is_free(one_tree, left) and g.point_is_free(one_tree, right)
    check = g.check_path(one_tree, np.stack([left, right]))
    assert not check.ok
    assert check.first_bad_segment == 0
    assert check.min_clearance < 0.0
    assert not g.segment_is_free(one_tree, left, right)
    around = np.stack([left, [0.0, -5.0, 5.0], right])
    detour = g.check_path(one_tree, around)
    assert detour.ok and detour.first_bad_segment == -1
    # A bad second segment is reported as such.
    check = g.check_path(one_tree, np.stack([[-5.0, -5.0, 5.0], left, right]))
    assert not check.ok and check.first_bad_segment == 1


def test_clearance_index_is_cached_per_scene(one_tree: Scene) -> None:
    assert g.clearance_index(one_tree) is g.clearance_index(one_tree)
    with pytest.raises(ValueError):
        g.ClearanceIndex(one_tree, pad=-1.0)
    with pytest.raises(ValueError):
        g.ClearanceIndex(one_tree, tol=0.0)


# ----------------------------------------------------------------------------------------
# Vectorised path checks vs the per-segment functions and a dense-sampling reference
# ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_path_static_clearances_match_per_segment_and_sampling(seed: int) -> None:
    rng = np.random.default_rng(seed)
    scene = random_scene(rng)
    segments = near_obstacle_segments(rng, scene, 60)
    path = np.array([p for a, b in segments for p in (a, b)])
    fast = g.path_static_clearances(scene, path)
    slow = np.array([g.segment_static_clearance(scene, a, b) for a, b in itertools.pairwise(path)])
    np.testing.assert_allclose(fast, slow, atol=1e-6)
    for i in range(0, len(path) - 1, 7):
        sampled = ref_segment_clearance(scene, path[i], path[i + 1], 400)
        length = float(np.linalg.norm(path[i + 1] - path[i]))
        # The exact minimum lies below every sample, by at most half a sample spacing.
        assert fast[i] <= sampled + 1e-9
        assert fast[i] >= sampled - length / 399 / 2 - 1e-6


def test_path_mover_clearances_match_per_segment() -> None:
    from apfsa_mj.scene import MovingSphere, SinusoidMotion

    scene = Scene(
        bounds=((0.0, 0.0, 0.0), (40.0, 40.0, 10.0)),
        uav_radius=0.3,
        start=(1.0, 1.0, 1.0),
        goal=(39.0, 39.0, 9.0),
        moving_spheres=(
            MovingSphere((20.0, 20.0, 5.0), 2.0, SinusoidMotion((1.0, 1.0, 0.0), 6.0, 0.7)),
            MovingSphere((10.0, 30.0, 3.0), 1.0, SinusoidMotion((0.0, 0.0, 1.0), 2.0, 1.3, 0.4)),
        ),
    )
    rng = np.random.default_rng(5)
    path = np.cumsum(rng.uniform(-2.0, 4.0, size=(40, 3)) * [1.0, 1.0, 0.2], axis=0)
    path += np.array([2.0, 2.0, 4.0])
    times = np.cumsum(rng.uniform(0.1, 1.0, size=40))
    fast = g.path_mover_clearances(scene, path, times)
    slow = [
        g.segment_mover_clearance(scene, a, b, ta, tb)
        for a, b, ta, tb in zip(path[:-1], path[1:], times[:-1], times[1:], strict=True)
    ]
    np.testing.assert_allclose(fast, slow, atol=1e-12)


def test_check_path_names_the_first_bad_segment(one_tree: Scene) -> None:
    c = one_tree.cylinders[0]
    x0, y0 = c.center
    far = c.radius + 3.0
    path = np.array([
        [x0 - far, y0 - far, 1.0],
        [x0 - far, y0 + far, 1.0],  # clear
        [x0 + far, y0 + far, 1.0],  # clear
        [x0 + far, y0, 1.0],  # clear
        [x0 - far, y0, 1.0],  # through the trunk: segment 3
        [x0 - far, y0 - far, 1.0],
    ])
    check = g.check_path(one_tree, path)
    assert not check.ok
    assert check.first_bad_segment == 3
    assert check.min_clearance < 0
    assert "static clearance" in check.reason
