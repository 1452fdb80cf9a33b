"""The cascaded PD (``controllers``) closing the loop around the MuJoCo quadrotor: hover, steps,
lines and saturation, flown by the helper loop of ``tests/flight.py``."""

from __future__ import annotations

import numpy as np
import pytest

from apfsa_mj.scene import Cylinder, Scene, validated
from apfsa_mj.scene.disturbances import Disturbances, MotorFault
from apfsa_mj.sim.simulation import Simulation
from controllers.cascaded_pd import CascadedPD, PDGains, Reference
from tests.flight import STEPS_PER_CONTROL, FlightRecord, fly, open_scene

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
    # 50 m away and turned by 2 rad: the yaw demand alone (K_yaw sin 2 J_z = 0.64 N m)
    # is beyond the rotors' drag torque at hover (0.26 N m).
    far = Reference.hold(START + np.array([40.0, -30.0, 10.0]), yaw=2.0)
    record = fly(sim, lambda t: far, 3.0)
    lo = sim.model.actuator_ctrlrange[:, 0]
    hi = sim.model.actuator_ctrlrange[:, 1]
    assert np.any(np.isclose(record.ctrl, lo)) or np.any(np.isclose(record.ctrl, hi))
    assert_commands_in_range(sim, record)
    assert not sim.diverged


def test_the_vertical_integral_removes_the_offset_a_payload_leaves_a_pure_pd() -> None:
    """+20 % unknown payload: a pure PD settles ``0.2 g / K_p`` low; the integral of the
    default gains brings the UAV back to its reference."""
    corridor = validated(
        Scene(
            name="corridor",
            bounds=((0.0, 0.0, 0.0), (60.0, 20.0, 10.0)),
            uav_radius=0.3,
            start=(5.0, 10.0, 3.0),
            goal=(55.0, 10.0, 3.0),
            cylinders=(Cylinder(center=(30.0, 10.5), radius=1.5, height=10.0),),
        )
    )
    hold = (5.0, 10.0, 3.0)
    settled = {}
    for ki_z in (0.0, PDGains().ki_z):
        sim = Simulation.from_scene(corridor, disturbances=Disturbances(payload_mass_error=0.2))
        sim.reset(list(hold), yaw=0.0)
        ctl = CascadedPD(sim.vehicle, PDGains(ki_z=ki_z), period_s=STEPS_PER_CONTROL * sim.timestep)
        record = fly(sim, lambda t: Reference.hold(hold), 12.0, ctl)
        settled[ki_z] = float(np.mean(record.position[record.t > 10.0, 2]))
        assert not any(st.violation or st.diverged for st in record.status)
    assert 3.0 - settled[0.0] == pytest.approx(0.2 * 9.81 / PDGains().kp_z, rel=0.05)
    assert abs(3.0 - settled[PDGains().ki_z]) < 0.01


# --- a vehicle whose motors lag (the controller is not told) ------------------------------


@pytest.mark.parametrize("tau", [0.02, 0.05])
def test_with_lagging_motors_the_pd_still_hovers_and_settles_a_step(tau: float) -> None:
    lagging = Simulation.from_scene(
        open_scene(start=START), disturbances=Disturbances(motor_lag=tau)
    )
    assert lagging.model.na == 4
    hold = Reference.hold(START)
    record = fly(lagging, lambda t: hold, 10.0)
    assert np.linalg.norm(record.position - START, axis=1).max() < 0.02
    goal = START + np.array([5.0, 0.0, 0.0])
    step = Reference.hold(goal)
    record = fly(lagging, lambda t: step, 6.0)
    after = record.t - record.t[0] >= 4.0
    assert np.linalg.norm(record.position[after] - goal, axis=1).max() < 0.1
    assert not any(s.violation or s.diverged for s in record.status)


def test_the_attitude_integral_removes_the_offset_a_weak_motor_leaves() -> None:
    """Motor 0 at 55 % of its thrust: the soft, lag-robust attitude gains alone hold the
    torque it lacks with a tilt, which the position loop meets with an offset; the
    attitude integral of the default gains learns the torque and takes the offset away."""
    hold = START
    offsets = {}
    for ki in (0.0, PDGains().ki_attitude):
        sim = Simulation.from_scene(open_scene(start=START),
                                    disturbances=Disturbances(motor_faults=(MotorFault(0, 0.55),)))
        sim.reset(list(hold), yaw=0.0)
        gains = PDGains(ki_attitude=ki, ki_attitude_yaw=ki and PDGains().ki_attitude_yaw)
        ctl = CascadedPD(sim.vehicle, gains, period_s=STEPS_PER_CONTROL * sim.timestep)
        record = fly(sim, lambda t: Reference.hold(hold), 15.0, ctl)
        settled = record.position[record.t > 12.0]
        offsets[ki] = float(np.linalg.norm(settled - hold, axis=1).mean())
        assert not any(st.violation or st.diverged for st in record.status)
    assert offsets[0.0] > 0.1
    assert offsets[PDGains().ki_attitude] < 0.02
