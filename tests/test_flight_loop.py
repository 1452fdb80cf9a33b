"""The flight loop (``apfsa_mj.flight.loop.Flight``): its named steps and every end reason."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest

from apfsa_mj import outcomes
from apfsa_mj.flight.config import FlightConfig
from apfsa_mj.flight.guidance import FieldGuidance
from apfsa_mj.flight.loop import Flight
from apfsa_mj.flight.reference import ReferenceConfig
from apfsa_mj.flight.result import FlightResult, Progress
from apfsa_mj.flight.view import planning_view
from apfsa_mj.geometry import cylinder_distance, sphere_distance
from apfsa_mj.planners import make_planner
from apfsa_mj.planners.base import PlanResult, timed_path
from apfsa_mj.run.fly import fly
from apfsa_mj.run.spec import RunSpec
from apfsa_mj.scenarios import get_scene
from apfsa_mj.scene import Cylinder, EnergyModel, Scene, Sphere
from apfsa_mj.scene.disturbances import Disturbances, SensorNoiseConfig
from apfsa_mj.sim.simulation import StepStatus
from controllers import CascadedPD
from tests.flight import corridor, straight_plan

TRACK = FlightConfig(mode="track")
GUIDE = FlightConfig(mode="guide")
TREE = Cylinder(center=(30.0, 10.5), radius=1.5, height=10.0)


def flight(
    scene: Scene, planner: str, config: FlightConfig, plan: PlanResult | None = None,
    *, compiled_control: bool = True,
) -> Flight:
    """A flight of ``scene`` (planned by ``planner`` in the planning view unless given)."""
    view = planning_view(scene, config)
    if plan is None:
        plan = make_planner(planner, view).plan(0)
    return Flight(scene, planner, plan, config, planning_scene=view,
                  compiled_control=compiled_control)


def flown(
    scene: Scene, planner: str, config: FlightConfig, plan: PlanResult | None = None
) -> FlightResult:
    """Run a :func:`flight` to its end."""
    f = flight(scene, planner, config, plan)
    f.run()
    return f.finish()


def path_plan(scene: Scene, waypoints: list[tuple[float, float, float]]) -> PlanResult:
    """A successful 'plan' through ``waypoints``."""
    w = np.array(waypoints, dtype=float)
    return dataclasses.replace(
        straight_plan(scene), waypoints=w, times=timed_path(w, scene.speed.max)
    )


# --- the named steps -------------------------------------------------------------------


def test_a_control_tick_logs_a_row_and_a_step_advances_the_physics() -> None:
    f = flight(corridor(), "astar", TRACK, straight_plan(corridor()))
    assert f.control_steps == 0 and len(f.recorder) == 0
    assert f.control_tick() is None
    assert len(f.recorder) == 1  # the row of the state before the step
    before = f.sim.time
    status = f.step()
    assert f.sim.time == pytest.approx(before + TRACK.physics_per_control * TRACK.timestep)
    assert f.control_steps == 1
    assert status == StepStatus()  # hovering at the start touches nothing
    assert f.state == f.sim.state_flat()
    assert f.termination(status) is None


def test_termination_checks_in_order_physics_energy_goal_time_then_stop_requests() -> None:
    f = flight(corridor(), "astar", TRACK, straight_plan(corridor()))
    f.control_tick()
    f.step()
    order = [
        (StepStatus(diverged=True, tree_contact=True), outcomes.DIVERGED),
        (StepStatus(tree_contact=True, no_fly=True), outcomes.COLLISION),
        (StepStatus(ground_contact=True), outcomes.COLLISION),
        (StepStatus(mover_contact=True), outcomes.COLLISION),
        (StepStatus(no_fly=True, out_of_bounds=True), outcomes.NO_FLY),
        (StepStatus(out_of_bounds=True), outcomes.LEFT_BOUNDS),
    ]
    for status, reason in order:
        assert f.termination(status) == reason, status
    assert f.termination(StepStatus(), lambda: 0) is None
    assert f.termination(StepStatus(), lambda: 1) == outcomes.INTERRUPTED


def test_the_goal_is_reached_only_close_to_it_and_slow() -> None:
    scene = corridor()
    f = flight(scene, "astar", TRACK, straight_plan(scene))
    goal = list(scene.goal)
    near = [goal[0] - 0.9 * TRACK.goal_tolerance_m, goal[1], goal[2]]
    far = [goal[0] - 1.1 * TRACK.goal_tolerance_m, goal[1], goal[2]]
    slow = [0.9 * TRACK.goal_speed_mps, 0.0, 0.0]
    fast = [1.1 * TRACK.goal_speed_mps, 0.0, 0.0]
    quaternion, rates = [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
    for position, velocity, reason in (
        (near, slow, outcomes.REACHED),
        (near, fast, None),
        (far, slow, None),
    ):
        f.state = [*position, *quaternion, *velocity, *rates]
        assert f.termination(StepStatus()) == reason, (position, velocity)


def test_progress_is_reported_every_so_many_control_steps() -> None:
    scene = corridor()
    f = flight(scene, "astar", dataclasses.replace(TRACK, time_limit_s=6.0), straight_plan(scene))
    reports: list[Progress] = []
    assert f.run(progress=reports.append, progress_every=100) == outcomes.TIME_LIMIT
    assert len(reports) == f.control_steps // 100 == 6
    assert [round(p.sim_time, 6) for p in reports] == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    last = reports[-2]
    assert last.time_limit == 6.0
    assert 0.0 < last.distance_to_goal < 50.0 and last.speed > 0.5


# --- end reasons -----------------------------------------------------------------------


def test_flying_straight_at_a_tree_ends_in_a_sensor_collision() -> None:
    scene = corridor(cylinders=(Cylinder(center=(30.0, 10.0), radius=1.0, height=10.0),))
    result = flown(scene, "astar", TRACK, straight_plan(scene))
    m = result.metrics
    assert m["end_reason"] == "collision"
    assert m["collided"] is True
    assert m["contacts"]["trees"] == {"tree_0": 1}
    # The sensor fired when the UAV's bounding sphere reached the trunk: at the last
    # logged state the centre is within the bounding radius of the surface, and until
    # shortly before it was clear.
    log = result.log
    d = cylinder_distance(
        log.position, scene.cylinder_centers, scene.cylinder_radii, scene.cylinder_heights
    )[:, 0]
    assert d[-1] < scene.uav_radius
    assert d[-1] > -0.2
    assert np.all(d[:-3] > 0.0)
    # Expected time: 24 m to the trunk surface at <= 5 m/s, from rest.
    assert 24.0 / 5.0 < m["flight_time_s"] < 24.0 / 5.0 + 3.0
    assert log.tree_contact[-1] == 1
    assert log.tree_contact[:-1].sum() == 0


def test_flying_through_a_no_fly_sphere_is_a_violation_not_a_collision() -> None:
    scene = corridor(spheres=(Sphere(center=(30.0, 10.0, 3.0), radius=3.0),))
    result = flown(scene, "astar", TRACK, straight_plan(scene))
    m = result.metrics
    assert m["end_reason"] == "no-fly violation"
    assert m["collided"] is False
    assert m["no_fly_violations"]["spheres"] == {"nofly_0": 1}
    d = sphere_distance(result.log.position, scene.sphere_centers, scene.sphere_radii)[:, 0]
    assert d[-1] < scene.uav_radius  # some UAV geometry is inside the sphere
    assert np.all(d[:-3] > 0.0)


def test_a_path_out_of_the_bounds_ends_as_left_bounds() -> None:
    scene = corridor()
    plan = path_plan(scene, [scene.start, (20.0, 24.0, 3.0), scene.goal])  # y <= 20 inside
    m = flown(scene, "astar", TRACK, plan).metrics
    assert m["end_reason"] == outcomes.LEFT_BOUNDS
    assert m["out_of_bounds_events"] == 1 and m["collided"] is False


def test_a_flight_that_cannot_keep_the_floor_ends_below_minimum_height() -> None:
    """A payload four times the UAV's mass: the motors cannot hold it up, and it sinks."""
    scene = dataclasses.replace(corridor(), disturbances=Disturbances(payload_mass_error=3.0))
    result = flown(scene, "astar", TRACK, straight_plan(scene))
    m = result.metrics
    assert m["end_reason"] == outcomes.BELOW_FLOOR == "below minimum height"
    floor = TRACK.floor(scene)
    assert m["floor_m"] == floor == 2.0
    # It ended on the first step below the floor less its tolerance, before any contact.
    z = result.log.position[:, 2]
    assert z[-1] < floor - TRACK.floor_tolerance_m <= z[:-1].min()
    assert m["collided"] is False
    # Without a floor the same flight sinks on to the ground.
    grounded = flown(scene, "astar", dataclasses.replace(TRACK, min_agl_m=0.0),
                     straight_plan(scene)).metrics
    assert grounded["end_reason"] == outcomes.COLLISION and grounded["contacts"]["ground"] >= 1


def test_the_energy_budget_ends_the_flight_once_the_flown_energy_passes_it() -> None:
    scene = corridor(energy=EnergyModel(w_per_m=40.0, w_max=400.0))  # 10 m of flight
    m = flown(scene, "astar", TRACK, straight_plan(scene)).metrics
    assert m["end_reason"] == outcomes.ENERGY_EXCEEDED == "energy budget exceeded"
    # It stopped on the step that passed the budget (one control step is < 0.06 m).
    assert 400.0 < m["energy_paper_j"] < 400.0 + 40.0 * 0.06


def test_the_time_limit_ends_the_flight_and_the_log_ends_with_the_final_state() -> None:
    scene = corridor()
    f = flight(scene, "astar", dataclasses.replace(TRACK, time_limit_s=2.0), straight_plan(scene))
    assert f.run() == outcomes.TIME_LIMIT
    result = f.finish()
    assert len(result.log) == f.control_steps + 1
    # It ended on the first step at or past the limit.
    assert result.log.t[-2] < 2.0 <= result.log.t[-1] < 2.0 + 0.011
    np.testing.assert_array_equal(result.log.position[-1], f.sim.position)


@pytest.mark.parametrize("compiled_control", [False, True])
def test_a_stop_request_interrupts_the_flight_at_the_next_poll(compiled_control: bool) -> None:
    """Polled after every control step in Python; after every compiled run of control
    steps (up to the next guidance tick) otherwise: the flight ends at the poll that
    sees the request."""
    scene = corridor()
    f = flight(scene, "astar", TRACK, straight_plan(scene), compiled_control=compiled_control)
    assert (f.segment is not None) == compiled_control
    polls = [0]

    def stop_requests() -> int:
        polls[0] += 1
        return int(polls[0] >= 40)

    assert f.run(stop_requests=stop_requests) == outcomes.INTERRUPTED
    per_poll = TRACK.control_per_guidance if compiled_control else 1
    assert polls[0] == 40 and f.control_steps == 40 * per_poll


def test_track_mode_refuses_to_fly_without_a_plan() -> None:
    # The goal is sealed by a full-height ring of trees: no planner finds a path.
    ring = tuple(
        Cylinder(center=(45 + 4 * math.cos(a), 10 + 4 * math.sin(a)), radius=0.9, height=10.0)
        for a in np.linspace(0, 2 * math.pi, 16, endpoint=False)
    )
    scene = corridor(cylinders=ring, goal=(45.0, 10.0, 3.0))
    f = flight(scene, "astar", TRACK)
    assert f.end_reason == outcomes.no_plan(f.plan.reason)
    assert f.run() == f.end_reason  # it ends before the first control step
    result = f.finish()
    assert result.metrics["end_reason"].startswith("no plan: ")
    assert not result.metrics["reached"]
    assert len(result.log) == 0  # nothing was flown


def test_a_non_finite_motor_command_ends_the_flight_as_diverged(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    scene = corridor()
    f = flight(scene, "astar", TRACK, straight_plan(scene))
    real = f.controller.update_flat
    calls = [0]

    def broken(*args: Any) -> list[float]:
        calls[0] += 1
        u = real(*args)
        return [math.nan, *u[1:]] if calls[0] == 30 else u

    monkeypatch.setattr(f.controller, "update_flat", broken)
    assert f.run() == outcomes.DIVERGED
    m = f.finish().metrics
    assert f.control_steps == 29 and m["control_steps"] == 30  # the last tick is logged
    assert m["divergence"] == "non-finite motor command at t = 0.290 s"


# --- what the guidance and the controller see -------------------------------------------


def test_guidance_and_controller_see_the_noisy_state_and_the_log_the_true_one(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    controller_seen: list[list[float]] = []
    guidance_seen: list[np.ndarray] = []

    class RecordingPD(CascadedPD):
        def update_flat(self, state: Any, *args: Any, **kwargs: Any) -> list[float]:
            controller_seen.append(list(state))
            return super().update_flat(state, *args, **kwargs)

    original = FieldGuidance.update

    def recording_update(self: FieldGuidance, position: np.ndarray, *args: Any) -> Any:
        guidance_seen.append(np.array(position))
        return original(self, position, *args)

    monkeypatch.setattr("apfsa_mj.flight.loop.CascadedPD", RecordingPD)
    monkeypatch.setattr(FieldGuidance, "update", recording_update)
    noise = SensorNoiseConfig(position=0.05, velocity=0.1)
    scene = corridor(cylinders=(TREE,), disturbances=Disturbances(noise=noise))
    result = flown(scene, "apfsa", dataclasses.replace(GUIDE, time_limit_s=4.0))
    log = result.log
    seen = np.array(controller_seen)
    n = len(seen)
    assert n >= 300 and len(log) == n + 1  # plus the final state
    position_error = seen[:, 0:3] - log.position[:n]
    velocity_error = seen[:, 7:10] - log.velocity[:n]
    assert position_error.std(axis=0) == pytest.approx([0.05] * 3, rel=0.2)
    assert velocity_error.std(axis=0) == pytest.approx([0.1] * 3, rel=0.2)
    assert np.array_equal(seen[:, 3:7], log.quaternion[:n])  # no attitude noise configured
    # Guidance ticks every 4th control step and sees the same measurement.
    ticks = np.array(guidance_seen)
    assert np.array_equal(ticks, seen[::4, 0:3][: len(ticks)])
    reported = result.metrics["disturbances"]["position_error_rms_m"]
    assert reported == pytest.approx(float(np.sqrt((position_error**2).sum(1).mean())), rel=1e-6)


# --- stepping from outside (apfsa_mj.envs) ----------------------------------------------


def _noisy_corridor() -> Scene:
    noise = Disturbances(noise=SensorNoiseConfig(position=0.05, velocity=0.05))
    return dataclasses.replace(corridor(cylinders=(TREE,)), disturbances=noise)


def test_advancing_in_chunks_with_measurements_asked_ahead_is_the_same_flight() -> None:
    scene = _noisy_corridor()
    # The direct reference: the first reference is then the first tick's measurement.
    direct = dataclasses.replace(GUIDE, reference=ReferenceConfig(mode="direct"))
    whole = flight(scene, "apfsa", direct)
    whole.run()
    chunked = flight(scene, "apfsa", direct)
    seen = []
    while chunked.end_reason is None:
        seen.append(chunked.measurement())
        assert chunked.measurement() is seen[-1]  # drawn once per control step
        chunked.advance(3)
    assert chunked.end_reason == whole.end_reason == outcomes.REACHED
    a, b = whole.finish(), chunked.finish()
    np.testing.assert_array_equal(a.log.position, b.log.position)
    np.testing.assert_array_equal(a.log.ref_position, b.log.ref_position)
    assert a.metrics["flown_length_m"] == b.metrics["flown_length_m"]
    assert chunked.advance(5) == outcomes.REACHED  # an ended flight stays ended
    assert len(chunked.finish().log) == len(b.log)
    # what was asked ahead is what the guidance saw at that tick
    assert not np.array_equal(seen[0][0:3], scene.start)
    np.testing.assert_array_equal(b.log.ref_position[0], seen[0][0:3])


def test_an_outside_guidance_and_controller_fly_instead_of_the_planner_s() -> None:
    from apfsa_mj.flight.guidance import GuidanceOutput

    class Hold:
        escapes = 0

        def update(self, position: np.ndarray, velocity: np.ndarray, t: float) -> GuidanceOutput:
            return GuidanceOutput(np.array([5.0, 10.0, 4.0]), np.zeros(3), 0.0)

    scene = corridor()
    config = dataclasses.replace(GUIDE, time_limit_s=6.0)  # the smooth reference climbs in ~4 s
    f = Flight(scene, "my policy", straight_plan(scene), config, guidance=Hold())
    assert f.run() == outcomes.TIME_LIMIT
    result = f.finish()
    assert result.log.position[-1, 2] == pytest.approx(4.0, abs=0.1)  # climbed to the hold
    assert result.metrics["planner"] == "my policy"
    assert result.metrics["configuration"]["planner_params"] is None
    built = []

    def idle(vehicle: Any) -> CascadedPD:
        pd = CascadedPD(vehicle, config.gains, period_s=0.01)
        built.append(pd)
        return pd

    g = Flight(scene, "apfsa", straight_plan(scene), config, controller=idle)
    assert g.controller is built[0] and built[0].vehicle is g.sim.vehicle


# --- what a real quadrotor could follow -------------------------------------------------

QUALITY_FLIGHTS = [("demo", "apfsa")] + [
    (name, planner)
    for planner in ("apfsa", "apfsa-plus")
    for name in ("paper-local-minimum", "paper-unreachable-target", "paper-complex",
                 "forest:0", "forest:1", "forest:2", "forest:3", "forest:4")
]


@pytest.mark.parametrize(("name", "planner"), QUALITY_FLIGHTS)
def test_default_flights_keep_the_floor_without_contact_within_the_reference_limits(
    name: str, planner: str
) -> None:
    """The default ``apfsa-mj fly`` (demo), and the paper scenes and forests, guided."""
    spec = RunSpec.build(get_scene(name), planner)
    cfg = spec.flight
    assert cfg.mode == "guide" and cfg.reference.mode == "jerk" and cfg.min_agl_m == 2.0
    result = fly(spec)
    m, log = result.metrics, result.log
    assert m["contacts"]["total_events"] == 0 and m["no_fly_violations"]["total_events"] == 0
    assert log.position[:, 2].min() >= cfg.min_agl_m
    assert m["flight_quality"]["min_height_m"] >= cfg.min_agl_m
    accel = np.diff(log.ref_velocity, axis=0) / np.diff(log.t)[:, None]
    assert np.hypot(accel[:, 0], accel[:, 1]).max() <= cfg.reference.max_accel_xy + 1e-6
    assert np.abs(accel[:, 2]).max() <= cfg.reference.max_accel_z + 1e-6
    assert m["reached"], m["end_reason"]


def test_flying_straight_into_a_slope_ends_in_a_terrain_collision() -> None:
    from tests.terrain import ridge_scene

    scene = ridge_scene()
    no_floor = dataclasses.replace(TRACK, min_agl_m=0.0)
    result = flown(scene, "astar", no_floor, straight_plan(scene))
    m = result.metrics
    assert m["end_reason"] == outcomes.TERRAIN_COLLISION == "terrain collision"
    assert m["collided"] is True
    assert m["contacts"]["terrain"] == 1 and m["contacts"]["ground"] == 0
    log = result.log
    assert log.terrain_contact is not None and log.agl is not None
    assert log.terrain_contact[-1] == 1 and log.terrain_contact[:-1].sum() == 0
    # The sensor fired when the UAV reached the slope: its centre is within its
    # bounding radius of the surface at the end, and was clear before.
    clear = m["min_clearance_m"]["terrain"]
    assert -0.2 < clear < 0.05
    terrain = scene.terrain
    assert terrain is not None
    p = log.position
    np.testing.assert_allclose(log.agl, p[:, 2] - terrain.height(p[:, 0], p[:, 1]))
    assert m["min_height_above_ground_m"] == pytest.approx(log.agl.min())


def test_over_terrain_the_floor_is_a_height_above_the_ground() -> None:
    """min_agl_m over a terrain: the flight ends below minimum height on its AGL."""
    from apfsa_mj.flight.view import terrain_lift
    from apfsa_mj.scene import with_margin
    from tests.terrain import ridge_scene

    scene = ridge_scene()
    config = dataclasses.replace(TRACK, min_agl_m=2.0)
    assert config.floor(scene) == 0.0  # no floor above z = 0 over a terrain ...
    result = flown(scene, "astar", config, straight_plan(scene))
    m = result.metrics
    assert m["end_reason"] == outcomes.BELOW_FLOOR
    assert m["collided"] is False  # ... it ended before the slope was touched
    log = result.log
    assert log.agl is not None
    lift = terrain_lift(with_margin(scene, config.safety_margin_m), config.min_agl_m)
    assert 1.0 < lift <= 2.0
    assert log.agl[-1] < lift - config.floor_tolerance_m <= log.agl[:-1].min()
    assert log.position[:, 2].min() > 3.5  # far above z = 0 all the way


@pytest.mark.parametrize("planner", ["apfsa", "apfsa-plus", "apf"])
def test_online_the_step_budget_is_the_flights_time_limit_not_the_planning_budget(
    planner: str,
) -> None:
    """A long flight (km-scale terrain, a headwind) is bounded by its time limit: the
    stepper's ``max_steps``, one per guidance tick online, is raised to the ticks of the
    time limit unless the caller set it (a long flight over mountain:4 against a 6 m/s
    wind once ended as ``planner: step budget exhausted`` after 800 s of a 1860 s limit)."""
    from apfsa_mj.flight.loop import online_planner

    scene = get_scene("demo")
    default = make_planner(planner, scene).params.max_steps  # type: ignore[attr-defined]
    long = FlightConfig(time_limit_s=2000.0)  # 50,000 ticks at 25 Hz
    assert online_planner(planner, scene, long, None).params.max_steps == 50_001  # type: ignore[attr-defined]
    kept = online_planner(planner, scene, long, {"max_steps": 50})
    assert kept.params.max_steps == 50  # type: ignore[attr-defined]
    longest = FlightConfig(time_limit_s=FlightConfig.MAX_TIME_LIMIT_S)  # more ticks than allowed
    assert online_planner(planner, scene, longest, None).params.max_steps == 10_000_000  # type: ignore[attr-defined]
    short = FlightConfig(time_limit_s=100.0)
    assert online_planner(planner, scene, short, None).params.max_steps == default  # type: ignore[attr-defined]
    flight = Flight(scene, planner, make_planner(planner, scene).plan(0), long)
    assert isinstance(flight.guidance, FieldGuidance)
    assert flight.guidance.stepper.params.max_steps == 50_001  # type: ignore[attr-defined]


def test_a_flight_reuses_a_matching_simulation_and_flies_as_in_a_new_one() -> None:
    """``reuse=``: the earlier flight's simulation when it was built from the same scene
    object with the same settings (reset, the same flight as in a new one), else a new one."""
    scene = corridor(cylinders=(TREE,))
    plan = straight_plan(scene)
    first = Flight(scene, "apfsa", plan, TRACK)
    assert first.run() == outcomes.COLLISION  # straight into the tree: a used world
    again = Flight(scene, "apfsa", plan, TRACK, reuse=first.sim)
    assert again.sim is first.sim
    new = Flight(scene, "apfsa", plan, TRACK)
    assert again.run() == new.run() == outcomes.COLLISION
    a, b = again.finish(), new.finish()
    np.testing.assert_array_equal(a.log.position, b.log.position)
    assert a.metrics["contacts"] == b.metrics["contacts"]
    # Another scene object (even an equal one), other world settings: a world of its own.
    assert Flight(corridor(cylinders=(TREE,)), "apfsa", plan, TRACK, reuse=first.sim).sim \
        is not first.sim
    finer = dataclasses.replace(TRACK, timestep=0.0025)
    assert Flight(scene, "apfsa", plan, finer, reuse=first.sim).sim is not first.sim
