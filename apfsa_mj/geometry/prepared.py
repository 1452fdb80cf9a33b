"""What every query of a scene shares, built before anyone's clock starts.

A scene's spatial grids (:func:`~apfsa_mj.geometry.spatial.tree_grid`,
:func:`~apfsa_mj.geometry.spatial.sphere_grid`), its
:class:`~apfsa_mj.geometry.index.ClearanceIndex` and its terrain's
:class:`~apfsa_mj.geometry.terrain.TerrainIndex` are built on first use and kept with the
scene; the compiled kernels (:mod:`~apfsa_mj.geometry.compiled`,
:mod:`~apfsa_mj.geometry.terrain_kernels`) are loaded from numba's cache on their first
call in a process. Whoever asks first pays for them: in a benchmark, the first planner
to run on a scene in a worker process (on ``mountain:12``: 0.175 s for APF-SA+'s first
plan against 0.121 s for the same plan again). :func:`prepare` builds and loads all of
them, so that timings compare the planners and not their order.
"""

from __future__ import annotations

import numpy as np

from apfsa_mj.geometry.clearance import segment_static_clearance, static_clearance_within
from apfsa_mj.geometry.index import clearance_index
from apfsa_mj.geometry.raycast import free_distance
from apfsa_mj.geometry.spatial import sphere_grid, tree_grid
from apfsa_mj.geometry.terrain import terrain_index
from apfsa_mj.scene import Scene

__all__ = ["prepare"]


def prepare(scene: Scene) -> Scene:
    """Build ``scene``'s shared indexes and load the kernels its queries use; return it.

    One query of each kind from the start (a clearance, a ray towards the goal, a short
    segment, the index's segment test) makes sure the compiled kernels are loaded too.
    The results of every later query are the same as without it.
    """
    tree_grid(scene)
    sphere_grid(scene)
    index = clearance_index(scene)
    terrain_index(scene)
    start, goal = scene.start_array, scene.goal_array
    towards = goal - start
    static_clearance_within(scene, start, 1.0)
    free_distance(scene, start, towards, 1.0)
    step = start + 0.1 * towards / max(float(np.linalg.norm(towards)), 1e-9)
    segment_static_clearance(scene, start, step)
    ax, ay, az = start.tolist()
    bx, by, bz = step.tolist()
    index.segment_is_free_xyz(ax, ay, az, bx, by, bz, 0.0)
    index.load_compiled()  # the many-tree test, which the short segment did not need
    return scene
