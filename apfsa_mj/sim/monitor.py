"""Contact and no-fly monitoring: the collision flags of each physics step, and their counts.

:class:`ContactMonitor` reads the sensors that :mod:`apfsa_mj.sim.world` adds to a world
(names from :mod:`apfsa_mj.constants`, one per obstacle, in scene order) after each
physics step:

* the ``<contact>`` sensors (``data="found"``) between the UAV subtree and each tree,
  the ground, the terrain (a scene with one) and each mover: ``found > 0`` is a contact.
  A step with no contact at all (``data.ncon == 0``) skips reading them; they are then
  all zero;
* the ``<distance>`` sensors between the UAV body's geoms and each no-fly sphere:
  ``d < 0`` is a violation;
* "out of bounds" when the UAV's centre is outside ``scene.bounds`` (a non-finite
  position is divergence, :mod:`apfsa_mj.sim.divergence`, not out of bounds).

In a culled world (:mod:`apfsa_mj.sim.pool`) the tree and no-fly sensors belong to the
pool's slots; the monitor counts each reading for the obstacle its slot holds at that
step (``tree_of_slot``, ``nofly_of_slot``), so the counts stay per obstacle of the scene.

Per obstacle it counts the physics steps in violation and the *events* (a step in
violation after one that was not), in :class:`ViolationCounts`. What one
:meth:`Simulation.step <apfsa_mj.sim.simulation.Simulation.step>` call raised is a
:class:`StepStatus`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from apfsa_mj import constants
from apfsa_mj.scene import Scene
from apfsa_mj.sim._mujoco import mujoco
from apfsa_mj.sim.pool import ObstaclePool

__all__ = ["ContactMonitor", "StepStatus", "ViolationCounts", "sensor_span", "step_status"]


@dataclass(frozen=True)
class StepStatus:
    """What happened during one :meth:`Simulation.step` call (OR over its physics steps).

    Attributes:
        tree_contact: The UAV touched a tree.
        ground_contact: The UAV touched the ground.
        terrain_contact: The UAV touched the terrain (MuJoCo's contact with the hfield).
        mover_contact: A moving sphere touched the UAV.
        no_fly: Some UAV geometry was inside a no-fly sphere.
        out_of_bounds: The UAV's centre was outside ``scene.bounds``.
        diverged: The physics diverged (see :attr:`Simulation.divergence`).

    """

    tree_contact: bool = False
    ground_contact: bool = False
    mover_contact: bool = False
    no_fly: bool = False
    out_of_bounds: bool = False
    diverged: bool = False
    terrain_contact: bool = False

    @property
    def collision(self) -> bool:
        """Any physical contact (tree, ground, terrain or mover)."""
        return (
            self.tree_contact or self.ground_contact or self.mover_contact
            or self.terrain_contact
        )

    @property
    def violation(self) -> bool:
        """Any contact, no-fly violation or leaving the bounds."""
        return self.collision or self.no_fly or self.out_of_bounds


@dataclass(frozen=True, eq=False)
class ViolationCounts:
    """Per-obstacle violation counts since the last reset.

    ``*_steps`` count physics steps in violation; ``*_events`` count onsets (a step in
    violation whose previous step was not).

    Attributes:
        steps: Physics steps run.
        tree_steps: Shape (N,), one per tree.
        tree_events: Shape (N,).
        ground_steps: Steps touching the ground.
        ground_events: Ground touch-downs.
        mover_steps: Shape (K,), one per moving sphere.
        mover_events: Shape (K,).
        no_fly_steps: Shape (M,), one per no-fly sphere.
        no_fly_events: Shape (M,).
        out_of_bounds_steps: Steps with the centre outside the bounds.
        out_of_bounds_events: Exits from the bounds.
        terrain_steps: Steps touching the terrain (0 without one).
        terrain_events: Touch-downs on the terrain.

    """

    steps: int
    tree_steps: np.ndarray
    tree_events: np.ndarray
    ground_steps: int
    ground_events: int
    mover_steps: np.ndarray
    mover_events: np.ndarray
    no_fly_steps: np.ndarray
    no_fly_events: np.ndarray
    out_of_bounds_steps: int
    out_of_bounds_events: int
    terrain_steps: int = 0
    terrain_events: int = 0

    @property
    def collision_events(self) -> int:
        """Contact events with trees, the ground, the terrain and movers."""
        return int(
            self.tree_events.sum() + self.ground_events + self.mover_events.sum()
            + self.terrain_events
        )


_CLEAR = StepStatus()
_DIVERGED = StepStatus(diverged=True)

# Bits of the per-step flag word that ContactMonitor.observe returns.
_TREE, _GROUND, _MOVER, _NO_FLY, _OUT, _TERRAIN = 1, 2, 4, 8, 16, 32


def sensor_span(model: mujoco.MjModel, names: Sequence[str]) -> slice:
    """Return the ``sensordata`` slice of consecutive one-dimensional sensors ``names``.

    Raises:
        ValueError: When a sensor is missing, is not one-dimensional, or the sensors are
            not stored one after the other in the given order.

    """
    addresses = []
    for name in names:
        try:
            sensor = model.sensor(name)
        except KeyError:
            raise ValueError(f"the model has no sensor {name!r}") from None
        if int(sensor.dim[0]) != 1:
            raise ValueError(f"sensor {name!r} has dimension {int(sensor.dim[0])}, expected 1")
        addresses.append(int(sensor.adr[0]))
    if not addresses:
        return slice(0, 0)
    if addresses != list(range(addresses[0], addresses[0] + len(addresses))):
        raise ValueError(f"sensors {names[0]!r}..{names[-1]!r} are not consecutive")
    return slice(addresses[0], addresses[0] + len(addresses))


class ContactMonitor:
    """The UAV's contacts, no-fly violations and bounds, step by step, in one ``mjData``.

    Call :meth:`observe` after every physics step (``mj_step`` evaluates the sensors at
    the start of the step) and :meth:`reset` whenever the data is reset.

    Args:
        model: The compiled world; its sensors must be the ones
            :mod:`apfsa_mj.sim.world` creates for ``scene``.
        data: The data the physics steps.
        scene: The scene the world was built from (obstacle counts, bounds).
        position: The ``qpos`` slice of the UAV's position [m].

    Raises:
        ValueError: When a sensor is missing, misshapen or out of order.

    """

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        scene: Scene,
        position: slice,
        pool: ObstaclePool | None = None,
    ) -> None:
        self._model = model
        self._data = data
        n_tree, n_nofly, n_mover = (
            len(scene.cylinders),
            len(scene.spheres),
            len(scene.moving_spheres),
        )
        if pool is None:  # the full world: sensor i watches obstacle i
            tree_names = [f"{constants.TREE_CONTACT_PREFIX}{i}" for i in range(n_tree)]
            nofly_names = [f"{constants.NO_FLY_DISTANCE_PREFIX}{i}" for i in range(n_nofly)]
            self._tree_of_slot = np.arange(n_tree, dtype=np.int64)
            self._nofly_of_slot = np.arange(n_nofly, dtype=np.int64)
        else:
            tree_names = [
                f"{constants.TREE_SLOT_CONTACT_PREFIX}{k}" for k in range(pool.size.trees)
            ]
            nofly_names = [
                f"{constants.NO_FLY_SLOT_DISTANCE_PREFIX}{k}" for k in range(pool.size.no_fly)
            ]
            # The pool's own arrays: they change in place as it is filled.
            self._tree_of_slot = pool.tree_of_slot
            self._nofly_of_slot = pool.nofly_of_slot
        self._n_tree, self._n_nofly = n_tree, n_nofly
        tree_span = sensor_span(model, tree_names)
        self._ground_adr = sensor_span(model, [constants.GROUND_CONTACT_SENSOR]).start
        self._terrain_adr = (
            sensor_span(model, [constants.TERRAIN_CONTACT_SENSOR]).start
            if scene.terrain is not None
            else -1
        )
        mover_span = sensor_span(
            model, [f"{constants.MOVER_CONTACT_PREFIX}{i}" for i in range(n_mover)]
        )
        nofly_span = sensor_span(model, nofly_names)
        self._nofly_cutoff = (
            float(model.sensor(nofly_names[0]).cutoff[0]) if nofly_names else math.inf
        )
        self._has_movers = n_mover > 0
        self._has_nofly = len(nofly_names) > 0
        self._lower = scene.lower.tolist()
        self._upper = scene.upper.tolist()
        # Views into mjData, valid for the lifetime of data (cached: observe() runs
        # after every physics step).
        self._sensordata = data.sensordata
        self._contact_adr = np.array(
            [*range(tree_span.start, tree_span.stop), self._ground_adr,
             *([self._terrain_adr] if self._terrain_adr >= 0 else []),
             *range(mover_span.start, mover_span.stop)],
            dtype=np.int64,
        )
        self._nofly_adr = np.arange(nofly_span.start, nofly_span.stop, dtype=np.int64)
        self._tree_sensors = self._sensordata[tree_span]
        self._mover_sensors = self._sensordata[mover_span]
        self._nofly_sensors = self._sensordata[nofly_span]
        self._position = data.qpos[position]

        self._tree_steps = np.zeros(n_tree, dtype=np.int64)
        self._tree_events = np.zeros(n_tree, dtype=np.int64)
        self._mover_steps = np.zeros(n_mover, dtype=np.int64)
        self._mover_events = np.zeros(n_mover, dtype=np.int64)
        self._nofly_steps = np.zeros(n_nofly, dtype=np.int64)
        self._nofly_events = np.zeros(n_nofly, dtype=np.int64)
        self._no_ids = np.zeros(0, dtype=np.int64)
        # Obstacles in violation at the previous step (tree and no-fly indices).
        self._tree_prev = self._no_ids
        self._mover_prev = np.zeros(n_mover, dtype=bool)
        self._nofly_prev = self._no_ids
        self._ground_prev = False
        self._terrain_prev = False
        self._terrain_steps = self._terrain_events = 0
        self._out_prev = False
        self._in_contact = False
        self._in_nofly = False
        self._ground_steps = self._ground_events = 0
        self._out_steps = self._out_events = 0
        self._steps = 0

    def reset(self) -> None:
        """Zero the counts and forget the previous step's flags."""
        for array in (
            self._tree_steps,
            self._tree_events,
            self._mover_steps,
            self._mover_events,
            self._nofly_steps,
            self._nofly_events,
        ):
            array[:] = 0
        self._tree_prev = self._nofly_prev = self._no_ids
        self._mover_prev[:] = False
        self._ground_prev = self._out_prev = self._in_contact = self._in_nofly = False
        self._terrain_prev = False
        self._ground_steps = self._ground_events = 0
        self._terrain_steps = self._terrain_events = 0
        self._out_steps = self._out_events = 0
        self._steps = 0

    # ------------------------------------------------------------------ per step
    @property
    def quiet(self) -> bool:
        """Whether the last step raised nothing and left nothing to clear.

        No contact, no no-fly violation and inside the bounds: then a step whose contact
        sensors all read zero, whose no-fly distances are all non-negative and whose UAV
        centre is inside the bounds changes nothing here but the step count (what
        :class:`~apfsa_mj.sim.control_segment.ControlSegment` relies on).
        """
        return not (self._in_contact or self._in_nofly or self._out_prev)

    def quiet_sensor_addresses(self) -> tuple[np.ndarray, np.ndarray]:
        """``sensordata`` addresses of every contact sensor and every no-fly distance."""
        return self._contact_adr, self._nofly_adr

    def count_quiet_steps(self, n: int) -> None:
        """Count ``n`` physics steps that were quiet (see :attr:`quiet`) without observing them."""
        self._steps += n

    def observe(self) -> int:
        """Count the physics step that just ran; return its flag bits (0: nothing).

        Use :func:`step_status` to turn the OR of several steps' bits into a
        :class:`StepStatus`.
        """
        self._steps += 1
        flags = 0
        if self._data.ncon:
            flags |= self._contact_flags()
        elif self._in_contact:
            self._clear_contacts()
        if self._has_nofly:
            distances = self._nofly_sensors
            if self._in_nofly or min(distances.tolist()) < 0.0:
                flags |= self._nofly_flags(distances)
        x, y, z = self._position.tolist()
        lo, hi = self._lower, self._upper
        out = not (lo[0] <= x <= hi[0] and lo[1] <= y <= hi[1] and lo[2] <= z <= hi[2])
        if out and math.isfinite(x + y + z):  # a non-finite state is divergence
            flags |= _OUT
            self._out_steps += 1
            self._out_events += not self._out_prev
        self._out_prev = out
        return flags

    def _contact_flags(self) -> int:
        """Update contact counts from the contact sensors; return their flag bits."""
        flags = 0
        slots = self._tree_sensors > 0.0
        if slots.any():
            flags |= _TREE
            trees = self._tree_of_slot[slots]
            self._tree_steps[trees] += 1
            self._tree_events[trees[~np.isin(trees, self._tree_prev)]] += 1
            self._tree_prev = trees
        else:
            self._tree_prev = self._no_ids
        ground = bool(self._sensordata[self._ground_adr] > 0.0)
        if ground:
            flags |= _GROUND
            self._ground_steps += 1
            self._ground_events += not self._ground_prev
        self._ground_prev = ground
        if self._terrain_adr >= 0:
            terrain = bool(self._sensordata[self._terrain_adr] > 0.0)
            if terrain:
                flags |= _TERRAIN
                self._terrain_steps += 1
                self._terrain_events += not self._terrain_prev
            self._terrain_prev = terrain
        if self._has_movers:
            mover = self._mover_sensors > 0.0
            if mover.any():
                flags |= _MOVER
            self._mover_steps += mover
            self._mover_events += mover & ~self._mover_prev
            self._mover_prev = mover
        self._in_contact = bool(flags)
        return flags

    def _clear_contacts(self) -> None:
        """A step without any contact: every contact flag is off."""
        self._tree_prev = self._no_ids
        self._mover_prev[:] = False
        self._ground_prev = False
        self._terrain_prev = False
        self._in_contact = False

    def _nofly_flags(self, distances: np.ndarray) -> int:
        inside = distances < 0.0
        spheres = self._nofly_of_slot[inside]
        self._nofly_steps[spheres] += 1
        self._nofly_events[spheres[~np.isin(spheres, self._nofly_prev)]] += 1
        self._nofly_prev = spheres
        self._in_nofly = bool(len(spheres))
        return _NO_FLY if self._in_nofly else 0

    # ------------------------------------------------------------------ readings
    def counts(self) -> ViolationCounts:
        """Per-obstacle violation counts since the last reset (a snapshot)."""
        return ViolationCounts(
            steps=self._steps,
            tree_steps=self._tree_steps.copy(),
            tree_events=self._tree_events.copy(),
            ground_steps=self._ground_steps,
            ground_events=self._ground_events,
            mover_steps=self._mover_steps.copy(),
            mover_events=self._mover_events.copy(),
            no_fly_steps=self._nofly_steps.copy(),
            no_fly_events=self._nofly_events.copy(),
            out_of_bounds_steps=self._out_steps,
            out_of_bounds_events=self._out_events,
            terrain_steps=self._terrain_steps,
            terrain_events=self._terrain_events,
        )

    def sensor(self, name: str) -> np.ndarray:
        """Return the data of any sensor of the world, by ``name`` (a copy).

        Raises:
            ValueError: When the model has no such sensor.

        """
        try:
            sensor = self._model.sensor(name)
        except KeyError:
            raise ValueError(f"the model has no sensor {name!r}") from None
        adr, dim = int(sensor.adr[0]), int(sensor.dim[0])
        return self._sensordata[adr : adr + dim].copy()

    def tree_contacts(self) -> np.ndarray:
        """Contacts found between the UAV and each tree at the last step, shape (N,)."""
        out = np.zeros(self._n_tree)
        held = self._tree_of_slot >= 0
        out[self._tree_of_slot[held]] = self._tree_sensors[held]
        return out

    def ground_contacts(self) -> int:
        """Contacts found between the UAV and the ground at the last step."""
        return int(self._sensordata[self._ground_adr])

    def terrain_contacts(self) -> int:
        """Contacts found between the UAV and the terrain at the last step (0 without one)."""
        return int(self._sensordata[self._terrain_adr]) if self._terrain_adr >= 0 else 0

    def mover_contacts(self) -> np.ndarray:
        """Contacts found between the UAV and each mover at the last step, shape (K,)."""
        return self._mover_sensors.copy()

    def no_fly_distances(self) -> np.ndarray:
        """Signed distance of the UAV's geoms to each no-fly sphere [m], shape (M,).

        Negative inside; clamped at the world's ``no_fly_cutoff``. In a culled world a
        sphere that is not in the pool (farther than its radius) reads the cutoff.
        """
        out = np.full(self._n_nofly, self._nofly_cutoff)
        held = self._nofly_of_slot >= 0
        out[self._nofly_of_slot[held]] = self._nofly_sensors[held]
        return out

    def out_of_bounds(self) -> bool:
        """Whether the UAV's centre is outside ``scene.bounds`` now."""
        x, y, z = self._position.tolist()
        lo, hi = self._lower, self._upper
        return not (lo[0] <= x <= hi[0] and lo[1] <= y <= hi[1] and lo[2] <= z <= hi[2])


def step_status(flags: int, diverged: bool) -> StepStatus:
    """The :class:`StepStatus` of the OR of :meth:`ContactMonitor.observe`'s bits."""
    if not flags:
        return _DIVERGED if diverged else _CLEAR
    return StepStatus(
        tree_contact=bool(flags & _TREE),
        ground_contact=bool(flags & _GROUND),
        mover_contact=bool(flags & _MOVER),
        no_fly=bool(flags & _NO_FLY),
        out_of_bounds=bool(flags & _OUT),
        diverged=diverged,
        terrain_contact=bool(flags & _TERRAIN),
    )
