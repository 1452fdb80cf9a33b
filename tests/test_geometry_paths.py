"""Path checks: vectorised per-segment clearances and check_path's verdicts."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from apfsa_mj.geometry.clearance import segment_mover_clearance, segment_static_clearance
from apfsa_mj.geometry.index import point_is_free, segment_is_free
from apfsa_mj.geometry.paths import (
    check_path,
    path_length,
    path_mover_clearances,
    path_static_clearances,
)
from apfsa_mj.scene import MovingSphere, Scene, SinusoidMotion
from tests.geometry_cases import (
    near_obstacle_segments,
    one_tree_scene,
    random_scene,
    ref_segment_clearance,
)


@pytest.fixture
def one_tree() -> Scene:
    return one_tree_scene()


def mover_scene() -> Scene:
    return Scene(
        bounds=((0.0, 0.0, 0.0), (40.0, 40.0, 10.0)),
        uav_radius=0.3,
        start=(1.0, 1.0, 1.0),
        goal=(39.0, 39.0, 9.0),
        moving_spheres=(
            MovingSphere((20.0, 20.0, 5.0), 2.0, SinusoidMotion((1.0, 1.0, 0.0), 6.0, 0.7)),
            MovingSphere((10.0, 30.0, 3.0), 1.0, SinusoidMotion((0.0, 0.0, 1.0), 2.0, 1.3, 0.4)),
        ),
    )


def test_check_path_catches_a_segment_through_a_tree(one_tree: Scene) -> None:
    left, right = np.array([-5.0, 0.0, 5.0]), np.array([5.0, 0.0, 5.0])
    assert point_is_free(one_tree, left) and point_is_free(one_tree, right)
    check = check_path(one_tree, np.stack([left, right]))
    assert not check.ok
    assert check.first_bad_segment == 0
    assert check.min_clearance < 0.0
    assert not segment_is_free(one_tree, left, right)
    around = np.stack([left, [0.0, -5.0, 5.0], right])
    detour = check_path(one_tree, around)
    assert detour.ok and detour.first_bad_segment == -1
    # A bad second segment is reported as such.
    check = check_path(one_tree, np.stack([[-5.0, -5.0, 5.0], left, right]))
    assert not check.ok and check.first_bad_segment == 1


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_path_static_clearances_match_per_segment_and_sampling(seed: int) -> None:
    rng = np.random.default_rng(seed)
    scene = random_scene(rng)
    segments = near_obstacle_segments(rng, scene, 60)
    path = np.array([p for a, b in segments for p in (a, b)])
    fast = path_static_clearances(scene, path)
    slow = np.array([segment_static_clearance(scene, a, b) for a, b in itertools.pairwise(path)])
    np.testing.assert_allclose(fast, slow, atol=1e-6)
    for i in range(0, len(path) - 1, 7):
        sampled = ref_segment_clearance(scene, path[i], path[i + 1], 400)
        length = float(np.linalg.norm(path[i + 1] - path[i]))
        # The exact minimum lies below every sample, by at most half a sample spacing.
        assert fast[i] <= sampled + 1e-9
        assert fast[i] >= sampled - length / 399 / 2 - 1e-6


def test_path_mover_clearances_match_per_segment() -> None:
    scene = mover_scene()
    rng = np.random.default_rng(5)
    path = np.cumsum(rng.uniform(-2.0, 4.0, size=(40, 3)) * [1.0, 1.0, 0.2], axis=0)
    path += np.array([2.0, 2.0, 4.0])
    times = np.cumsum(rng.uniform(0.1, 1.0, size=40))
    fast = path_mover_clearances(scene, path, times)
    slow = [
        segment_mover_clearance(scene, a, b, ta, tb)
        for a, b, ta, tb in zip(path[:-1], path[1:], times[:-1], times[1:], strict=True)
    ]
    np.testing.assert_allclose(fast, slow, atol=1e-12)


def test_check_path_names_the_first_bad_segment(one_tree: Scene) -> None:
    c = one_tree.cylinders[0]
    x0, y0 = c.center
    far = c.radius + 3.0
    path = np.array(
        [
            [x0 - far, y0 - far, 1.0],
            [x0 - far, y0 + far, 1.0],  # clear
            [x0 + far, y0 + far, 1.0],  # clear
            [x0 + far, y0, 1.0],  # clear
            [x0 - far, y0, 1.0],  # through the trunk: segment 3
            [x0 - far, y0 - far, 1.0],
        ]
    )
    check = check_path(one_tree, path)
    assert not check.ok
    assert check.first_bad_segment == 3
    assert check.min_clearance < 0
    assert "static clearance" in check.reason


def test_check_path_reports_leaving_the_bounds_and_bad_input(one_tree: Scene) -> None:
    out = check_path(one_tree, np.array([[0.0, -15.0, 5.0], [0.0, -25.0, 5.0]]))
    assert not out.ok and out.first_bad_segment == 0 and out.reason == "leaves bounds"
    bad = check_path(one_tree, np.array([[0.0, -15.0, np.nan]]))
    assert not bad.ok and "finite" in bad.reason


def test_check_path_sees_movers_only_with_times() -> None:
    scene = mover_scene()
    # Hover through the first mover's rest centre while it passes: blocked in time.
    path = np.array([[20.0, 20.0, 5.0], [20.0, 20.0, 5.0]])
    assert check_path(scene, path).ok  # no times: movers are not checked
    timed = check_path(scene, path, np.array([0.0, 1.0]))
    assert not timed.ok and "moving-sphere" in timed.reason


def test_path_length_sums_the_segments() -> None:
    assert path_length(np.array([[0.0, 0.0, 0.0], [3.0, 4.0, 0.0], [3.0, 4.0, 2.0]])) == 7.0
    assert path_length(np.zeros((1, 3))) == 0.0


def test_first_mover_conflict_names_the_sphere_and_the_time() -> None:
    from apfsa_mj.geometry.paths import first_mover_conflict

    scene = mover_scene()
    # Hover at the first mover's rest centre's height, right in its sweep.
    path = np.array([[20.0, 20.0, 5.0], [20.0, 20.0, 5.0]])
    times = np.array([0.0, 1.0])
    conflict = first_mover_conflict(scene, path, times)
    assert conflict is not None
    assert conflict.sphere == 0 and conflict.time_s == 0.0 and conflict.segment == 0
    assert conflict.clearance_m < 0.0 and conflict.distance_m == 0.0
    assert "moving sphere 0 at t = 0.00 s" in conflict.describe()
    assert not check_path(scene, path, times).ok
    # A path the timed check passes has no conflict.
    far = np.array([[1.0, 1.0, 1.0], [1.0, 5.0, 1.0]])
    assert check_path(scene, far, np.array([0.0, 2.0])).ok
    assert first_mover_conflict(scene, far, np.array([0.0, 2.0])) is None


def test_first_mover_conflict_is_the_first_sample_check_path_rejects() -> None:
    from apfsa_mj.geometry.paths import first_mover_conflict

    scene = mover_scene()
    rng = np.random.default_rng(5)
    for _ in range(30):
        path = rng.uniform([0, 0, 0], [40, 40, 10], (4, 3))
        times = np.concatenate([[0.0], np.cumsum(rng.uniform(1.0, 6.0, 3))])
        check = check_path(scene, path, times)
        conflict = first_mover_conflict(scene, path, times)
        movers = path_mover_clearances(scene, path, times)
        assert (conflict is None) == bool(np.all(movers >= 0.0))
        if conflict is not None:
            assert conflict.segment == int(np.argmax(movers < 0.0))
            assert times[conflict.segment] <= conflict.time_s <= times[conflict.segment + 1]
            if "moving-sphere" in check.reason:
                assert check.first_bad_segment == conflict.segment
