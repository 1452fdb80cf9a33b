"""Exact geometry of a scene (pure numpy): the one validity checker of the project.

Every planner plans against it, the tests verify every path with it, and the MuJoCo
world is built from the same :class:`~apfsa_mj.scene.Scene`, so planning and simulation
agree on where obstacles are.

* :mod:`~apfsa_mj.geometry.primitives`: signed distance to a tree or a sphere, its
  gradient (vectorised and scalar twins) and segment minima;
* :mod:`~apfsa_mj.geometry.clearance`: clearance of points and segments to a scene
  (:class:`Clearances`, :func:`static_clearance`, ...) and :func:`flight_box`;
* :mod:`~apfsa_mj.geometry.paths`: per-segment clearances of a path,
  :func:`check_path` and :func:`first_mover_conflict` (which moving sphere, when);
* :mod:`~apfsa_mj.geometry.index`: :class:`ClearanceIndex`, fast exact boolean tests;
* :mod:`~apfsa_mj.geometry.raycast`: :func:`free_distance` along a ray (and
  :func:`~apfsa_mj.geometry.raycast.free_distances` of many rays);
* :mod:`~apfsa_mj.geometry.difficulty`: how hard a scene is (straight-line obstruction,
  obstacle density, narrowest passage along a path);
* :mod:`~apfsa_mj.geometry.grid`: :class:`ClearanceGrid`, cell-centre clearances on the
  paper's grid (eq. 2);
* :mod:`~apfsa_mj.geometry.terrain`: :class:`~apfsa_mj.geometry.terrain.TerrainIndex`,
  exact distances to a heightfield terrain (one more static obstacle of every query
  here), with its compiled kernels in :mod:`~apfsa_mj.geometry.terrain_kernels`;
* :mod:`~apfsa_mj.geometry.spatial`: :class:`FootprintGrid`, the obstacles near a point
  or a box (every query above asks it first, so none loops over a whole forest);
* :mod:`~apfsa_mj.geometry.prepared`: :func:`~apfsa_mj.geometry.prepared.prepare`, a
  scene's shared indexes and kernels built before timings start.
"""

from apfsa_mj.geometry.clearance import (
    Clearances,
    flight_box,
    inside_bounds,
    nearest_sphere_distance,
    nearest_tree_distance,
    point_clearances,
    segment_mover_clearance,
    segment_static_clearance,
    static_clearance,
    static_clearance_within,
)
from apfsa_mj.geometry.index import (
    ClearanceIndex,
    clearance_index,
    point_is_free,
    segment_is_free,
)
from apfsa_mj.geometry.paths import (
    MoverConflict,
    PathCheck,
    check_path,
    first_mover_conflict,
    path_length,
    path_mover_clearances,
    path_static_clearances,
)
from apfsa_mj.geometry.primitives import (
    cylinder_distance,
    cylinder_distance_gradient,
    cylinder_distance_gradient_scalar,
    cylinder_distance_local,
    cylinder_distance_scalar,
    pairwise_segment_cylinder_distance,
    segment_cylinder_distance,
    segment_sphere_distance,
    segments_sphere_distance,
    sphere_distance,
    sphere_distance_gradient,
    sphere_distance_gradient_scalar,
    sphere_distance_local,
    sphere_distance_scalar,
)
from apfsa_mj.geometry.raycast import free_distance

__all__ = [
    "ClearanceIndex",
    "Clearances",
    "MoverConflict",
    "PathCheck",
    "check_path",
    "clearance_index",
    "cylinder_distance",
    "cylinder_distance_gradient",
    "cylinder_distance_gradient_scalar",
    "cylinder_distance_local",
    "cylinder_distance_scalar",
    "first_mover_conflict",
    "flight_box",
    "free_distance",
    "inside_bounds",
    "nearest_sphere_distance",
    "nearest_tree_distance",
    "pairwise_segment_cylinder_distance",
    "path_length",
    "path_mover_clearances",
    "path_static_clearances",
    "point_clearances",
    "point_is_free",
    "segment_cylinder_distance",
    "segment_is_free",
    "segment_mover_clearance",
    "segment_sphere_distance",
    "segment_static_clearance",
    "segments_sphere_distance",
    "sphere_distance",
    "sphere_distance_gradient",
    "sphere_distance_gradient_scalar",
    "sphere_distance_local",
    "sphere_distance_scalar",
    "static_clearance",
    "static_clearance_within",
]
