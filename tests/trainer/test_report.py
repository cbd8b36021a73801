"""The report from stored experiment data: curve statistics, tables, plots."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from trainer.evaluate import fisher_p_value, wilson_interval
from trainer.report import PAPER, curve_bands, steps_to_reach, write_report

PNG = b"\x89PNG\r\n\x1a\n"


def _metrics(seed: int, offset: float, steps=(1000, 2000, 3000)) -> dict:
    curve = [
        {"timesteps": t, "episodes": 10, "reward_mean": offset + t / 3000, "reward_std": 0.1,
         "length_mean": 100 - t / 100, "success_rate": min(1.0, offset + t / 4000)}
        for t in steps
    ]  # fmt: skip
    return {"method": "x", "seed": seed, "max_steps": 3000, "dense_until": 2000, "curve": curve}


def test_curve_bands_are_mean_sd_and_quantiles_over_runs():
    runs = [_metrics(k, 0.1 * k) for k in range(5)]
    bands = curve_bands(runs, "reward_mean")
    values = np.array([[0.1 * k + t / 3000 for t in (1000, 2000, 3000)] for k in range(5)])
    assert np.array_equal(bands["steps"], [1000, 2000, 3000])
    assert np.allclose(bands["mean"], values.mean(axis=0))
    assert np.allclose(bands["sd"], values.std(axis=0))
    assert np.allclose(bands["q10"], np.quantile(values, 0.1, axis=0))
    assert np.allclose(bands["q90"], np.quantile(values, 0.9, axis=0))


def test_curve_bands_interpolate_runs_logged_at_other_steps():
    a, b = _metrics(0, 0.0), _metrics(1, 0.0, steps=(500, 1500, 2500, 3500))
    bands = curve_bands([a, b], "reward_mean")
    assert np.array_equal(bands["steps"], [1000, 2000, 3000])  # the steps both runs cover
    assert np.allclose(bands["mean"], [1 / 3, 2 / 3, 1.0])
    assert curve_bands([{"curve": []}], "reward_mean") == {}


def _evaluation(successes: int, n: int, length: float) -> dict:
    return {
        "policy": "p", "n_episodes": n, "successes": successes, "success_rate": successes / n,
        "wilson_95": list(wilson_interval(successes, n)), "mean_return": 0.5,
        "mean_length": length, "mean_grasp_duration": length * 0.04,
        "seeds": [3_000_000, 3_000_050],
    }  # fmt: skip


@pytest.fixture
def experiment(tmp_path: Path) -> Path:
    """An experiment folder as `run_experiment` leaves it, with made-up numbers."""
    out = tmp_path / "exp"
    runs = {}
    for i, method in enumerate(["rl", "rl_il", "ref"]):
        runs[method] = []
        for seed in range(3):
            run_dir = Path("raw/runs") / method / f"seed-{seed}"
            (out / run_dir).mkdir(parents=True)
            metrics = _metrics(seed, 0.1 * i + 0.01 * seed)
            (out / run_dir / "metrics.json").write_text(json.dumps(metrics))
            runs[method].append(
                {"method": method, "seed": seed, "run_dir": str(run_dir),
                 "policy": str(run_dir / "policy.zip"), "num_timesteps": 3000,
                 "final_success": 0.5 + 0.1 * i + 0.01 * seed,
                 "final_reward": 1.0 + 0.1 * i + 0.01 * seed, "final_length": 70.0,
                 "wall_time_s": 12.0, "fps": 250.0}
            )  # fmt: skip
        (out / "raw/configs").mkdir(parents=True, exist_ok=True)
        (out / f"raw/configs/{method}.yaml").write_text(f"method: {method}\n")
    evaluation = {"rl": _evaluation(30, 51, 40.0), "rl_il": _evaluation(40, 51, 90.0),
                  "ref": _evaluation(47, 51, 80.0)}  # fmt: skip
    methods = list(evaluation)
    summary = {
        "command": "avstudio experiment --seeds 3 --steps 3000 --out exp",
        "started": 0.0, "wall_time_s": 90.0, "env": {"id": "avstudio/BinPicking-v1", "kwargs": {}},
        "seed_ranges": {"eval": [3_000_000, 4_000_000]}, "methods": methods, "runs": runs,
        "representative": {m: 1 for m in methods}, "evaluation": evaluation,
        "p_values": {
            f"{a} vs {b}": fisher_p_value(evaluation[a]["successes"], 51,
                                          evaluation[b]["successes"], 51)
            for i, a in enumerate(methods) for b in methods[i + 1 :]
        },
        "demos": {"wanted": 350, "accepted": 350, "rejected": 2, "attempts": 352},
        "fault_search": {"wanted": 25, "found": 7, "episodes": 1000, "budget": 1000,
                         "policy_version": "rl/seed-1@abc", "short": True},
        "clearance": {"faults": 7, "resolved": 7, "demos_accepted": 70, "demos_rejected": 1},
        "store": {"accepted_vr": 350, "accepted_av": 70, "rollouts": 7, "faults": 7,
                  "resolved_faults": 7},
        "configs": {m: f"raw/configs/{m}.yaml" for m in methods},
        "notes": ["RL failed only 7 times in 1000 fault-search episodes (wanted 25)."],
    }  # fmt: skip
    (out / "experiment.json").write_text(json.dumps(summary))
    return out


def test_report_states_the_stored_numbers_beside_the_papers(experiment):
    path = write_report(experiment)
    text = path.read_text()
    summary = json.loads((experiment / "experiment.json").read_text())
    for name in ("reward_curves", "length_curves", "success_curves", "success_rates"):
        png = experiment / f"{name}.png"
        assert png.read_bytes().startswith(PNG) and f"({name}.png)" in text
    table = [line for line in text.splitlines() if line.startswith("| ") and " × 3000 |" in line]
    rows = {line.split(" | ")[0].strip("| "): line for line in table}
    assert set(rows) == {"RL (PPO)", "RL-IL", "REF"}
    ref = rows["REF"]
    lo, hi = summary["evaluation"]["ref"]["wilson_95"]
    assert "92.16 % (47/51)" in ref and f"[{100 * lo:.2f} %, {100 * hi:.2f} %]" in ref
    assert f"{100 * PAPER['ref']['success']:.2f} %" in ref and "84.38 %" in ref
    assert "1.210 (0.008)" in ref  # final reward over the 3 runs: mean (SD)
    assert "80.0 | 97.6 | 3.20 s | 4.9 s" in ref
    for pair, p in summary["p_values"].items():
        assert f"| {pair} | {p:.4f} |" in text
    assert "- REF ≥ 90 %: yes (92.16 %)" in text
    assert f"REF beats RL with p < 0.05: yes (p = {summary['p_values']['rl vs ref']:.4f})" in text
    assert "failed 7 times (wanted 25: short of the target)" in text
    assert "RL failed only 7 times" in text and summary["command"] in text
    assert "| REF | 1 (representative) |" in text
    assert "method: rl_il" in text  # the configs as run


def test_steps_to_reach_needs_a_level_held_over_the_window():
    rates = [0.0, 0.9, 0.0, 0.0, 0.6, 0.6, 0.6, None, 0.9]
    metrics = {"curve": [{"timesteps": 1000 * (i + 1), "success_rate": r}
                         for i, r in enumerate(rates)]}  # fmt: skip
    assert steps_to_reach(metrics, 0.5, window=3) == 7000  # one lucky rollout is not enough
    assert steps_to_reach(metrics, 0.8, window=1) == 2000
    assert steps_to_reach(metrics, 0.95, window=3) is None
    assert steps_to_reach({"curve": []}, 0.5) is None


def test_report_times_how_soon_each_method_learns(experiment):
    text = write_report(experiment).read_text()
    assert "## Learning speed" in text
    rows = {line.split(" | ")[0].strip("| "): line for line in text.splitlines()
            if line.startswith("| ") and "never" in line}  # fmt: skip
    # made-up curves: REF's runs average >= 50 % from step 2000, RL's from 3000; none hits 80 %
    assert "| REF | 2k (2k, 2k, 2k) | 0.67 | — (never, never, never) | — |" in rows["REF"]
    assert "| RL (PPO) | 3k (3k, 3k, 3k) | 1.00 |" in rows["RL (PPO)"]
