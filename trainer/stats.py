"""Statistics that resolve differences between methods: pooled episodes and seeds.

Two views of the same test episodes, both in every report:

- **pooled**: every test episode of every run of a method counts once (N = seeds × episodes):
  Wilson 95 % intervals and a two-sided Fisher exact test against another method's pool.
  it treats episodes as independent and so hides the spread between seeds;
- **seed level**: one number per run (its success rate), compared with a two-sided
  Mann–Whitney U test and a bootstrap 95 % interval of the difference of the mean over seeds.
  With few seeds it resolves less, but it does not mistake one lucky seed for a method.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, TypedDict

import numpy as np
from scipy import stats

from trainer.evaluate import fisher_p_value, wilson_interval

BOOTSTRAP_SAMPLES = 10_000


class Comparison(TypedDict):
    """`compare`'s result, typed per key so that reports can do arithmetic on each figure."""

    difference: float
    fisher_p: float
    mann_whitney_p: float | None
    bootstrap_95: list[float] | None


def pooled(counts: Sequence[tuple[int, int]]) -> dict[str, Any]:
    """(successes, episodes) per run -> pooled successes, N, rate and Wilson 95 %."""
    k = int(sum(c[0] for c in counts))
    n = int(sum(c[1] for c in counts))
    return {
        "successes": k,
        "n": n,
        "success_rate": k / n if n else float("nan"),
        "wilson_95": list(wilson_interval(k, n)),
    }


def mann_whitney_p(a: Sequence[float], b: Sequence[float]) -> float | None:
    """Two-sided Mann–Whitney U p-value of two sets of per-seed rates (None: too few, or all
    equal, where the test says nothing)."""
    if len(a) < 2 or len(b) < 2 or len(set(a) | set(b)) < 2:
        return None
    return float(stats.mannwhitneyu(a, b, alternative="two-sided").pvalue)


def bootstrap_difference(
    a: Sequence[float], b: Sequence[float], seed: int = 0, samples: int = BOOTSTRAP_SAMPLES
) -> list[float] | None:
    """Bootstrap 95 % interval of mean(a) − mean(b), resampling seeds within each method."""
    if len(a) < 2 or len(b) < 2:
        return None
    rng = np.random.default_rng(seed)
    xa, xb = np.asarray(a, float), np.asarray(b, float)
    da = xa[rng.integers(len(xa), size=(samples, len(xa)))].mean(axis=1)
    db = xb[rng.integers(len(xb), size=(samples, len(xb)))].mean(axis=1)
    low, high = np.quantile(da - db, [0.025, 0.975])
    return [float(low), float(high)]


def compare(a: Sequence[tuple[int, int]], b: Sequence[tuple[int, int]]) -> Comparison:
    """Method a against method b: pooled Fisher p, seed-level Mann–Whitney p, bootstrap CI."""
    pa, pb = pooled(a), pooled(b)
    rates_a = [k / n for k, n in a if n]
    rates_b = [k / n for k, n in b if n]
    return {
        "difference": pa["success_rate"] - pb["success_rate"],
        "fisher_p": fisher_p_value(pa["successes"], pa["n"], pb["successes"], pb["n"]),
        "mann_whitney_p": mann_whitney_p(rates_a, rates_b),
        "bootstrap_95": bootstrap_difference(rates_a, rates_b),
    }


def steps_to(points: Sequence[dict[str, Any]], level: float) -> int | None:
    """Env steps of the first validation point at or above `level`; None if none is."""
    for point in sorted(points, key=lambda p: p["timesteps"]):
        if point["success_rate"] >= level:
            return int(point["timesteps"])
    return None
