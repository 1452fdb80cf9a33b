"""The paper's escape (Algorithm 1): Metropolis rule (eq. 17), ball draws, SA cooling (eq. 18)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from apfsa_mj.outcomes import TEMPERATURE_EXHAUSTED
from apfsa_mj.planners.escape import (
    EscapeOutcome,
    SimulatedAnnealingEscape,
    metropolis_accept,
    random_in_ball,
)


@pytest.mark.parametrize("ratio", [0.1, 0.7, 1.5, 3.0])
def test_metropolis_frequency_matches_boltzmann(ratio: float) -> None:
    rng = np.random.default_rng(int(ratio * 100))
    temperature = 7.0
    n = 40_000
    accepted = sum(metropolis_accept(ratio * temperature, temperature, rng) for _ in range(n))
    p = math.exp(-ratio)
    sigma = math.sqrt(p * (1.0 - p) / n)
    assert abs(accepted / n - p) < 4.0 * sigma


def test_metropolis_always_accepts_downhill() -> None:
    rng = np.random.default_rng(0)
    assert all(metropolis_accept(-d, 0.5, rng) for d in np.linspace(0.0, 10.0, 50))
    assert not metropolis_accept(1.0, 0.0, rng)


def test_random_in_ball_is_uniform_in_the_ball() -> None:
    """Uniform in volume: ``(r / R)^3`` is uniform on [0, 1) and the directions balance."""
    rng = np.random.default_rng(2)
    radius = 2.5
    points = np.array([random_in_ball(rng, radius) for _ in range(20_000)])
    r = np.linalg.norm(points, axis=1)
    assert np.all(r <= radius)
    fraction = np.sort((r / radius) ** 3)
    uniform = (np.arange(len(fraction)) + 0.5) / len(fraction)
    assert np.max(np.abs(fraction - uniform)) < 0.015  # Kolmogorov-Smirnov, p ~ 1e-3
    np.testing.assert_allclose(points.mean(axis=0), 0.0, atol=0.05)


class _Walls:
    """An escape world where every candidate is inside an obstacle."""

    def energy(self, point: np.ndarray, t: float) -> float:
        return 0.0

    def point_clearance(self, point: np.ndarray, t: float) -> float:
        return -1.0

    def segment_free(
        self, a: np.ndarray, b: np.ndarray, t_a: float, t_b: float, margin: float
    ) -> bool:
        return False


class _Bowl:
    """An escape world with E = |x|^2 and no obstacles."""

    def energy(self, point: np.ndarray, t: float) -> float:
        return float(point @ point)

    def point_clearance(self, point: np.ndarray, t: float) -> float:
        return 10.0

    def segment_free(
        self, a: np.ndarray, b: np.ndarray, t_a: float, t_b: float, margin: float
    ) -> bool:
        return True


def test_sa_cools_geometrically_and_gives_up_at_t_min() -> None:
    t0, t_min, alpha, candidates = 50.0, 0.5, 0.9, 4
    sa = SimulatedAnnealingEscape(t0, t_min, alpha, radius=2.0, candidates=candidates)
    outcome = sa.escape(_Walls(), np.zeros(3), 0.0, 1.0, np.random.default_rng(0))
    levels = math.ceil(math.log(t_min / t0) / math.log(alpha))
    assert outcome == EscapeOutcome(
        None, 0, levels * candidates, levels * candidates, TEMPERATURE_EXHAUSTED
    )
    assert sa.temperature == pytest.approx(t0 * alpha**levels)
    assert sa.temperature < t_min <= t0 * alpha ** (levels - 1)


def test_sa_accepts_within_radius_and_cools_once_per_escape() -> None:
    rng = np.random.default_rng(1)
    sa = SimulatedAnnealingEscape(10.0, 0.01, 0.95, radius=1.5, candidates=10)
    start = np.array([3.0, 0.0, 0.0])
    for k in range(1, 20):
        outcome = sa.escape(_Bowl(), start, 0.0, 1.0, rng)
        assert outcome.target is not None and outcome.accepted == 1
        assert np.linalg.norm(outcome.target - start) <= 1.5
        assert sa.temperature == pytest.approx(10.0 * 0.95**k)
