"""The settings of a closed-loop flight, and where they come from.

:class:`FlightConfig` is one frozen dataclass with units; a scene file's ``"flight"``
section fills it in (:func:`scene_flight_config`), the CLI's flags after that.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

from apfsa_mj.config import apply_overrides, require
from apfsa_mj.flight.guidance import GuidanceConfig
from apfsa_mj.flight.reference import ReferenceConfig
from apfsa_mj.flight.tracking import TrackerConfig
from apfsa_mj.planners import get_spec, require_reactive
from apfsa_mj.scene import Scene
from controllers import PDGains

MODES = ("guide", "track")


@dataclass(frozen=True)
class FlightConfig:
    """Settings of a closed-loop flight.

    Attributes:
        mode: ``"guide"`` (online potential-field guidance from the measured state;
            APF and APF-SA only) or ``"track"`` (fly the planner's path).
        timestep: Physics timestep [s], in ``[MIN_TIMESTEP_S, 0.005]`` (the physics at
            200 Hz to 10 kHz: a smaller step would make a control step, and a stop
            request, wait on millions of physics steps).
        control_rate_hz: Rate of the PD controller [Hz], >= ``MIN_CONTROL_RATE_HZ``; a
            multiple of it must divide the physics rate.
        guidance_rate_hz: Rate of the guidance [Hz]; must divide the control rate.
        goal_tolerance_m: The goal is reached within this distance [m] ...
        goal_speed_mps: ... and below this speed [m/s].
        time_limit_s: Simulated-time limit [s], at most ``MAX_TIME_LIMIT_S``; 0 chooses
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
        min_agl_m: The floor: the UAV centre keeps at least this height above the
            ground [m] (0: no floor beyond the ground). Planning sees it as the floor of
            its flight box and the field planners are repelled by it
            (:attr:`apfsa_mj.scene.Scene.floor_m`); guidance brakes any descent to stop
            above it (with ``guidance.safe_clearance_m`` in reserve) and climbs back
            when below. A start or a goal lower than the floor lowers it to theirs.
            Over a scene's terrain the floor is above the terrain beneath the UAV:
            planning and guidance see the terrain raised by it (lowered to what the
            start's and the goal's clearances allow,
            :func:`apfsa_mj.flight.view.terrain_lift`), so paths keep off the slopes
            and field guidance follows the terrain at least this high.
        floor_tolerance_m: A flight whose UAV centre sinks more than this below the floor
            [m] ends as ``below minimum height`` (it cannot keep the floor).
        air_density: Air density for the power estimate [kg/m^3].
        figure_of_merit: Rotor figure of merit for the power estimate (0, 1].
        guidance: Guidance settings.
        reference: The reference generator between guidance and the PD (jerk-limited by
            default, ``reference.mode="direct"`` for the guidance's target as it is).
        tracker: Path-tracking settings (``mode="track"``); its cruise speed is capped
            at the scene's ``speed.max``.
        gains: PD gains.
    """

    MIN_TIMESTEP_S: ClassVar[float] = 1e-4
    MIN_CONTROL_RATE_HZ: ClassVar[float] = 10.0
    MAX_TIME_LIMIT_S: ClassVar[float] = 1e6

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
    min_agl_m: float = 2.0
    floor_tolerance_m: float = 0.5
    air_density: float = 1.225
    figure_of_merit: float = 0.6
    guidance: GuidanceConfig = field(default_factory=GuidanceConfig)
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    gains: PDGains = field(default_factory=PDGains)

    def __post_init__(self) -> None:
        require(self.mode in MODES, f"mode: {self.mode!r} must be one of {', '.join(MODES)}")
        require(
            self.MIN_TIMESTEP_S <= self.timestep <= 0.005,
            f"timestep: {self.timestep} must be in [{self.MIN_TIMESTEP_S:g}, 0.005] s "
            "(the physics at 200 Hz to 10 kHz)",
        )
        require(
            self.control_rate_hz >= self.MIN_CONTROL_RATE_HZ,
            f"control_rate_hz: {self.control_rate_hz} must be >= "
            f"{self.MIN_CONTROL_RATE_HZ:g} Hz",
        )
        require(self.guidance_rate_hz > 0, f"guidance_rate_hz: {self.guidance_rate_hz} must be > 0")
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
        require(
            0 <= self.time_limit_s <= self.MAX_TIME_LIMIT_S,
            f"time_limit_s: {self.time_limit_s} must be in [0, {self.MAX_TIME_LIMIT_S:g}] s",
        )
        require(self.rotor_radius_m >= 0, "rotor_radius_m must be >= 0")
        require(self.safety_margin_m >= 0, f"safety_margin_m: {self.safety_margin_m} must be >= 0")
        require(self.mover_horizon_s >= 0, f"mover_horizon_s: {self.mover_horizon_s} must be >= 0")
        require(
            math.isfinite(self.min_agl_m) and self.min_agl_m >= 0,
            f"min_agl_m: {self.min_agl_m} must be >= 0",
        )
        require(
            math.isfinite(self.floor_tolerance_m) and self.floor_tolerance_m > 0,
            f"floor_tolerance_m: {self.floor_tolerance_m} must be > 0",
        )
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

    def floor(self, scene: Scene) -> float:
        """The floor [m] of a flight through ``scene`` (0 without a floor).

        It is ``min_agl_m``, lowered to the start's or the goal's height where one is
        lower. Over a terrain it is 0: the floor is then a height above the terrain
        beneath the UAV, which planning sees as the terrain raised
        (:func:`apfsa_mj.flight.view.terrain_lift`).
        """
        if self.min_agl_m <= 0 or scene.terrain is not None:
            return 0.0
        return min(self.min_agl_m, float(scene.start_array[2]), float(scene.goal_array[2]))

    def time_limit(self, scene: Scene) -> float:
        """The simulated-time limit for ``scene`` [s]."""
        if self.time_limit_s > 0:
            return self.time_limit_s
        cruise = 0.5 * (scene.speed.min + scene.speed.max)
        return 60.0 + 3.0 * scene.straight_line_length / cruise


def scene_flight_config(scene: Scene, base: FlightConfig | None = None) -> FlightConfig:
    """``base`` (default ``FlightConfig()``) with the scene's ``"flight"`` section applied.

    Raises:
        ConfigError: For a setting the flight does not have or a value it rejects.
    """
    config = base or FlightConfig()
    if not scene.flight_overrides:
        return config
    return apply_overrides(config, scene.flight_overrides, "flight", strict=True)


def check_mode(planner_name: str, mode: str) -> None:
    """Check that planner ``planner_name`` exists and can fly in ``mode``.

    Raises:
        UnknownNameError: For an unknown planner.
        ConfigError: When ``mode="guide"`` is asked of a planner that cannot guide online.
    """
    get_spec(planner_name)
    if mode == "guide":
        require_reactive(planner_name)
