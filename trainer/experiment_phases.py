"""The experiment's phases beside training: the faults and their clearance, the
representative run's scores, the reference controllers (`trainer.experiment` runs them)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from demos_store import DemoStore
from trainer.backends import load_policy
from trainer.collect import clear_faults, search_faults
from trainer.config import TrainerConfig
from trainer.evaluate import make_eval_env
from trainer.experiment_options import ExperimentError, ExperimentOptions
from trainer.scoring import score_references
from trainer.train import make_env

PAPER_N = 51  # the paper's inference runs: the paper-comparable column


def recording_env(config: TrainerConfig) -> Any:
    env = make_env(config.env.id, dict(config.env.kwargs))
    base = env.unwrapped
    if not hasattr(base, "set_dense_reward"):
        raise ExperimentError(f"{config.env.id} has no set_dense_reward(bool) to record demos with")
    base.set_dense_reward(False)  # stored returns are the sparse outcome
    return env


def find_and_clear_faults(
    opts: ExperimentOptions, store: DemoStore, rl: dict[str, Any], config: TrainerConfig,
    bar: Any, remote: Any = None,
) -> tuple[dict[str, Any], dict[str, Any]]:  # fmt: skip
    """Fault search with RL's representative policy, then clearance demos for each fault
    (both phases' episodes on Ray with `remote`)."""
    model = load_policy(rl) if remote is None else None
    env = make_eval_env(rl["run_dir"]) if remote is None else None
    task = bar.add_task("fault search (failed RL grasps)", total=opts.faults)
    found = search_faults(
        store, model, env,
        policy_version=rl["policy_version"], wanted=opts.faults,
        budget=opts.fault_search_episodes, demos_per_fault=opts.demos_per_fault,
        tick=lambda n: bar.advance(task, n),
        episodes=remote.faults(rl["run_dir"]) if remote is not None else None,
    )  # fmt: skip
    if remote is not None:
        remote.close()  # the chunks played past the last fault: cancelled
    elif env is not None:
        env.close()
    if found["short"]:
        opts.notes.append(
            f"RL failed only {found['found']} times in {found['episodes']} fault-search "
            f"episodes (wanted {opts.faults}): REF was refined on those {found['found']} faults."
        )
    env = recording_env(config) if remote is None else None
    task = bar.add_task("fault clearance demos", total=found["found"] * opts.demos_per_fault)
    cleared = clear_faults(
        store, env, found["faults"], tick=lambda n: bar.advance(task, n),
        choose_held=opts.choose_held,
        episodes=remote.clearances(
            config.env.id, config.env.kwargs, store, found["faults"], opts.choose_held
        ) if remote is not None else None,
    )  # fmt: skip
    if remote is not None:
        remote.close()  # a fault cleared before its last try: that chunk's rest is dropped
    elif env is not None:
        env.close()
    if cleared["resolved"] < cleared["faults"]:
        opts.notes.append(
            f"{cleared['faults'] - cleared['resolved']} fault(s) could not be cleared "
            "within the demonstrator's attempts; their accepted demos were still used."
        )
    return found, cleared


def evaluate_representative(method: str, run: dict[str, Any], raw: Path) -> dict[str, Any]:
    """The representative run's deployed policy on the test scenes, per episode (its worker
    scored it: `test.json`), kept as `raw/eval/<method>.json`."""
    scored = json.loads((Path(run["run_dir"]) / "test.json").read_text())
    first = scored["deployed"]["episodes"][:PAPER_N]  # the paper's N, the first test scenes
    result = scored["deployed"] | {
        "policy_version": run["policy_version"],
        "run_seed": run["seed"],
        "paper_n": {"n": len(first), "successes": sum(e["success"] for e in first)},
    }
    path = raw / "eval" / f"{method}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=1))
    return result


def wants_references(opts: ExperimentOptions, config: TrainerConfig) -> bool:
    return opts.references and config.env.id.startswith("avstudio/BinPicking")


def score_reference_rows(
    opts: ExperimentOptions, config: TrainerConfig, raw: Path, bar: Any, pending: Any = None
) -> dict:
    """The reference controllers on the test scenes (twin envs only), `raw/eval/controller-*`;
    `pending`: collects the Ray tasks that scored them."""
    if not wants_references(opts, config):
        return {}
    task = bar.add_task("reference controllers on the test scenes", total=1)
    found = pending() if pending is not None else score_references(
        config.env.id, dict(config.env.kwargs), opts.eval_episodes,
        opts.choose_held)  # fmt: skip
    bar.advance(task, 1)
    out = {}
    for name, ev in found.items():
        data = ev.to_dict()
        path = raw / "eval" / f"controller-{name}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(data, indent=1))
        out[name] = {k: v for k, v in data.items() if k != "episodes"}
    return out
