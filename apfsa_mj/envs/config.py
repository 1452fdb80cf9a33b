"""The settings of the environment: actions, observations, reward (frozen, with units).

:class:`EnvConfig` gathers them; :class:`~apfsa_mj.envs.forest_nav.ForestNavEnv` takes
its fields as keyword arguments (``gymnasium.make("apfsa_mj/ForestNav-v0", action=...,
reward={"collision": 50.0}, lidar={"azimuths": 32})``), a mapping being applied to the
defaults by name or dotted path (:func:`apfsa_mj.config.apply_overrides`). The flight's
own settings (rates, gains, goal tolerance, time limit) and the disturbances come from
the run specification (:class:`apfsa_mj.run.spec.RunSpec`), as for ``apfsa-mj fly``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from apfsa_mj.config import require
from apfsa_mj.sim.lidar import LidarConfig

__all__ = [
    "ACTIONS",
    "OBSERVATIONS",
    "VELOCITY_ACTIONS",
    "EnvConfig",
    "ObservationConfig",
    "RewardConfig",
]

ACTIONS = ("velocity", "velocity_stop", "motors")
# The action modes that command the reference velocity (one step per guidance period).
VELOCITY_ACTIONS = ("velocity", "velocity_stop")
OBSERVATIONS = ("flat", "dict")

STEP_INFOS = ("full", "lean")
"""What ``info`` a step returns while the episode goes on: everything, or only the
end reason (the final step's info is always full, with ``fly``'s metrics)."""


@dataclass(frozen=True)
class RewardConfig:
    """Weights of the reward terms; each term is reported in ``info["reward_terms"]``.

    The reward of a step is

    ``progress * (d_before - d_after) - energy * E_step - collision * [contact]
    - no_fly * [no-fly violation] - left_bounds * [left the bounds] + goal * [reached]``

    with ``d`` the UAV's distance to the goal [m] and ``E_step = w_per_m * ds`` the
    paper's energy (eq. 5) of the ``ds`` metres flown in the step [J].

    Attributes:
        progress: Reward per metre of progress towards the goal [1/m].
        energy: Cost per joule of the paper's energy [1/J] (0.001: 0.04 per metre at
            the default 40 J/m).
        collision: Penalty of a contact with a tree, the ground or a moving sphere
            (from MuJoCo's contact sensors), which ends the episode.
        no_fly: Penalty of entering a no-fly sphere, which ends the episode.
        left_bounds: Penalty of leaving the scene's bounds, which ends the episode.
        goal: Bonus for reaching the goal.
    """

    progress: float = 1.0
    energy: float = 0.001
    collision: float = 100.0
    no_fly: float = 100.0
    left_bounds: float = 100.0
    goal: float = 100.0

    def __post_init__(self) -> None:
        for name in ("progress", "energy", "collision", "no_fly", "left_bounds", "goal"):
            value = getattr(self, name)
            require(
                isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0,
                f"reward.{name}: {value!r} must be a finite number >= 0",
            )


@dataclass(frozen=True)
class ObservationConfig:
    """What the agent observes besides its state relative to the goal.

    Attributes:
        lidar: The range sensor (:class:`~apfsa_mj.sim.lidar.LidarConfig`).
        nearest_obstacles: ``K``: also observe the ``K`` nearest obstacles (trees,
            no-fly spheres, moving spheres, by clearance), each as its relative position
            [m], its radius [m] and a flag that the slot is filled; 0 for none.
        obstacle_range_m: Obstacles whose surface is farther than this [m] fill no slot.
    """

    lidar: LidarConfig = field(default_factory=LidarConfig)
    nearest_obstacles: int = 0
    obstacle_range_m: float = 30.0

    def __post_init__(self) -> None:
        require(
            isinstance(self.nearest_obstacles, int) and self.nearest_obstacles >= 0,
            f"observation.nearest_obstacles: {self.nearest_obstacles!r} must be an integer >= 0",
        )
        require(
            math.isfinite(self.obstacle_range_m) and self.obstacle_range_m > 0.0,
            f"observation.obstacle_range_m: {self.obstacle_range_m} must be a finite number > 0",
        )


@dataclass(frozen=True)
class EnvConfig:
    """Everything of the environment that is not the flight's or the scene's.

    Attributes:
        action: ``"velocity"``: a reference velocity [m/s] and yaw rate [rad/s] for the
            cascaded PD, one step per guidance period (the level APF-SA guidance
            commands); ``"velocity_stop"``: the same and a stop point, the farthest
            point [m, relative to the measured position of ``info``] the reference
            may fly to and must be able to stop at, which the jerk-limited reference
            brakes towards as it does for ``fly``'s guidance (so the expert flies as
            ``fly`` does); ``"motors"``: the four rotor commands, normalised to
            [-1, 1] over each motor's range, one step per control period.
        observation: ``"flat"`` (one ``Box``) or ``"dict"`` (a ``Dict`` of ``Box`` es).
        observe: The surroundings observed (lidar, nearest obstacles).
        reward: The weights of the reward terms.
        stop_offset_max_m: ``"velocity_stop"``: the largest stop-point offset per axis
            [m] (the action's bound; > 0).
        step_info: ``"full"``: every step's ``info`` carries the measured state, the
            reward terms and the rest (the expert policy reads it); ``"lean"``: only
            ``end_reason`` until the final step, whose ``info`` is full either way.
            Lean steps are for vectorised training: Gymnasium's ``AsyncVectorEnv``
            merges every key of every worker's ``info`` in the main process at every
            step, which costs as much as a step of this environment.
    """

    action: str = "velocity"
    observation: str = "flat"
    observe: ObservationConfig = field(default_factory=ObservationConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    stop_offset_max_m: float = 20.0
    step_info: str = "full"

    def __post_init__(self) -> None:
        require(
            self.action in ACTIONS,
            f"action: {self.action!r} must be one of {', '.join(ACTIONS)}",
        )
        require(
            self.observation in OBSERVATIONS,
            f"observation: {self.observation!r} must be one of {', '.join(OBSERVATIONS)}",
        )
        require(
            self.step_info in STEP_INFOS,
            f"step_info: {self.step_info!r} must be one of {', '.join(STEP_INFOS)}",
        )
        require(
            math.isfinite(self.stop_offset_max_m) and self.stop_offset_max_m > 0.0,
            f"stop_offset_max_m: {self.stop_offset_max_m} must be a finite number > 0",
        )
