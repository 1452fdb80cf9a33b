"""The compiled kernels are found in numba's on-disk cache by the next process.

A kernel that closes over other compiled functions gets a new cache key in every
process (numba pickles the closure's dispatchers, and their pickles differ), so each
process compiled the PD, the tree queries and the terrain queries again: about 1.8 s
before the first flight, in every bench worker, Ray worker and vector-env worker. The
planners' compiled plain steps are checked the same way, and the compiled control steps
(they call MuJoCo at addresses passed as arguments, so the cached code holds none).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# Calls each compiled kernel once through the code that uses it, then prints how often
# each kernel was compiled (a cache miss) or loaded from the cache (a hit).
SCRIPT = """
import json
import numpy as np
from apfsa_mj.geometry import clearance_index, free_distance, static_clearance_within
from apfsa_mj.geometry.compiled import kernels
from apfsa_mj.geometry.terrain import TerrainIndex
from apfsa_mj.geometry.terrain_kernels import terrain_kernels
from apfsa_mj.scenarios.forest import ForestConfig, make_forest
from controllers.cascaded_pd import CascadedPD
from controllers.compiled import pd_kernel
from tests.terrain import ridge_scene
from tests.vehicles import x_quad

forest = make_forest(1, ForestConfig(size=(60.0, 60.0, 20.0), goal=(55.0, 55.0, 5.0), trees=30))
free_distance(forest, np.array([5.0, 5.0, 4.0]), np.array([1.0, 1.0, 0.0]), 6.0)
static_clearance_within(forest, np.array([5.0, 5.0, 4.0]), 7.0)
from apfsa_mj.geometry import nearest_tree_distance
nearest_tree_distance(forest, np.array([[5.0, 5.0, 4.0], [50.0, 5.0, 4.0]]))
clearance_index(forest).segment_is_free_xyz(1.0, 1.0, 4.0, 59.0, 59.0, 4.0, 0.0)  # many trees
CascadedPD(x_quad()).update_flat([0.0, 0.0, 1.0, 1.0] + [0.0] * 9, [1.0, 0.0, 1.0],
                                 [0.0, 0.0, 0.0], 0.0)
index = TerrainIndex(ridge_scene().terrain)
index.point_distance_gradient(np.array([10.0, 10.0, 20.0]), 4.0)
index.segment_distance(np.array([10.0, 10.0, 20.0]), np.array([14.0, 12.0, 18.0]))
index.free_distance(np.array([10.0, 10.0, 20.0]), np.array([1.0, 0.0, 0.0]), 0.3, 5.0)
index.height(10.0, 10.0)
index.SCAN_CELLS = 1  # a wide reach: the pyramid's path, which asks the cells' kernel
index.point_distance_gradient(np.array([10.0, 10.0, 20.0]), 4.0)
index.segment_distance(np.array([10.0, 10.0, 20.0]), np.array([14.0, 12.0, 18.0]))
from apfsa_mj.planners import make_planner
from apfsa_mj.planners.plain_steps import plain_step_kernel
make_planner("apfsa", forest).plan(0)  # the plain steps, compiled
from apfsa_mj.sim.lidar import Lidar, cast_kernel, lidar_kernels
from apfsa_mj.sim.simulation import Simulation
from apfsa_mj.sim.world import WorldConfig
# A reading in one compiled call, and the beams' turn and the readings alone:
lidar = Lidar(Simulation.from_scene(forest, WorldConfig(obstacle_pool=False)))
lidar.read()
lidar._cast = None
lidar.read()
from apfsa_mj.flight.config import FlightConfig
from apfsa_mj.flight.loop import Flight
from apfsa_mj.sim.control_segment import control_segment_kernel
from tests.flight import corridor, straight_plan
scene = corridor()  # the compiled control steps
Flight(scene, "astar", straight_plan(scene), FlightConfig(mode="track")).advance(8)
t = terrain_kernels()
dispatchers = {"pd": pd_kernel(), "nearest_tree": kernels()[0], "ray_trees": kernels()[1],
               "trees_segment": kernels()[2], "nearest_trees": kernels()[3],
               "plain_steps": plain_step_kernel()[0],
               "lidar_turn": lidar_kernels()[0], "lidar_ranges": lidar_kernels()[1],
               "lidar_cast": cast_kernel(),
               "terrain_cells": t[0], "terrain_segment": t[1], "terrain_height": t[2],
               "terrain_point": t[3], "terrain_ray": t[4], "terrain_segment_whole": t[5],
               "control_segment": control_segment_kernel()}
print(json.dumps({name: [sum(d.stats.cache_misses.values()), sum(d.stats.cache_hits.values())]
                  for name, d in dispatchers.items()}))
"""


def _counts(cache_dir: Path) -> dict[str, list[int]]:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache_dir), "APFSA_MJ_JIT": "1"}
    done = subprocess.run([sys.executable, "-c", SCRIPT], cwd=ROOT, env=env, text=True,
                          capture_output=True, timeout=300, check=True)
    counts: dict[str, list[int]] = json.loads(done.stdout.strip().splitlines()[-1])
    return counts


def test_a_second_process_loads_every_kernel_from_the_cache(tmp_path: Path) -> None:
    pytest.importorskip("numba")
    first = _counts(tmp_path)
    assert all(misses >= 1 for misses, _ in first.values()), first  # compiled here
    second = _counts(tmp_path)
    assert second == {name: [0, 1] for name in first}, second
