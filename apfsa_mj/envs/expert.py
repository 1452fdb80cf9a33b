"""The expert: APF-SA (or any reactive planner) flying the environment through its actions.

:class:`GuidancePolicy` is the online guidance of ``apfsa-mj fly``
(:class:`~apfsa_mj.flight.guidance.FieldGuidance` over the planner's stepper, in the
scene as planning sees it, :func:`~apfsa_mj.flight.view.planning_view`), turned into the
environment's velocity actions: at each step it feeds the measured position and
velocity of ``info`` to the guidance and answers with its reference velocity and the
yaw rate that turns the environment's heading reference onto the guidance's.
The environment moves its reference position the way the guidance would
(:class:`~apfsa_mj.envs.actions.VelocityCommand`), so the expert flies as ``fly``
does, the same scene and seed giving nearly the same flight.

Within ``final_approach_m`` of the goal the guidance holds the goal, which a velocity
action cannot say; the expert then commands ``approach_gain * (goal - p)`` [m/s]
(capped at the top speed), which brings the UAV to rest at the goal.

With ``action="velocity"`` the expert's reference is a velocity target, while ``fly``'s
guidance also hands its jerk-limited reference a stop point (the farthest point ahead at
which the UAV can still stop short of what it saw): in the paper's forests the two fly
within 1 % of each other, on ``demo``, among its no-fly spheres, the expert flies
farther. With ``action="velocity_stop"`` the expert gives the guidance's stop point as
well (and the goal as the stop point of the final approach), and flies as ``fly`` does.

It is called like any policy, ``action = policy(obs, info)`` after each ``reset`` and
``step``, and starts a new stepper (seeded with the episode's seed) when an episode
starts, so the same harness evaluates it and a learned policy, and its steps can be
recorded as demonstrations.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import gymnasium
import numpy as np

from apfsa_mj.envs.config import VELOCITY_ACTIONS
from apfsa_mj.envs.forest_nav import ForestNavEnv
from apfsa_mj.exceptions import ConfigError
from apfsa_mj.flight.guidance import FieldGuidance
from apfsa_mj.flight.loop import make_guidance
from apfsa_mj.flight.view import planning_view
from apfsa_mj.planners import require_reactive, resolve_params

__all__ = ["GuidancePolicy"]


class GuidancePolicy:
    """An online planner's guidance as a policy of :class:`ForestNavEnv` (velocity actions).

    Args:
        env: The environment (wrappers are looked through); its ``action`` must be
            ``"velocity"``.
        planner: A reactive planner: ``"apfsa"``, ``"apfsa-plus"`` or ``"apf"``.
        overrides: Planner parameter overrides (as ``fly --set``), after the scene
            file's ``"planner"`` section.
        approach_gain: Gain of the final approach [1/s] (> 0).

    Attributes:
        status: The planner's terminal status in this episode (e.g. stuck in a local
            minimum; the expert then hovers), or None.
        escapes: Simulated-annealing escapes started in this episode.

    Raises:
        ConfigError: For an environment that is not a ForestNavEnv with velocity actions,
            a planner that cannot guide online, or a bad override.
    """

    def __init__(
        self,
        env: gymnasium.Env[Any, Any],
        planner: str = "apfsa",
        overrides: Mapping[str, Any] | None = None,
        approach_gain: float = 1.0,
    ) -> None:
        base = env.unwrapped
        if not isinstance(base, ForestNavEnv):
            raise ConfigError(f"GuidancePolicy flies a ForestNavEnv, not {type(base).__name__}")
        if base.config.action not in VELOCITY_ACTIONS:
            raise ConfigError(
                f"GuidancePolicy commands velocity actions; the environment has "
                f"action={base.config.action!r}"
            )
        if base.config.step_info != "full":
            raise ConfigError(
                "GuidancePolicy reads each step's info (the measured state); the "
                f"environment has step_info={base.config.step_info!r}: use 'full'"
            )
        require_reactive(planner)
        if not (math.isfinite(approach_gain) and approach_gain > 0.0):
            raise ConfigError(f"approach_gain: {approach_gain} must be a finite number > 0")
        resolve_params(planner, base.scene, overrides)  # rejects a bad override now
        self.env = base
        self.planner = planner
        self.overrides = dict(overrides or {})
        self.approach_gain = float(approach_gain)
        self._with_stop = base.config.action == "velocity_stop"
        self.status: str | None = None
        self._guidance: FieldGuidance | None = None
        self._period = 0.0  # the episode step [s]: set at each episode start (_start)

    @property
    def escapes(self) -> int:
        """SA escapes started in this episode."""
        return 0 if self._guidance is None else self._guidance.escapes

    def _start(self, info: Mapping[str, Any]) -> FieldGuidance:
        env = self.env
        flight = env.flight
        if flight is None:
            raise ConfigError("reset the environment before asking the policy for an action")
        cfg = dataclasses.replace(env.run_spec.flight, mode="guide")
        view = planning_view(env.scene, cfg)
        guidance = make_guidance(
            view,
            self.planner,
            flight.plan,
            cfg,
            seed=int(info["seed"]),
            overrides=self.overrides,
            yaw=float(info["reference_yaw"]),
        )
        assert isinstance(guidance, FieldGuidance)
        self.status = None
        self._period = env.step_period_s  # the episode's step [s], read at every call
        return guidance

    def __call__(self, obs: Any, info: Mapping[str, Any]) -> np.ndarray:
        """The velocity action ``(vx, vy, vz, yaw_rate)`` for the step after ``info``.

        With ``action="velocity_stop"``, followed by the stop point's offset from the
        measured position, ``(sx, sy, sz)`` [m] (the guidance's stop point; the goal
        in the final approach; the position itself when the planner has stopped).
        """
        del obs  # the guidance reads the measured state of ``info`` (float64)
        if self._guidance is None or info["step"] == 0:
            self._guidance = self._start(info)
        guidance = self._guidance
        position = np.asarray(info["position"], dtype=float)
        g = guidance.update(position, np.asarray(info["velocity"], dtype=float), float(info["t"]))
        if g.status is not None:
            self.status = g.status
        if guidance.holding:
            goal = self.env.scene.goal_array
            velocity = self.approach_gain * (goal - position)
            speed = float(np.linalg.norm(velocity))
            top = self.env.scene.speed.max
            if speed > top:
                velocity *= top / speed
        else:
            velocity = g.velocity
        period = self._period
        yaw_rate = math.remainder(g.yaw - float(info["reference_yaw"]), math.tau) / period
        vx, vy, vz = np.asarray(velocity, dtype=float).tolist()
        if not self._with_stop:
            return np.array([vx, vy, vz, yaw_rate])  # Python floats: float64
        if guidance.holding:
            stop = self.env.scene.goal_array
        elif g.stop_point is not None:
            stop = g.stop_point
        else:
            stop = position
        sx, sy, sz = (stop - position).tolist()
        return np.array([vx, vy, vz, yaw_rate, sx, sy, sz])
