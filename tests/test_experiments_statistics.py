"""Confidence intervals (apfsa_mj.experiments.statistics) against closed-form and
brute-force references on fixed data."""

from __future__ import annotations

import itertools
import math
import statistics

import numpy as np
import pytest

from apfsa_mj.exceptions import ConfigError
from apfsa_mj.experiments.statistics import (
    Interval,
    bootstrap_mean,
    paired_ratio,
    quantile,
    wilson_interval,
)

Z95 = 1.959963984540054  # the 97.5 % quantile of the standard normal


def wilson_closed_form(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return centre - half, centre + half


@pytest.mark.parametrize(("k", "n"), [(0, 10), (10, 10), (7, 10), (1, 3), (50, 100), (97, 100)])
def test_wilson_interval_is_the_closed_form(k: int, n: int) -> None:
    got = wilson_interval(k, n)
    low, high = wilson_closed_form(k, n)
    assert got.estimate == k / n and got.n == n
    assert got.low == pytest.approx(max(low, 0.0), abs=1e-12)
    assert got.high == pytest.approx(min(high, 1.0), abs=1e-12)


def test_wilson_interval_inverts_the_score_test() -> None:
    """Brute force: the interval is the set of rates the score test does not reject."""
    k, n = 7, 20
    grid = np.linspace(0.0, 1.0, 200_001)
    kept = grid[np.abs(k / n - grid) <= Z95 * np.sqrt(grid * (1 - grid) / n)]
    got = wilson_interval(k, n)
    assert got.low == pytest.approx(kept.min(), abs=1e-5)
    assert got.high == pytest.approx(kept.max(), abs=1e-5)


def test_wilson_textbook_values() -> None:
    # 0 of 10 and 10 of 10 (a commonly tabulated case): [0, 0.2775] and [0.7225, 1].
    assert wilson_interval(0, 10).high == pytest.approx(0.2775, abs=1e-4)
    assert wilson_interval(10, 10).low == pytest.approx(0.7225, abs=1e-4)
    assert wilson_interval(0, 10).low == 0.0 and wilson_interval(10, 10).high == 1.0


def exact_bootstrap_quantiles(values: list[float], q: tuple[float, float]) -> np.ndarray:
    """Brute force: every one of the n^n equally likely resamples, and its mean."""
    n = len(values)
    means = np.array([statistics.fmean(c) for c in itertools.product(values, repeat=n)])
    return np.quantile(means, q)


def test_bootstrap_mean_matches_the_exact_bootstrap_distribution() -> None:
    values = [1.0, 2.0, 4.0, 7.0, 11.0, 16.0]  # 6^6 = 46656 resamples
    low, high = exact_bootstrap_quantiles(values, (0.025, 0.975))
    got = bootstrap_mean(values, resamples=200_000, seed=1)
    assert got.estimate == statistics.fmean(values) and got.n == len(values)
    spread = max(values) - min(values)
    assert got.low == pytest.approx(low, abs=0.01 * spread)
    assert got.high == pytest.approx(high, abs=0.01 * spread)


def test_bootstrap_is_seeded_and_degenerate_data_give_a_point() -> None:
    values = np.random.default_rng(0).normal(250.0, 3.0, 30).tolist()
    assert bootstrap_mean(values, seed=4) == bootstrap_mean(values, seed=4)
    assert bootstrap_mean(values, seed=4) != bootstrap_mean(values, seed=5)
    flat = bootstrap_mean([2.5] * 7)
    assert (flat.low, flat.estimate, flat.high) == (2.5, 2.5, 2.5)
    one = bootstrap_mean([1.25])
    assert (one.low, one.high, one.n) == (1.25, 1.25, 1)


def test_paired_ratio_matches_the_exact_bootstrap_of_the_ratios() -> None:
    a = [10.0, 12.0, 11.0, 15.0, 9.0]
    b = [10.0, 10.0, 10.0, 10.0, 10.0]
    ratios = [x / y for x, y in zip(a, b, strict=True)]
    low, high = exact_bootstrap_quantiles(ratios, (0.025, 0.975))
    got = paired_ratio(a, b, resamples=200_000, seed=2)
    assert got.estimate == pytest.approx(statistics.fmean(ratios))
    assert got.low == pytest.approx(low, abs=0.01) and got.high == pytest.approx(high, abs=0.01)
    assert not got.excludes(1.1) and got.excludes(0.5)


def test_paired_ratio_with_strata_resamples_within_each() -> None:
    # Two scenes whose ratios are constant within each: a stratified resample keeps
    # each scene's count, so the pooled mean cannot move at all.
    a = [2.0, 2.0, 2.0, 3.0]
    b = [1.0, 1.0, 1.0, 1.0]
    pooled = paired_ratio(a, b, strata=["x", "x", "x", "y"], resamples=2000)
    assert pooled.low == pooled.high == pytest.approx(2.25)
    free = paired_ratio(a, b, resamples=2000)  # without strata it can
    assert free.low < 2.25 < free.high


def test_interval_excludes_and_plain_data() -> None:
    ci = Interval(1.02, 1.01, 1.03, 40)
    assert ci.excludes(1.0) and not ci.excludes(1.02)
    assert ci.as_dict() == {"estimate": 1.02, "low": 1.01, "high": 1.03, "n": 40,
                            "confidence": 0.95}  # fmt: skip


@pytest.mark.parametrize(
    "call",
    [
        lambda: wilson_interval(3, 0),
        lambda: wilson_interval(4, 3),
        lambda: wilson_interval(1, 3, confidence=1.0),
        lambda: bootstrap_mean([]),
        lambda: bootstrap_mean([1.0], resamples=0),
        lambda: paired_ratio([1.0], [0.0]),
        lambda: paired_ratio([1.0, 2.0], [1.0]),
        lambda: paired_ratio([1.0, 2.0], [1.0, 1.0], strata=["a"]),
    ],
)
def test_bad_input_is_named(call: object) -> None:
    with pytest.raises(ConfigError):
        call()  # type: ignore[operator]  # the lambdas above


def test_quantile_is_numpy_s_linear_interpolation() -> None:
    data = [5.0, 1.0, 3.0, 8.0, 2.0]
    for q in (0.0, 0.1, 0.5, 0.95, 1.0):
        assert quantile(data, q) == pytest.approx(float(np.quantile(data, q)))
