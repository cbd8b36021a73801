"""The report's statistics: pooled episodes and the seed-level view."""

from __future__ import annotations

import pytest
from scipy import stats as sp

from trainer.stats import bootstrap_difference, compare, mann_whitney_p, pooled, steps_to


def test_pooled_counts_every_episode_once():
    p = pooled([(180, 200), (190, 200), (170, 200)])
    assert (p["successes"], p["n"]) == (540, 600) and p["success_rate"] == pytest.approx(0.9)
    assert p["wilson_95"][0] < 0.9 < p["wilson_95"][1]


def test_seed_level_tests_separate_clear_gaps_and_not_noise():
    better = [(195, 200), (197, 200), (193, 200), (196, 200), (198, 200)]
    worse = [(160, 200), (170, 200), (150, 200), (165, 200), (158, 200)]
    result = compare(better, worse)
    assert result["fisher_p"] < 1e-6 and result["mann_whitney_p"] < 0.01
    low, high = result["bootstrap_95"]
    assert 0 < low < result["difference"] < high
    a, b = [0.90, 0.95, 0.85], [0.88, 0.93, 0.91]
    assert mann_whitney_p(a, b) == pytest.approx(sp.mannwhitneyu(a, b).pvalue)
    low, high = bootstrap_difference(a, b)
    assert low < 0 < high  # no difference resolved with three seeds of noise
    assert mann_whitney_p([0.5], [0.6]) is None and bootstrap_difference([0.5], [0.6]) is None


def test_steps_to_is_the_first_validation_point_at_the_level():
    points = [{"timesteps": 50_000 * (i + 1), "success_rate": r}
              for i, r in enumerate([0.3, 0.6, 0.92, 0.85])]  # fmt: skip
    assert steps_to(points, 0.5) == 100_000 and steps_to(points, 0.9) == 150_000
    assert steps_to(points, 0.95) is None
