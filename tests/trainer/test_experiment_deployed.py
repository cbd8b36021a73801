"""`avstudio experiment` with validated deployment, budgets, twin v2 and the reference rows.

A short real experiment (twin v2 through `--env v2`, 2 seeds, budgets of 1024 and 2048 env
steps, 3 validation and 4 test episodes): every pooled figure the report states is recomputed
here from the runs' stored test episodes.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.trainer.support import REPO, small_config
from trainer.config import dump_config, load_config
from trainer.evaluate import SEED_RANGES
from trainer.report import write_report
from trainer.stats import pooled
from trainer.validation import select_deployed

pytestmark = pytest.mark.slow  # real processes and training: make test, not test-fast
ARGS = [
    *("--methods", "rl,rl_il", "--seeds", "2", "--workers", "2", "--budgets", "1024,2048"),
    *("--env", "v2", "--val-episodes", "3", "--checkpoint-every", "512"),
    *("--eval-episodes", "4", "--demos", "3"),
]


def avstudio(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    """The root CLI, importing this checkout (an editable install may be stale)."""
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    return subprocess.run(
        [sys.executable, "-m", "server.cli", *args],
        capture_output=True, text=True, timeout=900, cwd=cwd, env=env,
    )  # fmt: skip


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("experiment-deployed")
    configs = root / "configs"
    configs.mkdir()
    for method in ("rl", "rl_il"):
        config = small_config(method, **{"env.kwargs": {"pool_size": 4, "fill_cache_dir": None}})
        dump_config(config, configs / f"{method}.yaml")
    out = root / "out"
    done = avstudio("experiment", "--config-dir", str(configs), "--out", str(out), *ARGS,
                    "--json", cwd=root)  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    return out, json.loads(done.stdout)


def _test_episodes(out: Path, run: dict, which: str) -> list[dict]:
    return json.loads((out / run["run_dir"] / "test.json").read_text())[which]["episodes"]


def test_each_budget_is_a_set_of_validated_runs_in_twin_v2(run):
    out, summary = run
    assert summary["budgets"] == [1024, 2048] and summary["env"]["id"] == "avstudio/BinPicking-v2"
    for method in ("rl", "rl_il"):
        runs = summary["runs"][method]
        assert sorted((r["budget"], r["seed"]) for r in runs) == [
            (1024, 0), (1024, 1), (2048, 0), (2048, 1)
        ]  # fmt: skip
        for r in runs:
            run_dir = out / r["run_dir"]
            assert run_dir.parent.name == f"{method}@{r['budget']}"
            config = load_config(run_dir / "config.yaml")
            assert config.env.id == "avstudio/BinPicking-v2" and config.max_steps == r["budget"]
            assert config.validation.episodes == 3
            points = r["validation"]
            assert [p["timesteps"] for p in points] == list(range(512, r["budget"] + 1, 512))
            assert all(p["n"] == 3 for p in points)
            assert r["deployed"]["timesteps"] == select_deployed(points)["timesteps"]
            deployed = (run_dir / "policy.safetensors").read_bytes()
            assert deployed == (run_dir / "best/policy.safetensors").read_bytes()


def test_every_run_and_reference_meets_the_same_test_scenes(run):
    out, summary = run
    seeds = None
    for runs in summary["runs"].values():
        for r in runs:
            for which in ("deployed", "final"):
                episodes = _test_episodes(out, r, which)
                assert len(episodes) == 4 == r["test"][which]["n_episodes"]
                assert sum(e["success"] for e in episodes) == r["test"][which]["successes"]
                seeds = seeds or [e["seed"] for e in episodes]
                assert [e["seed"] for e in episodes] == seeds
    lo, hi = SEED_RANGES["eval"]
    assert all(lo <= s < hi for s in seeds) and seeds[0] == 3_000_000
    assert set(summary["references"]) == {"demonstrator", "lunge", "line-up"}
    for name in summary["references"]:
        stored = json.loads((out / "raw/eval" / f"controller-{name}.json").read_text())
        assert [e["seed"] for e in stored["episodes"]] == seeds


def test_the_report_pools_the_stored_episodes_per_method_and_budget(run):
    out, summary = run
    text = (out / "report.md").read_text()
    assert (out / "validation_curves.png").stat().st_size > 1000
    for budget in (1024, 2048):
        assert f"### {budget:,} env steps per run" in text
        for method, label in (("rl", "RL (PPO)"), ("rl_il", "RL-IL")):
            runs = [r for r in summary["runs"][method] if r["budget"] == budget]
            counts = {
                which: pooled(
                    [(sum(e["success"] for e in _test_episodes(out, r, which)), 4) for r in runs]
                )
                for which in ("deployed", "final")
            }
            d, f = counts["deployed"], counts["final"]
            row = f"| {label} | 2 | {100 * d['success_rate']:.1f} % ({d['successes']}/8)"
            assert row in text
            assert f"| {100 * f['success_rate']:.1f} % ({f['successes']}/8) |" in text
    for method in ("rl", "rl_il"):  # the paper-comparable column: the first (≤ 51) scenes
        first = summary["evaluation"][method]["paper_n"]
        rep = summary["runs"][method]
        seed = summary["representative"][method]
        run_ = next(r for r in rep if r["seed"] == seed and r["budget"] == 2048)
        wins = sum(e["success"] for e in _test_episodes(out, run_, "deployed"))
        assert first == {"n": 4, "successes": wins}
        assert f"| {100 * wins / 4:.2f} % ({wins}/4) |" in text
    line_up = summary["references"]["line-up"]
    assert f"| line-up (reference) | — | {100 * line_up['success_rate']:.1f} %" in text
    for label in ("RL (PPO)", "RL-IL"):
        assert f"- {label} beats the line-up" in text or f"- {label} does **not** beat" in text
    assert "### Steps to X % (validation)" in text and "BC end" in text
    before = text
    write_report(out)  # from the stored data alone
    assert (out / "report.md").read_text() == before
