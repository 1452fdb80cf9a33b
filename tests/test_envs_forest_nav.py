"""The Gymnasium environment (``apfsa_mj.envs.forest_nav``): API, seeding, actions, ends."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import warnings
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import apfsa_mj.envs
from apfsa_mj import outcomes
from apfsa_mj.envs import ENV_ID, ForestNavEnv
from apfsa_mj.envs.actions import normalised_to_ctrl
from apfsa_mj.exceptions import ConfigError, OutputError, UnknownNameError
from apfsa_mj.geometry import free_distance
from apfsa_mj.scene import Cylinder, Scene, Sphere
from apfsa_mj.sim.lidar import LidarConfig
from controllers.vehicle import STATE_BODY_RATES, STATE_POSITION, STATE_QUATERNION, STATE_VELOCITY
from tests.flight import corridor

TREE = Cylinder(center=(30.0, 10.0), radius=1.5, height=10.0)
LEVEL = LidarConfig(azimuths=8, elevations_deg=(0.0,), max_range_m=40.0)
GUSTY = {"wind": {"mean": [1.0, 0.5, 0.0], "gust": 1.5},
         "noise": {"position": 0.05, "velocity": 0.05}}


def roll(env: gymnasium.Env[Any, Any], seed: int, actions: np.ndarray) -> list[Any]:
    """Observations, rewards and ends of ``env`` from ``reset(seed)`` under ``actions``."""
    obs, info = env.reset(seed=seed)
    out: list[Any] = [obs.copy()]
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        out += [obs.copy(), reward, terminated, truncated, info["end_reason"]]
        if terminated or truncated:
            break
    return out


def fly_to_end(env: ForestNavEnv, action: np.ndarray, limit: int = 5000) -> list[dict[str, Any]]:
    """Step ``action`` until the episode ends; every step's info (with its end flags)."""
    infos = []
    for _ in range(limit):
        _, _, terminated, truncated, info = env.step(action)
        infos.append({**info, "terminated": terminated, "truncated": truncated})
        if terminated or truncated:
            return infos
    raise AssertionError("the episode did not end")


# ---------------------------------------------------------------- the Gymnasium API
@pytest.mark.parametrize(
    "kwargs",
    [
        {"scene": corridor(cylinders=(TREE,))},
        {"scene": corridor(), "action": "motors"},
        {"scene": corridor(cylinders=(TREE,)), "action": "velocity_stop"},
        {"scene": corridor(spheres=(Sphere(center=(40.0, 14.0, 4.0), radius=2.0),)),
         "observation": "dict", "nearest_obstacles": 3, "action": "motors"},
        {"scene": "paper-local-minimum", "observation": "dict"},
        {"scene": "forest", "nearest_obstacles": 2, "render_mode": "rgb_array",
         "render_size": (64, 48)},
        {"scene": corridor(cylinders=(TREE,)), "config": {"step_info": "lean"}},
    ],
    ids=["corridor", "corridor-motors", "corridor-velocity-stop", "dict-motors-obstacles",
         "paper", "forest-family", "lean-info"],
)
def test_check_env_passes(kwargs: dict[str, Any]) -> None:
    env = ForestNavEnv(**kwargs)
    with warnings.catch_warnings():
        # Gymnasium's advice (normalised velocity bounds, infinite state bounds) is a
        # warning, not a failure; check_env raises on every real violation.
        warnings.simplefilter("ignore", UserWarning)
        check_env(env, skip_render_check=kwargs.get("render_mode") is None)
    env.close()


def test_registered_with_gymnasium() -> None:
    env = gymnasium.make(ENV_ID, scene=corridor(), action="motors")
    assert isinstance(env.unwrapped, ForestNavEnv)
    assert env.unwrapped.config.action == "motors"
    assert env.spec is not None and env.spec.id == "apfsa_mj/ForestNav-v0"
    env.close()
    assert apfsa_mj.envs.ENV_ID in gymnasium.registry


# ---------------------------------------------------------------- seeding
def test_same_seed_and_actions_give_identical_rollouts_with_disturbances() -> None:
    env = ForestNavEnv(corridor(cylinders=(TREE,)), disturbances=GUSTY)
    rng = np.random.default_rng(7)
    actions = rng.uniform(env.action_space.low, env.action_space.high, (60, 4))
    first, again = roll(env, 3, actions), roll(env, 3, actions)
    assert len(first) == len(again)
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a, b)
    other = roll(env, 4, actions)  # the gusts and the noise follow the seed
    assert not np.array_equal(first[1], other[1])


def test_a_fixed_scene_reuses_its_world_and_flies_as_in_a_new_one() -> None:
    """Episodes of a fixed scene fly in the world of the first one, reset rather than
    rebuilt, and give what a new environment gives: after an episode that ended in a
    tree, with a moving sphere, gusts, noise, a motor fault and a motor lag. A family's
    next member gets its own world."""
    from apfsa_mj.scene import MovingSphere, SinusoidMotion

    mover = MovingSphere(center=(20.0, 12.0, 4.0), radius=1.0,
                         motion=SinusoidMotion(direction=(1.0, 0.0, 0.0), amplitude=2.0,
                                               omega=0.5))
    scene = corridor(cylinders=(TREE,), moving_spheres=(mover,))
    disturbances = {**GUSTY, "motor_faults": [{"motor": 1, "thrust_scale": 0.9}],
                    "motor_lag": 0.02}
    into_tree = np.tile([2.5, 0.0, 0.0, 0.0], (400, 1))
    rng = np.random.default_rng(3)
    wander = rng.uniform(-1.5, 1.5, (80, 4))
    env = ForestNavEnv(scene, disturbances=disturbances)
    crash = roll(env, 5, into_tree)
    assert crash[-1] == outcomes.COLLISION  # the first episode ends in the tree
    world = env.flight.sim if env.flight is not None else None
    again = roll(env, 6, wander)
    assert env.flight is not None and env.flight.sim is world  # reused, not rebuilt
    fresh = roll(ForestNavEnv(scene, disturbances=disturbances), 6, wander)
    assert len(again) == len(fresh) > 40
    for a, b in zip(again, fresh, strict=True):
        np.testing.assert_array_equal(a, b)
    family = ForestNavEnv("forest")
    family.reset(seed=0)
    first = family.flight.sim if family.flight is not None else None
    family.reset(seed=1)
    assert family.flight is not None and family.flight.sim is not first


def test_different_seeds_draw_different_forests_and_the_same_seed_the_same() -> None:
    env = ForestNavEnv("forest")
    obs0, info0 = env.reset(seed=0)
    trees0 = env.scene.cylinders
    assert env.scene.name == "forest:0" and info0["scene"] == "forest:0"
    obs1, _ = env.reset(seed=1)
    assert env.scene.name == "forest:1" and env.scene.cylinders != trees0
    assert not np.array_equal(obs0, obs1)
    obs0_again, _ = env.reset(seed=0)
    assert env.scene.cylinders == trees0
    np.testing.assert_array_equal(obs0, obs0_again)


def test_reset_without_a_seed_follows_the_environment_generator() -> None:
    env = ForestNavEnv("forest")
    env.reset(seed=5)
    drawn = [env.reset()[1]["seed"] for _ in range(2)]
    env.reset(seed=5)
    assert [env.reset()[1]["seed"] for _ in range(2)] == drawn
    assert env.scene.name == f"forest:{drawn[-1]}"


def test_settings_as_mappings_reach_the_sensor_and_the_reward() -> None:
    env = ForestNavEnv(corridor(), lidar={"azimuths": 6, "elevations_deg": [0.0, 30.0]},
                       config={"reward.goal": 5.0, "observe.nearest_obstacles": 2})
    assert env.config.observe.lidar.beams == 12 and env.config.reward.goal == 5.0
    obs, _ = env.reset(seed=0)
    assert obs.shape == (13 + 12 + 10,) == env.observation_space.shape


def test_disturbance_mapping_changes_only_the_parts_it_names() -> None:
    base = corridor(disturbances=apfsa_mj.scene.disturbances_from_dict(
        {"noise": {"position": 0.1}, "payload": 0.2}))
    env = ForestNavEnv(base, disturbances={"wind": {"gust": 1.0}})
    env.reset(seed=0)
    d = env.scene.disturbances
    assert (d.wind.gust, d.noise.position, d.payload_mass_error) == (1.0, 0.1, 0.2)
    assert env.flight is not None and env.flight.sim.true_mass == pytest.approx(
        1.2 * env.flight.sim.vehicle.mass)


# ---------------------------------------------------------------- observations
def test_observation_parts_and_dict_agree_with_the_flat_layout() -> None:
    scene = corridor(cylinders=(TREE,), spheres=(Sphere(center=(40.0, 14.0, 4.0), radius=2.0),))
    wide = {"observe.obstacle_range_m": 40.0}
    flat_env = ForestNavEnv(scene, nearest_obstacles=3, lidar=LEVEL, config=wide)
    dict_env = ForestNavEnv(scene, nearest_obstacles=3, lidar=LEVEL, config=wide,
                            observation="dict")
    flat, info = flat_env.reset(seed=0)
    parts, _ = dict_env.reset(seed=0)
    layout = flat_env.layout
    for name, part in parts.items():
        np.testing.assert_array_equal(flat[layout[name]].reshape(part.shape), part)
    np.testing.assert_allclose(parts["position_error"], np.array(scene.start) - scene.goal)
    np.testing.assert_allclose(parts["attitude"], [1.0, 0.0, 0.0, 0.0], atol=1e-7)
    assert parts["lidar"][0] == pytest.approx(30.0 - 1.5 - 5.0, abs=1e-5)  # the tree ahead
    tree, sphere, empty = parts["obstacles"]
    np.testing.assert_allclose(tree, [25.0, 0.0, 0.0, 1.5, 1.0], atol=1e-6)
    np.testing.assert_allclose(sphere, [35.0, 4.0, 1.0, 2.0, 1.0], atol=1e-6)
    np.testing.assert_array_equal(empty, np.zeros(5))
    assert np.array_equal(info["position"], scene.start)
    near, _ = ForestNavEnv(scene, nearest_obstacles=3, observation="dict").reset(seed=0)
    assert near["obstacles"][:, 4].tolist() == [1.0, 0.0, 0.0]  # the sphere is 33 m away


def test_each_state_part_of_the_observation_is_the_measured_states_in_flight() -> None:
    """Velocity, attitude and body rates, non-zero in flight, each in its own slice."""
    env = ForestNavEnv(corridor(), lidar=LEVEL)
    obs, _ = env.reset(seed=0)
    for _ in range(15):
        obs, *_ = env.step(np.array([2.0, 0.5, 0.3, 0.4]))
    assert env.flight is not None
    seen = np.array(env.flight.measurement())
    layout = env.layout
    expected = {
        "position_error": seen[STATE_POSITION] - env.scene.goal_array,
        "velocity": seen[STATE_VELOCITY],
        "attitude": seen[STATE_QUATERNION],
        "body_rates": seen[STATE_BODY_RATES],
    }
    for name, value in expected.items():
        assert np.abs(value).max() > 1e-3, name  # moving: a misplaced part would show
        np.testing.assert_array_equal(obs[layout[name]], value.astype(np.float32), name)


@pytest.mark.parametrize("jit", ["1", "0"], ids=["compiled-lidar", "numpy-lidar"])
def test_the_observation_is_the_plain_assembly_of_its_parts_in_a_gusty_forest(
    jit: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The environment writes the lidar's readings straight into its observation; the
    plain assembly (``flat_observation`` of the measured state, a separate lidar reading
    and the nearest obstacles) gives the same observation, to the bit, at every step of
    an episode with sensor noise, a gusty wind and obstacles in sight."""
    from apfsa_mj.envs.observation import flat_observation, nearest_obstacles

    monkeypatch.setenv("APFSA_MJ_JIT", jit)
    env = ForestNavEnv("forest:1", nearest_obstacles=2, disturbances=GUSTY)
    obs, _ = env.reset(seed=3)
    assert env.lidar is not None and (env.lidar._cast is not None) == (jit == "1")
    seen_hits = 0
    for step in range(60):
        flight = env.flight
        assert flight is not None
        state = flight.state
        ranges = env.lidar.read(state[STATE_POSITION], state[STATE_QUATERNION])
        obstacles = nearest_obstacles(env.scene, np.array(state[STATE_POSITION]),
                                      flight.sim.mover_positions(), 2,
                                      env.config.observe.obstacle_range_m)
        expected = flat_observation(flight.measurement(), list(env.scene.goal), ranges,
                                    obstacles, env.layout)
        np.testing.assert_array_equal(obs, expected, f"step {step}")
        seen_hits += int(np.sum(ranges < env.config.observe.lidar.max_range_m))
        obs, _, terminated, truncated, _ = env.step(np.array([2.0, 0.3, 0.0, 0.1]))
        if terminated or truncated:
            break
    assert seen_hits > 50  # the beams saw trees: the readings were compared, not only misses


# ---------------------------------------------------------------- the ends
def test_flying_into_a_tree_ends_in_a_collision_with_the_lidar_closing_in() -> None:
    scene = corridor(cylinders=(TREE,))
    env = ForestNavEnv(scene, lidar=LEVEL)
    obs, info = env.reset(seed=0)
    exact_scene = dataclasses.replace(scene, uav_radius=0.0)  # the bare tree, ray from the centre
    ahead = [float(obs[env.layout["lidar"]][0])]
    errors = []
    assert env.lidar is not None and env.flight is not None
    while True:
        obs, _reward, terminated, truncated, info = env.step(np.array([2.0, 0.0, 0.0, 0.0]))
        if terminated or truncated:
            break
        reading = float(obs[env.layout["lidar"]][0])
        state = env.flight.state
        beam = env.lidar.world_directions(state[3:7])[0]
        exact = free_distance(exact_scene, np.array(state[0:3]), beam)
        errors.append(abs(reading - exact))
        ahead.append(reading)
    assert terminated and not truncated
    assert info["end_reason"] == outcomes.COLLISION == "collision"
    assert info["contacts"]["trees"] == {"tree_0": 1}
    assert info["collided"] and not info["reached"]
    assert info["reward_terms"]["collision"] == -100.0
    assert len(ahead) > 50
    # Strictly closing in once under way (the reference starts from rest, jerk-limited:
    # in the first 40 ms the UAV moves by less than the reading's float32 resolution).
    assert ahead[1] <= ahead[0]
    assert all(b < a for a, b in itertools.pairwise(ahead[1:]))
    assert ahead[-1] < 0.5
    assert max(errors) < 0.01  # MuJoCo's ray and the exact geometry agree to 1 cm


def test_reward_terms_add_up_and_progress_is_the_distance_gained() -> None:
    env = ForestNavEnv(corridor())
    _, info = env.reset(seed=0)
    before = info["distance_to_goal_m"]
    _, reward, _, _, info = env.step(np.array([3.0, 0.0, 0.0, 0.0]))
    terms = info["reward_terms"]
    assert reward == pytest.approx(sum(terms.values()))
    assert terms["progress"] == pytest.approx(before - info["distance_to_goal_m"])
    assert terms["progress"] > 0.0
    assert terms["energy"] < 0.0 and terms["collision"] == terms["goal"] == 0.0
    weighted = ForestNavEnv(corridor(), reward={"progress": 2.0, "energy": 0.0})
    weighted.reset(seed=0)
    _, _, _, _, info2 = weighted.step(np.array([3.0, 0.0, 0.0, 0.0]))
    assert info2["reward_terms"]["progress"] == pytest.approx(2.0 * terms["progress"])
    assert info2["reward_terms"]["energy"] == 0.0


def test_reaching_the_goal_terminates_with_the_metrics_of_fly() -> None:
    env = ForestNavEnv(corridor())
    _, info = env.reset(seed=0)
    goal = np.array(env.scene.goal)
    while True:
        to_goal = goal - info["position"]
        v = to_goal * min(3.0 / np.linalg.norm(to_goal), 1.0)
        _obs, _reward, terminated, truncated, info = env.step(np.array([*v, 0.0]))
        if terminated or truncated:
            break
    assert terminated and info["end_reason"] == outcomes.REACHED
    assert info["reached"] and info["reward_terms"]["goal"] == 100.0
    for key in ("flown_length_m", "min_clearance_m", "energy_paper_j", "flight_time_s",
                "contacts", "no_fly_violations", "straight_line_m", "final_distance_to_goal_m"):
        assert key in info
    assert info["flown_length_m"] == pytest.approx(50.0, rel=0.03)
    assert info["energy_paper_j"] == pytest.approx(info["flown_length_m"] * 40.0)
    assert info["planner"] == "policy" and info["seed"] == 0
    assert env.result is not None and env.result.metrics["end_reason"] == outcomes.REACHED
    with pytest.raises(ConfigError, match="after the episode ended"):
        env.step(np.zeros(4))


def test_time_limit_truncates() -> None:
    env = ForestNavEnv(corridor(), flight={"time_limit_s": 1.0})
    env.reset(seed=0)
    infos = fly_to_end(env, np.zeros(4))
    assert infos[-1]["end_reason"] == outcomes.TIME_LIMIT
    assert len(infos) == 25  # 1 s at the 25 Hz guidance rate
    assert infos[-1]["truncated"] and not infos[-1]["terminated"]
    assert not any(i["terminated"] or i["truncated"] for i in infos[:-1])


def test_leaving_the_bounds_terminates() -> None:
    env = ForestNavEnv(corridor())
    env.reset(seed=0)
    infos = fly_to_end(env, np.array([0.0, 3.0, 0.0, 0.0]))
    assert infos[-1]["end_reason"] == outcomes.LEFT_BOUNDS and infos[-1]["terminated"]
    assert infos[-1]["reward_terms"]["left_bounds"] == -100.0


# ---------------------------------------------------------------- the motor actions
def test_motor_actions_reach_the_rotors() -> None:
    env = ForestNavEnv(corridor(), action="motors", flight={"time_limit_s": 1.0})
    assert env.ticks_per_step == 1  # one step per control period
    assert env.metadata["render_fps"] == 100
    assert ForestNavEnv(corridor()).metadata["render_fps"] == 25
    env.reset(seed=0)
    assert env.flight is not None
    vehicle = env.flight.sim.vehicle
    hover_thrust = vehicle.mass * 9.81 / 4
    lo, hi = vehicle.ctrl_min[0], vehicle.ctrl_max[0]
    hover = 2.0 * (hover_thrust / vehicle.thrust_per_ctrl[0] - lo) / (hi - lo) - 1.0
    np.testing.assert_allclose(normalised_to_ctrl(np.full(4, hover), vehicle),
                               hover_thrust / vehicle.thrust_per_ctrl)
    infos = fly_to_end(env, np.full(4, hover, dtype=np.float32))
    assert infos[-1]["end_reason"] == outcomes.TIME_LIMIT and len(infos) == 100
    assert abs(infos[-1]["position"][2] - 3.0) < 0.2  # the hover thrust holds it up
    env.reset(seed=0)
    infos = fly_to_end(env, np.full(4, -1.0))  # motors off: it falls through the floor
    floor = env.run_spec.flight.min_agl_m - env.run_spec.flight.floor_tolerance_m
    assert infos[-1]["end_reason"] == outcomes.BELOW_FLOOR and infos[-1]["terminated"]
    assert floor - 0.2 < infos[-1]["position"][2] < floor
    # Without a floor it falls onto the ground.
    env = ForestNavEnv(corridor(), action="motors", flight={"time_limit_s": 1.0, "min_agl_m": 0.0})
    env.reset(seed=0)
    infos = fly_to_end(env, np.full(4, -1.0))
    heights = [i["position"][2] for i in infos]
    assert all(b < a for a, b in itertools.pairwise(heights))
    assert heights[-1] < 0.1 and infos[-1]["terminated"]
    # At 7 m/s the centre can pass z = 0 within the physics step in which the box
    # reaches the ground, before the contact sensor (read at a step's start) sees it.
    assert infos[-1]["end_reason"] in (outcomes.COLLISION, outcomes.LEFT_BOUNDS)
    np.testing.assert_allclose(env.flight.sim.motors, vehicle.ctrl_min)


# ---------------------------------------------------------------- render and record
def test_render_gives_the_project_cameras() -> None:
    env = ForestNavEnv(corridor(cylinders=(TREE,)), render_mode="rgb_array",
                       camera="side-by-side", render_size=(96, 64))
    env.reset(seed=0)
    frame = env.render()
    assert frame is not None and frame.shape == (64, 192, 3) and frame.dtype == np.uint8
    assert frame[:, :96].std() > 1.0 and frame[:, 96:].std() > 1.0
    env.step(np.array([2.0, 0.0, 0.0, 0.0]))
    assert not np.array_equal(env.render(), frame)
    env.close()
    assert ForestNavEnv(corridor()).render() is None


def test_a_reset_of_the_same_world_keeps_its_renderer_and_draws_the_new_episode() -> None:
    def made() -> ForestNavEnv:
        return ForestNavEnv(corridor(cylinders=(TREE,)), render_mode="rgb_array",
                            camera="side-by-side", render_size=(96, 64))

    env, fresh = made(), made()
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.array([2.0, 0.0, 0.0, 0.0]))
    first = env.render()
    renderer, sim = env._renderer, env.flight.sim
    env.reset(seed=1)
    fresh.reset(seed=1)
    assert env.flight.sim is sim and env._renderer is renderer  # the world reset, not rebuilt
    again = env.render()
    assert not np.array_equal(again, first)  # the new episode's start, not the old state
    np.testing.assert_array_equal(again, fresh.render())
    env.close()
    fresh.close()
    family = ForestNavEnv("forest", render_mode="rgb_array", render_size=(96, 64))
    family.reset(seed=0)
    family.render()
    renderer = family._renderer
    family.reset(seed=1)  # another forest: another world, another renderer
    assert family._renderer is None and family.render() is not None
    assert family._renderer is not renderer
    family.close()


def test_record_dir_writes_a_run_folder_like_fly(tmp_path: Path) -> None:
    env = ForestNavEnv(corridor(), record_dir=tmp_path / "episodes", flight={"time_limit_s": 1.0})
    env.reset(seed=2)
    info = fly_to_end(env, np.array([1.0, 0.0, 0.0, 0.0]))[-1]
    (folder,) = (tmp_path / "episodes").iterdir()
    assert folder.name == "episode-0001_corridor_s2"
    names = {p.name for p in folder.iterdir()}
    assert {"metrics.json", "trajectory.csv", "run.rrd", "scene.json", "plan.json"} <= names
    assert "video.mp4" not in names
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["flown_length_m"] == pytest.approx(info["flown_length_m"])
    assert metrics["end_reason"] == "time limit"
    rows = (folder / "trajectory.csv").read_text().splitlines()
    assert len(rows) == 1 + info["control_steps"]


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"scene": "no-such-scene"}, UnknownNameError, "no-such-scene"),
        ({"scene": 3}, ConfigError, "scene"),
        ({"action": "thrust"}, ConfigError, "action"),
        ({"observation": "image"}, ConfigError, "observation"),
        ({"reward": {"collisions": 1.0}}, ConfigError, "collisions"),
        ({"reward": {"goal": -1.0}}, ConfigError, "reward.goal"),
        ({"lidar": {"azimuths": 0}}, ConfigError, "azimuths"),
        ({"flight": {"mode": "track"}}, ConfigError, "mode"),
        ({"flight": {"goal_tolerance_m": -1.0}}, ConfigError, "goal_tolerance_m"),
        ({"disturbances": {"wind": {"gust": -1.0}}}, ConfigError, "gust"),
        ({"disturbances": 3}, ConfigError, "disturbances"),
        ({"render_mode": "human"}, ConfigError, "render_mode"),
        ({"camera": "top"}, ConfigError, "camera"),
        ({"config": {"stop_offset_max_m": 0.0}}, ConfigError, "stop_offset_max_m"),
    ],
)
def test_bad_settings_are_one_error_at_construction(
    kwargs: dict[str, Any], error: type[Exception], message: str
) -> None:
    kwargs = {"scene": corridor(), **kwargs}
    with pytest.raises(error, match=message):
        ForestNavEnv(**kwargs)


def test_bad_calls_are_errors(tmp_path: Path) -> None:
    env = ForestNavEnv(corridor())
    with pytest.raises(ConfigError, match="before reset"):
        env.step(np.zeros(4))
    env.reset(seed=0)
    with pytest.raises(ConfigError, match="4 numbers"):
        env.step(np.zeros(3))
    with pytest.raises(ConfigError, match="seed"):
        env.reset(seed=-1)
    stopping = ForestNavEnv(corridor(), action="velocity_stop")
    stopping.reset(seed=0)
    with pytest.raises(ConfigError, match="7 numbers"):
        stopping.step(np.zeros(4))
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(OutputError, match="record_dir"):
        ForestNavEnv(corridor(), record_dir=blocker / "sub")


def test_a_non_finite_action_ends_as_diverged() -> None:
    env = ForestNavEnv(corridor())
    env.reset(seed=0)
    _, _, terminated, _, info = env.step(np.array([math.nan, 0.0, 0.0, 0.0]))
    assert terminated and info["end_reason"] == outcomes.DIVERGED
    assert "non-finite guidance target" in info["divergence"]  # the velocity action


def test_scene_objects_and_files_are_accepted(tmp_path: Path) -> None:
    from apfsa_mj.scene import save_scene

    scene: Scene = corridor(cylinders=(TREE,))
    path = tmp_path / "c.json"
    save_scene(scene, path)
    from_file = ForestNavEnv(str(path))
    from_file.reset(seed=0)
    assert from_file.scene.cylinders == scene.cylinders


def test_a_stop_point_action_brakes_the_reference_short_of_it() -> None:
    """velocity_stop: the reference flies at the action's speed and stops at the point."""
    env = ForestNavEnv(corridor(), action="velocity_stop")
    space = env.action_space
    assert space.shape == (7,)
    assert np.allclose(space.high[4:], env.config.stop_offset_max_m)
    _, info = env.reset(seed=0)
    target = np.asarray(info["position"]) + np.array([6.0, 0.0, 0.0])
    free = ForestNavEnv(corridor())
    free.reset(seed=0)
    for _ in range(150):  # 6 s at 3 m/s would be 18 m; the stop point is 6 m ahead
        offset = target - np.asarray(info["position"])
        _, _, terminated, truncated, info = env.step(np.array([3.0, 0, 0, 0, *offset]))
        free.step(np.array([3.0, 0.0, 0.0, 0.0]))
        assert not (terminated or truncated)
    assert env.flight is not None and free.flight is not None
    x = float(env.flight.state[0])
    assert abs(x - target[0]) < 0.3  # at rest at the stop point
    assert float(np.linalg.norm(env.flight.state[7:10])) < 0.2
    assert float(free.flight.state[0]) > target[0] + 10.0  # the velocity action flew on


def test_lean_step_info_is_the_end_reason_until_the_final_step_on_the_same_episode() -> None:
    """``step_info="lean"``: a step's info is only ``end_reason`` while the episode goes
    on (for vectorised training), the final one is full; observations and rewards are
    those of the full-info environment."""
    full = ForestNavEnv(corridor(cylinders=(TREE,)))
    lean = ForestNavEnv(corridor(cylinders=(TREE,)), config={"step_info": "lean"})
    episodes = []
    for env in (full, lean):
        obs, _ = env.reset(seed=3)
        rows, infos = [obs], []
        while True:
            obs, reward, terminated, truncated, info = env.step(np.array([2.0, 0.0, 0.0, 0.0]))
            rows.append(np.append(obs, reward))
            infos.append(info)
            if terminated or truncated:
                break
        episodes.append((rows, infos))
    (rows_full, infos_full), (rows_lean, infos_lean) = episodes
    assert len(rows_full) == len(rows_lean) > 3
    for a, b in zip(rows_full, rows_lean, strict=True):
        np.testing.assert_array_equal(a, b)
    assert all(info == {"end_reason": None} for info in infos_lean[:-1])
    assert "reward_terms" in infos_full[0] and "position" in infos_full[0]
    last = infos_lean[-1]
    assert last["end_reason"] == infos_full[-1]["end_reason"] == outcomes.COLLISION
    assert last["flown_length_m"] == infos_full[-1]["flown_length_m"]
    with pytest.raises(ConfigError, match="step_info: 'none' must be one of full, lean"):
        ForestNavEnv(corridor(), config={"step_info": "none"})


def test_mujoco_s_warnings_in_a_step_are_captured_for_the_episode_s_end_not_printed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capfd: pytest.CaptureFixture[str]
) -> None:
    """A MuJoCo warning raised inside a step (a non-finite velocity: ``mj_step``'s own
    check) goes into the episode's end, in the final info's ``divergence``, in every
    episode; nothing is printed or logged to ``MUJOCO_LOG.TXT``, and the handler that
    was installed before is back after each step."""
    import mujoco

    monkeypatch.chdir(tmp_path)
    env = ForestNavEnv(corridor(cylinders=(TREE,)))
    before = mujoco.get_mju_user_warning()
    for seed in (0, 1):
        env.reset(seed=seed)
        env.step(np.zeros(4))
        assert mujoco.get_mju_user_warning() is before
        assert env.flight is not None
        env.flight.sim.data.qvel[0] = np.nan
        _, _, terminated, _, info = env.step(np.zeros(4))
        assert terminated and info["end_reason"] == outcomes.DIVERGED
        assert "QVEL" in info["divergence"]  # MuJoCo's own text, captured in this episode
        assert mujoco.get_mju_user_warning() is before
    out, err = capfd.readouterr()
    assert "QVEL" not in out + err
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
