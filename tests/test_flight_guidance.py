"""Guidance (``apfsa_mj.flight.guidance``): the field guidance's position filter, tracking,
and APF-SA guiding the closed loop to safe arrivals, judged by MuJoCo's sensors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from apfsa_mj.exceptions import ConfigError
from apfsa_mj.flight.config import FlightConfig
from apfsa_mj.flight.guidance import FieldGuidance, GuidanceConfig, TrackGuidance
from apfsa_mj.flight.tracking import PathTracker
from apfsa_mj.planners import make_reactive_planner
from apfsa_mj.run.fly import fly
from apfsa_mj.run.spec import RunSpec
from apfsa_mj.scenarios import get_scene
from apfsa_mj.scene import MovingSphere, Scene, SinusoidMotion, validated

# --- the field guidance's position filter: exact on clean motion, quieter than the noise


def guidance(gain: float) -> FieldGuidance:
    scene = get_scene("forest:0")
    stepper = make_reactive_planner("apfsa", scene).stepper(0)
    return FieldGuidance(stepper, scene, GuidanceConfig(position_filter_gain=gain))


def test_gain_one_passes_the_measurement_through() -> None:
    g = guidance(1.0)
    rng = np.random.default_rng(0)
    for k in range(20):
        p = rng.uniform(0.0, 100.0, 3)
        np.testing.assert_array_equal(g.filtered_position(p, rng.normal(size=3), 0.04 * k), p)


def test_clean_constant_velocity_motion_is_tracked_exactly() -> None:
    g = guidance(0.3)
    v = np.array([3.0, -1.0, 0.5])
    for k in range(50):
        t = 0.04 * k
        p = np.array([10.0, 20.0, 5.0]) + v * t
        np.testing.assert_allclose(g.filtered_position(p, v, t), p, atol=1e-12)


@pytest.mark.parametrize("gain", [0.15, 0.3, 0.6])
def test_white_position_noise_shrinks_by_sqrt_k_over_2_minus_k(gain: float) -> None:
    g = guidance(gain)
    rng = np.random.default_rng(1)
    sigma, v = 0.2, np.array([2.0, 1.0, 0.0])
    errors = []
    for k in range(20000):
        t = 0.04 * k
        truth = v * t
        estimate = g.filtered_position(truth + rng.normal(0.0, sigma, 3), v, t)
        if k > 100:
            errors.append(estimate - truth)
    std = float(np.std(np.array(errors)))
    assert std == pytest.approx(sigma * math.sqrt(gain / (2.0 - gain)), rel=0.05)


@pytest.mark.parametrize("gain", [0.0, -0.1, 1.5, math.nan])
def test_gain_outside_0_1_is_rejected(gain: float) -> None:
    with pytest.raises(ConfigError, match="position_filter_gain"):
        GuidanceConfig(position_filter_gain=gain)


# --- track guidance ----------------------------------------------------------------------


def test_track_guidance_follows_the_path_then_holds_its_end() -> None:
    path = np.array([[0.0, 0.0, 5.0], [20.0, 0.0, 5.0]])
    g = TrackGuidance(PathTracker(path), path[-1], GuidanceConfig(final_approach_m=2.0))
    out = g.update(np.array([5.0, 0.5, 5.0]), np.zeros(3), 0.0)
    np.testing.assert_allclose(out.position, [5.0, 0.0, 5.0])  # the projection on the path
    assert out.velocity[0] > 0.0 and out.status is None and out.yaw == 0.0
    held = g.update(np.array([18.5, 0.0, 5.0]), np.zeros(3), 1.0)  # 1.5 m before the end
    np.testing.assert_array_equal(held.position, path[-1])
    np.testing.assert_array_equal(held.velocity, np.zeros(3))
    assert g.escapes == 0  # a tracked path has no SA escapes


def test_field_guidance_counts_the_escapes_its_stepper_starts() -> None:
    scene = get_scene("paper-local-minimum")
    g = FieldGuidance(make_reactive_planner("apfsa", scene).stepper(0), scene)
    plan = make_reactive_planner("apfsa", scene).plan(0)
    assert plan.sa_escapes >= 1  # APF-SA escapes the trap when it plans
    # Fly the guidance along its own references until it has escaped once.
    position = scene.start_array
    for k in range(5000):
        out = g.update(position, np.zeros(3), 0.04 * k)
        assert out.status is None
        position = position + out.velocity * 0.04
        if g.escapes:
            break
    assert g.escapes == 1


# --- APF-SA guiding the closed loop --------------------------------------------------------


GUIDE = FlightConfig(mode="guide")
SCENES = [
    "demo",
    "paper-local-minimum",
    "paper-unreachable-target",
    "paper-complex",
    *(f"forest:{seed}" for seed in range(10)),
]  # demo: the README's main job


@pytest.mark.parametrize("name", SCENES)
def test_apfsa_guidance_reaches_the_goal_without_contacts(name: str) -> None:
    scene = get_scene(name)
    m = fly(RunSpec.build(scene, "apfsa", flight=GUIDE)).metrics
    assert m["reached"], m["end_reason"]
    assert m["contacts"]["total_events"] == 0
    assert m["contacts"]["tree_steps"] == 0 and m["contacts"]["mover_steps"] == 0
    assert m["no_fly_violations"]["total_events"] == 0
    assert m["out_of_bounds_events"] == 0
    assert m["final_distance_to_goal_m"] < GUIDE.goal_tolerance_m
    # Flown no shorter than the straight line, and not wildly longer than the plan.
    assert m["flown_length_m"] >= scene.straight_line_length - GUIDE.goal_tolerance_m
    assert m["flown_length_m"] < 1.2 * m["planned_length_m"]


@pytest.mark.parametrize("name", ["demo", "paper-complex"])
def test_scenes_with_movers_are_flown_without_contacts_for_every_seed(name: str) -> None:
    """The seed moves the SA draws, and so the track that meets the movers."""
    scene = get_scene(name)
    assert scene.moving_spheres
    for seed in range(1, 6):
        m = fly(RunSpec.build(scene, "apfsa", seed=seed, flight=GUIDE)).metrics
        assert m["reached"], (seed, m["end_reason"])
        assert m["contacts"]["total_events"] == 0, seed
        assert m["min_clearance_m"]["movers"] > 0.0, seed


def crossing_scene() -> Scene:
    """A sphere sweeps across the corridor, reaching the centre line at t = 8.85 s,
    about when a UAV flying the straight line arrives there."""
    omega = 0.5
    return validated(
        Scene(
            name="crossing",
            bounds=((0.0, 0.0, 0.0), (80.0, 20.0, 10.0)),
            uav_radius=0.3,
            start=(5.0, 10.0, 3.0),
            goal=(75.0, 10.0, 3.0),
            moving_spheres=(
                MovingSphere(
                    center=(40.0, 10.0, 3.0),
                    radius=1.5,
                    motion=SinusoidMotion(
                        direction=(0.0, 1.0, 0.0),
                        amplitude=8.0,
                        omega=omega,
                        phase=math.pi - omega * 8.85,
                    ),
                ),
            ),
        )
    )


def test_online_guidance_avoids_a_crossing_mover_that_a_blind_flight_hits() -> None:
    scene = crossing_scene()
    blind = fly(
        RunSpec.build(scene, "apfsa", flight=FlightConfig(mode="guide", ignore_movers=True))
    ).metrics
    assert blind["end_reason"] == "collision"
    assert blind["contacts"]["movers"] == {"mover_0": 1}
    seeing = fly(RunSpec.build(scene, "apfsa", flight=GUIDE)).metrics
    assert seeing["reached"], seeing["end_reason"]
    assert seeing["contacts"]["total_events"] == 0
    assert seeing["min_clearance_m"]["movers"] > 0.0


def test_classic_apf_guidance_stops_stuck_at_the_local_minimum() -> None:
    m = fly(RunSpec.build(get_scene("paper-local-minimum"), "apf", flight=GUIDE)).metrics
    assert m["end_reason"] == "planner: stuck in local minimum"
    assert not m["reached"]
    assert m["contacts"]["total_events"] == 0
