"""Velocity tuning (apfsa_mj.planners.timing): static paths timed to clear moving spheres."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from apfsa_mj.exceptions import ConfigError
from apfsa_mj.geometry import check_path
from apfsa_mj.outcomes import MOVER_IN_THE_WAY, REACHED
from apfsa_mj.planners import make_planner
from apfsa_mj.planners.base import timed_path
from apfsa_mj.planners.timing import (
    VelocityTuning,
    _close_under_waits,
    top_speed_times,
    tune_velocity,
)
from apfsa_mj.scene import MovingSphere, Scene, SinusoidMotion, validated

START, GOAL = (2.0, 10.0, 5.0), (58.0, 10.0, 5.0)
# At the top speed (5 m/s) the UAV passes x = 30 at t = 28 m / 5 m/s = 5.6 s.
PASS_TIME = 28.0 / 5.0


def corridor(*movers: MovingSphere) -> Scene:
    """60 x 20 x 10 m, nothing static: the straight line from START to GOAL is the path."""
    return validated(
        Scene(
            name="corridor",
            bounds=((0.0, 0.0, 0.0), (60.0, 20.0, 10.0)),
            uav_radius=0.3,
            start=START,
            goal=GOAL,
            moving_spheres=movers,
        )
    )


def crossing_scene() -> Scene:
    """A sphere sweeping across the line at x = 30 just as a top-speed flight passes."""
    omega = 0.5
    sweep = SinusoidMotion((0.0, 1.0, 0.0), 6.0, omega, -omega * PASS_TIME)
    return corridor(MovingSphere((30.0, 10.0, 5.0), 1.5, sweep))


def blocking_scene() -> Scene:
    """A sphere sliding to and fro along the line: every timing meets it (it must be
    passed, and there is no room beside it on the line)."""
    return corridor(MovingSphere((30.0, 10.0, 5.0), 1.5, SinusoidMotion((1, 0, 0), 3.0, 0.7)))


def straight() -> np.ndarray:
    return np.array([START, GOAL], dtype=float)


def test_astar_waits_or_slows_for_a_sphere_crossing_at_the_top_speed_moment() -> None:
    scene = crossing_scene()
    fast = timed_path(straight(), scene.speed.max)
    assert not check_path(scene, straight(), fast).ok  # the top speed meets the sphere
    result = make_planner("astar", scene).plan(seed=0)
    assert result.success, result.reason
    assert result.reason == REACHED
    # Verified with the movers at its own times, and later than the top speed.
    assert check_path(scene, result.waypoints, result.times).ok
    assert result.times[-1] > result.length_m / scene.speed.max + 0.05
    tuning = result.extra["velocity_tuning"]
    assert tuning["ok"] and tuning["retimed"] and tuning["delay_s"] > 0.0
    # The path is the same line: the waypoints lie on it, in order.
    assert result.length_m == pytest.approx(scene.straight_line_length, abs=1e-6)
    across = np.tile([10.0, 5.0], (len(result.waypoints), 1))
    np.testing.assert_allclose(result.waypoints[:, 1:], across)
    assert np.all(np.diff(result.waypoints[:, 0]) >= -1e-12)
    assert np.all(np.diff(result.times) > 0.0)


def test_the_tuned_speeds_keep_to_the_scene_s_limits_or_hover() -> None:
    scene = crossing_scene()
    out = tune_velocity(scene, straight())
    assert out.ok and out.retimed
    seg = np.linalg.norm(np.diff(out.waypoints, axis=0), axis=1)
    speed = seg / np.diff(out.times)
    moving = seg > 1e-9
    assert np.all(speed[moving] <= scene.speed.max * (1 + 1e-9))
    assert np.all(speed[moving] >= scene.speed.min * (1 - 1e-9))
    # Hovering time is what the zero-length segments take.
    assert out.hover_s == pytest.approx(float(np.diff(out.times)[~moving].sum()), abs=1e-9)
    assert out.delay_s == pytest.approx(out.times[-1] - scene.straight_line_length / 5.0)


def test_no_speed_profile_avoids_a_sphere_sliding_along_the_line() -> None:
    scene = blocking_scene()
    result = make_planner("astar", scene).plan(seed=0)
    assert result.success is False
    assert result.reason.startswith(MOVER_IN_THE_WAY)
    assert re_search(r"moving sphere 0 at t = \d+\.\d\d s", result.reason)
    assert "no speed profile within 1-5 m/s" in result.reason
    # The static path is kept, timed at the top speed, and fails the timed check.
    np.testing.assert_allclose(result.waypoints[[0, -1]], straight())
    np.testing.assert_allclose(result.times, timed_path(result.waypoints, 5.0))
    assert not check_path(scene, result.waypoints, result.times).ok
    assert result.extra["velocity_tuning"]["ok"] is False
    assert result.extra["velocity_tuning"]["conflict_sphere"] == 0


def re_search(pattern: str, text: str) -> bool:
    import re

    return re.search(pattern, text) is not None


def test_a_clear_path_keeps_the_top_speed_times_exactly() -> None:
    far = MovingSphere((30.0, 18.0, 5.0), 0.5, SinusoidMotion((0, 0, 1), 1.0, 0.3))
    scene = corridor(far)
    out = tune_velocity(scene, straight())
    assert out.ok and not out.retimed and not out.searched
    np.testing.assert_array_equal(out.times, timed_path(straight(), 5.0))
    np.testing.assert_array_equal(out.times, top_speed_times(straight(), 5.0))
    # Without moving spheres, A*'s result carries no tuning at all.
    plain = make_planner("astar", corridor()).plan(seed=0)
    assert "velocity_tuning" not in plain.extra
    np.testing.assert_array_equal(plain.times, timed_path(plain.waypoints, 5.0))


def test_a_sphere_covering_the_start_at_t0_is_named() -> None:
    sitting = MovingSphere(START, 1.0, SinusoidMotion((0, 0, 1), 0.5, 0.1))
    # Loading a scene file refuses such a start; a scene built in code is not checked.
    scene = dataclasses.replace(corridor(), moving_spheres=(sitting,))
    out = tune_velocity(scene, straight())
    assert not out.ok
    assert out.conflict is not None and out.conflict.sphere == 0
    assert out.conflict.time_s == 0.0 and out.conflict.distance_m == 0.0


def test_hovering_closure_matches_a_step_by_step_reference() -> None:
    rng = np.random.default_rng(3)
    for _ in range(200):
        n = int(rng.integers(1, 30))
        start = rng.random(n) < 0.2
        waits = rng.random(n) < 0.7
        want = start.copy()
        for j in range(1, n):
            want[j] |= want[j - 1] and waits[j - 1]
        np.testing.assert_array_equal(_close_under_waits(start, waits), want)


@pytest.mark.parametrize(
    "bad",
    [{"station_m": 0.0}, {"clearance_m": -0.1}, {"max_delay_s": -1.0}, {"mover_step_m": 0.0},
     {"station_m": math.inf}],
)  # fmt: skip
def test_bad_tuning_settings_are_rejected(bad: dict[str, float]) -> None:
    (key,) = bad
    with pytest.raises(ConfigError, match=key):
        VelocityTuning(**bad)
