"""Rotor power of a flight by momentum theory, for ``metrics.json``'s ``energy_rotor_j``.

The paper's energy (eq. 5, ``energy_paper_j``) charges a fixed ``w_per_m`` per metre
flown; this estimate instead follows the thrust the motors actually gave: ideal hover
power ``T^1.5 / sqrt(2 rho A)`` per rotor, over the figure of merit.
"""

from __future__ import annotations

import math

import numpy as np

from apfsa_mj import constants
from apfsa_mj.sim.simulation import Simulation
from apfsa_mj.sim.world import uav_name


def rotor_power(thrusts: np.ndarray, radius: float, density: float, merit: float) -> np.ndarray:
    """Momentum-theory shaft power ``sum_i T_i^1.5 / (FM sqrt(2 rho A))`` [W] per row.

    Args:
        thrusts: Thrust of each rotor [N], shape (N, 4); negative values count as 0.
        radius: Rotor radius [m] (disc area ``A = pi r^2``).
        density: Air density ``rho`` [kg/m^3].
        merit: Figure of merit ``FM`` in (0, 1].

    Returns:
        Power [W], shape (N,).
    """
    area = math.pi * radius * radius
    per_rotor = np.clip(thrusts, 0.0, None) ** 1.5
    return np.sum(per_rotor, axis=1) / (merit * math.sqrt(2 * density * area))


def propeller_radius(sim: Simulation) -> float:
    """Radius of the quadrotor's propeller disc, read from the simulated model [m]."""
    return float(sim.model.geom(uav_name(constants.UAV_PROP_GEOM)).size[0])
