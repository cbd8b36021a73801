"""The success chart at the edges: 0 % and 100 % success (server/core/inference_stats)."""

from __future__ import annotations

from pathlib import Path

import pytest

from server.core.inference_stats import InferenceStats, stats_png, wilson

PNG = b"\x89PNG\r\n\x1a\n"


def _episodes(stats: InferenceStats, version: str, wins: int, n: int) -> None:
    for i in range(n):
        result = {"success": i < wins, "length": 200, "return": 0.0}
        stats.add("run-1", version, i, result)


@pytest.mark.parametrize(("wins", "n"), [(0, 3), (0, 7), (10, 10), (0, 1), (1, 1), (2, 5)])
def test_the_wilson_interval_holds_the_rate(wins: int, n: int) -> None:
    low, high = wilson(wins, n)
    assert 0.0 <= low <= wins / n <= high <= 1.0  # 0/3 used to give low = 5.55e-17 > 0


def test_the_chart_draws_0_and_100_percent(tmp_path: Path) -> None:
    stats = InferenceStats(tmp_path / "inference.sqlite")
    try:
        _episodes(stats, "v-never", 0, 3)  # the 422: yerr went negative by float error
        _episodes(stats, "v-always", 10, 10)
        rows = stats.per_version()
    finally:
        stats.close()
    assert [(r["policy_version"], r["success_rate"]) for r in rows] == [
        ("v-never", 0.0),
        ("v-always", 1.0),
    ]
    assert rows[0]["wilson_95"][0] == 0.0 and rows[1]["wilson_95"][1] == 1.0
    assert stats_png(rows).startswith(PNG)


def test_the_chart_clips_bounds_that_cross_the_rate() -> None:
    """Bounds from anywhere (an older row, another formula) may sit a hair past the rate."""
    row = {"policy_version": "v", "episodes": 3, "successes": 0, "success_rate": 0.0}
    assert stats_png([{**row, "wilson_95": [5.55e-17, 0.56]}]).startswith(PNG)
    assert stats_png([]).startswith(PNG)
