"""Stepping the MuJoCo world: vehicle state, motor commands, movers, and what each step raised.

:class:`Simulation` wraps the compiled model of :mod:`apfsa_mj.sim.world` and its data. It
is, with the other modules of :mod:`apfsa_mj.sim`, the only runtime code that imports
MuJoCo; the controllers get plain arrays (:class:`~controllers.vehicle.VehicleState`, or
the flat 13-float state of :mod:`controllers.vehicle`) and the vehicle's parameters as
read from the compiled model (:func:`~apfsa_mj.sim.vehicle.vehicle_params`).

Each physics step of :meth:`Simulation.step`:

1. advances the physics by ``dt`` (``mujoco.mj_step``), which also evaluates the sensors
   of the world at the start of the step;
2. moves every mover's mocap body to its motion law ``c_k(t)`` at the new time, so that
   the next step (and every reader in between) sees ``mocap_pos == c_k(time)``;
3. has the :class:`~apfsa_mj.sim.monitor.ContactMonitor` read the collision flags from
   the sensors and count them (contacts with trees, the ground and movers, no-fly
   violations, leaving the bounds).

In a culled world (:mod:`apfsa_mj.sim.pool`) each physics step is preceded by the
pool's check of the UAV's position: once the UAV is more than the pool's skin from
where the slots were filled, they are filled again around it, so that the step
collides the UAV with every obstacle it can touch.

After the steps, the :class:`~apfsa_mj.sim.divergence.DivergenceDetector` looks for a new
MuJoCo warning or a non-finite state. Once diverged, :meth:`Simulation.step` reports
``diverged`` and does nothing more: the state is kept as it was (the world disables
MuJoCo's automatic reset), so that a caller can end the run and save what ran.

Disturbances (:mod:`apfsa_mj.scene.disturbances`) act inside the simulation, unknown to the
controller: :attr:`Simulation.vehicle` holds the *nominal* parameters read from the
world's model, and the physics flies a copy with the faults built in
(:func:`~apfsa_mj.sim.vehicle.with_faults`); :meth:`Simulation.set_wind_force` applies the
wind's drag through ``data.xfrc_applied`` at the UAV's centre of mass. A motor lag
(:func:`~apfsa_mj.sim.vehicle.with_motor_lag`) is compiled into the model; the lagging
motors start each reset at the keyframe's hover thrust.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence

import numpy as np

from apfsa_mj import constants
from apfsa_mj.exceptions import SimulationError
from apfsa_mj.scene import Scene
from apfsa_mj.scene.disturbances import Disturbances
from apfsa_mj.sim._mujoco import mujoco
from apfsa_mj.sim.divergence import DivergenceDetector
from apfsa_mj.sim.monitor import ContactMonitor, StepStatus, ViolationCounts, step_status
from apfsa_mj.sim.pool import ObstaclePool
from apfsa_mj.sim.vehicle import uav_mass, vehicle_params, with_faults, with_motor_lag
from apfsa_mj.sim.world import (
    World,
    WorldConfig,
    build_spec,
    build_world,
    compile_spec,
    uav_name,
)
from controllers.vehicle import (
    STATE_BODY_RATES,
    STATE_POSITION,
    STATE_QUATERNION,
    STATE_VELOCITY,
    VehicleParams,
    VehicleState,
)

__all__ = ["Simulation"]


def _shifted(part: slice, offset: int) -> slice:
    """``part`` moved by ``offset`` indices."""
    return slice(part.start + offset, part.stop + offset)


class Simulation:
    """The quadrotor flying through a compiled :class:`~apfsa_mj.sim.world.World`.

    Args:
        world: The compiled world; its sensors must be the ones :mod:`apfsa_mj.sim.world`
            creates (one per obstacle, named by :mod:`apfsa_mj.constants`).
        disturbances: Vehicle faults to build into the simulated vehicle (motor
            faults, payload mass error); the wind is applied by the caller through
            :meth:`set_wind_force` and the noise never reaches the simulation. None:
            the scene's.

    Attributes:
        world: The world (its model stays nominal).
        scene: The world's scene.
        disturbances: The flight's disturbances; their faults are built into :attr:`model`.
        vehicle: The nominal vehicle, the one the controller is given.
        model: The model the physics steps: the world's, or a copy with the faults.
        data: The model's data.
        monitor: The contact / no-fly / bounds monitor of :attr:`data`: per-obstacle
            readings and :meth:`~apfsa_mj.sim.monitor.ContactMonitor.counts`.
        pool: The obstacle pool of a culled world (None for the full world).

    Raises:
        ValueError: When a sensor, actuator or quadrotor element is missing.
        ConfigError: When a motor fault names a motor the vehicle does not have.

    """

    def __init__(self, world: World, disturbances: Disturbances | None = None) -> None:
        self.world = world
        self.scene: Scene = world.scene
        self.disturbances = world.scene.disturbances if disturbances is None else disturbances
        # The controller's vehicle: nominal, read before any fault is applied.
        self.vehicle: VehicleParams = vehicle_params(world.model)
        self.model: mujoco.MjModel = with_faults(world.model, self.disturbances)
        if world.pool is not None and self.model is world.model:
            self.model = copy.deepcopy(world.model)  # the pool writes its slots' geoms
        self.data: mujoco.MjData = mujoco.MjData(self.model)
        model, scene = self.model, self.scene
        self._body_id = int(model.body(uav_name(constants.UAV_BODY)).id)

        # The flat state is the free joint's qpos (position, quaternion) followed by its
        # qvel (world velocity, body rates): the slices of controllers.vehicle, moved to
        # the joint's addresses. state_flat() copies the two runs, _pose and _twist.
        joint = model.joint(uav_name(constants.UAV_FREEJOINT))
        qpos_adr = int(joint.qposadr[0])
        qvel_adr = int(joint.dofadr[0]) - STATE_VELOCITY.start
        self._position = _shifted(STATE_POSITION, qpos_adr)
        self._quaternion = _shifted(STATE_QUATERNION, qpos_adr)
        self._velocity = _shifted(STATE_VELOCITY, qvel_adr)
        self._body_rates = _shifted(STATE_BODY_RATES, qvel_adr)
        self._pose = slice(self._position.start, self._quaternion.stop)
        self._twist = slice(self._velocity.start, self._body_rates.stop)
        self._key = model.key(uav_name(constants.UAV_HOVER_KEY)).id
        motor_ids = [model.actuator(uav_name(name)).id for name in constants.UAV_MOTORS]
        self._motor_ids: slice | np.ndarray = (
            slice(motor_ids[0], motor_ids[0] + 4)
            if motor_ids == list(range(motor_ids[0], motor_ids[0] + 4))
            else np.array(motor_ids)
        )
        self._ctrl_lo = model.actuator_ctrlrange[self._motor_ids, 0].tolist()
        self._ctrl_hi = model.actuator_ctrlrange[self._motor_ids, 1].tolist()
        # Motors with a thrust lag (actuator dynamics) have a thrust state: its address.
        act_adr = [int(model.actuator_actadr[i]) for i in motor_ids]
        self._motor_act = np.array(act_adr, dtype=int) if min(act_adr) >= 0 else None

        sight = None
        if world.sight_model is not None:  # the pool writes its slots there too
            sight_model = copy.deepcopy(world.sight_model)
            sight = (sight_model, mujoco.MjData(sight_model))
            mujoco.mj_kinematics(*sight)
        self.pool: ObstaclePool | None = (
            ObstaclePool(
                model,
                self.data,
                scene,
                world.pool,
                world.config.uav_reach,
                self._body_id,
                sight,
            )
            if world.pool is not None
            else None
        )
        self.monitor = ContactMonitor(model, self.data, scene, self._position, self.pool)
        n_mover = len(scene.moving_spheres)
        self._mocap_ids = np.array(
            [int(model.body(f"{constants.MOVER_PREFIX}{i}").mocapid[0]) for i in range(n_mover)],
            dtype=int,
        )
        if np.any(self._mocap_ids < 0):
            raise ValueError("every mover must be a mocap body")
        self._has_movers = n_mover > 0

        # Cached views into mjData (valid for the lifetime of self.data).
        data = self.data
        self._qpos = data.qpos
        self._qvel = data.qvel
        self._ctrl = data.ctrl
        self._mocap_pos = data.mocap_pos
        self._xfrc = data.xfrc_applied
        self._pose_view = self._qpos[self._pose]
        self._twist_view = self._qvel[self._twist]
        self._divergence = DivergenceDetector(data, self._position)
        self.reset()

    @classmethod
    def from_scene(
        cls,
        scene: Scene,
        config: WorldConfig | None = None,
        disturbances: Disturbances | None = None,
    ) -> Simulation:
        """Build the world of ``scene`` and wrap it (faults: ``disturbances`` or the scene's).

        A motor lag of the disturbances is built into the world's spec before it is
        compiled (:func:`~apfsa_mj.sim.vehicle.with_motor_lag`).
        """
        lag = (scene.disturbances if disturbances is None else disturbances).motor_lag
        if lag == 0.0:
            return cls(build_world(scene, config), disturbances)
        config = config or WorldConfig()
        spec = with_motor_lag(build_spec(scene, config), lag)
        return cls(compile_spec(scene, spec, config), disturbances)

    @property
    def true_mass(self) -> float:
        """Mass of the simulated vehicle [kg] (the nominal one times ``1 + payload error``)."""
        return uav_mass(self.model)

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
        return bool(self._divergence.reason)

    @property
    def divergence(self) -> str:
        """Why the physics diverged (``""`` when it has not)."""
        return self._divergence.reason

    def raise_if_diverged(self) -> None:
        """Raise :class:`~apfsa_mj.exceptions.SimulationError` when the physics diverged."""
        if self._divergence.reason:
            raise SimulationError(self._divergence.reason)

    def reset(self, position: Sequence[float] | None = None, yaw: float = 0.0) -> None:
        """Hover keyframe at ``position`` (default ``scene.start``) with heading ``yaw``.

        Time, counts and divergence are cleared; movers are placed at ``c_k(0)``; the
        motors get the keyframe's hover commands; sensors are evaluated
        (``mj_forward``) so that the readings describe the initial state.

        Args:
            position: Body origin [m].
            yaw: Heading [rad] about world ``z``.

        """
        model, data = self.model, self.data
        mujoco.mj_resetDataKeyframe(model, data, self._key)
        start = self.scene.start if position is None else position
        self._qpos[self._position] = np.asarray(start, dtype=float)
        self._qpos[self._quaternion] = [math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)]
        self._qvel[self._twist] = 0.0
        data.time = 0.0
        if self._has_movers:
            self._mocap_pos[self._mocap_ids] = self.scene.mover_centers(0.0)
        if self._motor_act is not None:  # lagging motors start at the hover thrust
            data.act[self._motor_act] = data.ctrl[self._motor_ids]
        if self.pool is not None:
            self.pool.reset()
            self.pool.fill(float(self._qpos[self._position.start]),
                           float(self._qpos[self._position.start + 1]))
        mujoco.mj_forward(model, data)
        self.monitor.reset()
        self._divergence.reset()

    # ------------------------------------------------------------------ state
    def state(self) -> VehicleState:
        """Return the state: position, velocity (world), quaternion (w, x, y, z), body rates."""
        return VehicleState(
            position=self._qpos[self._position].copy(),
            velocity=self._qvel[self._velocity].copy(),
            quaternion=self._qpos[self._quaternion].copy(),
            angular_velocity=self._qvel[self._body_rates].copy(),
        )

    def state_flat(self) -> list[float]:
        """Return the flat state: 13 floats, sliced by ``controllers.vehicle.STATE_*``.

        Position [m], quaternion (w, x, y, z), world velocity [m/s], body rates [rad/s].
        """
        out: list[float] = self._pose_view.tolist()
        out += self._twist_view.tolist()
        return out

    @property
    def position(self) -> np.ndarray:
        """Body origin [m], a copy."""
        return self._qpos[self._position].copy()

    def qpos(self) -> np.ndarray:
        """Return the full generalised position ``data.qpos`` (a copy, for logging)."""
        return self._qpos.copy()

    # ------------------------------------------------------------------ actuation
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

    # ------------------------------------------------------------------ movers
    @property
    def mover_mocap_ids(self) -> tuple[int, ...]:
        """Mocap index of each moving sphere, in scene order (for replaying a log)."""
        return tuple(self._mocap_ids.tolist())

    def mover_positions(self) -> np.ndarray:
        """Return the mocap positions of the movers [m], shape (K, 3)."""
        return self._mocap_pos[self._mocap_ids].copy()

    # ------------------------------------------------------------------ stepping
    def counts(self) -> ViolationCounts:
        """Per-obstacle violation counts since the last reset (the monitor's snapshot)."""
        return self.monitor.counts()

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
        if self._divergence.reason:
            return step_status(0, diverged=True)
        model, data = self.model, self.data
        movers = self._has_movers
        observe = self.monitor.observe
        step = mujoco.mj_step
        flags = 0
        pool = self.pool
        qpos, ix = self._qpos, self._position.start
        for _ in range(n):
            if pool is not None:
                pool.ensure(float(qpos[ix]), float(qpos[ix + 1]))
            step(model, data)
            if movers:
                self._mocap_pos[self._mocap_ids] = self.scene.mover_centers(data.time)
            flags |= observe()
        return step_status(flags, diverged=self._divergence.check())
