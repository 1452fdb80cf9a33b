"""The expert policy (``apfsa_mj.envs.expert.GuidancePolicy``) against ``apfsa-mj fly``."""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
import pytest

from apfsa_mj import outcomes
from apfsa_mj.envs import ForestNavEnv, GuidancePolicy
from apfsa_mj.exceptions import ConfigError
from apfsa_mj.run.fly import fly
from apfsa_mj.run.spec import RunSpec
from apfsa_mj.scenarios import get_scene
from apfsa_mj.scene import Cylinder, disturbances_from_dict
from tests.flight import corridor


def expert_episode(env: ForestNavEnv, seed: int, **kwargs: Any) -> tuple[dict[str, Any], int]:
    """Fly one episode with the expert; its final info and step count."""
    policy = GuidancePolicy(env, **kwargs)
    obs, info = env.reset(seed=seed)
    steps = 0
    while True:
        obs, _, terminated, truncated, info = env.step(policy(obs, info))
        steps += 1
        if terminated or truncated:
            return info, steps


@functools.cache
def fly_metrics(name: str) -> dict[str, Any]:
    """``apfsa-mj fly NAME --seed 0``'s metrics (once per scene)."""
    return fly(RunSpec.build(get_scene(name), "apfsa", seed=0)).metrics


# How close the expert's flown length comes to fly's with velocity actions. fly's guidance
# hands the jerk-limited reference stop points (brake short of what it saw ahead, around
# the no-fly spheres) that a velocity action cannot carry: seed 0, with the heading
# reference and the lag-robust attitude gains, the expert flies demo 2.6 % (153.7 m
# against 149.9 m), forest:0 0.2 %, forest:1 0.4 % and forest:2 4.5 % (278.7 m against
# 266.6 m) longer (before them, demo 11 %, the forests within 1 %). With velocity_stop
# actions the expert gives the stop points too: within 1 % everywhere.
LENGTH_TOLERANCE = {"demo": 0.15, "forest:0": 0.05, "forest:1": 0.05, "forest:2": 0.05}


CASES = [(name, action) for action in ("velocity_stop", "velocity") for name in LENGTH_TOLERANCE]


@pytest.mark.parametrize(("name", "action"), CASES)
def test_expert_reaches_the_goal_as_fly_does(name: str, action: str) -> None:
    info, _ = expert_episode(ForestNavEnv(name, action=action), seed=0)
    flown = fly_metrics(name)
    assert info["end_reason"] == outcomes.REACHED == flown["end_reason"]
    assert info["contacts"]["total_events"] == 0 and not info["collided"]
    assert info["no_fly_violations"]["total_events"] == 0
    tolerance = 0.01 if action == "velocity_stop" else LENGTH_TOLERANCE[name]
    assert info["flown_length_m"] == pytest.approx(flown["flown_length_m"], rel=tolerance)


def test_expert_through_a_family_and_with_sensor_noise_follows_fly() -> None:
    noisy = disturbances_from_dict({"noise": {"position": 0.05, "velocity": 0.05}})
    scene = corridor(cylinders=(Cylinder(center=(30.0, 10.5), radius=1.5, height=10.0),),
                     disturbances=noisy)
    # The direct reference (the guidance's target as it is), so that the first
    # reference is the first guidance tick's target.
    direct = {"reference.mode": "direct"}
    env = ForestNavEnv(scene, flight=direct)
    info, _ = expert_episode(env, seed=3, planner="apfsa-plus")
    flown = fly(RunSpec.build(scene, "apfsa-plus", seed=3, flight_overrides=direct))
    assert info["reached"] and flown.reached
    assert info["flown_length_m"] == pytest.approx(flown.metrics["flown_length_m"], rel=0.01)
    # The first guidance tick sets the reference at the measured position: the expert
    # saw the very noise sample that fly's guidance saw.
    assert env.result is not None
    mine, theirs = env.result.log.ref_position[0], flown.log.ref_position[0]
    np.testing.assert_array_equal(mine, theirs)
    assert not np.array_equal(theirs, scene.start)  # it is noisy


def test_expert_restarts_with_each_episode() -> None:
    env = ForestNavEnv("forest")
    first, steps = expert_episode(env, seed=1)
    assert first["reached"] and first["scene"] == "forest:1"
    again, steps_again = expert_episode(env, seed=1)
    assert steps_again == steps
    assert again["flown_length_m"] == first["flown_length_m"]


def test_expert_commands_a_velocity_and_yaw_rate_within_the_action_space() -> None:
    env = ForestNavEnv(corridor())
    policy = GuidancePolicy(env)
    obs, info = env.reset(seed=0)
    for _ in range(40):
        action = policy(obs, info)
        assert action.shape == (4,)
        assert np.all(np.abs(action) <= env.action_space.high + 1e-9)
        obs, _, _, _, info = env.step(action)
    assert np.linalg.norm(info["velocity"]) > 1.0  # it flies towards the goal
    assert policy.status is None and policy.escapes == 0


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"planner": "rrtstar"}, "cannot guide online"),
        ({"planner": "nope"}, "nope"),
        ({"overrides": {"no_such_parameter": 1}}, "no_such_parameter"),
        ({"approach_gain": 0.0}, "approach_gain"),
    ],
)
def test_bad_expert_settings(kwargs: dict[str, Any], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        GuidancePolicy(ForestNavEnv(corridor()), **kwargs)


def test_expert_needs_velocity_actions() -> None:
    with pytest.raises(ConfigError, match="velocity"):
        GuidancePolicy(ForestNavEnv(corridor(), action="motors"))


def test_expert_needs_the_full_step_info() -> None:
    with pytest.raises(ConfigError, match="step_info='lean': use 'full'"):
        GuidancePolicy(ForestNavEnv(corridor(), config={"step_info": "lean"}))
