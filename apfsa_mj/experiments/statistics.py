"""Uncertainty of the bench's figures: confidence intervals on plain numbers.

Plain data in (sequences of floats, counts), plain data out (:class:`Interval`), so any
command can call these (the bench's summary does; so may a policy evaluation):

* :func:`wilson_interval`: a success rate with the Wilson score interval;
* :func:`bootstrap_mean`: a mean with the percentile bootstrap interval;
* :func:`paired_ratio`: the mean of paired ratios ``a_i / b_i`` (the same scene and seed
  run by two planners) with the percentile bootstrap interval over the pairs,
  resampled within strata (scenes) when given;
* :func:`quantile`: a quantile by linear interpolation (numpy's default method).

Bootstraps draw their resamples from ``numpy.random.default_rng(seed)``, so the same
data and seed give the same interval. The normal quantile comes from
:class:`statistics.NormalDist`.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Hashable, Sequence
from dataclasses import dataclass

import numpy as np

from apfsa_mj.config import require

__all__ = [
    "Interval",
    "bootstrap_mean",
    "paired_ratio",
    "quantile",
    "wilson_interval",
]


@dataclass(frozen=True)
class Interval:
    """An estimate with a two-sided confidence interval.

    Attributes:
        estimate: The point estimate.
        low: Lower end of the interval.
        high: Upper end of the interval.
        n: Number of observations (pairs for a paired ratio).
        confidence: Confidence level, in (0, 1).

    """

    estimate: float
    low: float
    high: float
    n: int
    confidence: float = 0.95

    def excludes(self, value: float) -> bool:
        """Whether ``value`` lies outside ``[low, high]``."""
        return value < self.low or value > self.high

    def as_dict(self) -> dict[str, float | int]:
        """``{"estimate", "low", "high", "n", "confidence"}``."""
        return {
            "estimate": self.estimate,
            "low": self.low,
            "high": self.high,
            "n": self.n,
            "confidence": self.confidence,
        }


def _z(confidence: float) -> float:
    require(0.0 < confidence < 1.0, f"confidence {confidence} must be in (0, 1)")
    return statistics.NormalDist().inv_cdf(0.5 + confidence / 2.0)


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> Interval:
    """Success rate ``successes / n`` with the Wilson score interval.

    The interval holds every rate ``p`` that the score test does not reject:
    ``|successes / n - p| <= z sqrt(p (1 - p) / n)``, which solves to
    ``(p_hat + z^2 / 2n -/+ z sqrt(p_hat (1 - p_hat) / n + z^2 / 4n^2)) / (1 + z^2 / n)``.

    Raises:
        ConfigError: For ``n < 1`` or ``successes`` outside ``[0, n]``.
    """
    require(n >= 1, f"n {n} must be >= 1")
    require(0 <= successes <= n, f"successes {successes} must be in [0, {n}]")
    z = _z(confidence)
    p = successes / n
    denom = 1.0 + z * z / n
    center = (p + z * z / (2.0 * n)) / denom
    half = z / denom * math.sqrt(p * (1.0 - p) / n + z * z / (4.0 * n * n))
    low = 0.0 if successes == 0 else max(0.0, center - half)  # exact ends, not rounded
    high = 1.0 if successes == n else min(1.0, center + half)
    return Interval(p, low, high, n, confidence)


def bootstrap_mean(
    values: Sequence[float],
    confidence: float = 0.95,
    resamples: int = 10_000,
    seed: int = 0,
) -> Interval:
    """Mean of ``values`` with the percentile bootstrap interval.

    ``resamples`` samples of ``len(values)`` drawn with replacement; the interval is
    their means' ``(1 - confidence) / 2`` and ``(1 + confidence) / 2`` quantiles.

    Raises:
        ConfigError: For no values or ``resamples < 1``.
    """
    data = np.asarray(values, dtype=float)
    require(data.size >= 1, "a mean needs at least one value")
    require(resamples >= 1, f"resamples {resamples} must be >= 1")
    rng = np.random.default_rng(seed)
    means = data[rng.integers(0, data.size, size=(resamples, data.size))].mean(axis=1)
    alpha = (1.0 - confidence) / 2.0
    _z(confidence)
    low, high = np.quantile(means, [alpha, 1.0 - alpha])
    estimate = float(data.mean())
    # Rounding can put the quantile of equal means a hair off their value.
    return Interval(
        estimate, min(float(low), estimate), max(float(high), estimate), data.size, confidence
    )


def paired_ratio(
    a: Sequence[float],
    b: Sequence[float],
    strata: Sequence[Hashable] | None = None,
    confidence: float = 0.95,
    resamples: int = 10_000,
    seed: int = 0,
) -> Interval:
    """Mean of the paired ratios ``a_i / b_i`` with its percentile bootstrap interval.

    Pairs are resampled with replacement; with ``strata`` (one label per pair, e.g. the
    scene), within each stratum, keeping its number of pairs, so that a pooled ratio
    over scenes is not carried by which scenes a resample happens to draw.

    Raises:
        ConfigError: For no pairs, lengths that differ, or a ``b_i`` that is not > 0.
    """
    x = np.asarray(a, dtype=float)
    y = np.asarray(b, dtype=float)
    require(x.size >= 1 and x.shape == y.shape, "paired ratios need pairs of equal count")
    require(bool(np.all(y > 0.0)), "paired ratios need every b > 0")
    ratios = x / y
    labels = list(strata) if strata is not None else [0] * ratios.size
    require(len(labels) == ratios.size, "one stratum per pair")
    rng = np.random.default_rng(seed)
    total = np.zeros(resamples)
    for label in dict.fromkeys(labels):
        group = ratios[[i for i, s in enumerate(labels) if s == label]]
        total += group[rng.integers(0, group.size, size=(resamples, group.size))].sum(axis=1)
    means = total / ratios.size
    alpha = (1.0 - confidence) / 2.0
    _z(confidence)
    low, high = np.quantile(means, [alpha, 1.0 - alpha])
    estimate = float(ratios.mean())
    return Interval(
        estimate, min(float(low), estimate), max(float(high), estimate), ratios.size, confidence
    )


def quantile(values: Sequence[float], q: float) -> float:
    """Quantile ``q`` in ``[0, 1]`` by linear interpolation (numpy's default method)."""
    data = sorted(values)
    if not data:
        raise ValueError("quantile of no values")
    pos = q * (len(data) - 1)
    lo = math.floor(pos)
    hi = min(lo + 1, len(data) - 1)
    return data[lo] + (data[hi] - data[lo]) * (pos - lo)
