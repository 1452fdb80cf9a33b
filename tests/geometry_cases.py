"""Shared cases of the geometry tests: plain-Python references, random scenes, hand cases.

The references build the closest point on each obstacle directly, independent of
:mod:`apfsa_mj.geometry`'s signed-distance formula.
"""

from __future__ import annotations

import math

import numpy as np

from apfsa_mj.scene import Cylinder, Scene, Sphere

ROOT2 = math.sqrt(2.0)


def ref_cylinder_sd(p: tuple[float, float, float], c: Cylinder) -> float:
    """Signed distance to a tree from its closest surface point (plain Python)."""
    x, y, z = p[0] - c.center[0], p[1] - c.center[1], p[2]
    radial = math.hypot(x, y)
    inside = radial <= c.radius and 0.0 <= z <= c.height
    if inside:
        return -min(c.radius - radial, z, c.height - z)
    scale = min(1.0, c.radius / radial) if radial > 0.0 else 0.0
    qx, qy, qz = x * scale, y * scale, min(max(z, 0.0), c.height)
    return math.dist((x, y, z), (qx, qy, qz))


def ref_sphere_sd(p: tuple[float, float, float], s: Sphere) -> float:
    """Signed distance to a sphere (plain Python)."""
    return math.dist(p, s.center) - s.radius


def ref_point_clearance(scene: Scene, p: tuple[float, float, float]) -> float:
    """Static clearance of ``p``: nearest trees or no-fly sphere, minus ``uav_radius``."""
    d = [ref_cylinder_sd(p, c) for c in scene.cylinders]
    d += [ref_sphere_sd(p, s) for s in scene.spheres]
    return min(d, default=math.inf) - scene.uav_radius


def ref_segment_clearance(scene: Scene, a: np.ndarray, b: np.ndarray, n: int) -> float:
    """Minimum over ``n`` evenly spaced samples (an upper bound of the true minimum)."""
    best = math.inf
    for k in range(n):
        t = k / (n - 1)
        p = (
            float(a[0] + t * (b[0] - a[0])),
            float(a[1] + t * (b[1] - a[1])),
            float(a[2] + t * (b[2] - a[2])),
        )
        best = min(best, ref_point_clearance(scene, p))
    return best


def random_scene(rng: np.random.Generator, trees: int = 12, spheres: int = 3) -> Scene:
    """A 40 x 40 x 10 m box with random trees and no-fly spheres (not validated)."""
    cyl = tuple(
        Cylinder(
            center=(float(rng.uniform(2, 38)), float(rng.uniform(2, 38))),
            radius=float(rng.uniform(0.3, 2.0)),
            height=float(rng.uniform(2.0, 9.0)),
        )
        for _ in range(trees)
    )
    sph = tuple(
        Sphere(
            center=(float(rng.uniform(5, 35)), float(rng.uniform(5, 35)), float(rng.uniform(2, 8))),
            radius=float(rng.uniform(0.5, 3.0)),
        )
        for _ in range(spheres)
    )
    return Scene(
        bounds=((0.0, 0.0, 0.0), (40.0, 40.0, 10.0)),
        uav_radius=0.3,
        start=(0.5, 0.5, 0.5),
        goal=(39.5, 39.5, 9.5),
        cylinders=cyl,
        spheres=sph,
    )


def near_obstacle_segments(
    rng: np.random.Generator, scene: Scene, n: int
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Segments aimed close to obstacles (sides, tops, rims) plus uniformly random ones."""
    out = []
    for k in range(n):
        if k % 3 == 0:
            a = rng.uniform([-2, -2, -1], [42, 42, 11])
            b = rng.uniform([-2, -2, -1], [42, 42, 11])
        else:
            c = scene.cylinders[int(rng.integers(len(scene.cylinders)))]
            target = np.array(
                [
                    c.center[0] + rng.normal(0, c.radius + 0.6),
                    c.center[1] + rng.normal(0, c.radius + 0.6),
                    c.height + rng.normal(0, 1.0) if k % 3 == 1 else rng.uniform(0, c.height),
                ]
            )
            u = rng.normal(size=3)
            u /= np.linalg.norm(u)
            half = rng.uniform(0.01, 8.0)
            s = rng.uniform(-1.0, 1.0)
            a = target + (s - 1.0) * half * u
            b = target + (s + 1.0) * half * u
        out.append((a, b))
    return out


def one_tree_scene() -> Scene:
    """One tree of radius 1 and height 10 at the origin and one sphere; ``uav_radius`` 0.5."""
    return Scene(
        bounds=((-20.0, -20.0, 0.0), (20.0, 20.0, 20.0)),
        uav_radius=0.5,
        start=(-15.0, -15.0, 1.0),
        goal=(15.0, 15.0, 1.0),
        cylinders=(Cylinder(center=(0.0, 0.0), radius=1.0, height=10.0),),
        spheres=(Sphere(center=(0.0, 10.0, 5.0), radius=2.0),),
    )


# Segments of one_tree_scene and their clearance (distance to the surface minus 0.5).
HAND_SEGMENTS = {
    # passes the side at horizontal distance 3 from the axis: 3 - 1 - 0.5
    "side": (((3.0, -5.0, 5.0), (3.0, 5.0, 5.0)), 1.5),
    # passes over the top, 2 m above it: 12 - 10 - 0.5
    "top": (((-5.0, 0.0, 12.0), (5.0, 0.0, 12.0)), 1.5),
    # descends along x + z = 11 + 2 sqrt(2) past the rim (1, 10): its distance to the
    # rim is 2; the closest point (1 + sqrt 2, 10 + sqrt 2) lies in the rim's corner region
    "corner": (
        (
            (1.0 + ROOT2 - 3.0, 0.0, 10.0 + ROOT2 + 3.0),
            (1.0 + ROOT2 + 3.0, 0.0, 10.0 + ROOT2 - 3.0),
        ),
        1.5,
    ),
    # passes the sphere (centre (0, 10, 5), radius 2) at distance 3 from the centre
    "sphere": (((-5.0, 13.0, 5.0), (5.0, 13.0, 5.0)), 0.5),
}

# Points of one_tree_scene and their clearance.
HAND_POINTS = [
    ((3.0, 0.0, 5.0), 1.5),  # side
    ((0.0, 0.0, 12.0), 1.5),  # top
    ((1.0 + ROOT2, 0.0, 10.0 + ROOT2), 1.5),  # corner (rim)
    ((0.0, 0.0, 5.0), -1.5),  # on the axis, inside: -(1 + 0.5)
    ((0.0, 13.0, 5.0), 0.5),  # sphere
]
