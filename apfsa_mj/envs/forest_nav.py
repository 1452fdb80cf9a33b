"""``apfsa_mj/ForestNav-v0``: fly the quadrotor to the goal through a forest, as a Gymnasium env.

:class:`ForestNavEnv` is the flight of ``apfsa-mj fly`` with the planner's guidance (or
the PD controller) replaced by the agent's actions. Each episode is one
:class:`~apfsa_mj.flight.loop.Flight`: the same MuJoCo world
(:mod:`apfsa_mj.sim.world`), simulation, cascaded PD, disturbances and collision judge
(MuJoCo's contact and distance sensors), with its settings gathered and checked by
:meth:`apfsa_mj.run.spec.RunSpec.build`, so that an episode and a ``fly`` run of the
same scene and seed differ only in who commands.

Scenes
    ``scene=`` a built-in name (``"demo"``, ``"forest:3"``), a family name
    (``"forest"``: ``reset(seed=s)`` draws ``forest:s``), a scene file, or a
    :class:`~apfsa_mj.scene.Scene`.
Seeds
    ``reset(seed=s)`` seeds the episode: the family member, the gusts and the sensor
    noise (as ``fly --seed s``). ``reset()`` without a seed draws the episode's seed
    from the environment's generator (itself seeded by the first seeded reset).
Actions
    ``action="velocity"`` (one step per guidance period, 25 Hz by default),
    ``"velocity_stop"`` (the same with a stop point for the jerk-limited reference) or
    ``"motors"`` (one step per control period, 100 Hz); see
    :mod:`apfsa_mj.envs.actions` and :func:`~apfsa_mj.envs.observation.action_space`.
Observations
    The state relative to the goal, a lidar (``mujoco.mj_multiRay``), optionally the K
    nearest obstacles; flat ``Box`` or ``Dict`` (:mod:`apfsa_mj.envs.observation`).
Reward
    :class:`~apfsa_mj.envs.config.RewardConfig`; its terms are in
    ``info["reward_terms"]``.
End
    ``terminated`` when the flight ends with ``reached goal``, ``collision``,
    ``no-fly violation``, ``left bounds``, ``energy budget exceeded`` or
    ``simulation diverged``; ``truncated`` at its ``time limit``. ``info["end_reason"]``
    is the flight's end reason (:mod:`apfsa_mj.outcomes`, None while it goes on), and
    the final ``info`` also holds every entry of the flight's ``metrics.json`` under its
    own name (``reached``, ``flown_length_m``, ``min_clearance_m``, ``contacts``, ...).
Every step's ``info``
    ``t`` (simulated time of the next guidance tick [s]), ``position`` and ``velocity``
    (the measured state that tick sees [m], [m/s], float64), ``reference_yaw`` [rad] (the
    heading that velocity actions' yaw rate turns; the flight's jerk-limited heading
    reference follows it),
    ``distance_to_goal_m`` (true), ``scene``, ``seed``, ``step``, ``end_reason``,
    ``reward_terms``.
Rendering and recording
    ``render_mode="rgb_array"``: :meth:`render` gives the project's cameras
    (``camera="side-by-side" | "chase" | "overview"``). ``record_dir=PATH`` writes each
    finished episode as a run folder like ``fly``'s (``metrics.json``,
    ``trajectory.csv``, ``run.rrd``, ``scene.json``, ``plan.json``; ``video.mp4`` with
    ``record_video=True``) under ``PATH/episode-NNNN_<scene>_s<seed>/``.
"""

from __future__ import annotations

import dataclasses
import math
import re
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np

from apfsa_mj import outcomes
from apfsa_mj.config import apply_overrides
from apfsa_mj.envs.actions import HoldGuidance, MotorCommand, VelocityCommand
from apfsa_mj.envs.config import VELOCITY_ACTIONS, EnvConfig, ObservationConfig, RewardConfig
from apfsa_mj.envs.observation import (
    action_space,
    nearest_obstacles,
    observation_dict,
    observation_layout,
    observation_space,
    write_state_part,
)
from apfsa_mj.exceptions import ApfsaError, ConfigError
from apfsa_mj.flight.loop import Flight
from apfsa_mj.flight.result import FlightResult
from apfsa_mj.planners.base import PlanResult
from apfsa_mj.run.spec import RunSpec, check_scene_sections, resolve_checked_scene
from apfsa_mj.scenarios import FAMILIES
from apfsa_mj.scene import Scene, disturbances_from_dict
from apfsa_mj.scene.disturbances import Disturbances
from apfsa_mj.sim.divergence import captured_warnings
from apfsa_mj.sim.lidar import Lidar, LidarConfig
from apfsa_mj.sim.rendering import CAMERA_LAYOUTS, FrameRenderer, VideoConfig
from controllers.vehicle import STATE_POSITION, STATE_QUATERNION, STATE_VELOCITY, VehicleParams

__all__ = ["ENV_ID", "POLICY_LABEL", "ForestNavEnv"]

ENV_ID = "apfsa_mj/ForestNav-v0"
# The planner name of an episode's metrics: a policy flies it, not a registered planner.
POLICY_LABEL = "policy"
# The planner whose settings RunSpec checks (its stepper is the expert's default).
_SPEC_PLANNER = "apfsa"
# End reasons that end an episode as truncated rather than terminated.
_TRUNCATING = (outcomes.TIME_LIMIT,)
_MAX_SEED = 2**31 - 1


def _merged(base: Any, value: Any, where: str) -> Any:
    """``value`` as a dataclass of ``base``'s type: itself, or a mapping applied to ``base``."""
    if value is None:
        return base
    if isinstance(value, type(base)):
        return value
    if isinstance(value, Mapping):
        # Tuple settings (the lidar's elevations) are given whole; the rest by name or
        # dotted path, coerced as --set values are.
        whole = {
            k: tuple(v) for k, v in value.items()
            if isinstance(getattr(base, k, None), tuple) and isinstance(v, (list, tuple))
        }
        rest = {k: v for k, v in value.items() if k not in whole}
        merged = dataclasses.replace(base, **whole) if whole else base
        return apply_overrides(merged, rest, where) if rest else merged
    raise ConfigError(
        f"{where}: expected a {type(base).__name__} or a mapping of its settings, "
        f"got {type(value).__name__}"
    )


def _no_plan(scene: Scene, seed: int) -> PlanResult:
    """The plan of an episode: none (the policy flies online); reported in the metrics."""
    start = scene.start_array.reshape(1, 3)
    return PlanResult(
        planner=POLICY_LABEL,
        success=False,
        reason="no offline plan: a policy flies the episode",
        waypoints=start,
        times=np.zeros(1),
        planning_time_s=0.0,
        energy_j=0.0,
        seed=seed,
    )


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "-", text).strip("-") or "scene"


class ForestNavEnv(gymnasium.Env[Any, np.ndarray]):
    """Fly the quadrotor to the goal; see the module docstring.

    Args:
        scene: A built-in scene name, a family name, a scene file, or a Scene.
        action: ``"velocity"``, ``"velocity_stop"`` or ``"motors"`` (default:
            ``config``'s).
        observation: ``"flat"`` or ``"dict"`` (default: ``config``'s).
        lidar: A :class:`~apfsa_mj.sim.lidar.LidarConfig` or a mapping of its settings.
        nearest_obstacles: K nearest obstacles to observe (0: none).
        reward: A :class:`~apfsa_mj.envs.config.RewardConfig` or a mapping of its weights.
        config: The environment's settings as one :class:`~apfsa_mj.envs.config.EnvConfig`
            (or a mapping of dotted settings), before the arguments above.
        disturbances: The episodes' disturbances, seeded by ``reset(seed=...)``: a
            :class:`~apfsa_mj.scene.disturbances.Disturbances` replaces the scene's; a
            mapping in the scene file's form (``{"wind": {"mean": [3, 0, 0], "gust":
            1.0}, "motor_faults": [{"motor": 0, "thrust_scale": 0.7}]}``) changes only
            the parts it names of each scene's own section.
        flight: Flight settings by name or dotted path (``{"time_limit_s": 60,
            "gains.kp_xy": 5}``), applied after the scene file's ``"flight"`` section,
            as ``fly --flight-set``; ``mode`` is not one (the policy guides).
        label: The ``planner`` of the episodes' metrics (default ``"policy"``).
        render_mode: None or ``"rgb_array"``.
        camera: Camera layout of :meth:`render`: ``"chase"``, ``"overview"`` or
            ``"side-by-side"``.
        render_size: ``(width, height)`` of one camera view [px].
        record_dir: Write each finished episode's run folder under this folder.
        record_video: Also render ``video.mp4`` into each run folder.

    Raises:
        ConfigError: For a bad scene, setting or output folder (before any episode).
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 25}  # noqa: RUF012

    def __init__(
        self,
        scene: str | Scene = "demo",
        *,
        action: str | None = None,
        observation: str | None = None,
        lidar: LidarConfig | Mapping[str, Any] | None = None,
        nearest_obstacles: int | None = None,
        reward: RewardConfig | Mapping[str, Any] | None = None,
        config: EnvConfig | Mapping[str, Any] | None = None,
        disturbances: Disturbances | Mapping[str, Any] | None = None,
        flight: Mapping[str, Any] | None = None,
        label: str = POLICY_LABEL,
        render_mode: str | None = None,
        camera: str = "chase",
        render_size: tuple[int, int] = (640, 480),
        record_dir: str | Path | None = None,
        record_video: bool = False,
    ) -> None:
        cfg = _merged(EnvConfig(), config, "config")
        observe = cfg.observe
        observe = dataclasses.replace(
            observe,
            lidar=_merged(observe.lidar, lidar, "lidar"),
            nearest_obstacles=(
                observe.nearest_obstacles if nearest_obstacles is None else nearest_obstacles
            ),
        )
        self.config: EnvConfig = dataclasses.replace(
            cfg,
            action=cfg.action if action is None else action,
            observation=cfg.observation if observation is None else observation,
            observe=ObservationConfig(**{
                f.name: getattr(observe, f.name) for f in dataclasses.fields(observe)
            }),
            reward=_merged(cfg.reward, reward, "reward"),
        )
        self._lean = self.config.step_info == "lean"
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(f"render_mode: {render_mode!r} must be None or 'rgb_array'")
        if camera not in CAMERA_LAYOUTS:
            raise ConfigError(f"camera: {camera!r} must be one of {', '.join(CAMERA_LAYOUTS)}")
        width, height = render_size
        self.video_config = VideoConfig(width=int(width), height=int(height), layout=camera)
        self.render_mode = render_mode
        self.label = label
        self._family, self._fixed = self._scene_source(scene)
        prototype = self._fixed if self._fixed is not None else self._family_member(0)
        if disturbances is not None and not isinstance(disturbances, (Disturbances, Mapping)):
            raise ConfigError(
                "disturbances: expected a Disturbances or a mapping, got "
                f"{type(disturbances).__name__}"
            )
        self._disturbances = disturbances
        self._flight_overrides = dict(flight or {})
        if "mode" in self._flight_overrides:
            raise ConfigError("flight.mode: not a setting of the environment (the policy guides)")
        self.run_spec = self._spec(prototype, 0)  # checks every setting now
        self._ticks = self._ticks_of(self.run_spec)
        # Frames come one per step: a video of them plays in real time at this rate.
        self.metadata = {**type(self).metadata, "render_fps": round(1.0 / self.step_period_s)}
        self.scene: Scene = self.run_spec.scene
        self._goal_list = [float(v) for v in self.scene.goal]
        self.record_dir = None if record_dir is None else Path(record_dir)
        self.record_video = bool(record_video)
        if self.record_dir is not None:
            from apfsa_mj.outputs.run_folder import prepare_output_folder

            prepare_output_folder(self.record_dir, "record_dir")
        guidance = self.run_spec.flight.guidance
        self.action_space = action_space(self.config, prototype.speed.max, guidance.max_yaw_rate)
        self.observation_space = observation_space(self.config)
        self.layout = observation_layout(self.config)
        self._observation_size = next(reversed(self.layout.values())).stop
        # Read at every step: the action's length, the lidar's and obstacles' parts.
        self._action_size = 7 if self.config.action == "velocity_stop" else 4
        self._lidar_part = self.layout["lidar"]
        self._nearest = self.config.observe.nearest_obstacles
        self._as_dict = self.config.observation == "dict"
        self.flight: Flight | None = None
        self.lidar: Lidar | None = None
        self.episode_seed = 0
        self.episodes = 0
        self.result: FlightResult | None = None
        self._renderer: FrameRenderer | None = None
        self._command: VelocityCommand | MotorCommand | None = None
        self._steps = 0
        self._flown: list[list[float]] = []
        self._warnings: list[str] = []
        self._capture = captured_warnings(self._warnings)
        self._started = 0.0
        self._distance = 0.0
        self._flown_m = 0.0

    # ---------------------------------------------------------------- settings
    @staticmethod
    def _scene_source(scene: str | Scene) -> tuple[str | None, Scene | None]:
        """(family prefix, None) or (None, fixed scene)."""
        if isinstance(scene, Scene):
            check_scene_sections(scene)
            return None, scene
        if not isinstance(scene, str):
            raise ConfigError(
                f"scene: expected a name, a file or a Scene, got {type(scene).__name__}"
            )
        if scene in FAMILIES:
            return scene, None
        return None, resolve_checked_scene(scene)

    def _family_member(self, seed: int) -> Scene:
        assert self._family is not None
        scene = resolve_checked_scene(f"{self._family}:{seed}")
        return scene

    def _spec(self, scene: Scene, seed: int) -> RunSpec:
        return RunSpec.build(
            scene,
            _SPEC_PLANNER,
            seed=seed,
            flight_overrides=self._flight_overrides,
            disturbances=self._scene_disturbances(scene),
        )

    def _scene_disturbances(self, scene: Scene) -> Disturbances | None:
        """The disturbances of an episode of ``scene`` (None: the scene's own)."""
        given = self._disturbances
        if given is None or isinstance(given, Disturbances):
            return given
        section = scene.disturbances.to_dict()
        for part, value in given.items():
            if isinstance(value, Mapping) and isinstance(section.get(part), dict):
                section[part] = {**section[part], **value}
            else:
                section[part] = value
        try:
            return disturbances_from_dict(section)
        except ApfsaError as err:
            raise ConfigError(f"disturbances: {err}") from None

    @property
    def ticks_per_step(self) -> int:
        """Control steps per environment step (a guidance period for velocity actions)."""
        return self._ticks

    def _ticks_of(self, spec: RunSpec) -> int:
        flight = spec.flight
        return flight.control_per_guidance if self.config.action in VELOCITY_ACTIONS else 1

    @property
    def step_period_s(self) -> float:
        """Simulated time of one environment step [s]."""
        return self.ticks_per_step / self.run_spec.flight.control_rate_hz

    # ---------------------------------------------------------------- the API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Start an episode (seeded by ``seed``, else by the environment's generator)."""
        del options
        if seed is not None:
            if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
                raise ConfigError(f"seed: {seed!r} must be an integer >= 0")
            seed = int(seed)
        super().reset(seed=seed)
        episode_seed = seed if seed is not None else int(self.np_random.integers(0, _MAX_SEED))
        self.episode_seed = episode_seed
        scene = self._fixed if self._fixed is not None else self._family_member(episode_seed)
        spec = self._spec(scene, episode_seed)
        previous = self.flight
        if (
            self._fixed is not None
            and previous is not None
            and spec.scene.disturbances == previous.scene.disturbances
        ):
            # The fixed scene with the same disturbances as the last episode's: that
            # episode's scene object, whose world the flight then resets, not rebuilds.
            spec = dataclasses.replace(spec, scene=previous.scene)
        self.run_spec = spec
        self._ticks = self._ticks_of(spec)
        self.scene = scene = spec.scene
        self._goal_list = [float(v) for v in scene.goal]
        cfg = spec.flight
        guidance: VelocityCommand | HoldGuidance
        controller = None
        if self.config.action in VELOCITY_ACTIONS:
            guidance = VelocityCommand(
                yaw=0.0,
                period_s=1.0 / cfg.guidance_rate_hz,
                leash_m=cfg.guidance.reference_leash_m,
                max_speed=scene.speed.max,
            )
            self._command = guidance
        else:
            guidance = HoldGuidance(yaw=0.0)
            period = 1.0 / cfg.control_rate_hz

            def controller(vehicle: VehicleParams) -> MotorCommand:
                command = MotorCommand(vehicle, period)
                self._command = command
                return command

        started = time.perf_counter()
        with captured_warnings() as warnings:
            self.flight = flight = Flight(
                scene,
                self.label,
                _no_plan(scene, episode_seed),
                cfg,
                seed=episode_seed,
                render_size=(self.video_config.width, self.video_config.height),
                guidance=guidance,
                controller=controller,
                # the lidar casts in MuJoCo: a culled world holds what it can see
                sensed_range_m=self.config.observe.lidar.max_range_m,
                # the same scene again (a fixed one): its world, reset, not rebuilt
                reuse=previous.sim if previous is not None else None,
            )
        guidance.yaw = flight.reference[2]
        if self._renderer is not None and (previous is None or flight.sim is not previous.sim):
            # A new world: a new renderer at the next render(). The same world, reset,
            # keeps its renderer (and the forest's tiles it built: about 1 s for region:0).
            self._renderer.close()
            self._renderer = None
        self._warnings = list(warnings)
        self._capture = captured_warnings(self._warnings)  # entered at every step
        self._started = started
        self.lidar = Lidar(flight.sim, self.config.observe.lidar)
        self.result = None
        self._steps = 0
        state = flight.state
        self._flown = [state[STATE_POSITION]]
        self._distance = math.dist(state[STATE_POSITION], scene.goal)
        self._flown_m = flight.flown_m
        return self._observation(), self._info(None, {})

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Fly one step with ``action``; see the module docstring for what comes back."""
        flight = self.flight
        if flight is None:
            raise ConfigError("step() before reset()")
        if flight.end_reason is not None:
            raise ConfigError("step() after the episode ended: call reset()")
        a = np.asarray(action, dtype=float).reshape(-1)
        size = self._action_size
        if a.shape != (size,):
            raise ConfigError(f"action: expected {size} numbers, got shape {np.shape(action)}")
        command = self._command
        if isinstance(command, VelocityCommand):
            values = a.tolist()
            stop = None
            if size == 7:
                bound = self.config.stop_offset_max_m
                stop = [min(max(v, -bound), bound) for v in values[4:7]]
            command.command(values[:3], values[3], stop)
        elif command is not None:
            command.command(a)
        with self._capture:
            reason = flight.advance(self._ticks)
        self._steps += 1
        state = flight.state
        position = state[STATE_POSITION]
        self._flown.append(position)
        finite = math.isfinite(sum(position))
        distance = math.dist(position, self._goal_list) if finite else self._distance
        terms = self._reward_terms(
            reason, self._distance - distance, flight.flown_m - self._flown_m
        )
        self._distance, self._flown_m = distance, flight.flown_m
        reward = float(sum(terms.values()))
        terminated = reason is not None and reason not in _TRUNCATING
        truncated = reason in _TRUNCATING
        if reason is None and self._lean:
            return self._observation(), reward, False, False, {"end_reason": None}
        info = self._info(reason, terms)
        if reason is not None:
            self.result = result = flight.finish(self._warnings, started=self._started)
            self.episodes += 1
            if self.record_dir is not None:
                self._record(result)
            info.update(result.metrics)
        return self._observation(), reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """The project's cameras now (``render_mode="rgb_array"``), ``(H, W, 3)`` uint8."""
        if self.render_mode != "rgb_array":
            return None
        flight = self.flight
        if flight is None:
            raise ConfigError("render() before reset()")
        if self._renderer is None:
            self._renderer = FrameRenderer(flight.sim.model, self.video_config, self.scene,
                                           spec=flight.sim.world.spec)
        return self._renderer.render(flight.sim.data, np.array(self._flown))

    def close(self) -> None:
        """Free the renderer."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()

    # ---------------------------------------------------------------- pieces
    def _observation(self) -> Any:
        flight, lidar = self.flight, self.lidar
        assert flight is not None and lidar is not None
        state = flight.state
        flat = np.empty(self._observation_size, dtype=np.float32)
        write_state_part(flat, flight.measurement(), self._goal_list)
        # The lidar's readings straight into their part of the observation.
        lidar.read(state[STATE_POSITION], state[STATE_QUATERNION], out=flat[self._lidar_part])
        k = self._nearest
        if k:
            flat[self.layout["obstacles"]] = nearest_obstacles(
                self.scene,
                np.array(state[STATE_POSITION]),
                flight.sim.mover_positions(),
                k,
                self.config.observe.obstacle_range_m,
            ).reshape(-1)
        if self._as_dict:
            return observation_dict(flat, self.layout, k)
        return flat

    def _reward_terms(
        self, reason: str | None, progress_m: float, flown_m: float
    ) -> dict[str, float]:
        w = self.config.reward
        return {
            "progress": w.progress * progress_m,
            "energy": -w.energy * flown_m * self.scene.energy.w_per_m,
            "collision": -w.collision if reason == outcomes.COLLISION else 0.0,
            "no_fly": -w.no_fly if reason == outcomes.NO_FLY else 0.0,
            "left_bounds": -w.left_bounds if reason == outcomes.LEFT_BOUNDS else 0.0,
            "goal": w.goal if reason == outcomes.REACHED else 0.0,
        }

    def _info(self, reason: str | None, terms: dict[str, float]) -> dict[str, Any]:
        flight = self.flight
        assert flight is not None
        seen = flight.measurement() if reason is None else flight.state
        command = self._command
        return {
            "t": flight.sim.time,
            "position": np.array(seen[STATE_POSITION]),
            "velocity": np.array(seen[STATE_VELOCITY]),
            "reference_yaw": float(
                command.yaw if isinstance(command, VelocityCommand) else flight.reference[2]
            ),
            "distance_to_goal_m": self._distance,
            "scene": self.scene.name,
            "seed": self.episode_seed,
            "step": self._steps,
            "end_reason": reason,
            "reward_terms": terms,  # made for this step
        }

    def _record(self, result: FlightResult) -> None:
        from apfsa_mj.outputs.run_folder import write_outputs

        assert self.record_dir is not None and self.flight is not None
        base = f"episode-{self.episodes:04d}_{_slug(self.scene.name)}_s{self.episode_seed}"
        folder = self.record_dir / base
        n = 1
        while folder.exists():
            n += 1
            folder = self.record_dir / f"{base}-{n}"
        write_outputs(
            result,
            self.scene,
            self.flight.sim,
            folder,
            video=self.record_video,
            video_config=self.video_config,
        )
