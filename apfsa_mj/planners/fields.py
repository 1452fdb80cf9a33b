"""Artificial potential fields of the paper (Section III), classic and modified (pure numpy).

Notation (the paper's): ``X_u`` the UAV position, ``X_g`` the goal, ``rho_g = |X_u - X_g|``
and, for obstacle ``i``, ``rho_i`` its clearance. Potentials are in *potential units*
(pu); forces are their negative gradients, in pu/m.

* Classic attraction, eqs. (9)-(10): ``U_att = 1/2 eta rho_g^2``,
  ``F_att = -eta (X_u - X_g)``.
* Modified attraction, eq. (12): ``|F_att| = eta [rho_g + exp(-(rho_g - eps ds))]`` along
  the unit vector to the goal. The paper gives only the force; its potential is
  ``U_att = eta [rho_g^2 / 2 - exp(-(rho_g - eps ds))]``.
* Classic repulsion, eq. (11), per obstacle: ``U_i = 1/2 beta (1/rho_i - 1/rho0)^2`` for
  ``rho_i < rho0``, else 0; the field is the sum over obstacles.
* Modified repulsion, eq. (13): ``U_i rho_g^mu``, whose force, eqs. (14)-(16), is
  ``F_rep1`` (eq. 15, along ``grad rho_i``, away from the obstacle) plus ``F_rep2``
  (eq. 16, ``mu/2 beta (1/rho_i - 1/rho0)^2 rho_g^(mu-1)`` along the unit vector to the
  goal). The paper writes eq. (16) with ``+ d rho_g / dx``; the negative gradient of
  eq. (13) has the opposite sign, which is what makes ``F_rep2`` point *towards* the goal
  as the paper's text says. This module implements the negative gradient.

**Distance to an obstacle.** The paper's ``rho(X_u, X_oi)`` (eq. 3) is the distance to the
obstacle's barycentre. Here ``rho_i`` is the *clearance*: the exact distance to the
obstacle's surface minus ``scene.uav_radius`` (for a tree, the finite cylinder with its
top; for spheres, centre distance minus radius; moving spheres at their position at the
query time), computed with :func:`apfsa_mj.geometry.cylinder_distance_gradient` and
:func:`apfsa_mj.geometry.sphere_distance_gradient`. This is a deliberate choice: with the
barycentre distance the repulsion of a tree would depend on its radius and height only
through ``rho0``, a 20 m tree would repel at its mid-height point only, and ``rho -> 0``
would not mean contact. With the clearance, ``rho0`` is an influence distance from the
surface and the repulsion diverges exactly at contact.

Two implementations share the same per-obstacle kernels: scene-level numpy functions
(:func:`classic_repulsion`, :func:`modified_repulsion`, ...) vectorised over every
obstacle, and :class:`FieldEvaluator`, a pure-Python evaluator over a neighbour list of
the obstacles within reach, which the planners use at every step because its arrays are
tiny. Tests check that both agree and that every force is the negative gradient of its
potential.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Protocol, overload

import numpy as np

from apfsa_mj.geometry import (
    cylinder_distance_gradient,
    cylinder_distance_gradient_scalar,
    sphere_distance,
    sphere_distance_gradient,
    sphere_distance_gradient_scalar,
    sphere_distance_scalar,
)
from apfsa_mj.geometry.spatial import sphere_grid, tree_grid
from apfsa_mj.geometry.terrain import TerrainIndex, terrain_index
from apfsa_mj.scene import MotionLaw, Scene, Vec3

# ----------------------------------------------------------------------------------------
# Per-obstacle and attraction kernels (float or ndarray)
# ----------------------------------------------------------------------------------------


@overload
def classic_repulsion_kernel(rho: float, beta: float, rho0: float) -> tuple[float, float]: ...


@overload
def classic_repulsion_kernel(
    rho: np.ndarray, beta: float, rho0: float
) -> tuple[np.ndarray, np.ndarray]: ...


def classic_repulsion_kernel(
    rho: float | np.ndarray, beta: float, rho0: float
) -> tuple[float | np.ndarray, float | np.ndarray]:
    """Classic repulsive potential of one obstacle and its derivative, eq. (11).

    Valid for ``0 < rho < rho0`` (the caller masks the rest, where both are 0).

    Args:
        rho: Clearance ``rho_i`` [m].
        beta: Repulsive gain ``beta`` [pu m^2].
        rho0: Influence distance ``rho0`` [m].

    Returns:
        ``(U_i, dU_i/drho_i)`` with ``U_i = 1/2 beta (1/rho - 1/rho0)^2`` [pu] and
        ``dU_i/drho = -beta (1/rho - 1/rho0) / rho^2`` [pu/m].

    """
    inv = 1.0 / rho - 1.0 / rho0
    return 0.5 * beta * inv * inv, -beta * inv / (rho * rho)


def classic_attraction_kernel(rho_g: float, eta: float) -> tuple[float, float]:
    """Classic attractive potential as a function of ``rho_g``, eq. (9).

    Args:
        rho_g: Distance to the goal [m].
        eta: Attractive gain ``eta`` [pu/m^2].

    Returns:
        ``(U_att, dU_att/drho_g) = (1/2 eta rho_g^2, eta rho_g)``; the force, eq. (10),
        is ``dU/drho_g`` times the unit vector to the goal.

    """
    return 0.5 * eta * rho_g * rho_g, eta * rho_g


def modified_attraction_kernel(
    rho_g: float, eta: float, eps: float, ds: float
) -> tuple[float, float]:
    """Return the modified attractive potential as a function of ``rho_g``, eq. (12).

    Args:
        rho_g: Distance to the goal [m].
        eta: Attractive gain ``eta`` [pu/m^2].
        eps: Step-size impact factor ``eps`` (dimensionless).
        ds: Step size ``ds`` [m].

    Returns:
        ``(U_att, dU_att/drho_g)`` with ``U_att = eta [rho_g^2/2 - exp(-(rho_g - eps ds))]``
        and ``dU/drho_g = eta [rho_g + exp(-(rho_g - eps ds))]``, the magnitude of eq. (12).
        The exponent is in metres, as in the paper.

    """
    boost = math.exp(-(rho_g - eps * ds))
    return eta * (0.5 * rho_g * rho_g - boost), eta * (rho_g + boost)


# ----------------------------------------------------------------------------------------
# Field models: classic (Khatib) and the paper's modified fields
# ----------------------------------------------------------------------------------------


class PotentialField(Protocol):
    """What a potential-field planner needs from its fields.

    The repulsive field is built from the per-obstacle sums ``S_u = sum_i U_i`` [pu] and
    ``S_g = sum_i dU_i/drho_i grad(rho_i)`` [pu/m] of the classic kernel, so both models
    share the obstacle loop.
    """

    @property
    def rho0(self) -> float:
        """Influence distance ``rho0`` [m]."""
        ...

    @property
    def beta(self) -> float:
        """Repulsive gain ``beta``."""
        ...

    def attraction(self, rho_g: float) -> tuple[float, float]:
        """``(U_att, dU_att/drho_g)`` at distance ``rho_g`` [m] from the goal."""
        ...

    def repulsion_factors(self, s_u: float, rho_g: float) -> tuple[float, float, float]:
        """``(U_rep, c1, c2)``: ``F_rep1 = -c1 S_g`` and ``F_rep2 = c2`` x unit-to-goal."""
        ...


@dataclass(frozen=True)
class ClassicField:
    """Khatib's fields, eqs. (9)-(11).

    Attributes:
        eta: Attractive gain [pu/m^2].
        beta: Repulsive gain [pu m^2].
        rho0: Influence distance of an obstacle [m].

    """

    eta: float
    beta: float
    rho0: float

    def attraction(self, rho_g: float) -> tuple[float, float]:
        """Eq. (9): ``(1/2 eta rho_g^2, eta rho_g)``."""
        return classic_attraction_kernel(rho_g, self.eta)

    def repulsion_factors(self, s_u: float, rho_g: float) -> tuple[float, float, float]:
        """Eq. (11): ``U_rep = S_u``, ``F_rep = -S_g``, no goal term."""
        del rho_g
        return s_u, 1.0, 0.0


@dataclass(frozen=True)
class ModifiedField:
    """The paper's modified fields, eqs. (12)-(16).

    Attributes:
        eta: Attractive gain [pu/m^2].
        beta: Repulsive gain [pu m^(2-mu)].
        rho0: Influence distance of an obstacle [m].
        mu: Goal-distance exponent ``mu`` (> 0, dimensionless).
        eps: Step-size impact factor ``eps`` of eq. (12) (dimensionless).
        ds: Step size ``ds`` [m] of eq. (12).

    """

    eta: float
    beta: float
    rho0: float
    mu: float
    eps: float
    ds: float

    def attraction(self, rho_g: float) -> tuple[float, float]:
        """Eq. (12), see :func:`modified_attraction_kernel`."""
        return modified_attraction_kernel(rho_g, self.eta, self.eps, self.ds)

    def repulsion_factors(self, s_u: float, rho_g: float) -> tuple[float, float, float]:
        """Eqs. (13)-(16): ``U_rep = rho_g^mu S_u`` and ``F_rep1 = -rho_g^mu S_g``.

        ``|F_rep2| = mu rho_g^(mu-1) S_u`` towards the goal (0 at the goal itself).
        """
        if rho_g <= 0.0:
            return 0.0, 0.0, 0.0
        scale = rho_g**self.mu
        return scale * s_u, scale, self.mu * scale / rho_g * s_u


# ----------------------------------------------------------------------------------------
# Scene-level numpy functions (vectorised over every obstacle)
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FieldValue:
    """A potential and its force at one point.

    Attributes:
        potential: ``U`` [pu].
        force: ``-grad U``, shape (3,) [pu/m].

    """

    potential: float
    force: np.ndarray


@dataclass(frozen=True)
class RepulsionValue:
    """The repulsive field at one point, with the paper's two force terms.

    Attributes:
        potential: ``U_rep`` [pu].
        force: ``F_rep = F_rep1 + F_rep2`` [pu/m], shape (3,).
        away: ``F_rep1`` (eq. 15): along the clearance gradients, away from obstacles.
        towards_goal: ``F_rep2`` (eq. 16): along the unit vector to the goal (zero for the
            classic field).

    """

    potential: float
    force: np.ndarray
    away: np.ndarray
    towards_goal: np.ndarray


def obstacle_clearances(
    scene: Scene, position: np.ndarray, t: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Clearance ``rho_i`` of ``position`` to every obstacle and its gradient.

    Trees first, then static spheres, then moving spheres at time ``t``, then the
    terrain (one obstacle: ``rho`` is the clearance to its surface, the gradient points
    away from the closest surface point), then, when the scene has a floor
    (``scene.floor_m > 0``), the floor: the plane ``z = floor_m``, whose clearance is
    ``z - floor_m`` (the floor is a height of the UAV centre, so ``uav_radius`` is not
    taken off) and whose gradient is ``+z``. The ground repels like any obstacle
    surface (eq. 11 or 13), so the field keeps the UAV above the floor.

    Args:
        scene: The scene.
        position: UAV position, shape (3,) [m].
        t: Time [s] at which the moving spheres are taken.

    Returns:
        ``(rho, grad)``: shapes ``(M,)`` [m] (surface distance minus ``uav_radius``) and
        ``(M, 3)`` (unit vectors).

    """
    p = np.asarray(position, dtype=float).reshape(1, 3)
    rhos: list[np.ndarray] = []
    grads: list[np.ndarray] = []
    if scene.cylinders:
        d, g = cylinder_distance_gradient(
            p, scene.cylinder_centers, scene.cylinder_radii, scene.cylinder_heights
        )
        rhos.append(d[0])
        grads.append(g[0])
    if scene.spheres:
        d, g = sphere_distance_gradient(p, scene.sphere_centers, scene.sphere_radii)
        rhos.append(d[0])
        grads.append(g[0])
    if scene.moving_spheres:
        d, g = sphere_distance_gradient(p, scene.mover_centers(t), scene.mover_radii)
        rhos.append(d[0])
        grads.append(g[0])
    terrain = terrain_index(scene)
    if terrain is not None:
        d_t, g_t = terrain.point_distance_gradient(p[0])
        rhos.append(np.array([d_t]))
        grads.append(g_t[None, :])
    if scene.floor_m > 0.0:
        rhos.append(np.array([p[0, 2] - scene.floor_m + scene.uav_radius]))
        grads.append(np.array([[0.0, 0.0, 1.0]]))
    if not rhos:
        return np.zeros(0), np.zeros((0, 3))
    return np.concatenate(rhos) - scene.uav_radius, np.concatenate(grads)


def _goal_geometry(position: np.ndarray, goal: np.ndarray) -> tuple[float, np.ndarray]:
    """``(rho_g, unit vector from X_u to X_g)``; the unit vector is 0 at the goal."""
    diff = np.asarray(goal, dtype=float) - np.asarray(position, dtype=float)
    rho_g = float(np.linalg.norm(diff))
    return rho_g, (diff / rho_g if rho_g > 0.0 else np.zeros(3))


def attraction(field: PotentialField, position: np.ndarray, goal: np.ndarray) -> FieldValue:
    """Attractive potential and force of ``field`` at ``position`` (eqs. 9-10 or 12)."""
    rho_g, unit = _goal_geometry(position, goal)
    u, du = field.attraction(rho_g)
    return FieldValue(float(u), du * unit)


def repulsion(
    field: PotentialField,
    scene: Scene,
    position: np.ndarray,
    t: float = 0.0,
    rho_floor: float = 0.0,
) -> RepulsionValue:
    """Repulsive potential and force of ``field`` from every obstacle of ``scene``.

    Args:
        field: Classic or modified field.
        scene: The scene; its goal enters the modified field through ``rho_g``.
        position: UAV position (3,) [m].
        t: Time [s] for the moving spheres.
        rho_floor: Clearances below this [m] are raised to it (0: none). Inside an
            obstacle the repulsion is otherwise undefined; planners use a small floor.

    Returns:
        A :class:`RepulsionValue` (eqs. 11 or 13-16).

    """
    rho, grad = obstacle_clearances(scene, position, t)
    if rho_floor > 0.0:
        rho = np.maximum(rho, rho_floor)
    active = rho < field.rho0
    u, du = classic_repulsion_kernel(rho[active], field.beta, field.rho0)
    s_u = float(np.sum(u))
    s_g = (np.asarray(du)[:, None] * grad[active]).sum(axis=0)
    rho_g, unit = _goal_geometry(position, scene.goal_array)
    u_rep, c1, c2 = field.repulsion_factors(s_u, rho_g)
    away = -c1 * s_g
    towards = c2 * unit
    return RepulsionValue(float(u_rep), away + towards, away, towards)


def total_potential(
    field: PotentialField,
    scene: Scene,
    position: np.ndarray,
    t: float = 0.0,
    rho_floor: float = 0.0,
) -> float:
    """``E = U_att + U_rep`` [pu] at ``position`` and time ``t`` (the SA energy)."""
    return (
        attraction(field, position, scene.goal_array).potential
        + repulsion(field, scene, position, t, rho_floor).potential
    )


def classic_attraction(position: np.ndarray, goal: np.ndarray, eta: float) -> FieldValue:
    """Eqs. (9)-(10): ``U = 1/2 eta rho_g^2``, ``F = -eta (X_u - X_g)``.

    Args:
        position: ``X_u`` (3,) [m].
        goal: ``X_g`` (3,) [m].
        eta: Attractive gain [pu/m^2].

    """
    return attraction(ClassicField(eta, 0.0, 1.0), position, goal)


def modified_attraction(
    position: np.ndarray, goal: np.ndarray, eta: float, eps: float, ds: float
) -> FieldValue:
    """Eq. (12): ``F = eta [rho_g + exp(-(rho_g - eps ds))]`` along the unit vector to the goal.

    Args:
        position: ``X_u`` (3,) [m].
        goal: ``X_g`` (3,) [m].
        eta: Attractive gain [pu/m^2].
        eps: Step-size impact factor (dimensionless).
        ds: Step size [m].

    """
    return attraction(ModifiedField(eta, 0.0, 1.0, 1.0, eps, ds), position, goal)


def classic_repulsion(
    position: np.ndarray, scene: Scene, t: float, beta: float, rho0: float
) -> RepulsionValue:
    """Eq. (11) summed over the obstacles: ``U = sum 1/2 beta (1/rho_i - 1/rho0)^2``.

    Args:
        position: ``X_u`` (3,) [m].
        scene: The scene.
        t: Time [s] for the moving spheres.
        beta: Repulsive gain [pu m^2].
        rho0: Influence distance [m].

    """
    return repulsion(ClassicField(1.0, beta, rho0), scene, position, t)


def modified_repulsion(
    position: np.ndarray, scene: Scene, t: float, beta: float, rho0: float, mu: float
) -> RepulsionValue:
    """Eqs. (13)-(16) summed over the obstacles: ``U = rho_g^mu sum U_i``.

    Args:
        position: ``X_u`` (3,) [m].
        scene: The scene (its goal gives ``rho_g``).
        t: Time [s] for the moving spheres.
        beta: Repulsive gain [pu m^(2-mu)].
        rho0: Influence distance [m].
        mu: Goal-distance exponent (> 0).

    """
    return repulsion(ModifiedField(1.0, beta, rho0, mu, 0.0, 0.0), scene, position, t)


class Evaluation(NamedTuple):
    """Fields at one point, from :meth:`FieldEvaluator.evaluate`.

    Attributes:
        u_att: ``U_att`` [pu].
        u_rep: ``U_rep`` [pu].
        f_att: ``F_att`` [pu/m].
        f_rep1: ``F_rep1`` (away from obstacles) [pu/m].
        f_rep2: ``F_rep2`` (towards the goal) [pu/m].
        rho_g: Distance to the goal [m].
        static_clearance: ``min(clearance to trees, no-fly spheres and terrain, exact_below)`` [m]
            with the evaluator's ``exact_below``: exact when smaller, and never above the
            true clearance.
        mover_clearance: Same for the moving spheres at the query time.

    """

    u_att: float
    u_rep: float
    f_att: Vec3
    f_rep1: Vec3
    f_rep2: Vec3
    rho_g: float
    static_clearance: float
    mover_clearance: float


class FieldEvaluator:
    """Fast field evaluation for one scene over a neighbour list (pure Python floats).

    Only obstacles whose clearance can be below ``cutoff = exact_below + skin`` at the
    list's centre are evaluated, with ``exact_below = max(rho0, horizon) + reach``. The
    list is rebuilt (from the obstacles the scene's spatial grid finds near the query,
    :mod:`apfsa_mj.geometry.spatial`) whenever a query is more than ``skin`` from the
    centre it was built at, so for any query point every skipped
    obstacle has clearance ``>= exact_below``: skipped obstacles exert no force, no
    segment of length ``<= reach`` from the query point comes closer than ``rho0`` to
    them, and the reported clearance ``min(clearance, exact_below)`` is exact.
    Moving spheres are culled by their swept ball (rest centre, radius + amplitude).
    A scene's terrain is one more static obstacle, asked of its own index
    (:mod:`apfsa_mj.geometry.terrain`) within ``exact_below`` at every evaluation.
    The floor of a scene with ``floor_m > 0`` is always evaluated (one plane); it repels
    but is not part of ``static_clearance`` (it is a bound, not an obstacle to slow
    down for).

    Args:
        scene: The scene.
        field: Classic or modified field.
        skin: Skin distance [m] of the neighbour list.
        reach: Longest segment [m] checked from a query point (the step size).
        rho_floor: Clearances below this [m] are raised to it for the forces.
        horizon: Clearances up to this distance [m] (at least ``rho0``) are reported
            exactly.

    """

    def __init__(
        self,
        scene: Scene,
        field: PotentialField,
        skin: float,
        reach: float,
        rho_floor: float,
        horizon: float = 0.0,
    ) -> None:
        self.scene = scene
        self.field = field
        self.skin = skin
        self.exact_below = max(field.rho0, horizon) + reach
        self.cutoff = self.exact_below + skin
        self.rho_floor = rho_floor
        self.floor_m = scene.floor_m
        self.uav_radius = scene.uav_radius
        self.goal: Vec3 = (float(scene.goal[0]), float(scene.goal[1]), float(scene.goal[2]))
        self._cyl_xy = scene.cylinder_centers
        self._cyl_r = scene.cylinder_radii
        self._cyl_h = scene.cylinder_heights
        self._sph_c = scene.sphere_centers
        self._sph_r = scene.sphere_radii
        self._mov_c = scene.mover_rest_centers
        self._mov_reach = scene.mover_radii + scene.mover_motions.max_excursions
        # (rest centre x, y, z, radius, motion law) per moving sphere.
        self._movers: list[tuple[float, float, float, float, MotionLaw]] = [
            (float(m.center[0]), float(m.center[1]), float(m.center[2]), float(m.radius), m.motion)
            for m in scene.moving_spheres
        ]
        self.mover_speeds = [m.motion.max_speed for m in scene.moving_spheres]
        self._terrain = terrain_index(scene)
        self._center: Vec3 | None = None
        # Neighbours: (x, y, radius, half height) per tree, (x, y, z, radius) per sphere.
        self.cylinders: list[tuple[float, float, float, float]] = []
        self.spheres: list[tuple[float, float, float, float]] = []
        # The same neighbours as (n, 4) arrays, for the compiled plain steps.
        self.cylinder_array = np.zeros((0, 4))
        self.sphere_array = np.zeros((0, 4))
        self.mover_ids: list[int] = []
        self.rebuilds = 0

    def _rebuild(self, x: float, y: float, z: float) -> None:
        """Collect the obstacles whose clearance lower bound near ``(x, y, z)`` < cutoff."""
        limit = self.cutoff + self.uav_radius
        self.cylinders = []
        if len(self._cyl_r):
            # The trees near (x, y) from the spatial grid, then the same exact test.
            near = tree_grid(self.scene).within(x, y, limit)
            gap = np.hypot(self._cyl_xy[near, 0] - x, self._cyl_xy[near, 1] - y) - self._cyl_r[near]
            idx = near[gap < limit]
            self.cylinders = [
                (float(self._cyl_xy[i, 0]), float(self._cyl_xy[i, 1]),
                 float(self._cyl_r[i]), 0.5 * float(self._cyl_h[i]))
                for i in idx
            ]
        self.cylinder_array = np.array(self.cylinders).reshape(-1, 4)
        self.spheres = []
        if len(self._sph_r):
            p = np.array([x, y, z])
            near = sphere_grid(self.scene).within(x, y, limit)
            gap = sphere_distance(p, self._sph_c[near], self._sph_r[near])
            idx = near[gap < limit]
            self.spheres = [
                (float(self._sph_c[i, 0]), float(self._sph_c[i, 1]), float(self._sph_c[i, 2]),
                 float(self._sph_r[i]))
                for i in idx
            ]
        self.sphere_array = np.array(self.spheres).reshape(-1, 4)
        self.mover_ids = []
        if self._movers:
            p = np.array([x, y, z])
            gap = sphere_distance(p, self._mov_c, self._mov_reach)
            self.mover_ids = [int(i) for i in np.flatnonzero(gap < limit)]
        self._center = (x, y, z)
        self.rebuilds += 1

    @property
    def terrain(self) -> TerrainIndex | None:
        """The scene's terrain index (None without terrain)."""
        return self._terrain

    @property
    def center(self) -> Vec3 | None:
        """Where the neighbour list was built [m] (None before the first evaluation)."""
        return self._center

    def ensure(self, x: float, y: float, z: float) -> None:
        """Rebuild the neighbour list if ``(x, y, z)`` is more than ``skin`` from its centre."""
        c = self._center
        if c is None:
            self._rebuild(x, y, z)
            return
        dx = x - c[0]
        dy = y - c[1]
        dz = z - c[2]
        if dx * dx + dy * dy + dz * dz > self.skin * self.skin:
            self._rebuild(x, y, z)

    def mover_center(self, i: int, t: float) -> Vec3:
        """Centre of moving sphere ``i`` at time ``t`` [s]."""
        cx, cy, cz, _, motion = self._movers[i]
        ox, oy, oz = motion.offset_scalar(t)
        return cx + ox, cy + oy, cz + oz

    def mover_clearance(self, i: int, x: float, y: float, z: float, t: float) -> float:
        """Clearance [m] of ``(x, y, z)`` to moving sphere ``i`` at time ``t``."""
        cx, cy, cz = self.mover_center(i, t)
        return sphere_distance_scalar(x - cx, y - cy, z - cz, self._movers[i][3]) - self.uav_radius

    def evaluate(self, x: float, y: float, z: float, t: float) -> Evaluation:
        """Attractive and repulsive potentials and forces at ``(x, y, z)``, time ``t``."""
        self.ensure(x, y, z)
        field = self.field
        rho0 = field.rho0
        beta = field.beta
        floor = self.rho_floor
        r_uav = self.uav_radius
        s_u = 0.0
        sgx = sgy = sgz = 0.0
        static_min = self.exact_below
        for cx, cy, rr, half in self.cylinders:
            d, gx, gy, gz = cylinder_distance_gradient_scalar(x - cx, y - cy, z, rr, half)
            rho = d - r_uav
            if rho < static_min:
                static_min = rho
            if rho < rho0:
                u, du = classic_repulsion_kernel(rho if rho > floor else floor, beta, rho0)
                s_u += u
                sgx += du * gx
                sgy += du * gy
                sgz += du * gz
        for cx, cy, cz, rr in self.spheres:
            d, gx, gy, gz = sphere_distance_gradient_scalar(x - cx, y - cy, z - cz, rr)
            rho = d - r_uav
            if rho < static_min:
                static_min = rho
            if rho < rho0:
                u, du = classic_repulsion_kernel(rho if rho > floor else floor, beta, rho0)
                s_u += u
                sgx += du * gx
                sgy += du * gy
                sgz += du * gz
        terrain = self._terrain
        if terrain is not None:  # one more static obstacle: the terrain's surface
            d, gx, gy, gz = terrain.distance_gradient_xyz(x, y, z, self.exact_below + r_uav)
            rho = d - r_uav
            if rho < static_min:
                static_min = rho
            if rho < rho0:
                u, du = classic_repulsion_kernel(rho if rho > floor else floor, beta, rho0)
                s_u += u
                sgx += du * gx
                sgy += du * gy
                sgz += du * gz
        if self.floor_m > 0.0:
            rho = z - self.floor_m
            if rho < rho0:
                u, du = classic_repulsion_kernel(rho if rho > floor else floor, beta, rho0)
                s_u += u
                sgz += du
        mover_min = self.exact_below
        for i in self.mover_ids:
            cx, cy, cz = self.mover_center(i, t)
            d, gx, gy, gz = sphere_distance_gradient_scalar(
                x - cx, y - cy, z - cz, self._movers[i][3]
            )
            rho = d - r_uav
            if rho < mover_min:
                mover_min = rho
            if rho < rho0:
                u, du = classic_repulsion_kernel(rho if rho > floor else floor, beta, rho0)
                s_u += u
                sgx += du * gx
                sgy += du * gy
                sgz += du * gz
        gx_, gy_, gz_ = self.goal
        vx = gx_ - x
        vy = gy_ - y
        vz = gz_ - z
        rho_g = math.sqrt(vx * vx + vy * vy + vz * vz)
        if rho_g > 0.0:
            vx /= rho_g
            vy /= rho_g
            vz /= rho_g
        u_att, du_att = field.attraction(rho_g)
        u_rep, c1, c2 = field.repulsion_factors(s_u, rho_g)
        return Evaluation(  # positional (u_att, u_rep, f_att, f_rep1, f_rep2, rho_g, ...)
            u_att,
            u_rep,
            (du_att * vx, du_att * vy, du_att * vz),
            (-c1 * sgx, -c1 * sgy, -c1 * sgz),
            (c2 * vx, c2 * vy, c2 * vz),
            rho_g,
            static_min,
            mover_min,
        )
