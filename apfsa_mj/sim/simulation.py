"""Stepping the MuJoCo world: vehicle state, motor commands, movers and collision flags.

:class:`Simulation` wraps the compiled model of :mod:`apfsa_mj.sim.world` and its data. It
is, with ``world.py`` and the renderer, the only runtime code that imports MuJoCo; the
controllers get plain arrays (:class:`~controllers.vehicle.VehicleState`) and the
vehicle's parameters as read from the compiled model
(:class:`~controllers.vehicle.VehicleParams`).

Each physics step of :meth:`Simulation.step`:

1. advances the physics by ``dt`` (``mujoco.mj_step``), which also evaluates the sensors
   of the world at the start of the step;
2. moves every mover's mocap body to its motion law ``c_k(t)`` at the new time, so that
   the next step (and every reader in between) sees ``mocap_pos == c_k(time)``;
3. reads the collision flags from ``sensordata``: the ``<contact>`` sensors (UAV against
   each tree, the ground and each mover; ``found > 0`` is a contact) and the
   ``<distance>`` sensors (UAV against each no-fly sphere; ``d < 0`` is a violation),
   plus "out of bounds" when the UAV's centre leaves ``scene.bounds``. A step with no
   contact at all (``data.ncon == 0``) skips reading the contact sensors, which are then
   all zero.

Per-obstacle counts are accumulated: the number of physics steps in violation and the
number of events (a step in violation after one that was not).

A simulation *diverges* when a MuJoCo warning counter (``data.warning[i].number``)
increases or the state becomes non-finite. :meth:`Simulation.step` then reports
``diverged`` and does nothing more: the state is kept as it was (the world disables
MuJoCo's automatic reset), so that a caller can end the run and save what ran.

Disturbances (:mod:`apfsa_mj.scene.disturbances`) act inside the simulation, unknown to the
controller: :attr:`Simulation.vehicle` holds the *nominal* parameters read from the
model before the faults are applied to a private copy of it (a weakened motor's gear
scaled by its ``thrust_scale``; the UAV's mass and inertia scaled by
``1 + payload_mass_error``), and :meth:`Simulation.set_wind_force` applies the wind's
drag through ``data.xfrc_applied`` at the UAV's centre of mass.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from apfsa_mj import constants
from apfsa_mj.exceptions import ConfigError, SimulationError
from apfsa_mj.scene import Scene
from apfsa_mj.scene.disturbances import Disturbances
from apfsa_mj.sim._mujoco import mujoco
from apfsa_mj.sim.world import World, WorldConfig, build_world, uav_name
from controllers.vehicle import VehicleParams, VehicleState

__all__ = [
    "Simulation",
    "StepStatus",
    "ViolationCounts",
    "captured_warnings",
    "vehicle_params",
]


@contextmanager
def captured_warnings() -> Iterator[list[str]]:
    """Collect MuJoCo's warning texts in a list instead of printing and logging them.

    By default MuJoCo prints a warning (e.g. ``Nan, Inf or huge value in QACC``) to the
    terminal and appends it to ``MUJOCO_LOG.TXT`` in the working directory. Inside this
    block it is only appended to the yielded list; the previous handler comes back at
    the end. The handler is process-wide: use it around one flight at a time.
    """
    texts: list[str] = []
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(texts.append)
    try:
        yield texts
    finally:
        mujoco.set_mju_user_warning(previous)


@dataclass(frozen=True)
class StepStatus:
    """What happened during one :meth:`Simulation.step` call (OR over its physics steps).

    Attributes:
        tree_contact: The UAV touched a tree.
        ground_contact: The UAV touched the ground.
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

    @property
    def collision(self) -> bool:
        """Any physical contact (tree, ground or mover)."""
        return self.tree_contact or self.ground_contact or self.mover_contact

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

    @property
    def collision_events(self) -> int:
        """Contact events with trees, the ground and movers."""
        return int(self.tree_events.sum() + self.ground_events + self.mover_events.sum())


_CLEAR = StepStatus()
_DIVERGED = StepStatus(diverged=True)

# Bits of the per-step flag word.
_TREE, _GROUND, _MOVER, _NO_FLY, _OUT = 1, 2, 4, 8, 16


def _sensor_span(model: mujoco.MjModel, names: Sequence[str]) -> slice:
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


def _subtree_bodies(model: mujoco.MjModel, root: int) -> list[int]:
    """Ids of ``root`` and all its descendants."""
    out = []
    for body in range(model.nbody):
        b = body
        while b > 0 and b != root:
            b = int(model.body_parentid[b])
        if b == root:
            out.append(body)
    return out


def _apply_faults(model: mujoco.MjModel, disturbances: Disturbances) -> None:
    """Build motor faults and the payload mass error into ``model`` (in place).

    A weakened motor's gear (thrust and reaction torque per unit of command) is scaled
    by its ``thrust_scale``; every body of the UAV gets ``1 + payload_mass_error`` times
    its mass and inertia, and the derived constants (subtree masses) are recomputed.

    Raises:
        ConfigError: When a fault names a motor the vehicle does not have.
    """
    motors = constants.UAV_MOTORS
    for fault in disturbances.motor_faults:
        if fault.motor >= len(motors):
            raise ConfigError(
                f"disturbances.motor_faults: motor {fault.motor} does not exist "
                f"(the vehicle has motors 0..{len(motors) - 1})"
            )
        act = model.actuator(uav_name(motors[fault.motor])).id
        model.actuator_gear[act, :] *= fault.thrust_scale
    factor = 1.0 + disturbances.payload_mass_error
    if factor != 1.0:
        root = model.body(uav_name(constants.UAV_BODY)).id
        for body in _subtree_bodies(model, root):
            model.body_mass[body] *= factor
            model.body_inertia[body] *= factor
        mujoco.mj_setConst(model, mujoco.MjData(model))


def vehicle_params(model: mujoco.MjModel) -> VehicleParams:
    """Read the quadrotor's physical parameters from a compiled world model.

    The model is evaluated at the ``hover`` keyframe; every quantity is then expressed
    in the UAV body frame:

    * ``mass`` = subtree mass of the UAV body, ``com`` its centre of mass;
    * ``inertia`` = sum over the UAV's bodies of ``R_b I_b R_b^T + m_b (|d|^2 1 - d d^T)``
      with ``d`` the body's centre of mass relative to ``com``;
    * rotor ``i`` from motor ``i`` (a site transmission with gear ``(g_f, g_t)``):
      ``thrust_per_ctrl = |g_f|``, axis ``a = R_s g_f / |g_f|``, position = site
      position relative to ``com``, ``yaw_coefficient = (R_s g_t . a) / |g_f|``;
      thrust range = ``ctrlrange * |g_f|``;
    * ``gravity`` = ``model.opt.gravity``.

    Raises:
        ValueError: When an element the controller needs is missing or not a thrust
            motor with a control range.

    """
    data = mujoco.MjData(model)
    try:
        key = model.key(uav_name(constants.UAV_HOVER_KEY)).id
        root = model.body(uav_name(constants.UAV_BODY)).id
    except KeyError as err:
        raise ValueError(f"the model lacks a quadrotor element: {err}") from None
    mujoco.mj_resetDataKeyframe(model, data, key)
    mujoco.mj_forward(model, data)
    rot_body = data.xmat[root].reshape(3, 3)
    com_world = data.subtree_com[root].copy()
    inertia_world = np.zeros((3, 3))
    for body in _subtree_bodies(model, root):
        rot = data.ximat[body].reshape(3, 3)
        mass = float(model.body_mass[body])
        offset = data.xipos[body] - com_world
        inertia_world += rot @ np.diag(model.body_inertia[body]) @ rot.T
        inertia_world += mass * (offset @ offset * np.eye(3) - np.outer(offset, offset))
    positions, axes, yaw, gains, lo, hi = [], [], [], [], [], []
    for motor in constants.UAV_MOTORS:
        try:
            act = model.actuator(uav_name(motor))
        except KeyError:
            raise ValueError(f"the model has no actuator {uav_name(motor)!r}") from None
        if int(act.trntype[0]) != int(mujoco.mjtTrn.mjTRN_SITE):
            raise ValueError(f"actuator {act.name!r} must act on a site")
        if not model.actuator_ctrllimited[act.id]:
            raise ValueError(f"actuator {act.name!r} must have a ctrlrange")
        site = int(act.trnid[0])
        rot_site = rot_body.T @ data.site_xmat[site].reshape(3, 3)
        force = rot_site @ act.gear[:3]
        torque = rot_site @ act.gear[3:]
        gain = float(np.linalg.norm(force))
        if gain <= 0.0:
            raise ValueError(f"actuator {act.name!r} has no force gear")
        axis = force / gain
        positions.append(rot_body.T @ (data.site_xpos[site] - com_world))
        axes.append(axis)
        yaw.append(float(torque @ axis) / gain)
        gains.append(gain)
        lo.append(float(act.ctrlrange[0]) * gain)
        hi.append(float(act.ctrlrange[1]) * gain)
    return VehicleParams(
        mass=float(model.body_subtreemass[root]),
        inertia=rot_body.T @ inertia_world @ rot_body,
        gravity=model.opt.gravity.copy(),
        rotor_positions=np.array(positions),
        rotor_axes=np.array(axes),
        yaw_coefficients=np.array(yaw),
        thrust_min=np.array(lo),
        thrust_max=np.array(hi),
        thrust_per_ctrl=np.array(gains),
        com=rot_body.T @ (com_world - data.xpos[root]),
    )


class Simulation:
    """The quadrotor flying through a compiled :class:`~apfsa_mj.sim.world.World`.

    Args:
        world: The compiled world; its sensors must be the ones :mod:`apfsa_mj.sim.world`
            creates (one per obstacle, named by :mod:`apfsa_mj.constants`).
        disturbances: Vehicle faults to build into the simulated vehicle (motor
            faults, payload mass error); the wind is applied by the caller through
            :meth:`set_wind_force` and the noise never reaches the simulation. None:
            the scene's.

    Raises:
        ValueError: When a sensor, actuator or quadrotor element is missing.
        ConfigError: When a motor fault names a motor the vehicle does not have.

    """

    def __init__(self, world: World, disturbances: Disturbances | None = None) -> None:
        self.world = world
        self.scene: Scene = world.scene
        self.disturbances = (
            world.scene.disturbances if disturbances is None else disturbances
        )
        self.model: mujoco.MjModel = world.model
        # The controller's vehicle: nominal, read before any fault is applied.
        self.vehicle: VehicleParams = vehicle_params(self.model)
        if self.disturbances.faults_active:
            self.model = copy.deepcopy(world.model)  # the world's model stays nominal
            _apply_faults(self.model, self.disturbances)
        self.data: mujoco.MjData = mujoco.MjData(self.model)
        model, scene = self.model, self.scene
        self._body_id = int(model.body(uav_name(constants.UAV_BODY)).id)

        joint = model.joint(uav_name(constants.UAV_FREEJOINT))
        self._qadr = int(joint.qposadr[0])
        self._vadr = int(joint.dofadr[0])
        self._key = model.key(uav_name(constants.UAV_HOVER_KEY)).id
        motor_ids = [model.actuator(uav_name(name)).id for name in constants.UAV_MOTORS]
        self._motor_ids: slice | np.ndarray = (
            slice(motor_ids[0], motor_ids[0] + 4)
            if motor_ids == list(range(motor_ids[0], motor_ids[0] + 4))
            else np.array(motor_ids)
        )
        self._ctrl_lo = model.actuator_ctrlrange[self._motor_ids, 0].tolist()
        self._ctrl_hi = model.actuator_ctrlrange[self._motor_ids, 1].tolist()

        n_tree, n_nofly, n_mover = (
            len(scene.cylinders),
            len(scene.spheres),
            len(scene.moving_spheres),
        )
        self._tree_span = _sensor_span(
            model, [f"{constants.TREE_CONTACT_PREFIX}{i}" for i in range(n_tree)]
        )
        self._ground_adr = _sensor_span(model, [constants.GROUND_CONTACT_SENSOR]).start
        self._mover_span = _sensor_span(
            model, [f"{constants.MOVER_CONTACT_PREFIX}{i}" for i in range(n_mover)]
        )
        self._nofly_span = _sensor_span(
            model, [f"{constants.NO_FLY_DISTANCE_PREFIX}{i}" for i in range(n_nofly)]
        )
        self._mocap_ids = np.array(
            [int(model.body(f"{constants.MOVER_PREFIX}{i}").mocapid[0]) for i in range(n_mover)],
            dtype=int,
        )
        if np.any(self._mocap_ids < 0):
            raise ValueError("every mover must be a mocap body")
        self._has_movers = n_mover > 0
        self._has_nofly = n_nofly > 0
        self._lower = scene.lower.tolist()
        self._upper = scene.upper.tolist()

        # Cached views into mjData (valid for the lifetime of self.data).
        data = self.data
        self._sensordata = data.sensordata
        self._qpos = data.qpos
        self._qvel = data.qvel
        self._ctrl = data.ctrl
        self._mocap_pos = data.mocap_pos
        self._xfrc = data.xfrc_applied
        self._warning_numbers = data.warning.number  # a live view

        self._tree_steps = np.zeros(n_tree, dtype=np.int64)
        self._tree_events = np.zeros(n_tree, dtype=np.int64)
        self._mover_steps = np.zeros(n_mover, dtype=np.int64)
        self._mover_events = np.zeros(n_mover, dtype=np.int64)
        self._nofly_steps = np.zeros(n_nofly, dtype=np.int64)
        self._nofly_events = np.zeros(n_nofly, dtype=np.int64)
        self._tree_prev = np.zeros(n_tree, dtype=bool)
        self._mover_prev = np.zeros(n_mover, dtype=bool)
        self._nofly_prev = np.zeros(n_nofly, dtype=bool)
        self._ground_prev = False
        self._out_prev = False
        self._in_contact = False
        self._in_nofly = False
        self._ground_steps = self._ground_events = 0
        self._out_steps = self._out_events = 0
        self._steps = 0
        self._divergence = ""
        self.reset()

    @classmethod
    def from_scene(
        cls,
        scene: Scene,
        config: WorldConfig | None = None,
        disturbances: Disturbances | None = None,
    ) -> Simulation:
        """Build the world of ``scene`` and wrap it (faults: ``disturbances`` or the scene's)."""
        return cls(build_world(scene, config), disturbances)

    @property
    def true_mass(self) -> float:
        """Mass of the simulated vehicle [kg] (the nominal one times ``1 + payload error``)."""
        return float(self.model.body_subtreemass[self._body_id])

    def set_wind_force(self, force: Sequence[float]) -> None:
        """Apply ``force`` [N] (world frame) at the UAV's centre of mass until changed.

        It goes through ``data.xfrc_applied``; :meth:`reset` clears it. A non-finite
        force is applied as given: the physics then diverges and :meth:`step` says so.
        """
        self._xfrc[self._body_id, 0:3] = force

    # ------------------------------------------------------------------ basic access
    @property
    def timestep(self) -> float:
        """Physics timestep ``dt`` [s]."""
        return float(self.model.opt.timestep)

    @property
    def time(self) -> float:
        """Simulated time since the last reset [s]."""
        return float(self.data.time)

    @property
    def diverged(self) -> bool:
        """Whether the physics has diverged since the last reset."""
        return bool(self._divergence)

    @property
    def divergence(self) -> str:
        """Why the physics diverged (``""`` when it has not)."""
        return self._divergence

    def reset(self, position: Sequence[float] | None = None, yaw: float = 0.0) -> None:
        """Hover keyframe at ``position`` (default ``scene.start``) with heading ``yaw``.

        Time, counts and divergence are cleared; movers are placed at ``c_k(0)``; the
        motors get the keyframe's hover commands; sensors are evaluated
        (``mj_forward``) so that the flags describe the initial state.

        Args:
            position: Body origin [m].
            yaw: Heading [rad] about world ``z``.

        """
        model, data = self.model, self.data
        mujoco.mj_resetDataKeyframe(model, data, self._key)
        start = self.scene.start if position is None else position
        a = self._qadr
        self._qpos[a : a + 3] = np.asarray(start, dtype=float)
        self._qpos[a + 3 : a + 7] = [math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)]
        self._qvel[self._vadr : self._vadr + 6] = 0.0
        data.time = 0.0
        if self._has_movers:
            self._mocap_pos[self._mocap_ids] = self.scene.mover_centers(0.0)
        mujoco.mj_forward(model, data)
        for array in (
            self._tree_steps,
            self._tree_events,
            self._mover_steps,
            self._mover_events,
            self._nofly_steps,
            self._nofly_events,
        ):
            array[:] = 0
        for flags in (self._tree_prev, self._mover_prev, self._nofly_prev):
            flags[:] = False
        self._ground_prev = self._out_prev = self._in_contact = self._in_nofly = False
        self._ground_steps = self._ground_events = 0
        self._out_steps = self._out_events = 0
        self._steps = 0
        self._divergence = ""
        self._warnings: list[int] = self._warning_numbers.tolist()

    def state(self) -> VehicleState:
        """Return the state: position, velocity (world), quaternion (w, x, y, z), body rates."""
        a, b = self._qadr, self._vadr
        return VehicleState(
            position=self._qpos[a : a + 3].copy(),
            velocity=self._qvel[b : b + 3].copy(),
            quaternion=self._qpos[a + 3 : a + 7].copy(),
            angular_velocity=self._qvel[b + 3 : b + 6].copy(),
        )

    def state_flat(self) -> list[float]:
        """Return the state as 13 floats: position, quaternion (w, x, y, z), velocity, rates."""
        a, b = self._qadr, self._vadr
        out: list[float] = self._qpos[a : a + 7].tolist()
        out += self._qvel[b : b + 6].tolist()
        return out

    @property
    def position(self) -> np.ndarray:
        """Body origin [m], a copy."""
        return self._qpos[self._qadr : self._qadr + 3].copy()

    def set_motors(self, ctrl: Sequence[float] | np.ndarray) -> None:
        """Set the four motor commands [ctrl units], clipped to their ``ctrlrange``.

        Raises:
            ValueError: For a command that is not four finite numbers.

        """
        values = ctrl.tolist() if isinstance(ctrl, np.ndarray) else list(ctrl)
        if len(values) != 4 or not all(math.isfinite(v) for v in values):
            raise ValueError(f"motor commands must be 4 finite numbers, got {values!r}")
        self._ctrl[self._motor_ids] = [
            min(max(v, lo), hi)
            for v, lo, hi in zip(values, self._ctrl_lo, self._ctrl_hi, strict=True)
        ]

    @property
    def motors(self) -> np.ndarray:
        """Current motor commands [ctrl units], a copy."""
        return self._ctrl[self._motor_ids].copy()

    # ------------------------------------------------------------------ sensors
    def sensor(self, name: str) -> np.ndarray:
        """Return the data of the sensor ``name`` (a copy).

        Raises:
            ValueError: When the model has no such sensor.

        """
        try:
            sensor = self.model.sensor(name)
        except KeyError:
            raise ValueError(f"the model has no sensor {name!r}") from None
        adr, dim = int(sensor.adr[0]), int(sensor.dim[0])
        return self._sensordata[adr : adr + dim].copy()

    def tree_contacts(self) -> np.ndarray:
        """Contacts found between the UAV and each tree at the last step, shape (N,)."""
        return self._sensordata[self._tree_span].copy()

    def ground_contacts(self) -> int:
        """Contacts found between the UAV and the ground at the last step."""
        return int(self._sensordata[self._ground_adr])

    def mover_contacts(self) -> np.ndarray:
        """Contacts found between the UAV and each mover at the last step, shape (K,)."""
        return self._sensordata[self._mover_span].copy()

    def no_fly_distances(self) -> np.ndarray:
        """Signed distance of the UAV's geoms to each no-fly sphere [m], shape (M,).

        Negative inside; clamped at the world's ``no_fly_cutoff``.
        """
        return self._sensordata[self._nofly_span].copy()

    def out_of_bounds(self) -> bool:
        """Whether the UAV's centre is outside ``scene.bounds`` now."""
        x, y, z = self._qpos[self._qadr : self._qadr + 3].tolist()
        lo, hi = self._lower, self._upper
        return not (lo[0] <= x <= hi[0] and lo[1] <= y <= hi[1] and lo[2] <= z <= hi[2])

    @property
    def mover_mocap_ids(self) -> tuple[int, ...]:
        """Mocap index of each moving sphere, in scene order (for replaying a log)."""
        return tuple(self._mocap_ids.tolist())

    def qpos(self) -> np.ndarray:
        """Return the full generalised position ``data.qpos`` (a copy, for logging)."""
        return self._qpos.copy()

    def mover_positions(self) -> np.ndarray:
        """Return the mocap positions of the movers [m], shape (K, 3)."""
        return self._mocap_pos[self._mocap_ids].copy()

    def imu(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """IMU readings: gyro [rad/s], accelerometer [m/s^2], orientation (w, x, y, z)."""
        return (
            self.sensor(uav_name(constants.UAV_GYRO)),
            self.sensor(uav_name(constants.UAV_ACCELEROMETER)),
            self.sensor(uav_name(constants.UAV_ORIENTATION)),
        )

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
        )

    # ------------------------------------------------------------------ stepping
    def _contact_flags(self) -> int:
        """Update contact counts from the contact sensors; return their flag bits."""
        sd = self._sensordata
        flags = 0
        tree = sd[self._tree_span] > 0.0
        if tree.any():
            flags |= _TREE
        self._tree_steps += tree
        self._tree_events += tree & ~self._tree_prev
        self._tree_prev = tree
        ground = bool(sd[self._ground_adr] > 0.0)
        if ground:
            flags |= _GROUND
            self._ground_steps += 1
            self._ground_events += not self._ground_prev
        self._ground_prev = ground
        if self._has_movers:
            mover = sd[self._mover_span] > 0.0
            if mover.any():
                flags |= _MOVER
            self._mover_steps += mover
            self._mover_events += mover & ~self._mover_prev
            self._mover_prev = mover
        self._in_contact = bool(flags)
        return flags

    def _clear_contacts(self) -> None:
        self._tree_prev[:] = False
        self._mover_prev[:] = False
        self._ground_prev = False
        self._in_contact = False

    def _nofly_flags(self, distances: np.ndarray) -> int:
        inside = distances < 0.0
        self._nofly_steps += inside
        self._nofly_events += inside & ~self._nofly_prev
        self._nofly_prev = inside
        self._in_nofly = bool(inside.any())
        return _NO_FLY if self._in_nofly else 0

    def step(self, n: int = 1) -> StepStatus:
        """Run ``n`` physics steps; return the flags raised in any of them.

        Args:
            n: Number of physics steps (>= 1); ``n * timestep`` seconds pass.

        Returns:
            The OR of the per-step flags, with ``diverged`` set when the physics diverged
            during (or before) this call; once diverged, nothing more is stepped.

        Raises:
            ValueError: For ``n < 1``.

        """
        if n < 1:
            raise ValueError(f"n: {n} must be >= 1")
        if self._divergence:
            return _DIVERGED
        model, data = self.model, self.data
        sd = self._sensordata
        nofly = self._nofly_span
        qpos = self._qpos
        a = self._qadr
        lo, hi = self._lower, self._upper
        movers = self._has_movers
        has_nofly = self._has_nofly
        step = mujoco.mj_step
        flags = 0
        for _ in range(n):
            step(model, data)
            if movers:
                self._mocap_pos[self._mocap_ids] = self.scene.mover_centers(data.time)
            if data.ncon:
                flags |= self._contact_flags()
            elif self._in_contact:
                self._clear_contacts()
            if has_nofly and (self._in_nofly or min(sd[nofly].tolist()) < 0.0):
                flags |= self._nofly_flags(sd[nofly])
            x, y, z = qpos[a : a + 3].tolist()
            out = not (lo[0] <= x <= hi[0] and lo[1] <= y <= hi[1] and lo[2] <= z <= hi[2])
            if out and math.isfinite(x + y + z):  # a non-finite state is divergence
                flags |= _OUT
                self._out_steps += 1
                self._out_events += not self._out_prev
            self._out_prev = out
        self._steps += n
        diverged = self._check_divergence()
        if not flags and not diverged:
            return _CLEAR
        return StepStatus(
            tree_contact=bool(flags & _TREE),
            ground_contact=bool(flags & _GROUND),
            mover_contact=bool(flags & _MOVER),
            no_fly=bool(flags & _NO_FLY),
            out_of_bounds=bool(flags & _OUT),
            diverged=diverged,
        )

    def _check_divergence(self) -> bool:
        """Detect a new MuJoCo warning or a non-finite state; remember why.

        MuJoCo itself checks ``qpos``, ``qvel`` and ``qacc`` for NaN, infinity and huge
        values every step and counts a warning; the position is checked here as well.
        """
        warnings = self._warning_numbers
        if warnings.tolist() != self._warnings:
            names = [mujoco.mjtWarning(i).name for i in range(len(warnings)) if warnings[i] > 0]
            self._divergence = f"MuJoCo warning {', '.join(names)} at t = {self.data.time:.3f} s"
            return True
        a = self._qadr
        if not math.isfinite(sum(self._qpos[a : a + 3].tolist())):
            self._divergence = f"non-finite state at t = {self.data.time:.3f} s"
            return True
        return False

    def raise_if_diverged(self) -> None:
        """Raise :class:`~apfsa_mj.exceptions.SimulationError` when the physics diverged."""
        if self._divergence:
            raise SimulationError(self._divergence)
