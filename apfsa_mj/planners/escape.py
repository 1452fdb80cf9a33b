"""Escape strategies for potential-field planners: the paper's simulated annealing.

When the stepper finds the UAV trapped (the resultant force vanished, no progress over a
window of steps, or the next step would collide), it asks its :class:`EscapeStrategy`
for a new target point. The strategy is a separate, replaceable object: APF-SA uses
:class:`SimulatedAnnealingEscape` (Algorithm 1 of the paper); an improved planner can
pass another implementation of the protocol. A strategy keeps its own state (the SA
temperature) across escapes and draws only from the generator it is given.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from apfsa_mj.outcomes import TEMPERATURE_EXHAUSTED


class EscapeWorld(Protocol):
    """What an escape strategy may ask about the scene (implemented by the stepper)."""

    def energy(self, point: np.ndarray, t: float) -> float:
        """``E = U_att + U_rep`` [pu] at ``point`` with the moving spheres at time ``t``."""
        ...

    def point_clearance(self, point: np.ndarray, t: float) -> float:
        """Clearance [m] of ``point`` (trees, no-fly and moving spheres at ``t``).

        It is -inf when the point lies outside the scene's bounds.
        """
        ...

    def segment_free(
        self, a: np.ndarray, b: np.ndarray, t_a: float, t_b: float, margin: float
    ) -> bool:
        """Whether flying ``a -> b`` from ``t_a`` to ``t_b`` keeps clearance > ``margin`` [m].

        Exact, moving spheres included, and inside the flight box.
        """
        ...


@dataclass(frozen=True)
class EscapeOutcome:
    """Result of one escape attempt.

    Attributes:
        target: Point to fly to (shape (3,) [m]), or None when the strategy gave up.
        accepted: Candidate moves accepted (0 or 1).
        rejected: Candidate moves rejected (invalid or refused by the Metropolis rule).
        invalid: Of the rejected, those inside an obstacle, outside the bounds, or whose
            straight segment from the UAV is not collision-free.
        status: Terminal reason when ``target`` is None (a constant of ``base.py``).

    """

    target: np.ndarray | None
    accepted: int
    rejected: int
    invalid: int
    status: str | None = None


class EscapeStrategy(Protocol):
    """A way out of a local minimum; see :class:`SimulatedAnnealingEscape`."""

    @property
    def temperature(self) -> float:
        """Current temperature (0 for strategies without one)."""
        ...

    def escape(
        self,
        world: EscapeWorld,
        position: np.ndarray,
        t: float,
        speed: float,
        rng: np.random.Generator,
    ) -> EscapeOutcome:
        """Pick a target to fly to from ``position`` at time ``t`` flying at ``speed`` [m/s]."""
        ...


def metropolis_accept(delta_e: float, temperature: float, rng: np.random.Generator) -> bool:
    """Apply the Metropolis criterion, eq. (17): accept with probability ``min(1, exp(-dE/T))``.

    A move that does not raise the energy is always accepted without drawing a number;
    otherwise one uniform number ``r`` in ``[0, 1)`` is drawn and the move is accepted when
    ``r < exp(-delta_e / temperature)`` (the Boltzmann constant is folded into ``T``).

    Args:
        delta_e: ``E(X') - E(X_u)`` [pu].
        temperature: ``T`` [pu], > 0.
        rng: Generator to draw from.

    Returns:
        Whether the move is accepted.

    """
    if delta_e <= 0.0:
        return True
    if temperature <= 0.0:
        return False
    return bool(rng.random() < math.exp(-delta_e / temperature))


def random_in_ball(rng: np.random.Generator, radius: float) -> np.ndarray:
    """Draw a point uniformly in the ball of ``radius`` [m] around the origin, shape (3,)."""
    direction = rng.normal(size=3)
    norm = float(np.linalg.norm(direction))
    while norm == 0.0:  # probability zero, but keep the draw well defined
        direction = rng.normal(size=3)
        norm = float(np.linalg.norm(direction))
    return direction * (radius * float(rng.random()) ** (1.0 / 3.0) / norm)


def anneal_level(
    world: EscapeWorld,
    position: np.ndarray,
    t: float,
    speed: float,
    rng: np.random.Generator,
    temperature: float,
    radius: float,
    candidates: int,
    min_clearance: float,
    energy: Callable[[np.ndarray, float], float],
    e0: float,
) -> tuple[np.ndarray | None, int, int]:
    """One temperature level of Algorithm 1 from ``position`` at time ``t``.

    Draws up to ``candidates`` points uniformly in the ball of ``radius`` [m] around
    ``position``. A candidate closer than ``min_clearance`` to an obstacle (at the time
    it is reached flying at ``speed``) or whose straight segment from ``position`` is
    not free is invalid; the others are accepted by :func:`metropolis_accept` with
    ``dE = energy(X') - e0``, ``e0 = energy(X_u, t)``. The segment test runs only for a
    candidate the Metropolis rule accepts (it is the dearest test).

    Returns:
        ``(accepted candidate or None, rejected, invalid)``; invalid ones count as
        rejected too.
    """
    rejected = invalid = 0
    for _ in range(candidates):
        candidate = position + random_in_ball(rng, radius)
        t_c = t + float(np.linalg.norm(candidate - position)) / speed
        if world.point_clearance(candidate, t_c) <= min_clearance:
            rejected += 1
            invalid += 1
            continue
        if not metropolis_accept(energy(candidate, t_c) - e0, temperature, rng):
            rejected += 1
            continue
        if not world.segment_free(position, candidate, t, t_c, min_clearance):
            rejected += 1
            invalid += 1
            continue
        return candidate, rejected, invalid
    return None, rejected, invalid


class SimulatedAnnealingEscape:
    """Algorithm 1 of the paper: random points near ``X_u``, Metropolis acceptance, cooling.

    Each escape runs temperature levels. At a level of temperature ``T`` it draws up to
    ``candidates`` points uniformly in the ball of radius ``radius`` around ``X_u``;
    a candidate outside the flight box, inside an obstacle (clearance below
    ``min_clearance``, i.e. inside the obstacle inflated by ``uav_radius +
    min_clearance``), or whose straight segment from ``X_u`` is not collision-free with
    that clearance (checked exactly, moving spheres included, with the flight time at
    ``speed``) is rejected; a valid one is accepted by
    :func:`metropolis_accept` with ``dE = E(X') - E(X_u)``, ``E = U_att + U_rep``. The
    first accepted candidate is returned. After every level, accepted or not, the
    temperature cools as ``T <- alpha T`` (eq. 18). The temperature persists from one
    escape to the next, so the number of escapes is bounded by
    ``log(t_min / t0) / log(alpha)`` levels; below ``t_min`` the strategy gives up with
    :data:`~apfsa_mj.outcomes.TEMPERATURE_EXHAUSTED`.

    Args:
        t0: Initial temperature [pu], > 0.
        t_min: Temperature [pu] below which annealing stops, in ``(0, t0)``.
        alpha: Cooling factor in ``(0.85, 1)``.
        radius: Radius [m] of the ball candidates are drawn in.
        candidates: Candidates drawn per temperature level, >= 1.
        min_clearance: Clearance [m] a candidate and its segment must keep, >= 0.

    """

    def __init__(
        self,
        t0: float,
        t_min: float,
        alpha: float,
        radius: float,
        candidates: int,
        min_clearance: float = 0.0,
    ) -> None:
        self._temperature = t0
        self.t_min = t_min
        self.alpha = alpha
        self.radius = radius
        self.candidates = candidates
        self.min_clearance = min_clearance

    @property
    def temperature(self) -> float:
        """Current temperature ``T`` [pu]."""
        return self._temperature

    def escape(
        self,
        world: EscapeWorld,
        position: np.ndarray,
        t: float,
        speed: float,
        rng: np.random.Generator,
    ) -> EscapeOutcome:
        """Run temperature levels until a candidate is accepted or ``T < t_min``."""
        p = np.asarray(position, dtype=float)
        e0 = world.energy(p, t)
        rejected = invalid = 0
        while self._temperature >= self.t_min:
            temperature = self._temperature
            self._temperature = self.alpha * temperature
            candidate, r, i = anneal_level(world, p, t, speed, rng, temperature, self.radius,
                                           self.candidates, self.min_clearance, world.energy,
                                           e0)
            rejected += r
            invalid += i
            if candidate is not None:
                return EscapeOutcome(candidate, 1, rejected, invalid)
        return EscapeOutcome(None, 0, rejected, invalid, TEMPERATURE_EXHAUSTED)
