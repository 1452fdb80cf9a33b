"""The scene's obstacle world as frozen dataclasses: trees, no-fly spheres, movers, limits.

A scene is a box ``bounds`` that the UAV centre must stay inside, a start and a goal,
trees (vertical cylinders standing on the ground, ``z`` in ``[0, h]``), static no-fly
spheres, and moving spheres whose centre follows a motion law
(:mod:`apfsa_mj.scene.motion`), and optionally a heightfield terrain
(:mod:`apfsa_mj.scene.terrain`). Units are metres, seconds and radians; ``z`` points up
and the ground is ``z = 0`` (without terrain; with it, the terrain's surface).
:class:`Scene` also holds numpy views of its obstacles for the vectorised geometry,
computed once. Build a validated scene with :func:`apfsa_mj.scene.scene_from_dict` or
:func:`apfsa_mj.scene.load_scene`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from apfsa_mj.scene.disturbances import Disturbances
from apfsa_mj.scene.motion import MotionLaw, MoverMotions
from apfsa_mj.scene.terrain import Terrain
from apfsa_mj.scene.vector import Vec3

__all__ = [
    "Cylinder",
    "EnergyModel",
    "MovingSphere",
    "Scene",
    "SpeedLimits",
    "Sphere",
    "with_margin",
]


@dataclass(frozen=True)
class Cylinder:
    """A tree: a solid vertical cylinder on the ground.

    Attributes:
        center: Axis position ``(x, y)`` [m].
        radius: Radius [m], > 0.
        height: Height [m], > 0, above the ground at its centre: the tree occupies ``z``
            in ``[base, ground + height]``.
        ground: The ground's height at the centre [m] (0 without terrain).
        base: The lowest ground under the tree's footprint [m] (0 without terrain): its
            trunk reaches down to it, so it never floats on a slope.
    """

    center: tuple[float, float]
    radius: float
    height: float
    ground: float = 0.0
    base: float = 0.0

    @property
    def top(self) -> float:
        """Height of the tree's top [m] (absolute ``z``)."""
        return self.ground + self.height


@dataclass(frozen=True)
class Sphere:
    """A static no-fly zone: a sphere the UAV must not enter.

    Attributes:
        center: Centre ``(x, y, z)`` [m].
        radius: Radius [m], > 0.
    """

    center: Vec3
    radius: float


@dataclass(frozen=True)
class MovingSphere:
    """Another flying object: a sphere whose centre follows ``motion``.

    Attributes:
        center: Rest centre ``c0`` [m].
        radius: Radius [m], > 0.
        motion: Its motion law.
    """

    center: Vec3
    radius: float
    motion: MotionLaw

    def center_at(self, t: float | np.ndarray) -> np.ndarray:
        """Centre at time(s) ``t`` [s]; shape ``(3,)`` or ``(len(t), 3)``."""
        return np.asarray(self.center, dtype=float) + self.motion.offset(t)

    def swept_segment(self) -> tuple[np.ndarray, np.ndarray]:
        """Ends [m] of the segment the centre sweeps (see the motion law's)."""
        return self.motion.swept_segment(self.center)


@dataclass(frozen=True)
class EnergyModel:
    """The paper's energy model, eq. (5): ``sum(ds * dw) <= W_max``.

    Attributes:
        w_per_m: Energy used per metre of path ``dw`` [J/m]. The default, 40 J/m, is a
            1.3 kg quadrotor drawing about 200 W at 5 m/s.
        w_max: Energy capacity ``W_max`` [J]. The default, 200 kJ, is about a 4S
            3.7 Ah battery used down to 20 %.
    """

    w_per_m: float = 40.0
    w_max: float = 200_000.0


@dataclass(frozen=True)
class SpeedLimits:
    """Speed range ``[v_min, v_max]`` of the UAV [m/s] (paper, Section II-A)."""

    min: float = 1.0
    max: float = 5.0


@dataclass(frozen=True)
class Scene:
    """A validated scene. Build one with :func:`scene_from_dict` or :func:`load_scene`.

    Attributes:
        bounds: ``((x0, y0, z0), (x1, y1, z1))`` [m], the box the UAV centre stays in.
        uav_radius: Radius [m] by which obstacles are inflated for clearance.
        start: Start position [m].
        goal: Goal position [m].
        cylinders: Trees.
        spheres: Static no-fly zones.
        moving_spheres: Moving objects.
        name: Human-readable name.
        energy: Energy model (eq. 5).
        speed: Speed limits.
        planner_overrides: ``{planner: {parameter: value}}`` from the scene file.
        flight_overrides: ``{setting or dotted path: value}`` of the flight (``"flight"``
            section; groups as nested mappings), e.g. ``{"safety_margin_m": 0.5}``.
        disturbances: Wind, sensor noise and vehicle faults of a flight.
        terrain: The heightfield ground (None: the plane ``z = 0``).
        floor_m: Height [m] above the ground (``z = 0``) that the UAV centre keeps: the
            floor of the planners' flight box, and a surface the potential fields repel
            from like an obstacle's (0: no floor beyond the ground itself). Not part of
            the scene file: a flight sets it on the scene as planning sees it, from its
            ``min_agl_m``.
    """

    bounds: tuple[Vec3, Vec3]
    uav_radius: float
    start: Vec3
    goal: Vec3
    cylinders: tuple[Cylinder, ...] = ()
    spheres: tuple[Sphere, ...] = ()
    moving_spheres: tuple[MovingSphere, ...] = ()
    name: str = "scene"
    energy: EnergyModel = field(default_factory=EnergyModel)
    speed: SpeedLimits = field(default_factory=SpeedLimits)
    planner_overrides: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    flight_overrides: Mapping[str, Any] = field(default_factory=dict)
    disturbances: Disturbances = field(default_factory=Disturbances.none)
    terrain: Terrain | None = None
    floor_m: float = 0.0

    # --- numpy views for vectorised geometry (computed once) ---
    @cached_property
    def lower(self) -> np.ndarray:
        """Lower corner of ``bounds`` [m], shape (3,)."""
        return np.asarray(self.bounds[0], dtype=float)

    @cached_property
    def upper(self) -> np.ndarray:
        """Upper corner of ``bounds`` [m], shape (3,)."""
        return np.asarray(self.bounds[1], dtype=float)

    @cached_property
    def start_array(self) -> np.ndarray:
        """Start position [m], shape (3,)."""
        return np.asarray(self.start, dtype=float)

    @cached_property
    def goal_array(self) -> np.ndarray:
        """Goal position [m], shape (3,)."""
        return np.asarray(self.goal, dtype=float)

    @cached_property
    def cylinder_centers(self) -> np.ndarray:
        """Tree axes ``(x, y)`` [m], shape (N, 2)."""
        return np.array([c.center for c in self.cylinders], dtype=float).reshape(-1, 2)

    @cached_property
    def cylinder_radii(self) -> np.ndarray:
        """Tree radii [m], shape (N,)."""
        return np.array([c.radius for c in self.cylinders], dtype=float)

    @cached_property
    def cylinder_heights(self) -> np.ndarray:
        """Tree tops [m] (absolute ``z``; the heights without terrain), shape (N,).

        The geometry takes a tree as the cylinder ``z`` in ``[0, top]``. With terrain its
        trunk starts at ``base``; the part below lies inside the terrain (under the
        ground of its whole footprint), so every clearance that also counts the terrain
        is the same, and the plain cylinder keeps one kernel for all trees.
        """
        return np.array([c.top for c in self.cylinders], dtype=float)

    @cached_property
    def sphere_centers(self) -> np.ndarray:
        """No-fly sphere centres [m], shape (M, 3)."""
        return np.array([s.center for s in self.spheres], dtype=float).reshape(-1, 3)

    @cached_property
    def sphere_radii(self) -> np.ndarray:
        """No-fly sphere radii [m], shape (M,)."""
        return np.array([s.radius for s in self.spheres], dtype=float)

    @cached_property
    def mover_rest_centers(self) -> np.ndarray:
        """Moving-sphere rest centres [m], shape (K, 3)."""
        return np.array([m.center for m in self.moving_spheres], dtype=float).reshape(-1, 3)

    @cached_property
    def mover_radii(self) -> np.ndarray:
        """Moving-sphere radii [m], shape (K,)."""
        return np.array([m.radius for m in self.moving_spheres], dtype=float)

    @cached_property
    def mover_motions(self) -> MoverMotions:
        """The moving spheres' motion laws side by side (vectorised over movers)."""
        return MoverMotions.of([m.motion for m in self.moving_spheres])

    def mover_centers(self, t: float) -> np.ndarray:
        """Centres of all moving spheres at time ``t`` [s], shape (K, 3) [m]."""
        return self.mover_rest_centers + self.mover_motions.offsets(t)

    def mover_velocities(self, t: float) -> np.ndarray:
        """Velocities of all moving spheres at time ``t`` [s], shape (K, 3) [m/s]."""
        return self.mover_motions.velocities(t)

    @property
    def size(self) -> np.ndarray:
        """Extent ``(l_x, l_y, l_z)`` of ``bounds`` [m]."""
        return self.upper - self.lower

    @property
    def straight_line_length(self) -> float:
        """Distance from start to goal [m]."""
        return float(np.linalg.norm(self.goal_array - self.start_array))

    @property
    def obstacle_count(self) -> int:
        """Number of obstacles of every kind."""
        return len(self.cylinders) + len(self.spheres) + len(self.moving_spheres)

    def to_dict(self, *, inline_terrain: bool = False) -> dict[str, Any]:
        """The scene in the JSON interchange format (plus apfsa-mj's own sections).

        A terrain from an elevation file is written by the file's name, or with its
        samples inline when ``inline_terrain`` (a copy that stands on its own: a run
        folder's ``scene.json``, the bench's configuration hash).
        """
        out: dict[str, Any] = {
            "name": self.name,
            "bounds": [list(self.bounds[0]), list(self.bounds[1])],
            "uav_radius": self.uav_radius,
            "start": list(self.start),
            "goal": list(self.goal),
            "cylinders": [
                {"center": list(c.center), "radius": c.radius, "height": c.height}
                for c in self.cylinders
            ],
            "spheres": [{"center": list(s.center), "radius": s.radius} for s in self.spheres],
            "moving_spheres": [
                {
                    "center": list(m.center),
                    "radius": m.radius,
                    "motion": m.motion.to_dict(),
                }
                for m in self.moving_spheres
            ],
            "energy": {"w_per_m": self.energy.w_per_m, "w_max": self.energy.w_max},
            "speed": {"min": self.speed.min, "max": self.speed.max},
        }
        if self.planner_overrides:
            out["planner"] = {k: dict(v) for k, v in self.planner_overrides.items()}
        if self.flight_overrides:
            out["flight"] = dict(self.flight_overrides)
        if self.disturbances != Disturbances.none():
            out["disturbances"] = self.disturbances.to_dict()
        if self.terrain is not None:
            out["terrain"] = self.terrain.to_dict(inline=inline_terrain)
        return out


def with_margin(scene: Scene, margin: float) -> Scene:
    """``scene`` with obstacles inflated by a further safety ``margin`` [m].

    Planners and guidance that plan against the returned scene keep at least ``margin``
    more clearance than the UAV's bounding radius. The result is not re-validated: a
    start or goal within ``margin`` of an obstacle is the planner's problem to report.
    """
    if margin == 0.0:
        return scene
    return dataclasses.replace(scene, uav_radius=scene.uav_radius + margin)
