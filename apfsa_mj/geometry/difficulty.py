"""How hard a scene is: what a reader needs beside a result to see what was hard.

* :func:`straight_line_obstruction`: the fraction of the start-goal segment inside the
  static obstacles inflated by ``uav_radius`` (0: the straight line is free; 1: all of
  it is blocked).
* :func:`obstacle_density`: the fraction of the flight box
  (:func:`~apfsa_mj.geometry.clearance.flight_box`) inside the inflated static
  obstacles, from the cell centres of the paper's grid (eq. 2,
  :mod:`apfsa_mj.geometry.grid`).
* :func:`narrowest_passage`: along a path, the smallest horizontal free width across it:
  at points no more than ``step`` apart, the free distance to the left plus the free
  distance to the right (:func:`~apfsa_mj.geometry.raycast.free_distances`, obstacles
  inflated by ``uav_radius``, the box's walls included), capped at ``cap`` per side. On
  the best path found, it is the tightest gap the best route squeezes through.

:func:`scene_difficulty` gathers the two that need no path. Moving spheres are left out
of all three (their difficulty is in the timing of a path, not its geometry).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from apfsa_mj.config import require
from apfsa_mj.geometry.clearance import flight_box, static_clearance_within
from apfsa_mj.geometry.grid import GridLayout, clearance_grid
from apfsa_mj.geometry.raycast import free_distances
from apfsa_mj.scene import Scene

__all__ = [
    "SceneDifficulty",
    "narrowest_passage",
    "obstacle_density",
    "scene_difficulty",
    "straight_line_obstruction",
]


@dataclass(frozen=True)
class SceneDifficulty:
    """The difficulty figures of a scene that need no path.

    Attributes:
        straight_obstruction: Fraction of the start-goal segment inside the inflated
            static obstacles [-], in ``[0, 1]``.
        obstacle_density: Fraction of the flight box inside them [-], in ``[0, 1]``.
        moving_spheres: Number of moving spheres.

    """

    straight_obstruction: float
    obstacle_density: float
    moving_spheres: int

    def describe(self) -> str:
        """One line: ``straight line 34% blocked, obstacle density 1.2%, 2 movers``."""
        return (
            f"straight line {100.0 * self.straight_obstruction:.0f}% blocked, "
            f"obstacle density {100.0 * self.obstacle_density:.1f}%"
        )


def straight_line_obstruction(scene: Scene, step: float = 0.05) -> float:
    """Fraction of the start-goal segment inside the inflated static obstacles [-].

    Sampled at points no more than ``step`` metres apart (both ends included).
    """
    require(step > 0.0, f"step {step} must be > 0")
    a, b = scene.start_array, scene.goal_array
    length = float(np.linalg.norm(b - a))
    if length == 0.0 or not (scene.cylinders or scene.spheres):
        return 0.0
    n = max(2, math.ceil(length / step) + 1)
    points = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
    # Only the sign matters: the clearance from the obstacles near each point (exact
    # below the horizon), so a 2.8 km line through 10,000 trees costs grid queries, not
    # an all-pairs table.
    inside = [static_clearance_within(scene, p, 1.0) < 0.0 for p in points]
    return float(np.mean(inside))


def obstacle_density(scene: Scene, cell: float = 1.0, max_cells: int = 2_000_000) -> float:
    """Fraction of the flight box inside the inflated static obstacles [-].

    The share of the grid's cell centres (cell edge ``cell`` [m]) whose clearance is
    below 0. A box that would need more than ``max_cells`` cells (a km-scale area) is
    sampled with larger cells, ``(volume / max_cells)^(1/3)``, so the estimate costs the
    same for any area.
    """
    require(cell > 0.0 and max_cells > 0, f"cell {cell} and max_cells {max_cells} must be > 0")
    lower, upper = flight_box(scene)
    volume = float(np.prod(np.maximum(upper - lower, cell)))
    cell = max(cell, (volume / max_cells) ** (1.0 / 3.0))
    layout = GridLayout.cells(lower, upper, cell)
    grid = clearance_grid(scene, layout, cell)
    return float(np.mean(grid.clearance < 0.0))


def narrowest_passage(
    scene: Scene, waypoints: np.ndarray, step: float = 1.0, cap: float = 50.0
) -> float:
    """Smallest horizontal free width across a path [m] (module docstring).

    Args:
        scene: The scene.
        waypoints: The path, shape (N, 3) [m].
        step: Largest spacing of the probe points along the path [m], > 0.
        cap: Largest free distance counted on either side [m], > 0 (a passage is at
            most ``2 cap`` wide).

    Returns:
        The width [m]; ``2 cap`` for a path without horizontal extent.
    """
    require(step > 0.0 and cap > 0.0, f"step {step} and cap {cap} must be > 0")
    w = np.asarray(waypoints, dtype=float).reshape(-1, 3)
    d = np.diff(w, axis=0)
    across = np.stack([-d[:, 1], d[:, 0], np.zeros(len(d))], axis=1)
    keep = np.linalg.norm(across, axis=1) > 0.0
    d, a, across = d[keep], w[:-1][keep], across[keep]
    if len(d) == 0:
        return 2.0 * cap
    pieces = np.maximum(1, np.ceil(np.linalg.norm(d, axis=1) / step).astype(int))
    seg = np.repeat(np.arange(len(d)), pieces)
    first = np.concatenate([[0], np.cumsum(pieces)[:-1]])
    frac = (np.arange(len(seg)) - first[seg] + 0.5) / pieces[seg]  # midpoints of pieces
    points = a[seg] + frac[:, None] * d[seg]
    sideways = across[seg]
    width = free_distances(scene, points, sideways, cap) + free_distances(
        scene, points, -sideways, cap
    )
    return float(width.min())


def scene_difficulty(scene: Scene) -> SceneDifficulty:
    """:func:`straight_line_obstruction` and :func:`obstacle_density` of ``scene``."""
    return SceneDifficulty(
        straight_obstruction=straight_line_obstruction(scene),
        obstacle_density=obstacle_density(scene),
        moving_spheres=len(scene.moving_spheres),
    )
