"""The three test scenarios of the paper's Section IV, in its 200 m x 200 m x 20 m space.

The paper shows them only as figures, so the arrangements here are built to produce the
situations it describes:

* ``paper-local-minimum``: obstacles on the straight start-goal line, symmetric about
  it, where attraction and repulsion cancel in front of them (classic APF oscillates
  there; APF-SA leaves by simulated annealing).
* ``paper-unreachable-target``: the goal lies within the repulsion range (``rho0``) of
  a no-fly zone and two trees, so that with the classic fields the repulsion near the
  goal outweighs the vanishing attraction (the "goal non-reachable with obstacles
  nearby" problem); a few trees line the route.
* ``paper-complex``: a forest with no-fly zones and moving spheres that cross the route.
"""

from __future__ import annotations

import math

import numpy as np

from apfsa_mj.scenarios.forest import ForestConfig, make_forest
from apfsa_mj.scene import Cylinder, MovingSphere, Scene, SinusoidMotion, Sphere

_BOUNDS = ((0.0, 0.0, 0.0), (200.0, 200.0, 20.0))
_UAV_RADIUS = 0.3


def local_minimum_scene() -> Scene:
    """``paper-local-minimum``: a wall of a no-fly sphere and two trees across the route.

    Start ``(10, 100, 10)`` and goal ``(190, 100, 10)`` lie on the line ``y = 100,
    z = 10``; a no-fly sphere of radius 4 m is centred on it at ``x = 100`` and two
    full-height trees of radius 1.5 m stand at ``y = 100 +- 6``, leaving 0.5 m gaps at the
    sphere's equator, narrower than the UAV. The arrangement is symmetric about the
    line, so on it every lateral force cancels exactly: a classic APF flies straight at
    the sphere and oscillates where attraction and repulsion balance.
    """
    return Scene(
        name="paper-local-minimum",
        bounds=_BOUNDS,
        uav_radius=_UAV_RADIUS,
        start=(10.0, 100.0, 10.0),
        goal=(190.0, 100.0, 10.0),
        cylinders=(
            Cylinder(center=(100.0, 94.0), radius=1.5, height=20.0),
            Cylinder(center=(100.0, 106.0), radius=1.5, height=20.0),
        ),
        spheres=(Sphere(center=(100.0, 100.0, 10.0), radius=4.0),),
    )


def unreachable_target_scene() -> Scene:
    """``paper-unreachable-target``: the goal 1.2 m from a no-fly zone, between two trees.

    Start ``(20, 100, 8)``, goal ``(180, 100, 8)``. A no-fly sphere of radius 5 m is
    centred 6.5 m beyond the goal (goal clearance 1.2 m) and two trees of radius 1 m
    stand 3.5 m to either side of it (clearance 2.2 m), all within a 5 m influence
    distance; six trees stand off the route on the way.
    """
    route_trees = tuple(
        Cylinder(center=(x, 100.0 + side * offset), radius=1.0, height=15.0)
        for x, side, offset in (
            (50.0, 1.0, 4.0),
            (70.0, -1.0, 5.0),
            (95.0, 1.0, 3.5),
            (120.0, -1.0, 4.0),
            (140.0, 1.0, 6.0),
            (160.0, -1.0, 4.5),
        )
    )
    goal_trees = (
        Cylinder(center=(180.0, 96.5), radius=1.0, height=18.0),
        Cylinder(center=(180.0, 103.5), radius=1.0, height=18.0),
    )
    return Scene(
        name="paper-unreachable-target",
        bounds=_BOUNDS,
        uav_radius=_UAV_RADIUS,
        start=(20.0, 100.0, 8.0),
        goal=(180.0, 100.0, 8.0),
        cylinders=route_trees + goal_trees,
        spheres=(Sphere(center=(186.5, 100.0, 8.0), radius=5.0),),
    )


def _movers() -> tuple[MovingSphere, ...]:
    """Four spheres oscillating across the diagonal route of ``paper-complex``."""
    across = (1.0, -1.0, 0.0)  # perpendicular to the diagonal, horizontal
    return (
        MovingSphere(
            center=(55.0, 55.0, 5.0), radius=2.0,
            motion=SinusoidMotion(direction=across, amplitude=12.0, omega=0.25, phase=0.0),
        ),
        MovingSphere(
            center=(95.0, 95.0, 5.0), radius=2.5,
            motion=SinusoidMotion(direction=across, amplitude=10.0, omega=0.3, phase=1.5),
        ),
        MovingSphere(
            center=(130.0, 130.0, 6.0), radius=2.0,
            motion=SinusoidMotion(direction=(0.0, 0.0, 1.0), amplitude=3.0, omega=0.4,
                                  phase=0.5),
        ),
        MovingSphere(
            center=(160.0, 160.0, 6.0), radius=2.0,
            motion=SinusoidMotion(direction=across, amplitude=8.0, omega=0.35, phase=3.0),
        ),
    )


def _clear_of_movers(tree: Cylinder, movers: tuple[MovingSphere, ...], gap: float) -> bool:
    """Whether ``tree`` keeps ``gap`` metres horizontally from every mover's sweep."""
    c = np.asarray(tree.center)
    for m in movers:
        a, b = (end[:2] for end in m.swept_segment())
        ab = b - a
        denom = float(ab @ ab)
        s = 0.0 if denom == 0.0 else min(max(float((c - a) @ ab) / denom, 0.0), 1.0)
        if math.dist(c, a + s * ab) < tree.radius + m.radius + gap:
            return False
    return True


def complex_scene() -> Scene:
    """``paper-complex``: 150 trees, 6 no-fly zones and 4 moving spheres, 255 m route.

    A seeded forest (start ``(10, 10, 4)``, goal ``(190, 190, 6)``) from which the trees
    in the way of the moving spheres' sweeps are removed; the spheres oscillate across
    the diagonal (three horizontally, one vertically) at up to 3.5 m/s.
    """
    base = make_forest(
        2024, ForestConfig(trees=150, no_fly=6), name="paper-complex"
    )
    movers = _movers()
    trees = tuple(t for t in base.cylinders if _clear_of_movers(t, movers, 1.0))
    return Scene(
        name="paper-complex",
        bounds=base.bounds,
        uav_radius=base.uav_radius,
        start=base.start,
        goal=base.goal,
        cylinders=trees,
        spheres=base.spheres,
        moving_spheres=movers,
    )
