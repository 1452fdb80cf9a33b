"""The reference generator (``apfsa_mj.flight.reference``): limits, holds, the direct mode."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from apfsa_mj.exceptions import ConfigError
from apfsa_mj.flight.reference import (
    DirectReference,
    HeadingReference,
    JerkLimitedReference,
    ReferenceConfig,
    braking_speed,
    make_reference,
    stopping_distance,
)

PERIOD = 0.01  # control period [s]
TICK = 4  # control steps per guidance tick
TOL = 1e-6


@dataclass
class FakeTarget:
    """A guidance tick (the attributes of ``GuidanceOutput`` the generator reads)."""

    position: np.ndarray
    velocity: np.ndarray
    hold: bool = False
    stop_point: np.ndarray | None = None


vectors = st.lists(st.floats(-30.0, 30.0), min_size=3, max_size=3).map(np.array)
speeds = st.lists(st.floats(-9.0, 9.0), min_size=3, max_size=3).map(np.array)
targets = st.one_of(
    st.builds(FakeTarget, position=vectors, velocity=speeds),
    st.builds(FakeTarget, position=vectors, velocity=speeds, stop_point=vectors),
    st.builds(FakeTarget, position=vectors, velocity=st.just(np.zeros(3)), hold=st.just(True)),
)


def fly(reference: JerkLimitedReference, sequence: list[FakeTarget], ticks_each: int,
        start_step: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Drive ``reference`` with each target for ``ticks_each`` ticks; the sampled (p, v, a)."""
    ps, vs, accs = [], [], []
    step = start_step
    for target in sequence:
        for _ in range(ticks_each * TICK):
            t = step * PERIOD
            if step % TICK == 0:
                p_now, _, _ = reference.state(t)
                reference.retarget(t, target, p_now)  # the UAV tracks the reference
            p, v, a = reference.sample(t)
            assert a is not None
            ps.append(p)
            vs.append(v)
            accs.append(a)
            step += 1
    return np.array(ps), np.array(vs), np.array(accs)


def assert_within_limits(cfg: ReferenceConfig, v: np.ndarray, a: np.ndarray) -> None:
    assert np.all(np.abs(v[:, :2]) <= cfg.max_speed_xy + TOL)
    assert np.all(np.abs(v[:, 2]) <= cfg.max_speed_z + TOL)
    assert np.all(np.hypot(a[:, 0], a[:, 1]) <= cfg.max_accel_xy + TOL)
    assert np.all(np.abs(a[:, 2]) <= cfg.max_accel_z + TOL)
    jerk = np.diff(a, axis=0) / PERIOD
    assert np.all(np.hypot(jerk[:, 0], jerk[:, 1]) <= cfg.max_jerk_xy + 1e-4)
    assert np.all(np.abs(jerk[:, 2]) <= cfg.max_jerk_z + 1e-4)


@settings(max_examples=40, deadline=None)
@given(sequence=st.lists(targets, min_size=1, max_size=8), ticks=st.integers(1, 30),
       hold=vectors)
def test_for_any_targets_the_reference_keeps_its_limits_and_reaches_a_held_target(
    sequence: list[FakeTarget], ticks: int, hold: np.ndarray
) -> None:
    cfg = ReferenceConfig()
    reference = JerkLimitedReference(cfg, [0.0, 0.0, 5.0])
    _, v, a = fly(reference, sequence, ticks)
    # Then hold a target long enough for the slowest axis (60 m at 2 m/s vertically).
    held = FakeTarget(hold, np.zeros(3), hold=True)
    p_end, v_end, a_end = fly(reference, [held], 1000, start_step=len(v))
    assert_within_limits(cfg, np.vstack([v, v_end]), np.vstack([a, a_end]))
    assert np.allclose(p_end[-1], hold, atol=1e-6)
    assert np.allclose(v_end[-1], 0.0, atol=1e-9)
    assert np.allclose(a_end[-1], 0.0, atol=1e-9)
    assert reference.failures == 0


def test_acceleration_is_continuous_while_the_target_velocity_jumps() -> None:
    cfg = ReferenceConfig()
    reference = JerkLimitedReference(cfg, [0.0, 0.0, 5.0])
    jumps = [FakeTarget(np.zeros(3), np.array(v, dtype=float))
             for v in ([5, 0, 0], [-5, 0, 0], [0, 5, 1], [3, -4, -2], [0, 0, 0])]
    _, v, a = fly(reference, jumps, 25)
    # The largest change of acceleration in one step is the jerk limit times the step.
    assert np.abs(np.diff(a, axis=0)).max() <= max(cfg.axis_jerk) * PERIOD + 1e-9
    assert np.abs(np.diff(v, axis=0)).max() <= max(cfg.axis_accel) * PERIOD + 1e-9
    assert_within_limits(cfg, v, a)


def test_a_stop_point_is_never_passed_and_the_speed_stays_at_the_target_speed() -> None:
    """Flying at 4 m/s towards a wall 10 m ahead: the reference stops before the wall."""
    cfg = ReferenceConfig()
    reference = JerkLimitedReference(cfg, [0.0, 0.0, 5.0])
    wall = 10.0
    ps, vs = [], []
    for step in range(800):
        t = step * PERIOD
        if step % TICK == 0:
            p_now, _, _ = reference.state(t)
            room = max(wall - p_now[0], 0.0)  # what guidance would see ahead
            reference.retarget(t, FakeTarget(np.array(p_now), np.array([4.0, 0, 0]),
                                             stop_point=np.array([p_now[0] + room, 0, 5.0])),
                               p_now)
        p, v, _ = reference.sample(t)
        ps.append(p)
        vs.append(v)
    x = np.array(ps)[:, 0]
    assert x.max() <= wall + 1e-6
    assert x[-1] == pytest.approx(wall, abs=1e-3)
    assert np.array(vs)[:, 0].max() == pytest.approx(4.0, abs=1e-6)


def test_the_reference_position_stays_on_the_leash() -> None:
    cfg = ReferenceConfig(leash_m=0.5)
    reference = JerkLimitedReference(cfg, [0.0, 0.0, 5.0])
    reference.retarget(0.0, FakeTarget(np.zeros(3), np.array([3.0, 0, 0])), [0.0, 0.0, 5.0])
    p, v_before, _ = reference.sample(2.0)
    reference.retarget(2.0, FakeTarget(np.zeros(3), np.array([3.0, 0, 0])), [0.0, 0.0, 5.0])
    p_after, v_after, _ = reference.sample(2.0)
    assert p[0] > 1.0  # it had gone on without the UAV
    assert math.dist(p_after, [0.0, 0.0, 5.0]) == pytest.approx(0.5)
    assert v_after == pytest.approx(v_before)  # only the position is pulled in


def test_the_direct_mode_is_the_target_moved_on_with_its_velocity() -> None:
    reference = make_reference(ReferenceConfig(mode="direct"), [1.0, 2.0, 3.0])
    assert isinstance(reference, DirectReference)
    reference.retarget(0.4, FakeTarget(np.array([1.0, 2.0, 3.0]), np.array([2.0, 0, -1.0])),
                       [0.0, 0.0, 0.0])
    p, v, a = reference.sample(0.4)
    assert (p, v, a) == ([1.0, 2.0, 3.0], [2.0, 0.0, -1.0], None)
    p, v, a = reference.sample(0.43)
    assert p == pytest.approx([1.06, 2.0, 2.97])
    assert v == [2.0, 0.0, -1.0]


def test_jerk_limited_stopping_distance_bounds_the_generators_own_stop() -> None:
    """The stopping distance guidance uses is at least what the generator needs."""
    cfg = ReferenceConfig()
    axis_accel, _, _ = cfg.axis_accel
    axis_jerk, _, _ = cfg.axis_jerk
    for speed in (0.3, 1.0, 2.5, 5.0):
        reference = JerkLimitedReference(cfg, [0.0, 0.0, 5.0])
        here = np.array([0.0, 0.0, 5.0])  # the guidance position: where the UAV is
        reference.retarget(0.0, FakeTarget(here, np.array([speed, 0.0, 0.0])), here)
        start, _, _ = reference.state(20.0)
        reference.retarget(20.0, FakeTarget(np.array(start), np.zeros(3)), start)
        end, _, _ = reference.state(40.0)
        needed = end[0] - start[0]
        assert needed <= stopping_distance(speed, axis_accel, axis_jerk) + 1e-9
        assert stopping_distance(speed, axis_accel, axis_jerk) < needed * 1.6
        assert braking_speed(stopping_distance(speed, 2.0, 7.0), 2.0, 7.0) == pytest.approx(speed)
    assert braking_speed(3.0, 2.0) == pytest.approx(math.sqrt(12.0))
    assert braking_speed(-1.0, 2.0, 7.0) == 0.0


@pytest.mark.parametrize("setting", [
    {"mode": "smooth"}, {"max_accel_xy": 0.0}, {"max_jerk_z": -1.0},
    {"leash_m": 0.0}, {"position_gain": -0.1}, {"max_speed_xy": math.inf},
])
def test_bad_settings_are_refused_by_name(setting: dict[str, object]) -> None:
    name = next(iter(setting))
    with pytest.raises(ConfigError, match=rf"reference\.{name}"):
        ReferenceConfig(**setting)  # type: ignore[arg-type]  # deliberately bad values


# ---------------------------------------------------------------- the heading
def turn(heading: HeadingReference, yaws: list[float], ticks_each: int, start_step: int = 0,
         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ask for each heading for ``ticks_each`` ticks; the sampled (psi, rate, accel)."""
    psi, rate, accel = [], [], []
    step = start_step
    for yaw in yaws:
        for _ in range(ticks_each * TICK):
            t = step * PERIOD
            if step % TICK == 0:
                heading.retarget(t, yaw)
            p, r, a = heading.state(t)
            psi.append(p)
            rate.append(r)
            accel.append(a)
            step += 1
    return np.array(psi), np.array(rate), np.array(accel)


@settings(max_examples=40, deadline=None)
@given(yaws=st.lists(st.floats(-10.0, 10.0), min_size=1, max_size=8),
       ticks=st.integers(1, 30), held=st.floats(-math.pi, math.pi))
# Found by hypothesis: a held heading across the +-pi seam, unwrapped anew at each tick,
# moved in its last bits and kept the reference turning at ~1e-7 rad/s after 5 s.
@example(yaws=[0.0, 0.0, 0.0, 0.0], ticks=1, held=-3.0388447346025305)
def test_the_heading_keeps_its_limits_and_reaches_a_held_heading(
    yaws: list[float], ticks: int, held: float
) -> None:
    cfg = ReferenceConfig()
    heading = HeadingReference(cfg, 0.3)
    psi, rate, accel = turn(heading, [*yaws, held], ticks)
    assert np.all(np.abs(psi) <= math.pi + TOL)
    assert np.all(np.abs(rate) <= cfg.max_yaw_rate + TOL)
    assert np.all(np.abs(accel) <= cfg.max_yaw_accel + TOL)
    assert np.all(np.abs(np.diff(accel)) / PERIOD <= cfg.max_yaw_jerk + 1e-4)
    # The heading's rate is its change: no jump across the +-pi seam.
    steps = np.remainder(np.diff(psi) + math.pi, math.tau) - math.pi
    assert np.all(np.abs(steps) <= cfg.max_yaw_rate * PERIOD + TOL)
    # Held 5 s (the longest turn, pi at 2 rad/s, 1.5 rad/s^2, 20 rad/s^3: 3 s), it is reached.
    turn(heading, [held], 125, start_step=len(psi))
    end, end_rate, _ = heading.state((len(psi) + 125 * TICK) * PERIOD)
    assert abs(math.remainder(end - held, math.tau)) < 1e-6 and abs(end_rate) < 1e-9


def test_a_steady_turn_is_followed_at_its_rate_not_stopped_at_every_tick() -> None:
    cfg = ReferenceConfig()
    heading = HeadingReference(cfg, 0.0)
    rate_asked = 1.5  # guidance's heading filter turns at 1.5 rad/s
    yaws = [rate_asked * TICK * PERIOD * k for k in range(200)]  # 8 s of turning
    psi, rate, _ = turn(heading, yaws, 1)
    last = slice(3 * len(rate) // 4, None)  # the last 2 s, once caught up from rest
    assert np.all(np.abs(rate[last] - rate_asked) < 1e-3)
    at_ticks = psi[::TICK][3 * len(yaws) // 4:]  # the heading when each target is given
    behind = np.remainder(np.array(yaws[3 * len(yaws) // 4:]) - at_ticks + math.pi,
                          math.tau) - math.pi
    assert np.all(np.abs(behind) < 1e-3)
    # The ramp of guidance's heading filter steps at each tick; the reference's does not.
    assert np.all(np.abs(np.diff(rate[last])) < 1e-3)


def test_the_direct_mode_takes_the_heading_as_it_is() -> None:
    reference = make_reference(ReferenceConfig(mode="direct"), [0.0, 0.0, 5.0], yaw=0.2)
    assert reference.sample_yaw(0.0) == (0.2, 0.0, 0.0)
    reference.retarget_yaw(0.04, 3.0)
    assert reference.sample_yaw(0.05) == (3.0, 0.0, 0.0)


def test_without_feedforward_no_heading_rate_is_handed_to_the_pd() -> None:
    reference = make_reference(ReferenceConfig(feedforward=False), [0.0, 0.0, 5.0])
    for k in range(20):
        reference.retarget_yaw(k * TICK * PERIOD, 0.06 * k)
    _, rate, accel = reference.sample_yaw(20 * TICK * PERIOD)
    assert rate == 0.0 and accel == 0.0


def test_a_target_ruckig_raises_for_is_a_stop_not_an_exception() -> None:
    """Ruckig raised ``RuckigError`` (its step 1 found no profile for the vertical axis of
    a stop point flown at creep speed) on forest:2, and the flight ended in a traceback;
    the state cannot be rebuilt from Ruckig's printout, so the error is injected."""
    from ruckig import RuckigError

    cfg = ReferenceConfig()
    reference = JerkLimitedReference(cfg, [0.0, 0.0, 5.0])
    real = reference._otg
    calls = []

    class FirstCallFails:
        def calculate(self, inp: object, trajectory: object) -> object:
            calls.append(1)
            if len(calls) == 1:
                raise RuckigError("[ruckig] error in step 1, dof: 2")
            return real.calculate(inp, trajectory)

    reference._otg = FirstCallFails()  # type: ignore[assignment]
    stop = np.array([3.0, 4.0, 5.0])
    reference.retarget(0.0, FakeTarget(position=stop, velocity=np.ones(3), stop_point=stop),
                       [0.0, 0.0, 5.0])
    assert reference.failures == 1 and len(calls) == 2  # fell back to a stop
    for k in range(100):
        sp, sv, sa = reference.sample(k * PERIOD)
        assert sa is not None and np.isfinite([*sp, *sv, *sa]).all()
    heading = HeadingReference(cfg, 0.0)
    heading._otg = FirstCallFails()  # type: ignore[assignment]
    calls.clear()
    heading.retarget(0.0, 1.0)
    assert heading.failures == 1 and heading.state(1.0) == (0.0, 0.0, 0.0)
