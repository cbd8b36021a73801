"""`avstudio experiment` end to end in a subprocess: real twin, store, training and report.

CI-sized: 1 seed per method, a few thousand env steps, 4 demos, 2 faults of 2 demos each and
5 evaluation episodes. Every number the report states is checked against the stored data.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from demos_store import DemoStore
from tests.polling import scaled
from tests.trainer.support import small_config
from trainer.config import dump_config
from trainer.evaluate import SEED_RANGES

REPO = Path(__file__).resolve().parents[2]
STEPS = 1536
ARGS = [
    *("--seeds", "1", "--workers", "1", "--steps", str(STEPS)),
    *("--demos", "4", "--faults", "2", "--demos-per-fault", "2"),
    *("--eval-episodes", "5", "--fault-search-episodes", "30"),
]


def avstudio(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    """The root CLI, importing this checkout (an editable install may be stale)."""
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    return subprocess.run(
        [sys.executable, "-m", "server.cli", *args],
        capture_output=True, text=True, timeout=scaled(600), cwd=cwd, env=env,
    )  # fmt: skip


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """Tiny method configs, one experiment, then the same command again."""
    root = tmp_path_factory.mktemp("experiment")
    configs = root / "configs"
    configs.mkdir()
    for method in ("rl", "rl_il", "ref"):
        config = small_config(method, **{"env.kwargs": {"pool_size": 4, "fill_cache_dir": None}})
        dump_config(config, configs / f"{method}.yaml")
    command = ["experiment", "--config-dir", str(configs), "--out", str(root / "out"), *ARGS]
    first = avstudio(*command, "--json", cwd=root)
    assert first.returncode == 0, first.stderr[-3000:]
    again = avstudio(*command, "--json", cwd=root)
    assert again.returncode == 0, again.stderr[-3000:]
    return root / "out", json.loads(first.stdout), json.loads(again.stdout)


def _in(kind: str, seed: int) -> bool:
    start, stop = SEED_RANGES[kind]
    return start <= seed < stop


def test_the_store_holds_what_the_procedure_recorded(run):
    out, summary, _ = run
    with DemoStore(out / "raw" / "data", create=False) as store:
        vr = store.list(mode="vr", status="accepted")
        assert len(vr) == summary["demos"]["accepted"] == 4
        assert {(r.operator, r.input_device, r.fault_id) for r in vr} == {
            ("sim-demonstrator", "scripted", None)
        }
        assert all(_in("demos", store.get(r.id).extra["seed"]) for r in vr)
        faults = store.faults.list()
        search = summary["fault_search"]
        assert len(faults) == search["found"] == 2 and not search["short"]
        for fault in faults:
            assert fault.status == "resolved" and fault.required_demos == 2
            assert _in("fault_search", fault.meta["seed"])
            assert fault.policy_version == search["policy_version"]
            rollout = store.get(fault.rollout_episode_id)
            assert (rollout.mode, rollout.operator, rollout.success) == ("rollout", "policy", False)
            assert np.all(rollout.labels == 0) and rollout.scene_id == fault.scene_id
            demos = store.list(mode="av", fault_id=fault.id, status="accepted")
            assert len(demos) == 2
            assert all(d.scene_id == fault.scene_id and d.operator == "sim-demonstrator"
                       for d in demos)  # fmt: skip
    rl = summary["runs"]["rl"][0]
    assert search["policy_version"] == rl["policy_version"]
    ref = (out / "raw/configs/ref.yaml").read_text()
    assert "limit: 4" in ref  # 4 of each kind, not the paper's 100 + 250 (said in the notes)
    assert any("instead of the config's 250" in n for n in summary["notes"])


def test_the_report_states_the_stored_evaluations(run):
    out, summary, _ = run
    text = (out / "report.md").read_text()
    for name in ("reward_curves", "length_curves", "success_curves", "success_rates"):
        assert (out / f"{name}.png").stat().st_size > 1000
    for method, label in (("rl", "RL (PPO)"), ("rl_il", "RL-IL"), ("ref", "REF")):
        stored = json.loads((out / f"raw/eval/{method}.json").read_text())
        episodes = stored["episodes"]
        assert len(episodes) == 5 and all(_in("eval", e["seed"]) for e in episodes)
        successes = sum(e["success"] for e in episodes)
        assert stored["successes"] == successes == summary["evaluation"][method]["successes"]
        lengths = np.mean([e["length"] for e in episodes])
        row = next(line for line in text.splitlines() if line.startswith(f"| {label} | 1 × "))
        assert f"{100 * successes / 5:.2f} % ({successes}/5)" in row
        assert f"| {lengths:.1f} |" in row
        run_ = summary["runs"][method][0]
        metrics = json.loads((out / run_["run_dir"] / "metrics.json").read_text())
        assert metrics["num_timesteps"] == run_["num_timesteps"] == STEPS
        assert f"{run_['final_reward']:.3f} (0.000)" in row
    for pair, p in summary["p_values"].items():
        assert f"| {pair} | {p:.4f} |" in text
    assert summary["command"] in text and "--demos-per-fault 2" in text
    assert "method: ref" in text
    # the reference controllers, on the same test scenes, in this report too (issue 14)
    assert set(summary["references"]) == {"demonstrator", "lunge", "line-up"}
    for name, ev in summary["references"].items():
        assert f"| {name} (reference) | — | {100 * ev['success_rate']:.1f} %" in text
    assert "- RL (PPO) beats the line-up" in text or "- RL (PPO) does **not** beat" in text


def test_a_second_run_reuses_demos_faults_and_runs(run):
    _, first, again = run
    assert again["demos"]["recorded_now"] == 0
    assert again["fault_search"]["faults"] == first["fault_search"]["faults"]
    assert all(r["reused"] for runs in again["runs"].values() for r in runs)
    assert again["evaluation"] == first["evaluation"]


def test_cli_mounts_train_and_experiment_and_refuses_unknown_methods(tmp_path):
    help_text = avstudio("--help", cwd=tmp_path).stdout
    assert "train" in help_text and "experiment" in help_text
    bad = avstudio(
        "experiment", "--methods", "rl,nope", "--config-dir", str(REPO / "configs"),
        "--out", str(tmp_path / "o"), cwd=tmp_path,
    )  # fmt: skip
    assert bad.returncode == 2 and "method 'nope': no config" in bad.stderr


def test_budgets_are_whole_env_step_counts_or_an_error_line(tmp_path):
    from trainer.cli import parse_budgets

    assert parse_budgets("2e5,1e6") == (200_000, 1_000_000)
    assert parse_budgets(" 1024 , 2048,") == (1024, 2048) and parse_budgets(None) == ()
    for bad in ("inf", "nan", "1.5", "0", "-5", "lots"):
        with pytest.raises(ValueError, match="is no env step count"):
            parse_budgets(f"1024,{bad}")
    out = tmp_path / "o"
    refused = avstudio("experiment", "--budgets", "2e5,inf", "--out", str(out), cwd=tmp_path)
    assert refused.returncode == 2 and "Traceback" not in refused.stderr  # was an OverflowError
    assert "error: --budgets '2e5,inf': 'inf' is no env step count" in refused.stderr
    assert not out.exists()  # refused before anything was recorded


def test_the_demonstrators_grasp_stays_with_its_demos_and_another_is_refused(run, tmp_path):
    out, first, _ = run
    assert json.loads((out / "raw" / "demonstrator.json").read_text()) == {"demo_grasp": "held"}
    assert first["options"]["demo_grasp"] == "held"
    other = avstudio("experiment", "--out", str(out), "--demo-grasp", "observed", cwd=tmp_path)
    assert other.returncode == 2 and "Traceback" not in other.stderr
    assert f"{out} holds demos recorded with --demo-grasp held: use a new --out" in other.stderr
    new = tmp_path / "o"
    bad = avstudio("experiment", "--out", str(new), "--demo-grasp", "sideways", cwd=tmp_path)
    assert bad.returncode == 2
    assert "--demo-grasp must be one of held, observed, got 'sideways'" in bad.stderr
    assert not new.exists()  # refused before anything was recorded


def test_rl_is_loaded_only_when_a_method_needs_its_faults(tmp_path):
    from trainer.experiment import ExperimentError, ExperimentOptions, _configs

    for method in ("rl_il", "ref"):
        dump_config(small_config(method), tmp_path / f"{method}.yaml")
    options = {"out": tmp_path / "o", "config_dir": tmp_path}
    assert list(_configs(ExperimentOptions(methods=("rl_il",), **options))) == ["rl_il"]
    with pytest.raises(ExperimentError, match="method 'rl': no config"):
        _configs(ExperimentOptions(methods=("ref",), **options))  # REF's faults need RL
    dump_config(small_config("rl"), tmp_path / "rl.yaml")
    refined = ExperimentOptions(methods=("ref",), **options)
    assert list(_configs(refined)) == ["rl", "ref"] and "RL was trained as well" in refined.notes[0]
