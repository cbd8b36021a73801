"""Evaluation on held-out seeds and the statistics of the report, against known values."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from trainer.evaluate import (
    SEED_RANGES,
    EpisodeResult,
    Evaluation,
    evaluate,
    final_value,
    fisher_p_value,
    representative,
    seeds,
    summarize,
    wilson_interval,
)

twin = pytest.importorskip("twin")


@pytest.mark.parametrize(
    ("successes", "n", "expected"),
    [
        (8, 10, (0.4902, 0.9433)),  # the textbook example (Wilson 1927 / Newcombe 1998)
        (0, 10, (0.0, 0.2775)),
        (10, 10, (0.7225, 1.0)),
        (39, 51, (0.6324, 0.8600)),
    ],
)
def test_wilson_interval_matches_known_values(successes, n, expected):
    assert wilson_interval(successes, n) == pytest.approx(expected, abs=1e-4)


def test_wilson_interval_is_wider_at_99_percent_and_refuses_impossible_counts():
    lo95, hi95 = wilson_interval(30, 51)
    lo99, hi99 = wilson_interval(30, 51, confidence=0.99)
    assert lo99 < lo95 < 30 / 51 < hi95 < hi99
    with pytest.raises(ValueError):
        wilson_interval(11, 10)


def test_fisher_p_value_matches_known_values():
    # Fisher's lady tasting tea: 3 of 4 right each way, p = 34/70
    assert fisher_p_value(3, 4, 1, 4) == pytest.approx(34 / 70)
    assert fisher_p_value(8, 10, 1, 6) == pytest.approx(5 / 143)
    assert fisher_p_value(20, 51, 20, 51) == pytest.approx(1.0)
    assert fisher_p_value(51, 51, 0, 51) < 1e-20
    assert fisher_p_value(40, 51, 30, 51) == pytest.approx(fisher_p_value(30, 51, 40, 51))


def test_seed_ranges_do_not_overlap_and_do_not_spill():
    bounds = sorted(SEED_RANGES.values())
    assert all(a_stop <= b_start for (_, a_stop), (b_start, _) in itertools.pairwise(bounds))
    assert seeds("eval", 3) == range(3_000_000, 3_000_003)
    assert seeds("demos", 2, offset=5) == range(1_000_005, 1_000_007)
    with pytest.raises(ValueError, match="leave"):
        seeds("fault_search", 1, offset=999_999 + 1)


def test_final_value_averages_the_tail_and_representative_is_the_median_run():
    curve = [
        {"timesteps": t, "success_rate": s, "reward_mean": s - 0.5}
        for t, s in [(100, 0.0), (900, 0.5), (1000, 0.7)]
    ]
    metrics = {"max_steps": 1000, "curve": curve}
    assert final_value(metrics) == pytest.approx(0.6)  # the points in the last 10 % of steps
    assert final_value(metrics, "reward_mean", tail=1.0) == pytest.approx(np.mean([-0.5, 0, 0.2]))
    assert np.isnan(final_value({"curve": []}))
    assert representative({0: 0.2, 1: 0.9, 2: 0.5, 3: 0.6, 4: 0.55}) == 4
    assert representative({0: 0.1, 1: 0.3}) == 0  # ties go to the first run


class _Still:
    """A 'policy' that never moves: every episode times out, return 0 with shaping off."""

    def predict(self, obs, deterministic=False):
        assert deterministic
        return np.zeros(6, dtype=np.float32), None


def test_evaluate_runs_held_out_episodes_with_shaping_off():
    env = twin.BinPickingEnv(pool_size=2, fill_cache_dir=None, max_steps=20)
    env.set_dense_reward(False)
    seen = []
    result = evaluate(_Still(), 3, env=env, on_episode=seen.append)
    assert [e.seed for e in result.episodes] == list(seeds("eval", 3)) and seen == result.episodes
    assert result.successes == 0 and result.success_rate == 0.0
    assert result.mean_length == 20 and result.mean_return == 0.0
    assert result.mean_grasp_duration is None
    assert result.wilson_95 == pytest.approx(wilson_interval(0, 3))
    again = evaluate(_Still(), 3, env=env)
    assert again.to_dict() == result.to_dict()
    assert Evaluation.from_dict(result.to_dict()).to_dict() == result.to_dict()


def test_summarize_takes_grasp_duration_over_successful_episodes():
    episodes = [
        EpisodeResult(seed=1, success=True, return_=1.0, length=50, grasp_duration=2.0,
                      collision=None),
        EpisodeResult(seed=2, success=False, return_=-0.5, length=10, grasp_duration=0.4,
                      collision="part"),
        EpisodeResult(seed=3, success=True, return_=1.0, length=30, grasp_duration=1.2,
                      collision=None),
    ]  # fmt: skip
    s = summarize("p", episodes)
    assert (s.successes, s.n_episodes, s.seeds) == (2, 3, (1, 3))
    assert s.mean_grasp_duration == pytest.approx(1.6)
    assert s.mean_length == pytest.approx(30.0) and s.mean_return == pytest.approx(0.5)
