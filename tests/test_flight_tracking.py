"""The path tracker (``apfsa_mj.flight.tracking.PathTracker``): projection, speeds, the end."""

from __future__ import annotations

import math

import numpy as np
import pytest

from apfsa_mj.exceptions import ConfigError
from apfsa_mj.flight.tracking import PathTracker, TrackerConfig

# An L: 20 m along x, a 90 degree corner, 10 m along y.
L_PATH = np.array([[0.0, 0.0, 5.0], [20.0, 0.0, 5.0], [20.0, 10.0, 5.0]])
CONFIG = TrackerConfig(cruise_speed=5.0, deceleration=2.0, corner_speed_fraction=0.3)


def test_the_reference_is_the_projection_on_the_path_with_the_tangent_velocity() -> None:
    tracker = PathTracker(L_PATH, CONFIG)
    ref = tracker.reference(np.array([3.0, 1.5, 6.0]))  # off to the side and above
    np.testing.assert_allclose(ref.position, [3.0, 0.0, 5.0])
    assert ref.progress == pytest.approx(3.0)
    assert ref.remaining == pytest.approx(27.0)
    np.testing.assert_allclose(ref.velocity, [5.0, 0.0, 0.0])  # cruise, along +x
    assert ref.yaw == pytest.approx(0.0)


def test_progress_is_monotone_it_does_not_fall_back_to_an_earlier_segment() -> None:
    tracker = PathTracker(L_PATH, CONFIG)
    on_leg_two = tracker.reference(np.array([20.0, 4.0, 5.0]))
    assert on_leg_two.progress == pytest.approx(24.0)
    assert on_leg_two.yaw == pytest.approx(math.pi / 2)
    # Nearer to the first leg now, but the tracker stays on the second one.
    back = tracker.reference(np.array([17.0, 0.5, 5.0]))
    np.testing.assert_allclose(back.position, [20.0, 0.5, 5.0])
    assert back.progress == pytest.approx(20.5)


def test_corner_speeds_follow_the_turn_angle() -> None:
    straight = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [20.0, 0.0, 0.0]])
    shallow = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [20.0, 10.0, 0.0]])  # 45 degrees
    u_turn = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    cruise, fraction = CONFIG.cruise_speed, CONFIG.corner_speed_fraction
    speed = {
        name: PathTracker(path, CONFIG).speed_limit(10.0 - 1e-9, 0)
        for name, path in (
            ("straight", straight),
            ("shallow", shallow),
            ("L", L_PATH),
            ("u", u_turn),
        )
    }
    assert speed["straight"] == pytest.approx(cruise)
    assert speed["shallow"] == pytest.approx(cruise * (fraction + (1 - fraction) * math.sqrt(0.5)))
    assert speed["u"] == pytest.approx(0.05 * cruise)  # the floor of a full reversal
    # The L's corner is 10 m further on: the braking curve sqrt(v_c^2 + 2 a d) allows cruise.
    assert speed["L"] == pytest.approx(cruise)


def test_the_speed_brakes_towards_the_corner_and_the_end() -> None:
    tracker = PathTracker(L_PATH, CONFIG)
    corner = CONFIG.corner_speed_fraction * CONFIG.cruise_speed
    for distance in (0.0, 1.0, 4.0):
        s = 20.0 - distance
        assert tracker.speed_limit(s, 0) == pytest.approx(
            min(CONFIG.cruise_speed, math.sqrt(corner**2 + 2 * CONFIG.deceleration * distance))
        )
    assert tracker.speed_limit(29.0, 1) == pytest.approx(math.sqrt(2 * 2.0 * 1.0))  # 1 m to go


def test_at_the_end_the_reference_is_the_last_waypoint_at_rest() -> None:
    tracker = PathTracker(L_PATH, CONFIG)
    tracker.reference(np.array([20.0, 5.0, 5.0]))
    end = tracker.reference(np.array([20.5, 12.0, 5.0]))  # beyond the end
    np.testing.assert_allclose(end.position, L_PATH[-1])
    np.testing.assert_array_equal(end.velocity, np.zeros(3))
    assert end.remaining == pytest.approx(0.0) and end.progress == pytest.approx(30.0)
    assert end.yaw == pytest.approx(math.pi / 2)


def test_repeated_waypoints_are_dropped_and_a_single_point_is_held() -> None:
    repeated = np.array([[0.0, 0.0, 5.0], [0.0, 0.0, 5.0], [10.0, 0.0, 5.0], [10.0, 0.0, 5.0]])
    tracker = PathTracker(repeated, CONFIG)
    assert len(tracker.waypoints) == 2 and tracker.length == pytest.approx(10.0)
    hold = PathTracker(np.array([[1.0, 2.0, 3.0]]), CONFIG).reference(np.array([0.0, 0.0, 3.0]))
    np.testing.assert_array_equal(hold.position, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(hold.velocity, np.zeros(3))
    with pytest.raises(ConfigError, match="no waypoints"):
        PathTracker(np.zeros((0, 3)))


def test_point_at_clamps_to_the_path() -> None:
    tracker = PathTracker(L_PATH, CONFIG)
    np.testing.assert_allclose(tracker.point_at(-5.0), L_PATH[0])
    np.testing.assert_allclose(tracker.point_at(25.0), [20.0, 5.0, 5.0])
    np.testing.assert_allclose(tracker.point_at(99.0), L_PATH[-1])
