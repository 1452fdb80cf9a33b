"""Trap scene families: seeded, solvable, full-height walls, valid endpoints, exported."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from apfsa_mj.cli import main
from apfsa_mj.geometry import (
    check_path,
    clearance_index,
    flight_box,
    segment_is_free,
    segment_sphere_distance,
    static_clearance,
)
from apfsa_mj.geometry.grid import GridLayout, clearance_grid
from apfsa_mj.planners.escape_plus import grid_route
from apfsa_mj.scenarios import FAMILIES, get_scene
from apfsa_mj.scenarios.traps import CupConfig, DenseConfig, GauntletConfig, WallConfig
from apfsa_mj.scene import Scene, load_scene

TRAPS = ("wall", "wall-gap", "cup", "gauntlet", "dense")
SEEDS = range(20)


def full_height(scene: Scene) -> list[tuple[float, float, float]]:
    """``(x, y, r)`` of the trees as tall as the box."""
    top = scene.bounds[1][2]
    return [(c.center[0], c.center[1], c.radius) for c in scene.cylinders if c.height >= top]


def surface_gaps(trees: list[tuple[float, float, float]], axis: np.ndarray) -> np.ndarray:
    """Gaps [m] between the surfaces of neighbouring trees of a wall, in order along it."""
    xy = np.array([(x, y) for x, y, _ in trees])
    r = np.array([rr for _, _, rr in trees])
    order = np.argsort(xy @ axis)
    xy, r = xy[order], r[order]
    return np.linalg.norm(np.diff(xy, axis=0), axis=1) - r[:-1] - r[1:]


def test_trap_families_are_registered() -> None:
    for prefix in TRAPS:
        assert prefix in FAMILIES
        assert FAMILIES[prefix].module == "apfsa_mj.scenarios.traps"


@pytest.mark.parametrize("family", TRAPS)
def test_same_seed_same_scene_other_seed_other_scene(family: str) -> None:
    a = get_scene(f"{family}:3")
    b = get_scene(f"{family}:3")
    c = get_scene(f"{family}:4")
    assert a.to_dict() == b.to_dict()
    assert a.name == f"{family}:3"
    assert a.to_dict()["cylinders"] != c.to_dict()["cylinders"] or a.start != c.start


@pytest.mark.parametrize("family", TRAPS)
def test_endpoints_are_free_and_the_straight_line_is_blocked(family: str) -> None:
    for seed in SEEDS:
        scene = get_scene(f"{family}:{seed}")  # validated: endpoints inside, not in obstacles
        ends = np.stack([scene.start_array, scene.goal_array])
        assert np.all(static_clearance(scene, ends) > 0.0)
        assert np.all(ends >= scene.lower) and np.all(ends <= scene.upper)
        # A trap: the straight line does not get through.
        assert not segment_is_free(scene, scene.start_array, scene.goal_array), (family, seed)


@pytest.mark.parametrize("family", TRAPS)
def test_every_trap_scene_is_solvable(family: str) -> None:
    """An A* route on a 1 m grid (exact edges), verified segment by segment."""
    for seed in SEEDS:
        scene = get_scene(f"{family}:{seed}")
        layout = GridLayout.nodes(*flight_box(scene), 1.0, scene.start[2])
        grid = clearance_grid(scene, layout, 3.0)
        found = grid_route(scene, clearance_index(scene), grid, scene.start_array,
                           scene.goal_array, 0.1, 2.0, 0.0, 200_000)
        assert found.points is not None, (family, seed, found.reason)
        np.testing.assert_array_equal(found.points[0], scene.start_array)
        np.testing.assert_array_equal(found.points[-1], scene.goal_array)
        check = check_path(scene, found.points)
        assert check.ok and check.min_clearance >= 0.1 - 1e-9, (family, seed, check)


@pytest.mark.parametrize("family", ["wall", "wall-gap", "gauntlet", "dense"])
def test_full_height_trees_reach_the_ceiling(family: str) -> None:
    for seed in range(5):
        scene = get_scene(f"{family}:{seed}")
        tall = full_height(scene)
        assert len(tall) >= 20
        top = scene.bounds[1][2]
        for x, y, r in tall[:: max(1, len(tall) // 10)]:
            # Nowhere above a full-height trunk is free, up to the ceiling.
            column = np.array([[x, y, z] for z in np.linspace(0.0, top, 9)])
            assert np.all(static_clearance(scene, column) < 0.0)
            assert r > 0.0
        if family == "dense":
            assert len(tall) == len(scene.cylinders) == DenseConfig().trees


def test_walls_overlap_except_at_gaps_wider_than_the_uav() -> None:
    cfg = WallConfig()
    need = 2.0 * (cfg.route.uav_radius + cfg.margin)
    for seed in SEEDS:
        # An open wall: every neighbour pair intersects, no gap.
        wall = full_height(get_scene(f"wall:{seed}"))
        xy = np.array([(x, y) for x, y, _ in wall])
        axis = np.linalg.svd(xy - xy.mean(axis=0))[2][0]
        gaps = surface_gaps(wall, axis)
        assert np.all(gaps < 0.0), seed
        length = float(np.ptp(xy @ axis))
        assert cfg.length[0] - 5.0 <= length <= cfg.length[1] + 5.0
        # A wall across the box: 1-3 gaps, each wide enough.
        wall = full_height(get_scene(f"wall-gap:{seed}"))
        xy = np.array([(x, y) for x, y, _ in wall])
        axis = np.linalg.svd(xy - xy.mean(axis=0))[2][0]
        gaps = surface_gaps(wall, axis)
        open_ = gaps[gaps > 0.0]
        assert 1 <= len(open_) <= 3, seed
        assert np.all(open_ >= need), (seed, open_)


def test_gauntlet_walls_have_one_staggered_gap_each() -> None:
    cfg = GauntletConfig()
    need = 2.0 * (cfg.uav_radius + cfg.margin)
    for seed in SEEDS:
        scene = get_scene(f"gauntlet:{seed}")
        xs = sorted({c.center[0] for c in scene.cylinders})
        assert cfg.walls[0] <= len(xs) <= cfg.walls[1]
        sides = []
        for x in xs:
            wall = [(c.center[0], c.center[1], c.radius) for c in scene.cylinders
                    if c.center[0] == x]
            ys = sorted(wall, key=lambda t: t[1])
            assert ys[0][1] - ys[0][2] <= 0.0 and ys[-1][1] + ys[-1][2] >= scene.bounds[1][1]
            gaps = surface_gaps(wall, np.array([0.0, 1.0]))
            open_idx = np.flatnonzero(gaps > 0.0)
            assert len(open_idx) == 1 and gaps[open_idx[0]] >= need, (seed, x)
            gap_y = ys[open_idx[0]][1] + ys[open_idx[0]][2] + 0.5 * gaps[open_idx[0]]
            sides.append(math.copysign(1.0, gap_y - 0.5 * scene.bounds[1][1]))
        assert all(a != b for a, b in itertools.pairwise(sides)), (seed, sides)


def test_cup_blocks_the_line_deep_inside_its_opening() -> None:
    cfg = CupConfig()
    for seed in SEEDS:
        scene = get_scene(f"cup:{seed}")
        a, b = scene.start_array, scene.goal_array
        d = (b - a) / np.linalg.norm(b - a)
        hit = segment_sphere_distance(a, b, scene.sphere_centers, scene.sphere_radii)
        assert hit.min() < scene.uav_radius, seed  # the spheres close the straight line
        # The first blocked point along the line lies well inside the cup: past its rim.
        rim = float(((scene.sphere_centers - a) @ d).min())
        s = np.linspace(0.0, float(np.linalg.norm(b - a)), 2001)
        pts = a + s[:, None] * d
        gap = np.linalg.norm(pts[:, None, :] - scene.sphere_centers[None], axis=2)
        blocked = np.flatnonzero((gap - scene.sphere_radii).min(axis=1) < scene.uav_radius)
        assert s[blocked[0]] > rim + cfg.cup_radius[0] / 2.0, seed
        # Neighbouring spheres overlap: each one's nearest neighbour is within 2 r_s.
        c = scene.sphere_centers
        dist = np.linalg.norm(c[:, None] - c[None], axis=2) + np.eye(len(c)) * 1e9
        assert np.all(dist.min(axis=1) < 2.0 * scene.sphere_radii)


def test_trap_scenes_export_through_the_cli(tmp_path: Path) -> None:
    for name in ("wall:0", "wall-gap:1", "cup:2", "gauntlet:3", "dense:4"):
        out = tmp_path / f"{name.replace(':', '-')}.json"
        assert main(["scene", "export", name, "--out", str(out)]) == 0
        assert load_scene(out) == get_scene(name)
