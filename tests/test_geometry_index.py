"""ClearanceIndex: fast boolean point and segment tests against references and hand cases."""

from __future__ import annotations

import numpy as np
import pytest

from apfsa_mj.geometry.clearance import segment_static_clearance, static_clearance
from apfsa_mj.geometry.index import (
    ClearanceIndex,
    clearance_index,
    point_is_free,
    segment_is_free,
)
from apfsa_mj.scene import Scene
from tests.geometry_cases import (
    HAND_POINTS,
    HAND_SEGMENTS,
    near_obstacle_segments,
    one_tree_scene,
    random_scene,
    ref_point_clearance,
    ref_segment_clearance,
)


@pytest.fixture
def one_tree() -> Scene:
    return one_tree_scene()


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("margin", [0.0, 0.4, -0.2, 2.5])
def test_segment_is_free_agrees_with_dense_sampling(seed: int, margin: float) -> None:
    rng = np.random.default_rng(seed)
    scene = random_scene(rng)
    index = ClearanceIndex(scene, pad=1.0)  # margin 2.5 exercises the no-grid fallback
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
    index = ClearanceIndex(scene)
    for a, b in near_obstacle_segments(rng, scene, 150):
        exact = segment_static_clearance(scene, a, b)
        for margin in (0.0, 0.25):
            if abs(exact - margin) > 1e-6:
                assert index.segment_is_free(a, b, margin) == (exact >= margin), (a, b, exact)


def test_grid_and_brute_force_give_the_same_answers() -> None:
    rng = np.random.default_rng(5)
    scene = random_scene(rng, trees=30, spheres=5)
    fine = ClearanceIndex(scene, cell_size=1.5)
    coarse = ClearanceIndex(scene, cell_size=1e4)  # one cell holds everything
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
        assert fine.segment_is_free(pa, pb) == (segment_static_clearance(scene, pa, pb) >= 0.0)


@pytest.mark.parametrize("seed", [6, 7])
def test_point_is_free_agrees_with_reference(seed: int) -> None:
    rng = np.random.default_rng(seed)
    scene = random_scene(rng)
    points = rng.uniform([-1, -1, -1], [41, 41, 11], size=(2000, 3))
    for p in points:
        ref = ref_point_clearance(scene, (float(p[0]), float(p[1]), float(p[2])))
        for margin in (0.0, 0.5, 3.0):
            if abs(ref - margin) > 1e-9:
                assert point_is_free(scene, p, margin) == (ref >= margin), (p, ref)
        assert static_clearance(scene, p)[0] == pytest.approx(ref, abs=1e-9)


def test_scalar_fast_paths_match_the_array_queries() -> None:
    rng = np.random.default_rng(8)
    scene = random_scene(rng)
    index = ClearanceIndex(scene)
    for a, b in near_obstacle_segments(rng, scene, 100):
        for margin in (0.0, 0.3):
            assert index.segment_is_free_xyz(*a.tolist(), *b.tolist(), margin) == (
                index.segment_is_free(a, b, margin)
            )
            assert index.point_is_free_xyz(*a.tolist(), margin) == index.point_is_free(a, margin)


def test_empty_scene_is_free_everywhere() -> None:
    scene = Scene(
        bounds=((0.0, 0.0, 0.0), (10.0, 10.0, 10.0)),
        uav_radius=0.3,
        start=(1.0, 1.0, 1.0),
        goal=(9.0, 9.0, 9.0),
    )
    assert segment_is_free(scene, np.zeros(3), np.full(3, 10.0))
    assert point_is_free(scene, np.full(3, 5.0), margin=100.0)


@pytest.mark.parametrize("case", sorted(HAND_SEGMENTS))
def test_hand_computed_segments_are_free_up_to_their_clearance(one_tree: Scene, case: str) -> None:
    (a, b), clearance = HAND_SEGMENTS[case]
    pa, pb = np.array(a), np.array(b)
    assert segment_is_free(one_tree, pa, pb, margin=clearance - 1e-6)
    assert not segment_is_free(one_tree, pa, pb, margin=clearance + 1e-6)
    # Reversed direction, same answer.
    assert segment_is_free(one_tree, pb, pa, margin=clearance - 1e-6)
    assert not segment_is_free(one_tree, pb, pa, margin=clearance + 1e-6)


@pytest.mark.parametrize(("point", "clearance"), HAND_POINTS)
def test_hand_computed_points_are_free_up_to_their_clearance(
    one_tree: Scene, point: tuple[float, float, float], clearance: float
) -> None:
    p = np.array(point)
    assert point_is_free(one_tree, p, margin=clearance - 1e-9)
    assert not point_is_free(one_tree, p, margin=clearance + 1e-9)


def test_segment_ending_inside_a_tree_is_not_free(one_tree: Scene) -> None:
    a, b = np.array([5.0, 0.0, 5.0]), np.array([0.0, 0.0, 5.0])
    assert not segment_is_free(one_tree, a, b)


def test_clearance_index_is_cached_per_scene(one_tree: Scene) -> None:
    assert clearance_index(one_tree) is clearance_index(one_tree)
    with pytest.raises(ValueError):
        ClearanceIndex(one_tree, pad=-1.0)
    with pytest.raises(ValueError):
        ClearanceIndex(one_tree, tol=0.0)


def test_the_compiled_many_tree_segment_test_answers_as_the_python_one(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Segments that pass many trees (long ones, through a dense forest, near tangency)
    are tested by one compiled call: the same answer as the tree-by-tree Python test."""
    import apfsa_mj.geometry.index as index_module
    from apfsa_mj.geometry.compiled import kernels
    from apfsa_mj.scenarios.forest import ForestConfig, make_forest

    if kernels() is None:
        pytest.skip("numba is not installed or APFSA_MJ_JIT=0")
    forest = make_forest(3, ForestConfig(size=(60.0, 60.0, 20.0), goal=(55.0, 55.0, 5.0),
                                         trees=150, tree_gap=1.0))
    compiled = ClearanceIndex(forest)
    assert compiled._segment_kernel is not None
    monkeypatch.setattr(index_module, "kernels", lambda: None)
    python = ClearanceIndex(forest)
    assert python._segment_kernel is None
    rng = np.random.default_rng(21)
    a = np.column_stack([rng.uniform(0, 60, 600), rng.uniform(0, 60, 600), rng.uniform(0, 18, 600)])
    b = a + rng.normal(size=(600, 3)) * rng.choice([1.0, 10.0, 40.0], size=600)[:, None]
    answers = []
    for p, q in zip(a.tolist(), b.tolist(), strict=True):
        for margin in (0.0, 0.3, 0.9):
            got = compiled.segment_is_free_xyz(*p, *q, margin)
            assert got == python.segment_is_free_xyz(*p, *q, margin)
            answers.append(got)
    assert 100 < sum(answers) < len(answers) - 100  # free and blocked segments both
