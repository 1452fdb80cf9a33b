"""The thrust-first mixer (controllers.mixer), against hand-derived numbers."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.mixer import Mixer
from tests.vehicles import ARM, F_MAX, MASS, G, K, x_quad


def hand_inverse(t: float, tx: float, ty: float, tz: float) -> list[float]:
    """Thrusts of the X layout, solved by hand from T = sum f, tau = (a dy, -a dx, k dz)."""
    r, p, y = tx / (4 * ARM), ty / (4 * ARM), tz / (4 * K)
    q = t / 4
    return [q + r - p + y, q - r - p - y, q + r + p - y, q - r + p + y]


def test_wrench_matrix_is_the_hand_derived_x_allocation() -> None:
    expected = np.array(
        [
            [1.0, 1.0, 1.0, 1.0],
            [ARM, -ARM, ARM, -ARM],
            [-ARM, -ARM, ARM, ARM],
            [K, -K, -K, K],
        ]
    )
    np.testing.assert_allclose(x_quad().wrench_matrix(), expected, atol=1e-15)


@pytest.mark.parametrize("seed", range(5))
def test_unsaturated_mix_matches_the_hand_inverse_and_round_trips(seed: int) -> None:
    rng = np.random.default_rng(seed)
    mixer = Mixer(x_quad())
    t = float(rng.uniform(10.0, 30.0))
    torque = rng.uniform([-0.3, -0.3, -0.05], [0.3, 0.3, 0.05])
    result = mixer.mix(t, torque)
    assert not result.saturated
    np.testing.assert_allclose(result.thrusts, hand_inverse(t, *torque), rtol=1e-12)
    np.testing.assert_allclose(mixer.wrench(result.thrusts), [t, *torque], atol=1e-12)


def test_hover_wrench_gives_m_g_over_four_each() -> None:
    result = Mixer(x_quad()).mix(MASS * G, (0.0, 0.0, 0.0))
    np.testing.assert_allclose(result.thrusts, MASS * G / 4, rtol=1e-14)


def test_collective_beyond_the_maximum_is_clipped_and_torque_dropped() -> None:
    result = Mixer(x_quad()).mix(80.0, (0.5, 0.0, 0.0))
    assert result.collective == pytest.approx(4 * F_MAX)
    assert result.roll_pitch_scale == 0.0
    np.testing.assert_allclose(result.thrusts, F_MAX)


def test_roll_is_scaled_to_fit_while_collective_is_kept() -> None:
    # T = 40 N (10 N each); roll asks +-6 N per rotor but only 3 N of room is left.
    result = Mixer(x_quad()).mix(40.0, (4 * ARM * 6.0, 0.0, 0.0))
    assert result.roll_pitch_scale == pytest.approx(0.5)
    np.testing.assert_allclose(result.thrusts, [13.0, 7.0, 13.0, 7.0], atol=1e-12)
    assert sum(result.thrusts) == pytest.approx(40.0)


def test_yaw_gives_way_before_roll_and_pitch() -> None:
    # Roll uses all the room exactly; any yaw would push fl above the limit.
    result = Mixer(x_quad()).mix(40.0, (4 * ARM * 3.0, 0.0, 4 * K * 1.0))
    assert result.roll_pitch_scale == pytest.approx(1.0)
    assert result.yaw_scale == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(result.thrusts, [13.0, 7.0, 13.0, 7.0], atol=1e-12)


def test_yaw_alone_is_scaled_to_the_room_left() -> None:
    result = Mixer(x_quad()).mix(40.0, (0.0, 0.0, 4 * K * 5.0))
    assert result.yaw_scale == pytest.approx(0.6)
    np.testing.assert_allclose(result.thrusts, [13.0, 7.0, 7.0, 13.0], atol=1e-12)


def test_low_collective_scales_torque_at_the_zero_thrust_limit() -> None:
    # 0.5 N each; pitch asks -+1 N: the front rotors would go to -0.5 N.
    result = Mixer(x_quad()).mix(2.0, (0.0, 4 * ARM * 1.0, 0.0))
    assert result.roll_pitch_scale == pytest.approx(0.5)
    np.testing.assert_allclose(result.thrusts, [0.0, 0.0, 1.0, 1.0], atol=1e-12)
    assert min(result.thrusts) >= 0.0


def test_mixer_uses_thrust_per_ctrl_for_commands() -> None:
    mixer = Mixer(x_quad(thrust_per_ctrl=np.full(4, 2.0)))
    assert mixer.thrusts_to_ctrl([2.0, 4.0, 6.0, 8.0]) == [1.0, 2.0, 3.0, 4.0]
