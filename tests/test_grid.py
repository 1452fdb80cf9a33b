"""The occupancy grid of eq. 2: cell counts, the conservative rule, index <-> world."""

from __future__ import annotations

import math

import numpy as np
import pytest

from apfsa_mj.exceptions import ConfigError
from apfsa_mj.geometry import sphere_distance, static_clearance
from apfsa_mj.geometry.grid import build_grid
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


@pytest.mark.parametrize("cell", [1.0, 2.0, 0.5])
def test_cell_counts_follow_eq_2(cell: float) -> None:
    scene = get_scene("forest:0")
    grid = build_grid(scene, cell)
    lx, ly, lz = scene.size
    assert grid.shape == (round(lx / cell), round(ly / cell), round(lz / cell))
    assert grid.occupied.dtype == bool
    assert grid.nbytes == grid.cell_count == math.prod(grid.shape)
    assert grid.build_time_s > 0.0


def test_counts_round_up_when_the_box_is_not_a_multiple() -> None:
    grid = build_grid(odd_scene(), 2.0)
    assert grid.shape == (11, 5, 3)  # 21/2, 10/2, 5/2 rounded up
    np.testing.assert_array_equal(grid.origin, [1.0, -2.0, 0.0])


@pytest.mark.parametrize(("conservative", "margin"), [(True, 0.0), (True, 0.4), (False, 0.0)])
def test_occupancy_matches_the_documented_rule(conservative: bool, margin: float) -> None:
    scene = odd_scene()
    cell = 0.5
    grid = build_grid(scene, cell, margin=margin, conservative=conservative)
    idx = np.argwhere(np.ones(grid.shape, dtype=bool))
    clearance = static_clearance(scene, grid.center_of(idx)).reshape(grid.shape)
    threshold = margin + (math.sqrt(3.0) / 2.0 * cell if conservative else 0.0)
    assert grid.threshold == pytest.approx(threshold)
    np.testing.assert_array_equal(grid.occupied, clearance < threshold)
    assert grid.occupied.any() and not grid.occupied.all()


def test_every_point_of_a_free_cell_is_free_when_conservative() -> None:
    scene = odd_scene()
    grid = build_grid(scene, 1.0, margin=0.2)
    rng = np.random.default_rng(0)
    free = np.argwhere(grid.free)
    # Free cells next to an occupied one are the ones that could be wrong.
    padded = np.pad(grid.occupied, 1)
    near = [
        f for f in free
        if padded[f[0]:f[0] + 3, f[1]:f[1] + 3, f[2]:f[2] + 3].any()
    ]
    assert len(near) > 20
    for f in near:
        points = grid.origin + (f + rng.uniform(0.0, 1.0, (50, 3))) * grid.cell
        assert static_clearance(scene, points).min() >= 0.2
    # Not conservative: some free cell has a point in collision.
    loose = build_grid(scene, 1.0, conservative=False)
    corners = grid.origin + (np.argwhere(loose.free)[:, None, :]
                             + np.array([[a, b, c] for a in (0, 1) for b in (0, 1)
                                         for c in (0, 1)])) * loose.cell
    assert static_clearance(scene, corners.reshape(-1, 3)).min() < 0.0


def test_index_world_round_trip() -> None:
    grid = build_grid(odd_scene(), 0.5)
    rng = np.random.default_rng(1)
    idx = np.stack([rng.integers(0, n, 200) for n in grid.shape], axis=1)
    centres = grid.center_of(idx)
    np.testing.assert_array_equal(grid.index_of(centres), idx)
    jitter = centres + rng.uniform(-0.24, 0.24, centres.shape)
    np.testing.assert_array_equal(grid.index_of(jitter), idx)
    np.testing.assert_array_equal(grid.index_of(centres[0]), idx[0])
    assert grid.contains(idx).all()
    assert not grid.contains(np.array([-1, 0, 0])) and not grid.contains(np.array(grid.shape))
    free = grid.is_free(idx)
    np.testing.assert_array_equal(free, ~grid.occupied[idx[:, 0], idx[:, 1], idx[:, 2]])
    assert not grid.is_free(np.array([[-1, 0, 0]]))[0]
    assert grid.is_free(np.array([0, 0, 4])).shape == ()


def test_moving_spheres_occupy_their_sweep_on_request() -> None:
    scene = get_scene("paper-complex")
    plain = build_grid(scene, 1.0)
    swept = build_grid(scene, 1.0, movers=True)
    assert swept.occupied.sum() > plain.occupied.sum()
    assert np.all(swept.occupied >= plain.occupied)
    mover = scene.moving_spheres[0]
    for t in np.linspace(0.0, 30.0, 13):
        c = mover.center_at(float(t))
        i = swept.index_of(c)
        assert swept.occupied[tuple(i)]
        assert sphere_distance(swept.center_of(i), c[None], np.array([mover.radius]))[0] < 0.0


@pytest.mark.parametrize(("cell", "margin"), [(0.0, 0.0), (-1.0, 0.0), (1.0, -0.1)])
def test_bad_grid_arguments(cell: float, margin: float) -> None:
    with pytest.raises(ConfigError):
        build_grid(odd_scene(), cell, margin=margin)
