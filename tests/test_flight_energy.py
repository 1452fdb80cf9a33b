"""Rotor power by momentum theory (``apfsa_mj.flight.energy``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from apfsa_mj.flight.energy import propeller_radius, rotor_power
from apfsa_mj.sim.simulation import Simulation
from tests.flight import corridor


def test_hover_power_is_the_ideal_power_over_the_figure_of_merit() -> None:
    # 1.325 kg hovering on four rotors of 9 cm: T = m g / 4 each.
    thrust = 1.325 * 9.81 / 4
    ideal = thrust**1.5 / math.sqrt(2 * 1.225 * math.pi * 0.09**2)  # per rotor [W]
    power = rotor_power(np.full((3, 4), thrust), 0.09, 1.225, 0.6)
    assert power.shape == (3,)
    assert power == pytest.approx([4 * ideal / 0.6] * 3, rel=1e-12)
    assert 100.0 < power[0] < 300.0  # the order of the scene's default 200 W


def test_power_grows_as_thrust_to_the_1_5_and_ignores_negative_thrust() -> None:
    rows = np.array([[1.0, 1.0, 1.0, 1.0], [4.0, 4.0, 4.0, 4.0], [-2.0, 1.0, 1.0, 1.0]])
    power = rotor_power(rows, 0.1, 1.2, 0.5)
    assert power[1] / power[0] == pytest.approx(8.0)
    assert power[2] == pytest.approx(0.75 * power[0])  # three rotors at 1 N, one at 0


def test_the_rotor_radius_is_read_from_the_models_propeller() -> None:
    sim = Simulation.from_scene(corridor())
    assert propeller_radius(sim) == pytest.approx(0.09)  # models/quadrotor.xml
