"""The forest generator: the same forests as the all-pairs sampler, sizes, densities, limits."""

from __future__ import annotations

import numpy as np
import pytest

from apfsa_mj.exceptions import ConfigError
from apfsa_mj.scenarios import get_scene
from apfsa_mj.scenarios.forest import AREA_CONFIG, REGION_CONFIG, ForestConfig, make_forest
from apfsa_mj.scene import Cylinder, Sphere


def all_pairs_forest(seed: int, cfg: ForestConfig) -> tuple[list[Cylinder], list[Sphere]]:
    """The rejection sampler one draw and one all-pairs gap test at a time (the reference)."""
    rng = np.random.default_rng(seed)
    lx, ly, _ = cfg.size

    def far(xy: np.ndarray, reach: float) -> bool:
        return all(
            np.hypot(xy[0] - p[0], xy[1] - p[1]) >= reach + cfg.endpoint_clearance
            for p in (cfg.start, cfg.goal)
        )

    trees: list[Cylinder] = []
    attempts = 0
    while len(trees) < cfg.tree_count and attempts < cfg.attempts_per_tree * cfg.tree_count:
        attempts += 1
        r = float(rng.uniform(*cfg.tree_radius))
        xy = rng.uniform([r, r], [lx - r, ly - r])
        h = float(rng.uniform(*cfg.tree_height))
        if not far(xy, r) or any(
            np.hypot(xy[0] - t.center[0], xy[1] - t.center[1]) < r + t.radius + cfg.tree_gap
            for t in trees
        ):
            continue
        trees.append(Cylinder((round(float(xy[0]), 3), round(float(xy[1]), 3)), round(r, 3),
                              round(h, 3)))
    spheres: list[Sphere] = []
    attempts = 0
    while len(spheres) < cfg.no_fly and attempts < max(1000, cfg.attempts_per_tree * cfg.no_fly):
        attempts += 1
        r = float(rng.uniform(*cfg.no_fly_radius))
        c = np.array([rng.uniform(r, lx - r), rng.uniform(r, ly - r),
                      rng.uniform(*cfg.no_fly_altitude)])
        if not far(c[:2], r) or any(
            np.linalg.norm(c - np.asarray(s.center)) < r + s.radius for s in spheres
        ):
            continue
        x, y, z = (round(float(v), 3) for v in c)
        spheres.append(Sphere((x, y, z), round(r, 3)))
    return trees, spheres


@pytest.mark.parametrize(
    ("seed", "cfg"),
    [
        (0, ForestConfig()),
        (7, ForestConfig(start=(40.0, 60.0, 4.0), goal=(160.0, 130.0, 6.0), no_fly=2)),
        (3, ForestConfig(trees=600, tree_gap=0.5, no_fly=12, no_fly_radius=(1.0, 9.0))),
        (5, ForestConfig(size=(300.0, 150.0, 20.0), goal=(290.0, 140.0, 6.0), density_per_ha=40)),
    ],
)
def test_the_cell_hash_draws_the_forest_the_all_pairs_sampler_draws(
    seed: int, cfg: ForestConfig
) -> None:
    trees, spheres = all_pairs_forest(seed, cfg)
    scene = make_forest(seed, cfg)
    assert scene.cylinders == tuple(trees)
    assert scene.spheres == tuple(spheres)


def test_a_density_sets_the_number_of_trees() -> None:
    cfg = ForestConfig(size=(500.0, 400.0, 20.0), goal=(490.0, 390.0, 6.0), density_per_ha=12.5)
    assert cfg.tree_count == 250
    assert len(make_forest(1, cfg).cylinders) == 250


def test_more_trees_than_can_fit_are_refused_before_any_drawing() -> None:
    cfg = ForestConfig(trees=10_000)
    assert cfg.max_trees < 10_000
    with pytest.raises(ConfigError, match=r"10000 trees do not fit .* \(at most \d+\)"):
        make_forest(0, cfg)


def test_a_forest_whose_draws_run_out_says_how_many_trees_it_placed() -> None:
    cfg = ForestConfig(trees=3000, attempts_per_tree=2)
    assert cfg.tree_count <= cfg.max_trees
    with pytest.raises(ConfigError, match=r"placed only \d+ of 3000 trees"):
        make_forest(0, cfg)


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"size": (0.0, 10.0, 20.0)}, "size"),
        ({"trees": -1}, "trees"),
        ({"density_per_ha": -2.0}, "density_per_ha"),
        ({"tree_radius": (1.0, 0.5)}, "tree_radius"),
        ({"tree_gap": float("nan")}, "tree_gap"),
        ({"attempts_per_tree": 0}, "attempts_per_tree"),
    ],
)
def test_bad_generator_settings_are_one_config_error(changes: dict, field: str) -> None:
    with pytest.raises(ConfigError, match=field):
        ForestConfig(**changes)


@pytest.mark.parametrize(("name", "cfg"), [("area:2", AREA_CONFIG), ("region:1", REGION_CONFIG)])
def test_the_rescue_areas_have_their_size_trees_and_route(name: str, cfg: ForestConfig) -> None:
    scene = get_scene(name)
    assert len(scene.cylinders) == cfg.trees and len(scene.spheres) == cfg.no_fly
    np.testing.assert_array_equal(scene.size, cfg.size)
    assert scene.straight_line_length > 0.99 * np.hypot(*cfg.size[:2]) - 30.0
