"""The compiled control steps (``apfsa_mj.sim.control_segment``) fly the Python loop's flight.

Every flight here is flown twice, with ``compiled_control`` on and off, and must be the
same bit for bit: the end reason, the control steps, the length flown, every column of
the log, the per-obstacle counts and MuJoCo's final state. The cases end in every way a
quiet step can stop being quiet (a tree, a no-fly sphere, a moving sphere, the bounds,
the floor) and in the end tests the compiled code only watches (energy, time, goal),
through a culled world that the pool re-fills on the way.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from apfsa_mj import outcomes
from apfsa_mj.flight.config import FlightConfig
from apfsa_mj.flight.loop import Flight
from apfsa_mj.flight.metrics import reproducible_view
from apfsa_mj.flight.reference import ReferenceConfig
from apfsa_mj.flight.view import planning_view
from apfsa_mj.planners import make_planner
from apfsa_mj.planners.base import PlanResult
from apfsa_mj.scenarios.forest import ForestConfig, make_forest
from apfsa_mj.scene import (
    Cylinder,
    EnergyModel,
    MovingSphere,
    Scene,
    SinusoidMotion,
    Sphere,
)
from apfsa_mj.scene.disturbances import (
    Disturbances,
    DrydenConfig,
    MotorFault,
    SensorNoiseConfig,
    WindConfig,
)
from apfsa_mj.sim.control_segment import control_segment_kernel
from tests.flight import corridor, straight_plan
from tests.terrain import ridge_scene

pytestmark = pytest.mark.skipif(
    control_segment_kernel() is None, reason="numba is not installed or APFSA_MJ_JIT=0"
)

TRACK = FlightConfig(mode="track")
GUIDE = FlightConfig(mode="guide")


def _small_forest() -> Scene:
    return make_forest(
        4, ForestConfig(size=(80.0, 80.0, 20.0), goal=(72.0, 72.0, 6.0), trees=60, no_fly=2)
    )


def _mover_across() -> Scene:
    """A sphere swinging across the corridor where the UAV passes (a mover contact)."""
    mover = MovingSphere(center=(30.0, 10.0, 3.0), radius=1.5,
                         motion=SinusoidMotion(direction=(0.0, 1.0, 0.0), amplitude=3.0,
                                               omega=2.0))
    return corridor(moving_spheres=(mover,))


# name -> (scene, planner, config, plan or None (planned), expected end reason)
CASES: dict[str, tuple[Callable[[], Scene], str, FlightConfig, bool, str]] = {
    "tree": (lambda: corridor(cylinders=(Cylinder(center=(30.0, 10.0), radius=1.0,
                                                  height=10.0),)),
             "astar", TRACK, True, outcomes.COLLISION),
    "no-fly": (lambda: corridor(spheres=(Sphere(center=(30.0, 10.0, 3.0), radius=3.0),)),
               "astar", TRACK, True, outcomes.NO_FLY),
    "mover": (_mover_across, "astar", TRACK, True, outcomes.COLLISION),
    "floor": (lambda: dataclasses.replace(
        corridor(), disturbances=Disturbances(payload_mass_error=3.0)),
              "astar", TRACK, True, outcomes.BELOW_FLOOR),
    "energy": (lambda: corridor(energy=EnergyModel(w_per_m=40.0, w_max=400.0)),
               "astar", TRACK, True, outcomes.ENERGY_EXCEEDED),
    "time": (corridor, "astar", dataclasses.replace(TRACK, time_limit_s=2.0), True,
             outcomes.TIME_LIMIT),
    "goal": (corridor, "apfsa", GUIDE, False, outcomes.REACHED),
    # Lagging and weakened motors (actuator states in MuJoCo's integration state).
    "motor lag, fault": (lambda: dataclasses.replace(corridor(), disturbances=Disturbances(
        motor_lag=0.05, motor_faults=(MotorFault(motor=1, thrust_scale=0.8),))),
                         "apfsa", GUIDE, False, outcomes.REACHED),
    # The guidance's target as it is (no feed-forward acceleration); other rates.
    "direct, 50 Hz, 2.5 ms": (corridor, "apfsa", dataclasses.replace(
        GUIDE, reference=ReferenceConfig(mode="direct"), timestep=0.0025,
        control_rate_hz=50.0, guidance_rate_hz=10.0), False, outcomes.REACHED),
    # Wind: a mean and Gauss-Markov gusts (more control steps than one block of drawn
    # normals: the steps before a new block run in Python), Dryden turbulence, drag.
    "wind, gusts": (lambda: dataclasses.replace(corridor(), disturbances=Disturbances(
        wind=WindConfig(mean=(2.0, 1.0, 0.0), gust=1.5))),
                    "apfsa", GUIDE, False, outcomes.REACHED),
    "dryden": (lambda: dataclasses.replace(corridor(), disturbances=Disturbances(
        wind=WindConfig(mean=(3.0, 0.0, 0.0), dryden=DrydenConfig()))),
               "apfsa", GUIDE, False, outcomes.REACHED),
    "linear drag": (lambda: dataclasses.replace(corridor(), disturbances=Disturbances(
        linear_drag=0.3)), "apfsa", GUIDE, False, outcomes.REACHED),
    # Over a terrain: into the slope (its contact sensor), below the floor above it.
    "terrain": (ridge_scene, "astar", dataclasses.replace(TRACK, min_agl_m=0.0), True,
                outcomes.TERRAIN_COLLISION),
    "terrain floor": (ridge_scene, "astar", dataclasses.replace(TRACK, min_agl_m=2.0), True,
                      outcomes.BELOW_FLOOR),
    "terrain, guided": (ridge_scene, "apfsa", GUIDE, False, outcomes.REACHED),
    # Sensor noise: white with attitude errors (the quaternion turned), correlated; with
    # a gusty wind too. The guidance and the PD see the measured state.
    "noise, white": (lambda: dataclasses.replace(corridor(), disturbances=Disturbances(
        noise=SensorNoiseConfig(position=0.05, velocity=0.05, attitude=0.01, rate=0.02))),
                     "apfsa", GUIDE, False, outcomes.REACHED),
    "noise, correlated, wind": (lambda: dataclasses.replace(
        corridor(cylinders=(Cylinder(center=(30.0, 12.0), radius=1.0, height=10.0),)),
        disturbances=Disturbances(
            noise=SensorNoiseConfig(position=0.1, velocity=0.05, correlation_time=0.5),
            wind=WindConfig(mean=(0.0, 2.0, 0.0), gust=1.0))),
                                "apfsa", GUIDE, False, outcomes.REACHED),
    "forest": (_small_forest, "apfsa", GUIDE, False, outcomes.REACHED),
    "forest, plus": (_small_forest, "apfsa-plus", GUIDE, False, outcomes.REACHED),
}


def _plan(scene: Scene, planner: str, config: FlightConfig, straight: bool) -> PlanResult:
    if straight:
        return straight_plan(scene)
    return make_planner(planner, planning_view(scene, config)).plan(0)


def _flights(name: str) -> tuple[Flight, Flight]:
    make_scene, planner, config, straight, _ = CASES[name]
    scene = make_scene()
    plan = _plan(scene, planner, config, straight)
    view = planning_view(scene, config)
    return tuple(  # type: ignore[return-value]
        Flight(scene, planner, plan, config, planning_scene=view, compiled_control=compiled)
        for compiled in (True, False)
    )


def _kept_steps(flight: Flight) -> list[int]:
    """Counts the control steps the compiled calls of ``flight`` keep (patched in)."""
    kept = [0]
    segment = flight.segment
    assert segment is not None
    run = segment.run

    def counted(*args: Any) -> tuple[int, int]:
        result = run(*args)
        kept[0] += result[0]
        return result

    segment.run = counted  # type: ignore[method-assign]
    return kept


def assert_same_flight(compiled: Flight, python: Flight) -> None:
    """The two flights are one: end, steps, length, log, counts, MuJoCo's state."""
    assert compiled.end_reason == python.end_reason
    assert compiled.control_steps == python.control_steps
    assert compiled.flown_m == python.flown_m
    a, b = compiled.recorder.finish(), python.recorder.finish()
    for field in dataclasses.fields(a):
        np.testing.assert_array_equal(getattr(a, field.name), getattr(b, field.name),
                                      err_msg=field.name)
    ca, cb = compiled.sim.counts(), python.sim.counts()
    for field in dataclasses.fields(ca):
        np.testing.assert_array_equal(getattr(ca, field.name), getattr(cb, field.name),
                                      err_msg=field.name)
    for array in ("qpos", "qvel", "ctrl", "mocap_pos", "act"):
        np.testing.assert_array_equal(getattr(compiled.sim.data, array),
                                      getattr(python.sim.data, array), err_msg=array)
    assert compiled.sim.time == python.sim.time
    assert compiled.controller.integral_accel_z == python.controller.integral_accel_z
    assert compiled.controller.integral_angular_accel == python.controller.integral_angular_accel
    ga, gb = compiled.disturbance_generator, python.disturbance_generator
    assert (ga.wind_force_max, ga.wind_speed_sum, ga.wind_samples) == \
        (gb.wind_force_max, gb.wind_speed_sum, gb.wind_samples)
    assert ga.gusts_ahead(3) == gb.gusts_ahead(3)
    assert (ga.position_error_sq_sum, ga.measurements) == \
        (gb.position_error_sq_sum, gb.measurements)
    assert ga.noise_ahead(3) == gb.noise_ahead(3)
    assert reproducible_view(compiled.finish().metrics) == \
        reproducible_view(python.finish().metrics)


@pytest.mark.parametrize("name", list(CASES))
def test_a_compiled_flight_is_the_python_flight_bit_for_bit(name: str) -> None:
    compiled, python = _flights(name)
    assert compiled.segment is not None and python.segment is None
    kept = _kept_steps(compiled)
    compiled.run()
    python.run()
    assert compiled.end_reason == CASES[name][4]
    assert_same_flight(compiled, python)
    # Most control steps ran compiled: the quiet ones (an event's step through Python).
    assert 0.7 * compiled.control_steps <= kept[0] <= compiled.control_steps


def test_the_culled_world_is_refilled_on_the_way_and_the_compiled_steps_give_way() -> None:
    """The forest's flight crosses the pool's skin many times: each time the step
    before which the pool fills is undone and runs in Python, which fills it."""
    compiled, python = _flights("forest")
    assert compiled.sim.pool is not None
    compiled.run()
    python.run()
    assert compiled.sim.pool.fills == python.sim.pool.fills >= 5
    assert_same_flight(compiled, python)


@pytest.mark.parametrize("name", ["goal", "noise, white"])
def test_advancing_in_chunks_and_progress_reports_are_those_of_the_python_loop(
    name: str,
) -> None:
    """A caller stepping from outside, asking for the next measurement ahead each time
    (as the environment does for its observation), then running to the end with
    progress reports: the Python loop's flight and reports."""
    compiled, python = _flights(name)
    reports: dict[bool, list[Any]] = {True: [], False: []}
    for flight in (compiled, python):
        for _ in range(40):  # a caller stepping from outside, 7 control steps at a time
            flight.measurement()
            flight.advance(7)
        flight.run(progress=reports[flight.segment is not None].append, progress_every=33)
    assert reports[True] == reports[False] and len(reports[True]) >= 10
    assert_same_flight(compiled, python)


def test_the_compiled_steps_apply_only_where_they_fly_as_python_does(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Another controller (or one overriding the PD's commands) keeps every step in
    Python; so does ``APFSA_MJ_JIT=0``. Noise, a wind and a terrain do not."""
    scene = corridor()
    plan = straight_plan(scene)
    assert Flight(scene, "astar", plan, TRACK).segment is not None
    noisy = dataclasses.replace(scene, disturbances=Disturbances(
        noise=SensorNoiseConfig(position=0.05)))
    assert Flight(noisy, "astar", plan, TRACK).segment is not None
    windy = dataclasses.replace(scene, disturbances=Disturbances(
        wind=WindConfig(mean=(2.0, 0.0, 0.0))))
    assert Flight(windy, "astar", plan, TRACK).segment is not None
    ridge = ridge_scene()
    assert Flight(ridge, "astar", straight_plan(ridge), TRACK).segment is not None
    from apfsa_mj.envs.actions import MotorCommand

    outside = Flight(scene, "astar", plan, TRACK, controller=lambda v: MotorCommand(v, 0.01))
    assert outside.segment is None
    from controllers import CascadedPD

    class Recording(CascadedPD):  # its own commands: every step through them
        def update_flat(self, *args: Any, **kwargs: Any) -> list[float]:
            return super().update_flat(*args, **kwargs)

    class Renamed(CascadedPD):  # the PD's commands
        pass

    assert Flight(scene, "astar", plan, TRACK, controller=Recording).segment is None
    assert Flight(scene, "astar", plan, TRACK, controller=Renamed).segment is not None
    monkeypatch.setenv("APFSA_MJ_JIT", "0")
    assert Flight(scene, "astar", plan, TRACK).segment is None


def test_a_non_finite_command_in_a_compiled_step_ends_the_flight_as_diverged(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A reference that turns to NaN: the compiled PD's command is not finite, the step
    is handed to Python, whose motors refuse it: ``simulation diverged``, as in Python."""
    compiled, python = _flights("goal")
    for flight in (compiled, python):
        sample = flight.reference_generator.sample

        def broken(t: float, sample: Any = sample) -> Any:
            p, v, a = sample(t)
            return ([float("nan"), *p[1:]], v, a) if t > 1.0 else (p, v, a)

        monkeypatch.setattr(flight.reference_generator, "sample", broken)
        assert flight.run() == outcomes.DIVERGED
    assert_same_flight(compiled, python)


def test_the_compiled_steps_call_only_the_mujoco_library_of_the_bindings(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """With another MuJoCo library mapped in the process beside the package's, the
    compiled steps are not used (whose warnings and data would they be?)."""
    import apfsa_mj.sim.control_segment as module
    from apfsa_mj.sim import native

    real = module.mujoco_functions()
    assert real is not None and all(address > 0 for address in real)
    two = {"/opt/a/libmujoco.so.4.1.0", "/opt/b/libmujoco.so.3.3.0"}
    monkeypatch.setattr(native, "_mapped_mujoco_libraries", lambda: two)
    native.forget()
    try:
        assert module.mujoco_functions() is None
        assert module.control_segment_kernel() is None
        scene = corridor()
        assert Flight(scene, "astar", straight_plan(scene), TRACK).segment is None
    finally:
        monkeypatch.undo()
        native.forget()
    assert module.mujoco_functions() == real


@pytest.mark.parametrize(("name", "draw", "ahead"), [
    ("wind, gusts", "_wind_normals", "gusts_ahead"),
    ("noise, white", "_noise_normals", "noise_ahead"),
])
def test_where_the_next_random_numbers_are_not_drawn_yet_the_step_runs_in_python(
    name: str, draw: str, ahead: str,
) -> None:
    """The gusts and sensor errors of a compiled run are read ahead from the normals
    already drawn; when a new block would be drawn within the run, that step runs in
    Python (which draws it, with the measurement already drawn) and the flight is still
    the Python loop's."""
    compiled, python = _flights(name)
    for flight in (compiled, python):  # two normals fewer: not a multiple of a run's 4
        getattr(flight.disturbance_generator, draw)()
        getattr(flight.disturbance_generator, draw)()
    generator = compiled.disturbance_generator
    read_ahead = getattr(generator, ahead)
    missing = [0]

    def counted(count: int) -> Any:
        numbers = read_ahead(count)
        missing[0] += numbers is None
        return numbers

    setattr(generator, ahead, counted)
    compiled.run()
    python.run()
    assert missing[0] >= 1
    assert_same_flight(compiled, python)


def test_an_environment_s_episodes_are_those_of_the_python_loop(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The Gymnasium environment (velocity actions from the expert, the measurement
    asked ahead for every observation, gusts and sensor noise): the same observations,
    rewards, ends and final infos with the compiled control steps as without."""
    import functools

    import apfsa_mj.envs.forest_nav as forest_nav
    from apfsa_mj.envs import ForestNavEnv, GuidancePolicy

    disturbances = {"wind": {"mean": [1.0, 0.5, 0.0], "gust": 1.5},
                    "noise": {"position": 0.05, "velocity": 0.05}}

    def episode() -> tuple[list[np.ndarray], list[float], dict[str, Any], int]:
        env = ForestNavEnv(corridor(cylinders=(Cylinder(center=(30.0, 12.0), radius=1.0,
                                                        height=10.0),)),
                           disturbances=disturbances)
        policy = GuidancePolicy(env)
        obs, info = env.reset(seed=3)
        observations, rewards = [obs], []
        while True:
            obs, reward, terminated, truncated, info = env.step(policy(obs, info))
            observations.append(obs)
            rewards.append(reward)
            if terminated or truncated:
                assert env.flight is not None
                compiled = env.flight.segment is not None
                return observations, rewards, info, compiled

    compiled = episode()
    monkeypatch.setattr(forest_nav, "Flight",
                        functools.partial(forest_nav.Flight, compiled_control=False))
    python = episode()
    assert compiled[3] and not python[3]
    assert compiled[2]["end_reason"] == python[2]["end_reason"] == outcomes.REACHED
    np.testing.assert_array_equal(np.array(compiled[0]), np.array(python[0]))
    assert compiled[1] == python[1]
    a, b = reproducible_view(compiled[2]), reproducible_view(python[2])
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_equal(a[key], b[key], err_msg=key)
