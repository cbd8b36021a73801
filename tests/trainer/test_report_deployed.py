"""The deployed-policy sections of the report on a synthetic experiment: the issue's targets."""

from __future__ import annotations

from trainer.evaluate import wilson_interval
from trainer.report_deployed import deployed_sections


def _ev(k: int, n: int = 200) -> dict:
    return {"successes": k, "n_episodes": n, "success_rate": k / n,
            "wilson_95": list(wilson_interval(k, n))}  # fmt: skip


def _run(budget: int, seed: int, deployed: int, final: int, curve: list[float], bc=True) -> dict:
    step = budget // len(curve)
    return {
        "budget": budget, "seed": seed, "bc_steps": budget // 3 if bc else None,
        "dense_until": 2 * budget // 3,
        "test": {"deployed": _ev(deployed), "final": _ev(final)},
        "validation": [{"timesteps": step * (i + 1), "success_rate": r}
                       for i, r in enumerate(curve)],
    }  # fmt: skip


def _summary() -> dict:
    runs: dict[str, list] = {"rl": [], "ref": []}
    for seed in range(5):
        runs["rl"] += [
            _run(200_000, seed, 120 + seed, 118, [0.2, 0.4, 0.55, 0.6]),
            _run(1_000_000, seed, 170 + seed, 165, [0.3, 0.6, 0.8, 0.9]),
        ]
        runs["ref"] += [_run(200_000, seed, 186 + seed, 150, [0.7, 0.93, 0.8, 0.9]),
                        _run(1_000_000, seed, 196, 180, [0.92, 0.97, 0.90, 0.98])]  # fmt: skip
    refs = {"line-up": _ev(147), "lunge": _ev(136)}
    return {"methods": ["rl", "ref"], "runs": runs, "references": refs}


def test_targets_pooled_figures_and_the_line_up_verdict(tmp_path):
    text = "\n".join(deployed_sections(_summary(), tmp_path))
    assert (tmp_path / "validation_curves.png").stat().st_size > 1000
    assert "| REF | 5 | 98.0 % (980/1000)" in text  # 5 × 196 of 5 × 200
    assert "| 90.0 % (900/1000) |" in text  # REF's final policy at 1e6
    assert "- REF deployed at 1,000,000 steps ≥ 97 %: yes (98.0 %) and above line-up: yes" in text
    assert (
        "- REF at 200,000 steps ≥ 90 % and above RL with p < 0.01 (pooled and seed-level): yes"
        in text
    )
    assert "- REF's median env steps to 90 % validation success ≤ 1/3 of RL's: yes" in text
    assert "(REF 250,000, RL 1,000,000)" in text
    assert "- RL (PPO) beats the line-up controller" in text  # 172/200 vs 147/200
    # REF at 1e6: 97 % at the dense switch (667k), 90 % at 750k
    assert "- no fall > 5 points after a schedule switch: no (largest 7.0)" in text
    assert "- REF, after BC end (333k): validation 92.0 % at the switch, at most 2.0" in text
    assert "| line-up (reference) | — | 73.5 % (147/200)" in text
