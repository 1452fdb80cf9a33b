"""APF-SA as online guidance in the closed loop: safe arrivals, judged by MuJoCo's sensors."""

from __future__ import annotations

import math

import pytest

from apfsa_mj.flight.runner import FlightConfig, fly
from apfsa_mj.scenarios import get_scene
from apfsa_mj.scene import MovingSphere, Scene, SinusoidMotion, validated

GUIDE = FlightConfig(mode="guide")
SCENES = ["demo", "paper-local-minimum", "paper-unreachable-target", "paper-complex",
          *(f"forest:{seed}" for seed in range(10))]  # demo: the README's main job


@pytest.mark.parametrize("name", SCENES)
def test_apfsa_guidance_reaches_the_goal_without_contacts(name: str) -> None:
    scene = get_scene(name)
    m = fly(scene, "apfsa", config=GUIDE, video=False).metrics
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
        m = fly(scene, "apfsa", seed=seed, config=GUIDE, video=False).metrics
        assert m["reached"], (seed, m["end_reason"])
        assert m["contacts"]["total_events"] == 0, seed
        assert m["min_clearance_m"]["movers"] > 0.0, seed


def crossing_scene() -> Scene:
    """A sphere sweeps across the corridor, reaching the centre line at t = 8.5 s,
    about when a UAV flying the straight line arrives there."""
    omega = 0.5
    return validated(Scene(
        name="crossing",
        bounds=((0.0, 0.0, 0.0), (80.0, 20.0, 10.0)),
        uav_radius=0.3,
        start=(5.0, 10.0, 3.0),
        goal=(75.0, 10.0, 3.0),
        moving_spheres=(
            MovingSphere(center=(40.0, 10.0, 3.0), radius=1.5,
                         motion=SinusoidMotion(direction=(0.0, 1.0, 0.0), amplitude=8.0,
                                               omega=omega, phase=math.pi - omega * 8.5)),
        ),
    ))


def test_online_guidance_avoids_a_crossing_mover_that_a_blind_flight_hits() -> None:
    scene = crossing_scene()
    blind = fly(scene, "apfsa", config=FlightConfig(mode="guide", ignore_movers=True),
                video=False).metrics
    assert blind["end_reason"] == "collision"
    assert blind["contacts"]["movers"] == {"mover_0": 1}
    seeing = fly(scene, "apfsa", config=GUIDE, video=False).metrics
    assert seeing["reached"], seeing["end_reason"]
    assert seeing["contacts"]["total_events"] == 0
    assert seeing["min_clearance_m"]["movers"] > 0.0


def test_classic_apf_guidance_stops_stuck_at_the_local_minimum() -> None:
    m = fly(get_scene("paper-local-minimum"), "apf", config=GUIDE, video=False).metrics
    assert m["end_reason"] == "planner: stuck in local minimum"
    assert not m["reached"]
    assert m["contacts"]["total_events"] == 0
