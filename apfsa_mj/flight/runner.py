"""Closed-loop flight: guidance -> cascaded PD -> MuJoCo, until the run ends.

:func:`fly` is the main job of apfsa-mj. It plans (for the record, and as the path to
track in ``mode="track"``), then flies the quadrotor in MuJoCo with the physics, the
controller and the guidance each at its own rate, and ends the run on the first of:

=====================  =========================================================
end reason             condition
=====================  =========================================================
``reached goal``       within ``goal_tolerance_m`` of the goal and slower than
                       ``goal_speed_mps``
``collision``          a contact sensor (tree, ground or moving sphere) fired
``no-fly violation``   a distance sensor to a no-fly sphere went negative
``left bounds``        the UAV centre left the scene's bounds
``energy budget
exceeded``             the flown energy (eq. 5) passed ``W_max``
``time limit``         simulated time passed the limit
``simulation
diverged``             a MuJoCo warning or a non-finite state
``planner: ...``       the online planner stopped (e.g. stuck, temperature out)
``no plan: ...``       ``mode="track"`` and the planner found no path
``interrupted``        the caller asked to stop (Ctrl-C, SIGTERM)
=====================  =========================================================

Every run returns a :class:`FlightResult` with the log and the metrics; with an output
folder it also writes ``metrics.json``, ``trajectory.csv``, ``run.rrd``, ``video.mp4``,
``plan.json`` and ``scene.json`` (see :func:`write_outputs`).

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
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from apfsa_mj.config import apply_overrides, require
from apfsa_mj.flight.guidance import FieldGuidance, Guidance, GuidanceConfig, TrackGuidance
from apfsa_mj.flight.log import FlightLog, FlightRecorder
from apfsa_mj.flight.tracking import PathTracker, TrackerConfig
from apfsa_mj.outputs.video import VideoConfig
from apfsa_mj.planners import get_spec, make_planner
from apfsa_mj.planners.base import PlanResult
from apfsa_mj.scene import Scene, with_margin
from apfsa_mj.scene.disturbances import DisturbanceGenerator
from controllers import CascadedPD, PDGains

MODES = ("guide", "track")

REACHED_GOAL = "reached goal"
COLLISION = "collision"
NO_FLY = "no-fly violation"
LEFT_BOUNDS = "left bounds"
ENERGY = "energy budget exceeded"
TIME_LIMIT = "time limit"
DIVERGED = "simulation diverged"
INTERRUPTED = "interrupted"


@dataclass(frozen=True)
class FlightConfig:
    """Settings of a closed-loop flight.

    Attributes:
        mode: ``"guide"`` (online potential-field guidance from the measured state;
            APF and APF-SA only) or ``"track"`` (fly the planner's path).
        timestep: Physics timestep [s].
        control_rate_hz: Rate of the PD controller [Hz]; a multiple of it must divide
            the physics rate.
        guidance_rate_hz: Rate of the guidance [Hz]; must divide the control rate.
        goal_tolerance_m: The goal is reached within this distance [m] ...
        goal_speed_mps: ... and below this speed [m/s].
        time_limit_s: Simulated-time limit [s]; 0 chooses
            ``60 + 3 L / ((v_min + v_max) / 2)`` for the straight-line length ``L``.
        rotor_radius_m: Rotor radius for the momentum-theory power estimate [m]; 0 reads
            it from the model's propeller geom.
        safety_margin_m: Clearance [m] that planning and guidance keep beyond the UAV's
            bounding radius (they plan against obstacles inflated by ``uav_radius`` plus
            this); ``metrics.json`` reports the clearance actually flown.
        mover_horizon_s: Planning and guidance see each moving sphere inflated by the
            distance it can travel in this time, ``A |w| tau`` [s]: the inflated sphere
            holds the mover for the next ``tau`` seconds wherever its motion takes it.
        ignore_movers: Plan and guide as if there were no moving spheres (they still fly
            and collide in the simulation): an ablation that shows what reacting to them
            is worth.
        air_density: Air density for the power estimate [kg/m^3].
        figure_of_merit: Rotor figure of merit for the power estimate (0, 1].
        guidance: Guidance settings.
        tracker: Path-tracking settings (``mode="track"``); its cruise speed is capped
            at the scene's ``speed.max``.
        gains: PD gains.
    """

    mode: str = "guide"
    timestep: float = 0.005
    control_rate_hz: float = 100.0
    guidance_rate_hz: float = 25.0
    goal_tolerance_m: float = 1.0
    goal_speed_mps: float = 0.5
    time_limit_s: float = 0.0
    rotor_radius_m: float = 0.0
    safety_margin_m: float = 0.3
    mover_horizon_s: float = 1.0
    ignore_movers: bool = False
    air_density: float = 1.225
    figure_of_merit: float = 0.6
    guidance: GuidanceConfig = field(default_factory=GuidanceConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    gains: PDGains = field(default_factory=PDGains)

    def __post_init__(self) -> None:
        require(self.mode in MODES, f"mode: {self.mode!r} must be one of {', '.join(MODES)}")
        require(0.0 < self.timestep <= 0.005, f"timestep: {self.timestep} must be in (0, 0.005] s")
        require(self.control_rate_hz > 0, f"control_rate_hz: {self.control_rate_hz} must be > 0")
        require(self.guidance_rate_hz > 0,
                f"guidance_rate_hz: {self.guidance_rate_hz} must be > 0")
        ratio = 1.0 / (self.timestep * self.control_rate_hz)
        require(
            ratio >= 1.0 - 1e-9 and abs(ratio - round(ratio)) < 1e-6,
            f"control_rate_hz: {self.control_rate_hz} must divide the physics rate "
            f"{1.0 / self.timestep:g} Hz",
        )
        ratio = self.control_rate_hz / self.guidance_rate_hz
        require(
            ratio >= 1.0 - 1e-9 and abs(ratio - round(ratio)) < 1e-6,
            f"guidance_rate_hz: {self.guidance_rate_hz} must divide control_rate_hz "
            f"{self.control_rate_hz:g}",
        )
        require(self.goal_tolerance_m > 0, "goal_tolerance_m must be > 0")
        require(self.goal_speed_mps > 0, "goal_speed_mps must be > 0")
        require(self.time_limit_s >= 0, f"time_limit_s: {self.time_limit_s} must be >= 0")
        require(self.rotor_radius_m >= 0, "rotor_radius_m must be >= 0")
        require(self.safety_margin_m >= 0, f"safety_margin_m: {self.safety_margin_m} must be >= 0")
        require(self.mover_horizon_s >= 0, f"mover_horizon_s: {self.mover_horizon_s} must be >= 0")
        require(self.air_density > 0, "air_density must be > 0")
        require(0 < self.figure_of_merit <= 1, "figure_of_merit must be in (0, 1]")

    @property
    def physics_per_control(self) -> int:
        """Physics steps per controller update."""
        return round(1.0 / (self.timestep * self.control_rate_hz))

    @property
    def control_per_guidance(self) -> int:
        """Controller updates per guidance tick."""
        return round(self.control_rate_hz / self.guidance_rate_hz)

    def time_limit(self, scene: Scene) -> float:
        """The simulated-time limit for ``scene`` [s]."""
        if self.time_limit_s > 0:
            return self.time_limit_s
        cruise = 0.5 * (scene.speed.min + scene.speed.max)
        return 60.0 + 3.0 * scene.straight_line_length / cruise


@dataclass(frozen=True)
class Progress:
    """What a progress callback is told, every few hundred control steps.

    Attributes:
        sim_time: Simulated time [s].
        time_limit: The run's time limit [s].
        distance_to_goal: Straight distance from the UAV to the goal [m].
        speed: UAV speed [m/s].
    """

    sim_time: float
    time_limit: float
    distance_to_goal: float
    speed: float


@dataclass
class FlightResult:
    """The outcome of :func:`fly`.

    Attributes:
        metrics: The content of ``metrics.json``.
        log: Everything recorded per control step and guidance tick.
        plan: The planner's offline result (the planned path).
        out_dir: Where the files were written (None without an output folder).
        files: Written files by kind (``metrics``, ``trajectory``, ``recording``,
            ``video``, ``plan``, ``scene``).
    """

    metrics: dict[str, Any]
    log: FlightLog
    plan: PlanResult
    out_dir: Path | None = None
    files: dict[str, Path] = field(default_factory=dict)

    @property
    def reached(self) -> bool:
        """Whether the UAV reached the goal."""
        return bool(self.metrics["reached"])

    def show_video(self) -> None:
        """Display the video in a notebook (mediapy)."""
        import mediapy

        from apfsa_mj.outputs.video import configure_ffmpeg

        if "video" not in self.files:
            raise FileNotFoundError("this run has no video (fly with video=True and out_dir)")
        configure_ffmpeg()
        mediapy.show_video(mediapy.read_video(str(self.files["video"])), fps=25)


def _rotor_power(thrusts: np.ndarray, radius: float, density: float, merit: float) -> np.ndarray:
    """Momentum-theory shaft power ``sum_i T_i^1.5 / (FM sqrt(2 rho A))`` [W] per row."""
    area = math.pi * radius * radius
    per_rotor = np.clip(thrusts, 0.0, None) ** 1.5
    return np.sum(per_rotor, axis=1) / (merit * math.sqrt(2 * density * area))


def _make_guidance(
    scene: Scene, planner_name: str, plan: PlanResult, config: FlightConfig, seed: int,
    overrides: Mapping[str, Any] | None, yaw: float,
) -> Guidance:
    if config.mode == "guide":
        planner = make_planner(planner_name, scene, overrides)
        stepper = planner.stepper(seed)  # type: ignore[attr-defined]
        return FieldGuidance(stepper, scene, config.guidance, yaw=yaw)
    tracker_cfg = config.tracker
    if tracker_cfg.cruise_speed > scene.speed.max:
        from dataclasses import replace

        tracker_cfg = replace(tracker_cfg, cruise_speed=scene.speed.max)
    return TrackGuidance(PathTracker(plan.waypoints, tracker_cfg), scene.goal_array,
                         config.guidance)


def planning_view(scene: Scene, config: FlightConfig) -> Scene:
    """The scene as planning and guidance see it.

    Obstacles are inflated, and the bounds shrunk, by the safety margin; moving spheres
    are inflated by their reach over ``mover_horizon_s`` (or dropped when
    ``ignore_movers``).
    """
    view = with_margin(scene, config.safety_margin_m)
    if config.safety_margin_m > 0:
        # Keep the margin from the faces of the bounds too, but never cut off the start
        # or the goal.
        m = config.safety_margin_m
        ends = np.stack([scene.start_array, scene.goal_array])
        lo = np.minimum(scene.lower + m, ends.min(axis=0))
        hi = np.maximum(scene.upper - m, ends.max(axis=0))
        view = dataclasses.replace(view, bounds=(tuple(lo.tolist()), tuple(hi.tolist())))
    if config.ignore_movers:
        return dataclasses.replace(view, moving_spheres=())
    if config.mover_horizon_s > 0 and view.moving_spheres:
        tau = config.mover_horizon_s
        movers = tuple(
            dataclasses.replace(m, radius=m.radius + m.motion.max_speed * tau)
            for m in view.moving_spheres
        )
        view = dataclasses.replace(view, moving_spheres=movers)
    return view


def scene_flight_config(scene: Scene, base: FlightConfig | None = None) -> FlightConfig:
    """``base`` (default ``FlightConfig()``) with the scene's ``"flight"`` section applied.

    Raises:
        ConfigError: For a setting the flight does not have or a value it rejects.
    """
    config = base or FlightConfig()
    if not scene.flight_overrides:
        return config
    return apply_overrides(config, scene.flight_overrides, "flight")


def check_mode(planner_name: str, mode: str) -> None:
    """Raise ConfigError when ``mode="guide"`` is asked of a non-reactive planner."""
    spec = get_spec(planner_name)
    require(
        mode != "guide" or spec.reactive,
        f"planner {planner_name!r} cannot guide online; use mode 'track' "
        "(--mode track) to fly its path",
    )


def fly(
    scene: Scene,
    planner: str = "apfsa",
    *,
    seed: int = 0,
    config: FlightConfig | None = None,
    overrides: Mapping[str, Any] | None = None,
    plan: PlanResult | None = None,
    out_dir: str | Path | None = None,
    video: bool = True,
    video_config: VideoConfig | None = None,
    progress: Callable[[Progress], None] | None = None,
    stop_requests: Callable[[], int] | None = None,
    video_progress: Callable[[int, int], None] | None = None,
) -> FlightResult:
    """Fly ``scene`` with ``planner`` in MuJoCo and measure what happened.

    Args:
        scene: The scene.
        planner: Registered planner name.
        seed: Seed of the planner and of everything random in the run (the gusts and
            the sensor noise of ``scene.disturbances``).
        config: Flight settings; None is ``FlightConfig()`` with the scene's
            ``"flight"`` section applied (:func:`scene_flight_config`). A given config is
            used as it is.
        overrides: Planner parameter overrides.
        plan: A plan computed earlier (skips planning); must be for this scene (and
            its safety margin).
        out_dir: Folder to write the run's files into (created); None writes nothing.
        video: Render ``video.mp4`` (needs ``out_dir``).
        video_config: Video settings (camera layout, size, fps).
        progress: Called with a :class:`Progress` now and then.
        stop_requests: Returns how many times the user asked to stop (Ctrl-C, SIGTERM);
            polled every control step. The first request ends the flight as
            ``interrupted`` and the files of what ran are still written; a further
            request while the video renders closes it with the frames so far.
        video_progress: Called as ``(frames done, frames total)`` while rendering.

    Returns:
        The :class:`FlightResult`.

    Raises:
        UnknownNameError: For an unknown planner.
        ConfigError: For bad settings or overrides, or ``mode="guide"`` with a planner
            that cannot guide online.
    """
    from apfsa_mj.sim.simulation import captured_warnings

    with captured_warnings() as warnings:
        return _fly(scene, planner, seed=seed, config=config, overrides=overrides, plan=plan,
                    out_dir=out_dir, video=video, video_config=video_config,
                    progress=progress, stop_requests=stop_requests,
                    video_progress=video_progress, warnings=warnings)


def _fly(
    scene: Scene,
    planner: str,
    *,
    seed: int,
    config: FlightConfig | None,
    overrides: Mapping[str, Any] | None,
    plan: PlanResult | None,
    out_dir: str | Path | None,
    video: bool,
    video_config: VideoConfig | None,
    progress: Callable[[Progress], None] | None,
    stop_requests: Callable[[], int] | None,
    video_progress: Callable[[int, int], None] | None,
    warnings: list[str],
) -> FlightResult:
    """:func:`fly`, with MuJoCo's warning texts collected in ``warnings``."""
    from apfsa_mj.flight.metrics import flight_metrics
    from apfsa_mj.sim.simulation import Simulation
    from apfsa_mj.sim.world import WorldConfig

    cfg = config if config is not None else scene_flight_config(scene)
    check_mode(planner, cfg.mode)
    wall_start = time.perf_counter()
    planning_scene = planning_view(scene, cfg)
    if plan is None:
        plan = make_planner(planner, planning_scene, overrides).plan(seed)
    disturbances = scene.disturbances
    frame = video_config or VideoConfig()
    world_config = WorldConfig(
        timestep=cfg.timestep,
        render_width=max(WorldConfig.render_width, frame.width),
        render_height=max(WorldConfig.render_height, frame.height),
    )
    sim = Simulation.from_scene(scene, world_config, disturbances)
    generator = DisturbanceGenerator(disturbances, seed, dt=1.0 / cfg.control_rate_hz)
    noisy = generator.noise_active
    windy = generator.wind_active
    start = scene.start_array
    to_goal = scene.goal_array - start
    yaw = math.atan2(float(to_goal[1]), float(to_goal[0]))
    sim.reset(start.tolist(), yaw=yaw)
    controller = CascadedPD(sim.vehicle, cfg.gains, period_s=1.0 / cfg.control_rate_hz)
    recorder = FlightRecorder(nq=sim.model.nq, n_movers=len(scene.moving_spheres))
    time_limit = cfg.time_limit(scene)
    end_reason: str | None = None
    if cfg.mode == "track" and not plan.success:
        end_reason = f"no plan: {plan.reason}"
    guidance = _make_guidance(planning_scene, planner, plan, cfg, seed, overrides, yaw)

    n_phys = cfg.physics_per_control
    n_guid = cfg.control_per_guidance
    goal = scene.goal_array.tolist()
    tol2 = cfg.goal_tolerance_m**2
    slow2 = cfg.goal_speed_mps**2
    w_per_m, w_max = scene.energy.w_per_m, scene.energy.w_max
    flown = 0.0
    flags = (0, 0, 0, 0, 0)
    ref_p = ref_tick = start.tolist()
    ref_v = [0.0, 0.0, 0.0]
    ref_yaw = yaw
    t_tick = 0.0
    last_pos = start.tolist()
    k = 0
    sim_start = sim.time
    loop_start = time.perf_counter()
    state = sim.state_flat()
    control_fault = ""
    while end_reason is None:
        pos = state[0:3]
        t = sim.time
        seen = generator.measure(state) if noisy else state  # what guidance and PD see
        if k % n_guid == 0:
            g = guidance.update(np.array(seen[0:3]), np.array(seen[7:10]), t)
            recorder.guidance_tick(t, g.attractive, g.repulsive, g.resultant, g.temperature,
                                   g.escape)
            ref_tick, ref_v, ref_yaw = g.position.tolist(), g.velocity.tolist(), g.yaw
            ref_p, t_tick = ref_tick, t
            if g.status is not None:
                end_reason = f"planner: {g.status}"
        else:  # the reference moves on with its velocity between guidance ticks
            lag = t - t_tick
            ref_p = [p + v * lag for p, v in zip(ref_tick, ref_v, strict=True)]
        ctrl = controller.update_flat(seen, ref_p, ref_v, ref_yaw)
        try:
            sim.set_motors(ctrl)
        except ValueError:  # a non-finite command: the loop has come apart
            control_fault = f"non-finite motor command at t = {t:.3f} s"
            end_reason = DIVERGED
        if windy:
            sim.set_wind_force(generator.wind_force(state[7:10]))
        recorder.control_step(
            t, pos, state[7:10], state[3:7], state[10:13], sim.motors, ref_p, ref_v,
            ref_yaw, flags, sim.mover_positions(), sim.qpos(),
        )
        if end_reason is not None:
            break
        status = sim.step(n_phys)
        k += 1
        new_pos = sim.state_flat()
        p3 = new_pos[0:3]
        flown += math.dist(p3, last_pos)
        last_pos = p3
        flags = (
            int(status.tree_contact), int(status.ground_contact), int(status.mover_contact),
            int(status.no_fly), int(status.out_of_bounds),
        )
        if status.diverged:
            end_reason = DIVERGED
        elif status.collision:
            end_reason = COLLISION
        elif status.no_fly:
            end_reason = NO_FLY
        elif status.out_of_bounds:
            end_reason = LEFT_BOUNDS
        elif flown * w_per_m > w_max:
            end_reason = ENERGY
        elif (
            sum((a - b) ** 2 for a, b in zip(p3, goal, strict=True)) < tol2
            and sum(v * v for v in new_pos[7:10]) < slow2
        ):
            end_reason = REACHED_GOAL
        elif sim.time - sim_start >= time_limit:
            end_reason = TIME_LIMIT
        elif stop_requests is not None and stop_requests() > 0:
            end_reason = INTERRUPTED
        if progress is not None and k % 250 == 0:
            progress(Progress(sim.time, time_limit, math.dist(p3, goal),
                              math.sqrt(sum(v * v for v in new_pos[7:10]))))
        state = new_pos
        if end_reason is not None and math.isfinite(sum(state)):
            # Record the final state so the log ends where the run ended (a non-finite
            # state of a diverged run is left out: the log ends at the last finite one).
            recorder.control_step(
                sim.time, state[0:3], state[7:10], state[3:7], state[10:13], sim.motors,
                ref_p, ref_v, ref_yaw, flags, sim.mover_positions(), sim.qpos(),
            )
    loop_wall = time.perf_counter() - loop_start
    log = recorder.finish()
    radius = cfg.rotor_radius_m or _prop_radius(sim)
    power = _rotor_power(log.motor * sim.vehicle.thrust_per_ctrl, radius, cfg.air_density,
                         cfg.figure_of_merit)
    counts = sim.counts()
    metrics = flight_metrics(
        scene=scene,
        log=log,
        plan=plan,
        planner=planner,
        seed=seed,
        config=cfg,
        end_reason=end_reason,
        counts=counts,
        rotor_power_w=power,
        divergence=_divergence_text(sim.divergence or control_fault, warnings),
        sa_escapes=getattr(guidance, "escapes", 0),
        loop_wall_s=loop_wall,
        total_wall_s=time.perf_counter() - wall_start,
        overrides=dict(overrides or {}),
        disturbance_effects={
            **generator.stats(),
            "nominal_mass_kg": sim.vehicle.mass,
            "true_mass_kg": sim.true_mass,
        },
    )
    result = FlightResult(metrics=metrics, log=log, plan=plan)
    if out_dir is not None:
        from apfsa_mj.outputs.run_folder import write_outputs

        write_outputs(result, scene, sim, Path(out_dir), video=video,
                      video_config=video_config, video_progress=video_progress,
                      stop_requests=stop_requests)
    return result


def _divergence_text(reason: str, warnings: list[str]) -> str:
    """The simulation's divergence reason with MuJoCo's first warning text, if any."""
    if not reason or not warnings:
        return reason
    return f"{reason}: {warnings[0].strip()}"


def _prop_radius(sim: Any) -> float:
    """Radius of the quadrotor's propeller disc, read from the model [m]."""
    from apfsa_mj import constants
    from apfsa_mj.sim.world import uav_name

    return float(sim.model.geom(uav_name(constants.UAV_PROP_GEOM)).size[0])
