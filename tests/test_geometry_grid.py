"""The grid of eq. 2: cell layouts, exact capped clearances, the occupancy rule, indices."""

from __future__ import annotations

import math

import numpy as np
import pytest

from apfsa_mj.exceptions import ConfigError
from apfsa_mj.geometry.clearance import flight_box, static_clearance
from apfsa_mj.geometry.grid import ClearanceGrid, GridLayout, clearance_grid
from apfsa_mj.geometry.primitives import sphere_distance
from apfsa_mj.scenarios import get_scene
from apfsa_mj.scene import Cylinder, Scene, Sphere, validated


def odd_scene() -> Scene:
    """A 21 x 10 x 5 m box (not a multiple of the cells used below) with a tree and a zone."""
    return validated(
        Scene(
            name="odd",
            bounds=((1.0, -2.0, 0.0), (22.0, 8.0, 5.0)),
            uav_radius=0.3,
            start=(2.0, 0.0, 2.0),
            goal=(20.0, 6.0, 2.0),
            cylinders=(Cylinder(center=(8.0, 3.0), radius=1.2, height=3.5),),
            spheres=(Sphere(center=(15.0, 2.0, 2.5), radius=1.8),),
        )
    )


def all_indices(grid: ClearanceGrid) -> np.ndarray:
    return np.argwhere(np.ones(grid.shape, dtype=bool))


@pytest.mark.parametrize("cell", [1.0, 2.0, 0.5])
def test_cell_counts_follow_eq_2(cell: float) -> None:
    scene = get_scene("forest:0")
    grid = clearance_grid(scene, GridLayout.cells(scene.lower, scene.upper, cell), 1.0)
    lx, ly, lz = scene.size
    assert grid.shape == (round(lx / cell), round(ly / cell), round(lz / cell))
    assert grid.clearance.shape == grid.shape
    assert grid.occupied(0.5).dtype == bool
    np.testing.assert_allclose(grid.origin, scene.lower + 0.5 * cell)  # cells tile the box


def test_cells_are_centred_when_the_box_is_not_a_multiple() -> None:
    scene = odd_scene()
    cells = GridLayout.cells(scene.lower, scene.upper, 2.0)
    assert cells.shape == (10, 5, 2)  # 21/2, 10/2, 5/2 rounded down
    np.testing.assert_allclose(cells.origin, [2.5, -1.0, 1.5])  # half the slack each side
    nodes = GridLayout.nodes(scene.lower, scene.upper, 2.0)
    assert nodes.shape == (11, 6, 3)  # centres on both faces where they fit
    np.testing.assert_allclose(nodes.origin, [1.5, -2.0, 0.5])
    layer = GridLayout.nodes(scene.lower, scene.upper, 2.0, z_slice=9.0)
    assert layer.shape == (11, 6, 1) and layer.origin[2] == 5.0  # clamped into the box


@pytest.mark.parametrize("layout", ["cells", "nodes", "slice"])
def test_clearances_are_exact_below_the_cap(layout: str) -> None:
    scene = odd_scene()
    lower, upper = flight_box(scene)
    cap = 1.0
    where = {
        "cells": GridLayout.cells(lower, upper, 0.5),
        "nodes": GridLayout.nodes(lower, upper, 0.5),
        "slice": GridLayout.nodes(lower, upper, 0.5, z_slice=2.5),
    }[layout]
    grid = clearance_grid(scene, where, cap)
    exact = static_clearance(scene, grid.centers(all_indices(grid))).reshape(grid.shape)
    np.testing.assert_array_equal(grid.clearance, np.minimum(exact, cap))
    assert (exact < cap).any() and (exact > cap).any()


def test_clearance_grid_is_exact_below_its_cap() -> None:
    scene = get_scene("cup:0")
    lower, upper = flight_box(scene)
    grid = clearance_grid(scene, GridLayout.nodes(lower, upper, 2.0), 3.0)
    rng = np.random.default_rng(0)
    idx = np.stack([rng.integers(0, n, 400) for n in grid.shape], axis=1)
    pts = grid.origin + grid.cell * idx
    exact = np.minimum(static_clearance(scene, pts), 3.0)
    np.testing.assert_allclose(grid.clearance[idx[:, 0], idx[:, 1], idx[:, 2]], exact, atol=1e-9)


@pytest.mark.parametrize("margin", [0.0, 0.4])
def test_occupancy_matches_the_documented_rule(margin: float) -> None:
    scene = odd_scene()
    grid = clearance_grid(scene, GridLayout.cells(scene.lower, scene.upper, 0.5), 2.0)
    clearance = static_clearance(scene, grid.centers(all_indices(grid))).reshape(grid.shape)
    threshold = margin + grid.half_diagonal
    assert grid.half_diagonal == pytest.approx(math.sqrt(3.0) / 2.0 * 0.5)
    np.testing.assert_array_equal(grid.occupied(threshold), clearance < threshold)
    assert grid.occupied(threshold).any() and not grid.occupied(threshold).all()


def test_every_point_of_a_free_cell_is_free_when_conservative() -> None:
    scene = odd_scene()
    grid = clearance_grid(scene, GridLayout.cells(scene.lower, scene.upper, 1.0), 3.0)
    occupied = grid.occupied(0.2 + grid.half_diagonal)
    rng = np.random.default_rng(0)
    free = np.argwhere(~occupied)
    # Free cells next to an occupied one are the ones that could be wrong.
    padded = np.pad(occupied, 1)
    near = [f for f in free if padded[f[0] : f[0] + 3, f[1] : f[1] + 3, f[2] : f[2] + 3].any()]
    assert len(near) > 20
    for f in near:
        points = grid.centers(f) + rng.uniform(-0.5, 0.5, (50, 3)) * grid.cell
        assert static_clearance(scene, points).min() >= 0.2
    # Not conservative (centre only): some free cell has a corner in collision.
    loose = np.argwhere(~grid.occupied(0.0))
    corners = grid.centers(
        loose[:, None, :]
        + np.array([[a, b, c] for a in (-0.5, 0.5) for b in (-0.5, 0.5) for c in (-0.5, 0.5)])
    )
    assert static_clearance(scene, corners.reshape(-1, 3)).min() < 0.0


def test_index_world_round_trip() -> None:
    scene = odd_scene()
    grid = clearance_grid(scene, GridLayout.cells(scene.lower, scene.upper, 0.5), 1.0)
    rng = np.random.default_rng(1)
    idx = np.stack([rng.integers(0, n, 200) for n in grid.shape], axis=1)
    centres = grid.centers(idx)
    jitter = centres + rng.uniform(-0.24, 0.24, centres.shape)
    for i, c, j in zip(idx, centres, jitter, strict=True):
        assert grid.index_of(c) == tuple(i)
        assert grid.index_of(j) == tuple(i)
        assert grid.center(*(int(v) for v in i)) == tuple(c)
    # Outside the grid, the nearest cell on its border.
    assert grid.index_of(np.array([-100.0, 100.0, 2.0]))[:2] == (0, grid.shape[1] - 1)


def test_moving_spheres_occupy_their_sweep_on_request() -> None:
    scene = get_scene("paper-complex")
    where = GridLayout.cells(scene.lower, scene.upper, 1.0)
    plain = clearance_grid(scene, where, 1.0).occupied(0.5)
    swept = clearance_grid(scene, where, 1.0, movers=True).occupied(0.5)
    assert swept.sum() > plain.sum()
    assert np.all(swept >= plain)
    mover = scene.moving_spheres[0]
    grid = clearance_grid(scene, where, 1.0, movers=True)
    for t in np.linspace(0.0, 30.0, 13):
        c = mover.center_at(float(t))
        i = grid.index_of(c)
        assert swept[i]
        assert sphere_distance(grid.centers(np.array(i)), c[None], np.array([mover.radius]))[0] < 0


@pytest.mark.parametrize(("cell", "cap"), [(0.0, 1.0), (-1.0, 1.0), (1.0, -0.1)])
def test_bad_grid_arguments(cell: float, cap: float) -> None:
    scene = odd_scene()
    with pytest.raises(ConfigError):
        clearance_grid(scene, GridLayout.cells(scene.lower, scene.upper, cell), cap)
    with pytest.raises(ConfigError):
        clearance_grid(scene, GridLayout.nodes(scene.lower, scene.upper, cell), cap)
