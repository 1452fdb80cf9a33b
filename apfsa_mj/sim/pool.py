"""The obstacle pool: MuJoCo holds only the trees and no-fly spheres that can matter now.

A scene of 40,000 trees compiled whole makes every physics step pay for 40,000 geoms
and sensors. A *culled* world (:class:`~apfsa_mj.sim.world.WorldConfig`'s
``obstacle_pool``, the default) instead holds a fixed number of *slots*:

* tree slot ``k``: a mocap body ``tree_slot_<k>`` with one cylinder geom (static for the
  physics, moved by ``mocap_pos`` like any mocap body), the same material, collision
  bits and contact parameters as a tree of the full world, and a ``<contact>`` sensor
  ``contact_tree_slot_<k>`` (``data="found"``) between the UAV subtree and it;
* no-fly slot ``k``: a world sphere geom ``nofly_slot_<k>`` (``contype = conaffinity =
  0``) with a ``<distance>`` sensor ``distance_nofly_slot_<k>``.

Before every physics step :class:`ObstaclePool` checks how far the UAV's body origin is
from where the slots were last filled (the pool centre ``c``). Once it is more than
``pool_skin`` away horizontally the slots are filled again around the UAV. They always
hold every obstacle whose footprint (a tree's trunk, a sphere's horizontal section)
comes within ``pool_skin + uav_reach`` of ``c``, where ``uav_reach`` bounds every UAV
geom's distance from the body origin (checked against the compiled model). So at the
state a step collides, every obstacle the UAV's geoms can touch is in the physics: no
speed bound is assumed, and a UAV moved by hand is covered too. Contacts are MuJoCo's
own, from the slot's sensor; the slot's current obstacle gives the per-tree counts.

Filling a slot moves its body (``data.mocap_pos``) or geom (``model.geom_pos``) and
writes the obstacle's size into ``model.geom_size`` with the bounds MuJoCo derives from
it at compile time (``geom_rbound``, ``geom_aabb``); a tree slot is a body of one geom,
whose bounding-volume hierarchy is that geom's box, so nothing else goes stale. Unused
slots are parked 1 km under the ground, tiny. The number of slots is a bound computed
from the scene (the most obstacles any such disc can hold, :meth:`FootprintGrid.max_in_disc
<apfsa_mj.geometry.spatial.FootprintGrid.max_in_disc>`), so a fill never runs out.

A world built for a range sensor (``WorldConfig.sensed_range``, e.g. the environment's
lidar) must also hold what the beams can see, farther than the UAV can reach. Those
obstacles go in *sight slots* (``tree_sight_<k>``, ``nofly_sight_<k>``) of a second
model, the *sight world* (:func:`apfsa_mj.sim.world.build_sight_spec`): the ground, the
terrain, the movers and every slot, tree and no-fly, pool and sight, as world geoms. Its
rays are cast there and no physics is stepped in it, so a lidar of 20 m adds nothing to
the physics step (a geom in the stepped model costs its kinematics at every physics
step, even one that collides with nothing). The pool fills the slots of both models
alike; the sight world's geoms are placed by ``mj_kinematics`` after each refill. An
obstacle in reach of the UAV is always in a slot with its sensor; a sight slot never
holds it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from apfsa_mj import constants
from apfsa_mj.geometry.spatial import FootprintGrid, sphere_grid, tree_grid
from apfsa_mj.scene import Scene
from apfsa_mj.sim._mujoco import mujoco

__all__ = ["PARK_DEPTH", "ObstaclePool", "PoolSize", "pool_size"]

PARK_DEPTH = 1000.0
"""Unused slots wait this far [m] under the ground (a geometric constant, not a tunable)."""

_PARK_SIZE = 0.01  # [m] radius and half height of a parked slot


@dataclass(frozen=True)
class PoolSize:
    """How many slots a culled world of a scene has, and the disc they cover.

    Attributes:
        trees: Tree slots (with a contact sensor each).
        no_fly: No-fly slots (with a distance sensor each).
        radius: Obstacles whose footprint is within this [m] of the pool centre are held
            in those slots (``pool_skin + uav_reach``).
        skin: The slots are filled again when the UAV is this far [m] from the centre.
        sight_trees: Sight slots for trees: no collision, no sensor; rays hit them.
        sight_no_fly: Sight slots for no-fly spheres.
        sight_radius: The obstacles within this [m] of the centre and beyond ``radius``
            are held in the sight slots (``pool_skin + sensed_range``; ``radius`` when
            there are none).
    """

    trees: int
    no_fly: int
    radius: float
    skin: float
    sight_trees: int = 0
    sight_no_fly: int = 0
    sight_radius: float = 0.0

    @property
    def sensed(self) -> bool:
        """Whether the pool holds obstacles for a range sensor beyond the UAV's reach."""
        return self.sight_radius > self.radius

    @property
    def held_radius(self) -> float:
        """Every obstacle within this [m] of the centre is in some slot."""
        return max(self.radius, self.sight_radius)


def pool_size(
    scene: Scene, skin: float, uav_reach: float, sensed_range: float = 0.0
) -> PoolSize:
    """The slots a culled world of ``scene`` needs for ``skin``, ``uav_reach``, ``sensed_range``.

    All three in metres; sight slots only when ``sensed_range > uav_reach``.
    """
    radius = skin + uav_reach
    trees = min(len(scene.cylinders), tree_grid(scene).max_in_disc(radius))
    no_fly = min(len(scene.spheres), sphere_grid(scene).max_in_disc(radius))
    if sensed_range <= uav_reach:
        return PoolSize(trees=trees, no_fly=no_fly, radius=radius, skin=skin,
                        sight_radius=radius)
    sight = skin + sensed_range
    # A bound of what the wider disc holds beyond the inner one (it may hold none within).
    sight_trees = min(len(scene.cylinders), tree_grid(scene).max_in_disc(sight))
    sight_no_fly = min(len(scene.spheres), sphere_grid(scene).max_in_disc(sight))
    return PoolSize(trees=trees, no_fly=no_fly, radius=radius, skin=skin,
                    sight_trees=sight_trees, sight_no_fly=sight_no_fly, sight_radius=sight)


class _Target(NamedTuple):
    """Slots of one kind in one model: their geoms, and their mocap bodies (or None)."""

    model: mujoco.MjModel
    data: mujoco.MjData
    geoms: np.ndarray
    mocap: np.ndarray | None


class ObstaclePool:
    """The slots of a culled world, filled around the UAV (see the module docstring).

    Args:
        model: The compiled culled world (its slot geoms are written to).
        data: Its data (the tree slots' ``mocap_pos``).
        scene: The scene it was built from.
        size: Its :class:`PoolSize`.
        uav_reach: What ``size`` assumed of the UAV's extent [m].
        uav_body: Body id of the UAV.
        sight: The sight world's model and data (its slots are written too), or None.

    Raises:
        ValueError: When a slot is missing or the UAV's geoms reach farther than
            ``uav_reach`` from its body origin.

    Attributes:
        tree_of_slot: Tree index held by each tree slot, -1 when parked, shape (K,).
        nofly_of_slot: No-fly sphere index held by each no-fly slot, -1 when parked.
        fills: How many times the slots were filled (since the pool was made).
        sight_model: The sight world's model (None without one).
        sight_data: Its data: the geoms where the last fill put them.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        scene: Scene,
        size: PoolSize,
        uav_reach: float,
        uav_body: int,
        sight: tuple[mujoco.MjModel, mujoco.MjData] | None = None,
    ) -> None:
        extent = uav_extent(model, uav_body)
        if extent > uav_reach:
            raise ValueError(
                f"the UAV's geoms reach {extent:.3f} m from its origin, more than the "
                f"obstacle pool assumes (uav_reach = {uav_reach} m)"
            )
        self._model = model
        self._data = data
        self.size = size
        self._radius = size.radius
        self._skin2 = size.skin * size.skin
        self._trees: FootprintGrid = tree_grid(scene)
        self._spheres: FootprintGrid = sphere_grid(scene)
        self._tree_xy = scene.cylinder_centers
        self._tree_r = scene.cylinder_radii
        self._tree_half = 0.5 * scene.cylinder_heights
        self._sphere_c = scene.sphere_centers
        self._sphere_r = scene.sphere_radii
        self._tree_geoms = np.array(
            [model.geom(f"{constants.TREE_SLOT_PREFIX}{k}").id for k in range(size.trees)],
            dtype=np.int64,
        )
        self._tree_mocap = np.array(
            [
                int(model.body(f"{constants.TREE_SLOT_PREFIX}{k}").mocapid[0])
                for k in range(size.trees)
            ],
            dtype=np.int64,
        )
        if np.any(self._tree_mocap < 0):
            raise ValueError("every tree slot must be a mocap body")
        self._nofly_geoms = np.array(
            [model.geom(f"{constants.NO_FLY_SLOT_PREFIX}{k}").id for k in range(size.no_fly)],
            dtype=np.int64,
        )
        self.sight_model: mujoco.MjModel | None = None if sight is None else sight[0]
        self.sight_data: mujoco.MjData | None = None if sight is None else sight[1]
        self._sight_tree_geoms = self._sight_ids(constants.TREE_SIGHT_PREFIX, size.sight_trees)
        self._sight_nofly_geoms = self._sight_ids(constants.NO_FLY_SIGHT_PREFIX,
                                                  size.sight_no_fly)
        # Where each slot kind (tree, tree sight, no-fly, no-fly sight) is written.
        trees = [_Target(model, data, self._tree_geoms, self._tree_mocap)]
        no_fly = [_Target(model, data, self._nofly_geoms, None)]
        tree_sight: list[_Target] = []
        nofly_sight: list[_Target] = []
        if self.sight_model is not None and self.sight_data is not None:
            there = (self.sight_model, self.sight_data)
            trees.append(_Target(*there, self._sight_ids(constants.TREE_SLOT_PREFIX,
                                                         size.trees), None))
            no_fly.append(_Target(*there, self._sight_ids(constants.NO_FLY_SLOT_PREFIX,
                                                          size.no_fly), None))
            tree_sight.append(_Target(*there, self._sight_tree_geoms, None))
            nofly_sight.append(_Target(*there, self._sight_nofly_geoms, None))
        self._targets = (trees, tree_sight, no_fly, nofly_sight)
        self.tree_of_slot = np.full(size.trees, -1, dtype=np.int64)
        self.nofly_of_slot = np.full(size.no_fly, -1, dtype=np.int64)
        self.tree_of_sight = np.full(size.sight_trees, -1, dtype=np.int64)
        self.nofly_of_sight = np.full(size.sight_no_fly, -1, dtype=np.int64)
        self.center = (math.inf, math.inf)
        self.fills = 0

    def _sight_ids(self, prefix: str, count: int) -> np.ndarray:
        """Geom ids of ``<prefix><k>`` in the sight world (empty without one)."""
        model = self.sight_model
        if model is None:
            if count and prefix in (constants.TREE_SIGHT_PREFIX, constants.NO_FLY_SIGHT_PREFIX):
                raise ValueError("a pool with sight slots needs the sight world")
            return np.zeros(0, dtype=np.int64)
        return np.array([model.geom(f"{prefix}{k}").id for k in range(count)], dtype=np.int64)

    # ------------------------------------------------------------------ per step
    def ensure(self, x: float, y: float) -> bool:
        """Fill the slots around ``(x, y)`` [m] if it is past the skin; True if it did."""
        cx, cy = self.center
        dx, dy = x - cx, y - cy
        if dx * dx + dy * dy <= self._skin2:
            return False
        if not (math.isfinite(x) and math.isfinite(y)):
            return False  # a diverged state: the simulation reports it
        self.fill(x, y)
        return True

    def fill(self, x: float, y: float) -> None:
        """Hold every obstacle within the pool radius of ``(x, y)`` [m] (in the slots).

        Only the slots whose obstacle changes are written: the model and data must hold
        what the pool wrote last (a reset of the data goes with :meth:`reset`, which
        writes every slot, as ``Simulation.reset`` does).
        """
        radius = self._radius
        before = (self.tree_of_slot.copy(), self.tree_of_sight.copy(),
                  self.nofly_of_slot.copy(), self.nofly_of_sight.copy())
        trees = self._trees.within(x, y, radius)
        _assign(self.tree_of_slot, trees, "tree")
        spheres = self._spheres.within(x, y, radius)
        _assign(self.nofly_of_slot, spheres, "no-fly")
        sight = self.size.sight_radius
        if len(self.tree_of_sight):
            _assign(self.tree_of_sight, _beyond(self._trees.within(x, y, sight), trees),
                    "tree (sight)")
        if len(self.nofly_of_sight):
            _assign(self.nofly_of_sight, _beyond(self._spheres.within(x, y, sight), spheres),
                    "no-fly (sight)")
        self._write(before)
        self.center = (x, y)
        self.fills += 1

    def reset(self) -> None:
        """Park every slot and forget the centre (the data was reset); fill again later."""
        self.tree_of_slot[:] = -1
        self.nofly_of_slot[:] = -1
        self.tree_of_sight[:] = -1
        self.nofly_of_sight[:] = -1
        self._write()
        self.center = (math.inf, math.inf)

    # ------------------------------------------------------------------ internals
    def _write(self, before: tuple[np.ndarray, ...] | None = None) -> None:
        """Write the slots' obstacles (or parking places) into the model and data.

        Every slot, or with ``before`` (what the tree, tree sight, no-fly and no-fly
        sight slots held before) only the slots whose obstacle changed: the others
        hold what was written for them. The sight world's slots (the mirrors of the
        tree and no-fly slots, and the sight slots) are written as the world's, and
        its geoms placed again by ``mj_kinematics`` (no physics step does it there).
        """
        held_by_kind = (self.tree_of_slot, self.tree_of_sight,
                        self.nofly_of_slot, self.nofly_of_sight)
        sight_written = False
        for k, (held, targets) in enumerate(zip(held_by_kind, self._targets, strict=True)):
            changed = None
            if before is not None:
                changed = held != before[k]
                if not changed.any():
                    continue
                held = held[changed]
            for target in targets:
                geoms, mocap = target.geoms, target.mocap
                if changed is not None:
                    geoms = geoms[changed]
                    mocap = None if mocap is None else mocap[changed]
                if k < 2:
                    self._write_trees(target.model, target.data, held, geoms, mocap)
                else:
                    self._write_spheres(target.model, held, geoms)
                sight_written |= target.model is self.sight_model
        if sight_written:
            mujoco.mj_kinematics(self.sight_model, self.sight_data)

    def _write_trees(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        held: np.ndarray,
        geoms: np.ndarray,
        mocap: np.ndarray | None,
    ) -> None:
        """Tree slots ``geoms`` of ``model`` hold trees ``held`` (-1: parked).

        A slot is moved by its mocap body (``mocap``, in ``data``), or, for world geoms
        (None), by its ``geom_pos``.
        """
        if not len(held):
            return
        used = held >= 0
        ids = held[used]
        r = np.full(len(held), _PARK_SIZE)
        half = np.full(len(held), _PARK_SIZE)
        pos = np.zeros((len(held), 3))
        pos[:, 2] = -PARK_DEPTH
        r[used] = self._tree_r[ids]
        half[used] = self._tree_half[ids]
        pos[used, 0:2] = self._tree_xy[ids]
        pos[used, 2] = half[used]
        if mocap is not None:
            data.mocap_pos[mocap] = pos
        else:
            model.geom_pos[geoms] = pos
        model.geom_size[geoms, 0] = r
        model.geom_size[geoms, 1] = half
        model.geom_rbound[geoms] = np.sqrt(r * r + half * half)
        model.geom_aabb[geoms, 0:3] = 0.0
        model.geom_aabb[geoms, 3] = r
        model.geom_aabb[geoms, 4] = r
        model.geom_aabb[geoms, 5] = half

    def _write_spheres(self, model: mujoco.MjModel, held: np.ndarray, geoms: np.ndarray) -> None:
        """No-fly slots ``geoms`` of ``model`` hold spheres ``held`` (-1: parked)."""
        if not len(held):
            return
        used = held >= 0
        ids = held[used]
        r = np.full(len(held), _PARK_SIZE)
        pos = np.zeros((len(held), 3))
        pos[:, 2] = -PARK_DEPTH
        r[used] = self._sphere_r[ids]
        pos[used] = self._sphere_c[ids]
        model.geom_pos[geoms] = pos
        model.geom_size[geoms, 0] = r
        model.geom_rbound[geoms] = r
        model.geom_aabb[geoms, 0:3] = 0.0
        model.geom_aabb[geoms, 3:6] = r[:, None]


def _assign(slots: np.ndarray, wanted: np.ndarray, kind: str) -> None:
    """Put ``wanted`` obstacles in ``slots``; those already held keep their slot."""
    if len(wanted) > len(slots):
        raise RuntimeError(  # the pool size is an upper bound: should not happen
            f"{len(wanted)} {kind} obstacles near the UAV but {len(slots)} slots"
        )
    # In plain Python: a handful of slots, where np.isin costs ~10 us a call.
    want = wanted.tolist()
    wanted_set = set(want)
    held = slots.tolist()
    kept = set()
    for k, obstacle in enumerate(held):
        if obstacle in wanted_set:
            kept.add(obstacle)
        else:
            held[k] = -1
    new = [obstacle for obstacle in want if obstacle not in kept]
    free = [k for k, obstacle in enumerate(held) if obstacle < 0]
    for k, obstacle in zip(free, new, strict=False):
        held[k] = obstacle
    slots[:] = held


def _beyond(seen: np.ndarray, held: np.ndarray) -> np.ndarray:
    """The obstacles of ``seen`` not in ``held``, in their order."""
    inner = set(held.tolist())
    return np.array([k for k in seen.tolist() if k not in inner], dtype=np.int64)


def uav_extent(model: mujoco.MjModel, body: int) -> float:
    """Farthest any geom of ``body`` reaches from the body's origin [m] (bounding spheres)."""
    geoms = np.flatnonzero(model.geom_bodyid == body)
    if len(geoms) == 0:
        return 0.0
    offsets = np.linalg.norm(model.geom_pos[geoms], axis=1)
    return float(np.max(offsets + model.geom_rbound[geoms]))
