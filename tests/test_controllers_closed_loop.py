"""The cascaded PD (``controllers``) closing the loop around the MuJoCo quadrotor: hover, steps,
lines and saturation, flown by the helper loop of ``tests/flight.py``."""

from __future__ import annotations

import numpy as np
import pytest

from apfsa_mj.sim.simulation import Simulation
from controllers.cascaded_pd import Reference
from tests.flight import FlightRecord, fly, open_scene

START = np.array([0.0, 0.0, 5.0])


@pytest.fixture(scope="module")
def sim() -> Simulation:
    return Simulation.from_scene(open_scene(start=START))


def assert_commands_in_range(sim: Simulation, record: FlightRecord) -> None:
    lo = sim.model.actuator_ctrlrange[:, 0]
    hi = sim.model.actuator_ctrlrange[:, 1]
    assert np.all(record.ctrl >= lo) and np.all(record.ctrl <= hi)
    assert np.all(record.applied_ctrl >= lo) and np.all(record.applied_ctrl <= hi)
    np.testing.assert_array_equal(record.ctrl, record.applied_ctrl)


def test_hover_from_the_keyframe_holds_within_2_cm_for_10_s(sim: Simulation) -> None:
    sim.reset()
    target = Reference.hold(START)
    record = fly(sim, lambda t: target, 10.0)
    assert record.t[-1] == pytest.approx(10.0 - 0.01)
    error = np.linalg.norm(record.position - START, axis=1)
    assert error.max() < 0.02
    assert not any(s.violation or s.diverged for s in record.status)
    assert_commands_in_range(sim, record)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_5_m_step_settles_within_3_s_with_under_10_percent_overshoot(
    sim: Simulation, axis: int
) -> None:
    sim.reset()
    goal = START.copy()
    goal[axis] += 5.0
    target = Reference.hold(goal)
    record = fly(sim, lambda t: target, 6.0)
    progress = record.position[:, axis] - START[axis]
    overshoot = (progress.max() - 5.0) / 5.0
    assert overshoot < 0.10
    after = record.t >= 3.0
    # Settled: within 2 % of the step (0.1 m) on the stepped axis and 0.1 m overall.
    assert np.abs(progress[after] - 5.0).max() < 0.1
    assert np.linalg.norm(record.position[after] - goal, axis=1).max() < 0.1
    assert_commands_in_range(sim, record)


def line_reference(t: float, direction: np.ndarray, speed: float, accel: float) -> Reference:
    """Accelerate at ``accel`` up to ``speed`` along ``direction``, then cruise."""
    t_ramp = speed / accel
    if t < t_ramp:
        s, v, a = 0.5 * accel * t * t, accel * t, accel
    else:
        s, v, a = 0.5 * accel * t_ramp**2 + speed * (t - t_ramp), speed, 0.0
    return Reference(
        position=START + s * direction,
        velocity=v * direction,
        yaw=0.0,
        acceleration=a * direction,
    )


def test_straight_line_at_5_m_s_is_tracked_within_0_3_m(sim: Simulation) -> None:
    sim.reset()
    direction = np.array([1.0, 0.6, 0.1])
    direction /= np.linalg.norm(direction)
    record = fly(sim, lambda t: line_reference(t, direction, 5.0, 2.5), 8.0)
    # It really flew the line at 5 m/s: 5 m of ramp plus 6 s of cruise.
    travelled = (record.position[-1] - START) @ direction
    assert travelled == pytest.approx(5.0 + 5.0 * (8.0 - 2.0 - 0.01), abs=0.3)
    tracking = np.linalg.norm(record.position - record.reference, axis=1)
    assert tracking.max() < 0.3
    rel = record.position - START
    cross = np.linalg.norm(rel - np.outer(rel @ direction, direction), axis=1)
    assert cross.max() < 0.3
    assert_commands_in_range(sim, record)


def test_aggressive_demand_saturates_but_commands_stay_in_range(sim: Simulation) -> None:
    sim.reset()
    far = Reference.hold(START + np.array([40.0, -30.0, 10.0]))
    record = fly(sim, lambda t: far, 3.0)
    lo = sim.model.actuator_ctrlrange[:, 0]
    hi = sim.model.actuator_ctrlrange[:, 1]
    assert np.any(np.isclose(record.ctrl, lo)) or np.any(np.isclose(record.ctrl, hi))
    assert_commands_in_range(sim, record)
    assert not sim.diverged
