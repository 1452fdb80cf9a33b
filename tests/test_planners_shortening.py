"""Shortening a path against exact geometry: the moves, and APF-SA+'s flown track in time.

The moves (``shortcut``, ``move_towards``, ``cut_corners``, ``drop_redundant``,
``chord_point``) are :mod:`apfsa_mj.planners.shortening`'s; APF-SA+ shortens its flown
track with them (``smooth_path``), testing shortcuts against the moving spheres in time
with ``MoverClock`` (both in :mod:`apfsa_mj.planners.apfsa_plus`).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from apfsa_mj.geometry import (
    check_path,
    clearance_index,
    path_length,
    path_mover_clearances,
)
from apfsa_mj.planners import make_planner
from apfsa_mj.planners.apfsa_plus import ApfsaPlusParams, ApfsaPlusPlanner, MoverClock
from apfsa_mj.planners.shortening import (
    chord_point,
    cut_corners,
    drop_redundant,
    move_towards,
    segment_free,
    shortcut,
)
from apfsa_mj.scenarios import get_scene
from apfsa_mj.scene import Cylinder, MovingSphere, Scene, SinusoidMotion, validated
from tests.planner_cases import assert_verified


def one_tree_scene() -> Scene:
    """20 x 20 x 6 m with one tree as tall as the box at (10, 10), radius 1 m."""
    return validated(
        Scene(
            name="one-tree",
            bounds=((0.0, 0.0, 0.0), (20.0, 20.0, 6.0)),
            uav_radius=0.3,
            start=(2.0, 10.0, 3.0),
            goal=(18.0, 10.0, 3.0),
            cylinders=(Cylinder(center=(10.0, 10.0), radius=1.0, height=6.0),),
        )
    )


def crossing_scene(phase: float) -> Scene:
    """One sphere sweeping across the straight line x = 50 (period 2 pi / 0.5 s)."""
    mover = MovingSphere(
        center=(50.0, 20.0, 5.0),
        radius=2.0,
        motion=SinusoidMotion(direction=(0.0, 1.0, 0.0), amplitude=4.0, omega=0.5, phase=phase),
    )
    return validated(
        Scene(
            name="crossing",
            bounds=((0.0, 0.0, 0.0), (100.0, 40.0, 20.0)),
            uav_radius=0.3,
            start=(2.0, 20.0, 5.0),
            goal=(98.0, 20.0, 5.0),
            moving_spheres=(mover,),
        )
    )


def xy(x: float, y: float) -> np.ndarray:
    """A point at the trees' mid-height (z = 3 m)."""
    return np.array([x, y, 3.0])


# ----------------------------------------------------------------------------------------
# The moves, against the static obstacles
# ----------------------------------------------------------------------------------------


def test_shortcut_keeps_one_bend_round_the_tree() -> None:
    index = clearance_index(one_tree_scene())
    corner = xy(10.0, 13.0)
    track = np.vstack(
        [np.linspace(xy(2.0, 10.0), corner, 20), np.linspace(corner, xy(18.0, 10.0), 20)[1:]]
    )
    out = np.array(shortcut(track, index, 0.1))
    assert not segment_free(index, track[0], track[-1], 0.1)  # the tree is in the way
    assert len(out) == 3
    np.testing.assert_array_equal(out[[0, -1]], track[[0, -1]])
    assert all((track == q).all(axis=1).any() for q in out)  # kept points of the track
    assert all(segment_free(index, a, b, 0.1) for a, b in itertools.pairwise(out))
    assert path_length(out) < path_length(track)
    free = np.linspace(xy(2.0, 2.0), xy(18.0, 2.0), 9)
    assert len(shortcut(free, index, 0.1)) == 2


def test_move_towards_goes_to_a_free_target_or_as_far_as_the_segments_stay_free() -> None:
    index = clearance_index(one_tree_scene())
    fixed, other, v = xy(2.0, 10.0), xy(18.0, 10.0), xy(10.0, 14.0)
    target = xy(10.0, 13.0)  # both new segments free: taken as it is
    np.testing.assert_array_equal(move_towards(index, fixed, other, v, target, 0.1, 12), target)
    target = chord_point(fixed, v, other)  # the tree's axis: blocked
    x = move_towards(index, fixed, other, v, target, 0.1, 12)
    assert x[0] == 10.0 and x[2] == 3.0 and 10.0 < x[1] < 14.0
    assert segment_free(index, fixed, x, 0.1) and segment_free(index, x, other, 0.1)
    further = x + (target - v) / 2**12  # one bisection step on: blocked
    assert not (
        segment_free(index, fixed, further, 0.1) and segment_free(index, further, other, 0.1)
    )
    assert path_length(np.array([fixed, x, other])) < path_length(np.array([fixed, v, other]))


def test_cut_corners_replaces_each_corner_by_two_points_on_its_segments() -> None:
    index = clearance_index(one_tree_scene())
    pts = [xy(2.0, 2.0), xy(2.0, 18.0), xy(18.0, 18.0)]  # far from the tree: half-way cuts
    cut_corners(pts, index, 0.1, 12)
    np.testing.assert_allclose(pts, [xy(2.0, 2.0), xy(2.0, 10.0), xy(10.0, 18.0), xy(18.0, 18.0)])
    v = xy(10.0, 12.0)  # a corner just above the tree: the half-way cut would cross it
    pts = [xy(2.0, 10.0), v, xy(18.0, 10.0)]
    before = path_length(np.array(pts))
    cut_corners(pts, index, 0.1, 12)
    assert len(pts) == 4
    a, b = pts[1], pts[2]
    assert np.linalg.norm(a - v) == pytest.approx(np.linalg.norm(b - v))
    assert 0.0 < np.linalg.norm(a - v) < 0.5 * math.dist(xy(2.0, 10.0), v)
    assert segment_free(index, a, b, 0.1)
    assert path_length(np.array(pts)) < before


def test_drop_redundant_removes_only_vertices_whose_neighbours_see_each_other() -> None:
    index = clearance_index(one_tree_scene())
    line = [xy(2.0, 2.0), xy(4.0, 2.0), xy(6.0, 3.0), xy(8.0, 2.0)]
    drop_redundant(line, index, 0.1)
    np.testing.assert_array_equal(line, [xy(2.0, 2.0), xy(8.0, 2.0)])
    bend = [xy(2.0, 10.0), xy(10.0, 14.0), xy(18.0, 10.0)]
    drop_redundant(bend, index, 0.1)
    assert len(bend) == 3


def test_chord_point_is_the_closest_point_of_the_chord() -> None:
    a, b = np.array([0.0, 0.0, 0.0]), np.array([10.0, 0.0, 0.0])
    np.testing.assert_allclose(chord_point(a, np.array([3.0, 4.0, 1.0]), b), [3.0, 0.0, 0.0])
    np.testing.assert_array_equal(chord_point(a, np.array([-5.0, 1.0, 0.0]), b), a)
    np.testing.assert_array_equal(chord_point(a, np.array([15.0, 2.0, 0.0]), b), b)
    np.testing.assert_array_equal(chord_point(a, np.array([1.0, 1.0, 1.0]), a), a)


# ----------------------------------------------------------------------------------------
# APF-SA+'s shortening, and the moving spheres in time
# ----------------------------------------------------------------------------------------


def test_shortening_keeps_forests_near_the_grid_reference() -> None:
    scene = get_scene("forest:0")
    plus = make_planner("apfsa-plus", scene).plan(seed=0)
    paper = make_planner("apfsa", scene).plan(seed=0)
    assert plus.success and paper.success
    assert_verified(scene, plus)
    assert plus.length_m <= paper.length_m
    assert plus.length_m < 1.005 * scene.straight_line_length


def test_shortening_with_moving_spheres_is_verified_at_the_new_times() -> None:
    """paper-complex has moving spheres: the shortened path arrives earlier than the
    flown track, so its shortcuts are tested in time, and it is kept only if it is free
    of the movers at its own (new) waypoint times."""
    scene = get_scene("paper-complex")
    assert scene.moving_spheres
    plus = make_planner("apfsa-plus", scene).plan(seed=0)
    assert plus.success and plus.extra["smoothed"]
    assert_verified(scene, plus)
    assert plus.length_m < plus.extra["flown_length_m"] - 1.0
    assert plus.length_m < 1.01 * scene.straight_line_length


def test_mover_clock_tells_a_crossing_sphere_by_the_time_the_uav_gets_there() -> None:
    a, b = np.array([2.0, 20.0, 5.0]), np.array([98.0, 20.0, 5.0])
    verdicts = set()
    for phase in np.linspace(0.0, 2.0 * math.pi, 9):
        scene = crossing_scene(float(phase))
        clock = MoverClock(scene, ApfsaPlusParams(), ApfsaPlusPlanner(scene).make_field(), 0.05)
        t_b = clock.duration(a, b, 0.0)
        assert 96.0 / scene.speed.max <= t_b <= 96.0 / scene.speed.min
        flown = check_path(scene, np.array([a, b]), np.array([0.0, t_b]), margin=0.05)
        assert clock.free(a, b) == flown.ok
        verdicts.add(flown.ok)
        clock.advance(a, b)
        assert clock.t == pytest.approx(t_b)
    assert verdicts == {True, False}  # the phase decides, not the geometry alone


def test_timed_shortcut_keeps_only_segments_free_of_the_mover_in_time() -> None:
    """A track that hops over the sphere's plane: the static shortcut is the straight
    line whatever the phase; the timed one keeps it only when the sphere is elsewhere
    at the time, and every segment it adds is free of the sphere when it is flown."""
    differed = False
    for phase in np.linspace(0.0, 2.0 * math.pi, 9):
        scene = crossing_scene(float(phase))
        track = np.linspace(scene.start_array, scene.goal_array, 97)
        track[40:57, 2] += np.concatenate([np.linspace(0, 8, 9), np.linspace(8, 0, 9)[1:]])
        clock = MoverClock(scene, ApfsaPlusParams(), ApfsaPlusPlanner(scene).make_field(), 0.05)
        index = clearance_index(scene)
        assert len(shortcut(track, index, 0.05, 32)) == 2
        timed = np.array(shortcut(track, index, 0.05, 32, clock))
        times = clock.retime(timed)
        rows = [int(np.flatnonzero((track == p).all(axis=1))[0]) for p in timed]
        for k in range(len(timed) - 1):
            if rows[k + 1] - rows[k] > 1:  # a new segment, not a step of the track
                gap = path_mover_clearances(scene, timed[k : k + 2], times[k : k + 2])
                assert gap[0] > 0.05
        differed |= len(timed) > 2
        assert path_length(timed) <= path_length(track)
    assert differed  # some phase puts the sphere on the straight line in time
