"""The closed loop: guidance -> cascaded PD -> MuJoCo, one control step at a time.

A :class:`Flight` is one flight of the quadrotor through a scene, with the physics, the
controller and the guidance each at its own rate. Like dm_control's
``before_step / physics.step / after_step / get_termination``, a control step has three
named parts, and :meth:`Flight.run` loops over them until the flight ends:

1. :meth:`Flight.control_tick`: the guidance tick (every ``control_per_guidance``
   steps) retargets the reference generator (:mod:`apfsa_mj.flight.reference`:
   jerk-limited, or the target as it is), whose reference the PD tracks at every step;
   the motors, the wind, and the step's log row;
2. :meth:`Flight.step`: ``physics_per_control`` MuJoCo steps; the new state;
3. :meth:`Flight.termination`: the end reason, if any, from the step's status, the
   energy flown, the goal, the time limit and the caller's stop requests.

:meth:`Flight.finish` turns the log into the :class:`~apfsa_mj.flight.result.FlightResult`
with its metrics. A flight ends on the first of (texts from :mod:`apfsa_mj.outcomes`):

=====================  =========================================================
end reason             condition
=====================  =========================================================
``reached goal``       within ``goal_tolerance_m`` of the goal and slower than
                       ``goal_speed_mps``
``collision``          a contact sensor (tree, ground or moving sphere) fired
``terrain collision``  the terrain's contact sensor fired (and no other)
``no-fly violation``   a distance sensor to a no-fly sphere went negative
``left bounds``        the UAV centre left the scene's bounds
``below minimum        the UAV centre sank more than ``floor_tolerance_m`` below
height``               the floor (``min_agl_m``, lowered to the start's or goal's
                       height if one is lower)
``energy budget
exceeded``             the flown energy (eq. 5) passed ``W_max``
``time limit``         simulated time passed the limit
``simulation
diverged``             a MuJoCo warning, a non-finite state or motor command
``planner: ...``       the online planner stopped (e.g. stuck, temperature out)
``no plan: ...``       ``mode="track"`` and the planner found no path
``interrupted``        the caller asked to stop (Ctrl-C, SIGTERM)
=====================  =========================================================

The scene's disturbances (:mod:`apfsa_mj.scene.disturbances`) are part of the flight: the
vehicle faults are built into the simulated vehicle, the wind's drag is applied every
control step from the UAV's true velocity, and the guidance and the controller see only
the noisy state. The end reasons, the contact and no-fly flags, the log and the metrics'
clearances use the true state. Everything random is seeded by ``seed``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from apfsa_mj import outcomes
from apfsa_mj.flight.config import FlightConfig
from apfsa_mj.flight.energy import propeller_radius, rotor_power
from apfsa_mj.flight.guidance import FieldGuidance, Guidance, TrackGuidance
from apfsa_mj.flight.log import FlightRecorder, with_terrain
from apfsa_mj.flight.metrics import flight_metrics
from apfsa_mj.flight.quality import flight_quality
from apfsa_mj.flight.reference import make_reference
from apfsa_mj.flight.result import FlightResult, Progress
from apfsa_mj.flight.tracking import PathTracker
from apfsa_mj.flight.view import planning_view, terrain_lift
from apfsa_mj.geometry.terrain import terrain_index
from apfsa_mj.planners import make_reactive_planner, resolve_params
from apfsa_mj.planners.base import PlanResult, ReactivePlanner
from apfsa_mj.planners.potential import PotentialFieldParams
from apfsa_mj.scene import Scene, with_margin
from apfsa_mj.scene.disturbances import DisturbanceGenerator
from apfsa_mj.sim.control_segment import END_MARGIN as _END_MARGIN
from apfsa_mj.sim.control_segment import (
    UNDONE,
    W_FLOOR,
    W_FLOWN,
    W_GOAL,
    W_GOAL_TOL2,
    W_LIMIT,
    W_MAX,
    W_PER_M,
    W_START,
    WATCH,
    ControlSegment,
    control_segment_kernel,
)
from apfsa_mj.sim.monitor import step_status
from apfsa_mj.sim.simulation import Simulation, StepStatus
from apfsa_mj.sim.world import WorldConfig
from controllers import CascadedPD, Controller, cascaded_pd
from controllers.vehicle import (
    STATE_BODY_RATES,
    STATE_POSITION,
    STATE_QUATERNION,
    STATE_VELOCITY,
    VehicleParams,
)

_NO_FLAGS = (0, 0, 0, 0, 0)
_QUIET = step_status(0, diverged=False)  # a physics step that raised nothing


def make_guidance(
    planning_scene: Scene,
    planner: str,
    plan: PlanResult,
    config: FlightConfig,
    *,
    seed: int,
    overrides: Mapping[str, Any] | None,
    yaw: float,
) -> Guidance:
    """The guidance of ``config.mode``: the planner's stepper online, or a path tracker.

    Args:
        planning_scene: The scene as guidance sees it (:func:`planning_view`).
        planner: Registered planner name (``mode="guide"`` builds its stepper).
        plan: The offline plan (``mode="track"`` tracks its waypoints).
        config: Flight settings; the tracker's cruise speed is capped at the scene's
            ``speed.max`` [m/s].
        seed: Seed of the stepper.
        overrides: Planner parameter overrides.
        yaw: Initial heading [rad].

    Raises:
        ConfigError: ``mode="guide"`` with a planner that cannot guide online.
    """
    floor = config.floor(planning_scene) if config.min_agl_m > 0 else None
    if config.mode == "guide":
        stepper = online_planner(planner, planning_scene, config, overrides).stepper(seed)
        jerk_limited = config.reference.mode == "jerk"
        return FieldGuidance(
            stepper, planning_scene, config.guidance, yaw=yaw, floor=floor,
            braking_jerk=min(config.reference.axis_jerk) if jerk_limited else None,
        )
    tracker_cfg = config.tracker
    if tracker_cfg.cruise_speed > planning_scene.speed.max:
        tracker_cfg = dataclasses.replace(tracker_cfg, cruise_speed=planning_scene.speed.max)
    return TrackGuidance(
        PathTracker(plan.waypoints, tracker_cfg), planning_scene.goal_array, config.guidance,
        floor=floor,
    )


def online_planner(
    planner: str, scene: Scene, config: FlightConfig, overrides: Mapping[str, Any] | None
) -> ReactivePlanner:
    """Planner ``planner`` for online guidance of a flight with ``config``.

    Online, a stepper's step is a guidance tick, so its ``max_steps`` (a planning budget:
    400 s of guidance at 50 Hz by default) would end a long flight, over a km-scale
    terrain or against the wind, as ``planner: step budget exhausted`` before the
    flight's own time limit. Unless ``overrides`` set ``max_steps``, it is raised to the
    ticks of the time limit (never lowered), so the time limit is what bounds a flight.
    """
    merged = dict(overrides or {})
    budget = getattr(resolve_params(planner, scene, overrides), "max_steps", None)
    if "max_steps" not in merged and budget is not None:
        ticks = math.ceil(config.time_limit(scene) * config.guidance_rate_hz) + 1
        ticks = min(ticks, PotentialFieldParams.MAX_STEPS)  # over 100 h of guidance at 25 Hz
        if budget < ticks:
            merged["max_steps"] = ticks
    return make_reactive_planner(planner, scene, merged)


def reusable(
    sim: Simulation, scene: Scene, world_config: WorldConfig, disturbances: Any
) -> bool:
    """Whether ``sim`` is the simulation a flight of ``scene`` would build.

    True when it was built from this very scene object (identity: a cheap test that
    never takes two scenes for one), with equal world settings and disturbances.
    """
    return (
        sim.scene is scene
        and sim.world.config == world_config
        and sim.disturbances == disturbances
    )


class Flight:
    """One closed-loop flight of ``scene``: build it, :meth:`run` it, :meth:`finish` it.

    Args:
        scene: The scene (the true one: the simulation, the end reasons, the log).
        planner: Registered planner name.
        plan: The offline plan (tracked in ``mode="track"``; reported in any mode).
        config: Flight settings.
        seed: Seed of the online planner and of everything random in the flight (the
            gusts and the sensor noise of ``scene.disturbances``).
        overrides: Planner parameter overrides.
        planning_scene: The scene as guidance sees it; None computes
            :func:`~apfsa_mj.flight.view.planning_view` (pass the one ``plan`` was made
            in to share its spatial index).
        render_size: ``(width, height)`` [px] of the largest image that will be rendered
            of this flight; the model's offscreen buffer is made at least this big.
        guidance: A guidance to fly with instead of the one of ``config.mode`` and
            ``planner`` (:func:`make_guidance`), e.g. the commands of a policy from
            outside (:mod:`apfsa_mj.envs`); ``planner`` is then only the flight's label.
        controller: Builds the controller (:class:`controllers.base.Controller`) from
            the nominal vehicle of the simulation, instead of the cascaded PD of
            ``config.gains``; e.g. one that gives the rotors a policy's commands.
        sensed_range_m: The world holds every obstacle within this distance [m] of the
            UAV at every step (at least what its own geoms can touch): a range sensor
            cast in MuJoCo (the environment's lidar) needs its range, since a culled
            world (:mod:`apfsa_mj.sim.pool`) holds only the obstacles near the UAV (those
            beyond its reach in sight slots: seen by rays, no collision, no sensor).
        reuse: The simulation of an earlier flight, to fly in again instead of building
            and compiling a new world (an environment's next episode): used when it was
            built from this very ``scene`` object with the same world settings and
            disturbances (:func:`reusable`), else a new one is built. It is reset
            (:meth:`~apfsa_mj.sim.simulation.Simulation.reset`), and the flight is the
            one a new simulation would give (tested); the earlier flight must be over.
        compiled_control: Run the control steps between two guidance ticks in one
            compiled call while nothing happens
            (:class:`~apfsa_mj.sim.control_segment.ControlSegment`: the same flight, bit
            for bit, cheaper per step) where it applies: the cascaded PD, numba present
            and ``APFSA_MJ_JIT`` not ``0``. False: every control step in Python.

    Attributes:
        sim: The simulation.
        end_reason: Why the flight ended (None while it goes on).
        state: The true state of the UAV, 13 floats (the slices of
            :mod:`controllers.vehicle`: ``STATE_POSITION``, ``STATE_QUATERNION``,
            ``STATE_VELOCITY``, ``STATE_BODY_RATES``).
        control_steps: Control steps run.
        flown_m: Length flown so far [m].
        loop_wall_s: Wall time of :meth:`run` [s].
    """

    def __init__(
        self,
        scene: Scene,
        planner: str,
        plan: PlanResult,
        config: FlightConfig,
        *,
        seed: int = 0,
        overrides: Mapping[str, Any] | None = None,
        planning_scene: Scene | None = None,
        render_size: tuple[int, int] = (WorldConfig.render_width, WorldConfig.render_height),
        guidance: Guidance | None = None,
        controller: Callable[[VehicleParams], Controller] | None = None,
        sensed_range_m: float = 0.0,
        reuse: Simulation | None = None,
        compiled_control: bool = True,
    ) -> None:
        cfg = config
        self.scene = scene
        self.planner = planner
        self.plan = plan
        self.config = cfg
        self.seed = seed
        self.overrides = overrides
        width, height = render_size
        world_config = WorldConfig(
            timestep=cfg.timestep,
            render_width=max(WorldConfig.render_width, width),
            render_height=max(WorldConfig.render_height, height),
            sensed_range=sensed_range_m,
        )
        disturbances = scene.disturbances
        if reuse is not None and reusable(reuse, scene, world_config, disturbances):
            self.sim = sim = reuse  # reset below, as a new one would be
        else:
            self.sim = sim = Simulation.from_scene(scene, world_config, disturbances)
        self.disturbance_generator = generator = DisturbanceGenerator(
            disturbances, seed, dt=1.0 / cfg.control_rate_hz
        )
        self._noisy = generator.noise_active
        self._windy = generator.wind_active
        start = scene.start_array
        to_goal = scene.goal_array - start
        yaw = math.atan2(float(to_goal[1]), float(to_goal[0]))
        sim.reset(start.tolist(), yaw=yaw)
        self.controller: Controller = (
            controller(sim.vehicle)
            if controller is not None
            else CascadedPD(sim.vehicle, cfg.gains, period_s=1.0 / cfg.control_rate_hz)
        )
        self.recorder = FlightRecorder(nq=sim.model.nq, n_movers=len(scene.moving_spheres))
        self.time_limit = cfg.time_limit(scene)
        self.end_reason: str | None = None
        if cfg.mode == "track" and not plan.success:
            self.end_reason = outcomes.no_plan(plan.reason)
        if guidance is None:
            view = planning_scene if planning_scene is not None else planning_view(scene, cfg)
            guidance = make_guidance(
                view, planner, plan, cfg, seed=seed, overrides=overrides, yaw=yaw
            )
        self.guidance: Guidance = guidance
        self._physics_per_control = cfg.physics_per_control
        self._control_per_guidance = cfg.control_per_guidance
        self._goal = scene.goal_array.tolist()
        self._goal_tolerance2 = cfg.goal_tolerance_m**2
        self._goal_speed2 = cfg.goal_speed_mps**2
        self._w_per_m = scene.energy.w_per_m
        self._w_max = scene.energy.w_max
        self.flown_m = 0.0
        self._flags = _NO_FLAGS  # the contact, no-fly and bounds flags of the last step
        # Below this height the flight cannot keep its floor (-inf: no floor).
        self._floor_end = (
            cfg.floor(scene) - cfg.floor_tolerance_m if cfg.min_agl_m > 0 else -math.inf
        )
        # The reference generator, and its reference now.
        self.reference_generator = make_reference(cfg.reference, start.tolist(), yaw)
        self._ref_position: list[float] = start.tolist()
        self._terrain_flag = False  # the terrain contact flag of the last step
        self._terrain_rows: list[int] = []  # log rows that carry a terrain contact
        # Over a terrain the floor is a height above it: below this (-inf: no floor).
        terrain = scene.terrain
        self._terrain = terrain_index(scene)  # its height: the terrain's, compiled
        self._agl_floor_end = (
            terrain_lift(with_margin(scene, cfg.safety_margin_m), cfg.min_agl_m)
            - cfg.floor_tolerance_m
            if terrain is not None and cfg.min_agl_m > 0
            else -math.inf
        )
        self._ref_velocity = [0.0, 0.0, 0.0]
        self._ref_yaw = yaw
        self._timestep = sim.timestep
        self._has_movers = bool(scene.moving_spheres)
        self._last_position: list[float] = start.tolist()
        self.control_steps = 0
        self._sim_start = sim.time
        self._control_fault = ""
        self.state: list[float] = sim.state_flat()
        self._seen: list[float] | None = None  # a measurement drawn ahead (measurement())
        self.loop_wall_s = 0.0
        #: The compiled control steps, or None where they do not apply (every step in Python).
        self.segment = self._control_segment() if compiled_control else None

    def _control_segment(self) -> ControlSegment | None:
        """The compiled control steps of this flight, where they fly it as Python does."""
        controller = self.controller
        if (
            # the cascaded PD's own commands (not a subclass's or a wrapper's)
            not isinstance(controller, cascaded_pd.CascadedPD)
            or type(controller).update_flat is not cascaded_pd.CascadedPD.update_flat
            or not controller.compiled
            or control_segment_kernel() is None
        ):
            return None
        segment = ControlSegment(
            self.sim, self.controller, self._physics_per_control, self._control_per_guidance
        )
        watch = segment.watch  # the end tests, with a margin: Python's exact test decides
        watch[W_FLOOR] = self._floor_end
        watch[W_GOAL:W_GOAL + 3] = self._goal
        watch[W_GOAL_TOL2] = self._goal_tolerance2 * (1.0 + _END_MARGIN) + _END_MARGIN
        watch[W_PER_M] = self._w_per_m
        watch[W_MAX] = self._w_max * (1.0 - _END_MARGIN)
        watch[W_START] = self._sim_start
        watch[W_LIMIT] = self.time_limit * (1.0 - _END_MARGIN)
        if self._windy:
            segment.set_wind(*self.disturbance_generator.wind_constants())
        if self._noisy:
            segment.set_attitude_noise(self.disturbance_generator.attitude_noise)
        terrain = self._terrain
        if terrain is not None and self._agl_floor_end > -math.inf:
            segment.set_terrain(terrain.heights_array, terrain.grid_origin_cell,
                                self._agl_floor_end + _END_MARGIN)
        return segment

    # ---------------------------------------------------------------- the named steps
    def control_tick(self) -> str | None:
        """Before the physics step: reference, PD, motors, wind, and the step's log row.

        At a guidance tick the guidance turns the measured state into a new target for
        the reference generator; at every step the PD tracks the generator's reference.

        Returns:
            An end reason when the control ends the flight here (the online planner
            stopped, or the PD gave a non-finite motor command), else None.
        """
        t = self.sim.time
        # What the guidance and the PD see: the true state, or a noisy measurement of it
        # (drawn ahead when measurement() was asked for it).
        seen = self._seen
        if seen is None:
            seen = self.disturbance_generator.measure(self.state) if self._noisy else self.state
        else:
            self._seen = None
        end_reason = None
        if self.control_steps % self._control_per_guidance == 0:
            end_reason = self._guidance_tick(seen, t)
        return self._control(seen, t, end_reason)

    def _guidance_tick(self, seen: list[float], t: float) -> str | None:
        """The guidance's new target for the reference generator; an end reason or None."""
        end_reason = None
        g = self.guidance.update(np.array(seen[STATE_POSITION]), np.array(seen[STATE_VELOCITY]), t)
        self.recorder.guidance_tick(
            t, g.attractive, g.repulsive, g.resultant, g.temperature, g.escape
        )
        finite = (
            math.isfinite(g.yaw)
            and all(map(math.isfinite, np.asarray(g.position, dtype=float).tolist()))
            and all(map(math.isfinite, np.asarray(g.velocity, dtype=float).tolist()))
            and all(map(math.isfinite, seen[STATE_POSITION]))
        )
        if finite:
            self.reference_generator.retarget(t, g, seen[STATE_POSITION])
            self.reference_generator.retarget_yaw(t, g.yaw)
        else:  # a policy's NaN action, a diverged state: the loop has come apart
            self._control_fault = f"non-finite guidance target at t = {t:.3f} s"
            end_reason = outcomes.DIVERGED
        if g.status is not None:
            end_reason = outcomes.planner_stopped(g.status)
        return end_reason

    def _control(self, seen: list[float], t: float, end_reason: str | None) -> str | None:
        """The reference at ``t``, the PD, the motors, the wind and the log row."""
        sim = self.sim
        state = self.state
        ref_p, ref_v, ref_a = self.reference_generator.sample(t)
        ref_yaw, ref_yaw_rate, ref_yaw_accel = self.reference_generator.sample_yaw(t)
        self._ref_yaw = ref_yaw
        self._ref_position = ref_p
        if self._terrain_flag:
            self._terrain_rows.append(len(self.recorder))
        self._ref_velocity = ref_v
        ctrl = self.controller.update_flat(
            seen, ref_p, ref_v, ref_yaw, ref_a, ref_yaw_rate, ref_yaw_accel
        )
        try:
            sim.set_motors(ctrl)
        except ValueError:  # a non-finite command: the loop has come apart
            self._control_fault = f"non-finite motor command at t = {t:.3f} s"
            end_reason = outcomes.DIVERGED
        if self._windy:
            sim.set_wind_force(self.disturbance_generator.wind_force(state[STATE_VELOCITY]))
        self.recorder.control_step(
            t,
            state[STATE_POSITION],
            state[STATE_VELOCITY],
            state[STATE_QUATERNION],
            state[STATE_BODY_RATES],
            sim.motors,
            ref_p,
            ref_v,
            ref_yaw,
            self._flags,
            sim.mover_positions(),
            sim.qpos(),
        )
        return end_reason

    def measurement(self) -> list[float]:
        """The state the guidance and the PD will see at the next :meth:`control_tick`.

        The true state, or with sensor noise a measurement of it, drawn once per
        control step: asking ahead draws the same numbers the tick would have drawn,
        and the tick then uses them.
        """
        if self._seen is None:
            state = self.state
            self._seen = self.disturbance_generator.measure(state) if self._noisy else state
        return self._seen

    @property
    def reference(self) -> tuple[list[float], list[float], float]:
        """The reference of the last control step: position [m], velocity [m/s], yaw [rad]."""
        return self._ref_position, self._ref_velocity, self._ref_yaw

    def step(self) -> StepStatus:
        """The physics: ``physics_per_control`` MuJoCo steps; then the new true state."""
        sim = self.sim
        status = sim.step(self._physics_per_control)
        self.control_steps += 1
        self.state = state = sim.state_flat()
        position = state[STATE_POSITION]
        self.flown_m += math.dist(position, self._last_position)
        self._last_position = position
        self._flags = (
            int(status.tree_contact),
            int(status.ground_contact),
            int(status.mover_contact),
            int(status.no_fly),
            int(status.out_of_bounds),
        )
        self._terrain_flag = status.terrain_contact
        return status

    def termination(
        self, status: StepStatus, stop_requests: Callable[[], int] | None = None
    ) -> str | None:
        """The end reason after a physics step with ``status``, or None to go on.

        In this order: divergence, collision (``terrain collision`` when the terrain is
        all the UAV touched), no-fly violation, leaving the bounds, sinking below the
        floor (more than ``floor_tolerance_m``; over a terrain, below the terrain's lift
        above the ground), the energy of eq. (5) past ``W_max``, the goal reached
        (within the tolerance and below the goal speed), the time limit, and a stop
        request (``stop_requests()`` > 0).
        """
        if status.diverged:
            return outcomes.DIVERGED
        if status.collision:
            if status.terrain_contact and not (
                status.tree_contact or status.ground_contact or status.mover_contact
            ):
                return outcomes.TERRAIN_COLLISION
            return outcomes.COLLISION
        if status.no_fly:
            return outcomes.NO_FLY
        if status.out_of_bounds:
            return outcomes.LEFT_BOUNDS
        if self.state[2] < self._floor_end:  # state[2]: the UAV centre's height z
            return outcomes.BELOW_FLOOR
        terrain = self._terrain
        if terrain is not None and self._agl_floor_end > -math.inf:
            x, y, z = self.state[STATE_POSITION]
            if z - terrain.height(x, y) < self._agl_floor_end:
                return outcomes.BELOW_FLOOR
        if self.flown_m * self._w_per_m > self._w_max:
            return outcomes.ENERGY_EXCEEDED
        state = self.state
        x, y, z = state[STATE_POSITION]
        gx, gy, gz = self._goal
        if (x - gx) ** 2 + (y - gy) ** 2 + (z - gz) ** 2 < self._goal_tolerance2:
            vx, vy, vz = state[STATE_VELOCITY]
            if vx * vx + vy * vy + vz * vz < self._goal_speed2:
                return outcomes.REACHED
        if self.sim.time - self._sim_start >= self.time_limit:
            return outcomes.TIME_LIMIT
        if stop_requests is not None and stop_requests() > 0:
            return outcomes.INTERRUPTED
        return None

    def _stepped(
        self, control_end: str | None, stop_requests: Callable[[], int] | None
    ) -> str | None:
        """The physics step and the end test after a control tick that ended with ``control_end``.

        The final state is logged when the flight ends; nothing is stepped when the
        control ended it.
        """
        if control_end is not None:
            return control_end
        end_reason = self.termination(self.step(), stop_requests)
        if end_reason is not None:
            self._record_final_state()
        return end_reason

    # ---------------------------------------------------------------- compiled steps
    def _can_segment(self) -> bool:
        """Whether the next control steps may be compiled.

        A segment, a quiet state, and the controller's own ``update_flat`` (not one set
        on the instance, e.g. a wrapper).
        """
        segment = self.segment
        return (
            segment is not None
            and segment.available()
            and "update_flat" not in vars(self.controller)
        )

    def _segment_steps(
        self, limit: int, stop_requests: Callable[[], int] | None = None
    ) -> str | None:
        """At most ``limit`` (>= 1) control steps, compiled while they are quiet.

        The guidance tick (when one is due) and the reference run here in Python; the
        compiled call flies the control steps up to the next tick; a step it undid runs
        through the Python path. Ends as the Python loop would (the end reason, the
        final state logged), else None.
        """
        segment = self.segment
        assert segment is not None
        sim = self.sim
        t = sim.time
        state = self.state
        generator = self.disturbance_generator
        per_guidance = self._control_per_guidance
        into = self.control_steps % per_guidance
        count = min(per_guidance - into, limit)
        # What guidance and the PD see now: the true state, or its measurement (drawn
        # ahead by measurement(), or now); the next steps' sensor errors and gusts are
        # read ahead from the random numbers already drawn.
        seen = state
        if self._noisy:
            seen = self._seen if self._seen is not None else generator.measure(state)
        self._seen = None
        errors = generator.noise_ahead(count - 1) if self._noisy else []
        gusts = generator.gusts_ahead(count) if self._windy else None
        if errors is None or (self._windy and gusts is None):
            # A new block of random numbers is drawn within these steps: this one in
            # Python, seeing what it would have seen.
            self._seen = seen if self._noisy else None
            return self._stepped(self.control_tick(), stop_requests)
        if into == 0:
            end_reason = self._guidance_tick(seen, t)
            if end_reason is not None:  # the tick's row, and no step (as control_tick)
                return self._control(seen, t, end_reason)
        per_control, dt = self._physics_per_control, self._timestep
        times = [t]
        for _ in range(count * per_control):  # data.time as MuJoCo adds it up
            times.append(times[-1] + dt)
        reference = self.reference_generator
        references = []
        for k in range(count):
            tk = times[k * per_control]
            p, v, a = reference.sample(tk)
            yaw, yaw_rate, yaw_accel = reference.sample_yaw(tk)
            references.append(
                [*p, *v, *(a if a is not None else (0.0, 0.0, 0.0)),
                 0.0 if a is None else 1.0, yaw, yaw_rate, yaw_accel]
            )
        movers = (
            np.array([self.scene.mover_centers(x) for x in times[1:]])
            if self._has_movers
            else None
        )
        segment.watch[W_FLOWN] = self.flown_m
        kept, code = segment.run(
            np.array(times), np.array(references), self._flags, movers,
            None if gusts is None else np.array(gusts),
            np.array([[0.0] * 12, *errors]) if self._noisy else None,
            seen if self._noisy else None,
        )
        if kept:
            rows = segment.rows[:kept]
            self.recorder.control_rows(rows, segment.qpos_rows[:kept], segment.mover_rows[:kept])
            # The random processes move on, and their statistics, as in Python.
            if gusts is not None:
                wind_force = generator.wind_force
                for velocity in rows[:, 4:7].tolist():
                    wind_force(velocity)
            if self._noisy:  # steps 1.. of the run were measured in the compiled call
                measure = generator.measure
                for r in rows[1:].tolist():
                    measure([*r[1:4], *r[7:11], *r[4:7], *r[11:14]])
            flown, last = self.flown_m, self._last_position
            for position in segment.positions[:kept].tolist():
                flown += math.dist(position, last)
                last = position
            self.flown_m, self._last_position = flown, last
            ref = references[kept - 1]
            self._ref_position, self._ref_velocity, self._ref_yaw = ref[0:3], ref[3:6], ref[10]
            self.control_steps += kept
            self.state = sim.state_flat()
            self._flags = _NO_FLAGS
            self._terrain_flag = False
        end_reason = None
        if code == WATCH:
            end_reason = self.termination(_QUIET, stop_requests)
        elif code == UNDONE:  # that step through the Python path
            # (with noise: the first step's measurement was drawn, the others not)
            if not self._noisy:
                seen = self.state
            elif kept:
                seen = generator.measure(self.state)
            return self._stepped(self._control(seen, sim.time, None), stop_requests)
        elif stop_requests is not None and stop_requests() > 0:
            end_reason = outcomes.INTERRUPTED
        if end_reason is not None:
            self._record_final_state()
        return end_reason

    # ---------------------------------------------------------------- the loop
    def run(
        self,
        progress: Callable[[Progress], None] | None = None,
        stop_requests: Callable[[], int] | None = None,
        *,
        progress_every: int = 250,
    ) -> str:
        """Fly until the flight ends; return the end reason.

        Args:
            progress: Called with a :class:`~apfsa_mj.flight.result.Progress` every
                ``progress_every`` control steps.
            stop_requests: Returns how many times the user asked to stop; polled after
                every control step in Python and after every compiled run of them (at
                most one guidance period), the first request ends the flight as
                ``interrupted``.
            progress_every: Control steps between two progress reports (>= 1).
        """
        loop_start = time.perf_counter()
        end_reason = self.end_reason
        can_segment, segment_steps = self._can_segment, self._segment_steps
        control_tick, stepped = self.control_tick, self._stepped
        while end_reason is None:
            before = self.control_steps
            if can_segment():
                end_reason = segment_steps(progress_every - before % progress_every,
                                           stop_requests)
            else:
                end_reason = stepped(control_tick(), stop_requests)
            if (progress is not None and self.control_steps != before
                    and self.control_steps % progress_every == 0):
                progress(self.progress())
        self.end_reason = end_reason
        self.loop_wall_s = time.perf_counter() - loop_start
        return end_reason

    def advance(self, control_steps: int) -> str | None:
        """Fly at most ``control_steps`` control steps, as :meth:`run` does; stepping from outside.

        For a caller that drives the flight a few steps at a time (an environment's
        ``step``). The wall time adds to :attr:`loop_wall_s`.

        Returns:
            The end reason when the flight ended (then also :attr:`end_reason`), else None.
        """
        start = time.perf_counter()
        end_reason = self.end_reason
        remaining = control_steps
        while remaining > 0 and end_reason is None:
            before = self.control_steps
            if self._can_segment():
                end_reason = self._segment_steps(remaining)
            else:
                end_reason = self._stepped(self.control_tick(), None)
            remaining -= self.control_steps - before  # 0 only when the flight ended
        self.end_reason = end_reason
        self.loop_wall_s += time.perf_counter() - start
        return end_reason

    def _record_final_state(self) -> None:
        """Log the final state, so the log ends where the run ended.

        A non-finite state of a diverged run is left out: the log ends at the last
        finite one.
        """
        state = self.state
        if not math.isfinite(sum(state)):
            return
        sim = self.sim
        if self._terrain_flag:
            self._terrain_rows.append(len(self.recorder))
        self.recorder.control_step(
            sim.time,
            state[STATE_POSITION],
            state[STATE_VELOCITY],
            state[STATE_QUATERNION],
            state[STATE_BODY_RATES],
            sim.motors,
            self._ref_position,
            self._ref_velocity,
            self._ref_yaw,
            self._flags,
            sim.mover_positions(),
            sim.qpos(),
        )

    def progress(self) -> Progress:
        """Where the flight is now."""
        state = self.state
        position = state[STATE_POSITION]
        return Progress(
            self.sim.time,
            self.time_limit,
            math.dist(position, self._goal),
            math.sqrt(sum(v * v for v in state[STATE_VELOCITY])),
        )

    def finish(self, warnings: Sequence[str] = (), started: float | None = None) -> FlightResult:
        """The log and the metrics of the flight (after :meth:`run`).

        Args:
            warnings: MuJoCo's warning texts collected during the flight
                (:func:`~apfsa_mj.sim.simulation.captured_warnings`); the first one is
                added to the divergence reason.
            started: ``time.perf_counter()`` when the run began (before planning), for
                ``metrics.json``'s ``wall_time_s``; None counts from the loop's start.
        """
        cfg = self.config
        sim = self.sim
        log = self.recorder.finish()
        if self.scene.terrain is not None:
            log = with_terrain(log, self.scene.terrain, self._terrain_rows)
        radius = cfg.rotor_radius_m or propeller_radius(sim)
        power = rotor_power(
            log.motor * sim.vehicle.thrust_per_ctrl, radius, cfg.air_density, cfg.figure_of_merit
        )
        total_wall_s = time.perf_counter() - started if started is not None else self.loop_wall_s
        quality = flight_quality(
            log.t, log.position, log.velocity, log.ref_velocity, log.angular_velocity,
            log.motor, sim.vehicle.ctrl_min, sim.vehicle.ctrl_max, self.scene.uav_radius,
        )
        metrics = flight_metrics(
            scene=self.scene,
            log=log,
            plan=self.plan,
            planner=self.planner,
            seed=self.seed,
            config=cfg,
            end_reason=self.end_reason,
            counts=sim.counts(),
            rotor_power_w=power,
            quality=quality,
            divergence=_divergence_text(sim.divergence or self._control_fault, warnings),
            sa_escapes=self.guidance.escapes,
            loop_wall_s=self.loop_wall_s,
            total_wall_s=total_wall_s,
            overrides=dict(self.overrides or {}),
            disturbance_effects={
                **self.disturbance_generator.stats(),
                "nominal_mass_kg": sim.vehicle.mass,
                "true_mass_kg": sim.true_mass,
            },
        )
        return FlightResult(
            metrics=metrics, log=log, plan=self.plan, rotor_power_w=power,
            motor_limits=(sim.vehicle.ctrl_min, sim.vehicle.ctrl_max),
        )


def _divergence_text(reason: str, warnings: Sequence[str]) -> str:
    """The simulation's divergence reason with MuJoCo's first warning text, if any."""
    if not reason or not warnings:
        return reason
    return f"{reason}: {warnings[0].strip()}"
