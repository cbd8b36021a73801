"""The paper's experiment end to end: RL vs RL-IL vs REF, from demos to report.

`run_experiment(ExperimentOptions(...))` (CLI: `avstudio experiment`) writes under `out`:

| path | content |
|---|---|
| `report.md`, `*.png` | the report (`trainer.report`) |
| `experiment.json` | everything the report states: options, command, phases, runs, evaluations |
| `raw/data/` | the DemoStore: random-scene demos, fault scenes, rollouts, faults, clearance demos |
| `raw/configs/<method>.yaml` | a method's config as run (steps, n_envs, demo selection) |
| `raw/runs/<method>/seed-<k>/` | one run (`trainer.train`): deployed + final policy, `test.json` |
| `raw/runs/<method>@<budget>/seed-<k>/` | the same with `budgets` (one set of runs per budget) |
| `raw/eval/<method>.json` | the deployed policy of the method's representative run, per episode |
| `raw/eval/controller-<name>.json` | a reference controller on the same test scenes |

Phases: (1) the scripted demonstrator records random-scene demos (`trainer.collect`);
(2) K runs per method train in W spawned worker processes (`trainer.runs`), or as Ray tasks
with `backend="ray"` (`trainer.ray_backend`: see docs/scale-out.md; then the demo episodes,
the fault search's episodes and the reference controllers are Ray tasks too, and only the
driver writes the store: `trainer.ray_collect`), RL and RL-IL first;
once RL is done, its representative run searches for faults, each cleared by demonstrator
runs from the fault's snapshot, and the methods that select fault demos (REF) train on
them; (3) every run's deployed (validated) and final policies are scored on the same
`eval_episodes` test scenes in its worker (`trainer.scoring`), the reference controllers
(demonstrator, lunge, line-up) on those scenes in the main process meanwhile; the report pools
them per method (`trainer.stats`). Each method's representative run (final training success
closest to the method's median) stays the paper-comparable row. With `budgets`, each budget
is a full set of runs (schedules scale with it); the faults come from RL at the largest one.
A second call with the same `out` reuses the demos, the faults and every finished run whose
config is unchanged (and its test scores), and resumes unfinished runs.
"""

from __future__ import annotations

import json
import time
from concurrent.futures import Future
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch as th
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from demos_store import DemoStore, EpisodeFilter
from trainer.backends import check_backend, make_pool
from trainer.collect import record_random_demos
from trainer.config import TrainerConfig, dump_config, load_config
from trainer.evaluate import SEED_RANGES, fisher_p_value, representative
from trainer.experiment_options import (
    DEMO_GRASPS,
    ENV_ALIASES,
    METHODS,
    ExperimentError,
    ExperimentOptions,
)
from trainer.experiment_phases import (
    evaluate_representative,
    find_and_clear_faults,
    recording_env,
    score_reference_rows,
    wants_references,
)

__all__ = ["ENV_ALIASES", "METHODS", "ExperimentError", "ExperimentOptions", "run_experiment"]
_SCENES = {True: " of faults", False: " in random scenes", None: ""}


def _needs_faults(config: TrainerConfig) -> bool:
    """Whether a method trains on fault-clearance demos (REF), so it waits for the faults."""
    return any(sel.fault for sel in config.demos)


def _method_config(opts: ExperimentOptions, method: str) -> TrainerConfig:
    """One method's config from `config_dir`, `steps`, `n_envs`, env and validation applied."""
    path = opts.config_dir / f"{method}.yaml"
    if not path.is_file():
        raise ExperimentError(f"method {method!r}: no config {path}")
    config = load_config(path, steps=opts.steps)
    env_id = ENV_ALIASES.get(opts.env or "", opts.env)
    return config.with_overrides(**{
        "env.n_envs": opts.n_envs, "env.id": env_id,
        "validation.episodes": opts.val_episodes,
        "validation.checkpoint_every": opts.checkpoint_every,
    })  # fmt: skip


def _configs(opts: ExperimentOptions) -> dict[str, TrainerConfig]:
    """Each method's config; RL joins (first) only when a method's faults need it."""
    configs = {method: _method_config(opts, method) for method in opts.methods}
    if "rl" not in configs and any(_needs_faults(c) for c in configs.values()):
        opts.notes.append("The faults come from RL's failures: RL was trained as well.")
        configs = {"rl": _method_config(opts, "rl"), **configs}
    envs = {(c.env.id, json.dumps(c.env.kwargs, sort_keys=True)) for c in configs.values()}
    if len(envs) > 1:
        raise ExperimentError(f"the methods' configs use different envs {sorted(envs)}")
    return configs


def _selection(config: TrainerConfig, opts: ExperimentOptions, store: DemoStore) -> list[dict]:
    """The config's demo selection, limits cut to this experiment's counts and to what the
    store holds (a store reused with larger counts keeps its extra demos out), said in the
    notes. Parts take the oldest episodes first, so REF's 100 random-scene demos are the
    first 100 of RL-IL's 350."""
    notes, parts = opts.notes, []
    caps: dict[bool | None, int] = {False: opts.demos, True: opts.faults * opts.demos_per_fault}
    for sel in config.demos:
        found = store.count(EpisodeFilter(mode=sel.mode, status=sel.status, has_fault=sel.fault))
        found = min(found, caps.get(sel.fault, found))
        what = f"{sel.status} {sel.mode} demos{_SCENES[sel.fault]}"
        if found == 0:
            notes.append(f"{config.method}: the store has no {what}; that part was left out.")
            continue
        if sel.limit is not None and sel.limit > found:
            notes.append(f"{config.method}: {found} {what} instead of the config's {sel.limit}.")
        limit = None if sel.limit is None else min(sel.limit, found)
        parts.append(sel.model_dump() | {"limit": limit})
    if config.uses_demos and not parts:
        raise ExperimentError(f"{config.method} needs demos and the store has none it selects")
    return parts


def _write_config(
    config: TrainerConfig, opts: ExperimentOptions, store: DemoStore, folder: str
) -> Path:
    if config.uses_demos:
        config = config.with_overrides(demos=_selection(config, opts, store))
    raw = opts.out / "raw"
    path = raw / "configs" / f"{folder}.yaml"
    path.parent.mkdir(parents=True, exist_ok=True)
    dump_config(config, path)
    return path


def _check_demo_grasp(opts: ExperimentOptions) -> None:
    """A known grasp, and the one the output folder's demos were recorded with (the store keeps
    its demos across calls, so a second call may not ask for the other one)."""
    if opts.demo_grasp not in DEMO_GRASPS:
        raise ExperimentError(
            f"--demo-grasp must be one of {', '.join(DEMO_GRASPS)}, got {opts.demo_grasp!r}"
        )
    mark = opts.out / "raw" / "demonstrator.json"
    if mark.exists():
        known = json.loads(mark.read_text()).get("demo_grasp")
    else:  # a folder from before the option recorded the default
        known = "held" if (opts.out / "raw" / "data").exists() else None
    if known is not None and known != opts.demo_grasp:
        raise ExperimentError(
            f"{opts.out} holds demos recorded with --demo-grasp {known}: use a new --out for "
            f"--demo-grasp {opts.demo_grasp}"
        )


def _mark_demo_grasp(opts: ExperimentOptions) -> None:
    """Note the grasp beside the store, before its first demo (`_check_demo_grasp`)."""
    mark = opts.out / "raw" / "demonstrator.json"
    mark.parent.mkdir(parents=True, exist_ok=True)
    mark.write_text(json.dumps({"demo_grasp": opts.demo_grasp}))


def _budgets(opts: ExperimentOptions) -> list[int | None]:
    if opts.budgets and opts.steps is not None:
        raise ExperimentError("give either --steps or --budgets, not both")
    if any(b < 1 for b in opts.budgets):
        raise ExperimentError(f"budgets must be positive env step counts, got {opts.budgets}")
    return [*sorted(set(opts.budgets))] or [None]


def run_experiment(opts: ExperimentOptions, console: Console | None = None) -> dict[str, Any]:
    """Run every phase and write `experiment.json` and the report; returns the summary."""
    started = time.time()
    opts.out = Path(opts.out)
    opts.methods = tuple(dict.fromkeys(opts.methods))
    if not opts.methods:
        raise ExperimentError("no methods given")
    counts = ("seeds", "workers", "demos", "faults", "demos_per_fault", "eval_episodes",
              "fault_search_episodes")  # fmt: skip
    if any(getattr(opts, name) < 1 for name in counts):
        raise ExperimentError(f"{', '.join(counts)} must each be at least 1")
    budgets = _budgets(opts)
    _check_demo_grasp(opts)
    try:
        check_backend(opts.backend, opts.ray_address, opts.storage)
    except ValueError as exc:
        raise ExperimentError(str(exc)) from None
    configs = _configs(opts)
    raw = opts.out / "raw"
    store = DemoStore(raw / "data")
    threads = th.get_num_threads()
    th.set_num_threads(1)
    summary: dict[str, Any] = {"fault_search": None, "clearance": None, "demos": None}
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
               TimeRemainingColumn())  # fmt: skip
    bar = Progress(*columns, console=console, disable=not opts.progress)
    training = make_pool(opts.backend, opts.workers, bar, opts.ray_address, opts.storage,
                         resources=(opts.ray_cpus, opts.ray_gpus))  # fmt: skip

    def folder(method: str, budget: int | None) -> str:
        return method if len(budgets) == 1 else f"{method}@{budget}"

    def submit(method: str, budget: int | None) -> list[Future]:
        config = (
            configs[method] if budget is None else configs[method].with_overrides(max_steps=budget)
        )
        path = _write_config(config, opts, store, folder(method, budget))
        return training.submit(
            method, path, config.max_steps, opts.seeds, raw, opts.eval_episodes,
            folder(method, budget),
        )  # fmt: skip

    try:
        with bar:
            first = next(iter(configs.values()))
            remote = getattr(training, "collect", None)  # Ray: the other work as tasks too
            pending = None  # Ray: the reference controllers scored meanwhile, collected last
            if remote is not None and wants_references(opts, first):
                pending = remote.references(
                    first.env.id, first.env.kwargs, opts.eval_episodes,
                    choose_held=opts.choose_held,
                )  # fmt: skip
            if any(c.uses_demos for c in configs.values()):
                env = recording_env(first) if remote is None else None
                _mark_demo_grasp(opts)
                task = bar.add_task("random-scene demos", total=opts.demos)
                summary["demos"] = record_random_demos(
                    store, env, opts.demos, tick=lambda n: bar.advance(task, n),
                    choose_held=opts.choose_held,
                    episodes=remote.demos(
                        first.env.id, first.env.kwargs, opts.choose_held
                    ) if remote else None,
                )  # fmt: skip
                if remote is not None:
                    remote.close()  # the chunks played past the last demo: cancelled
                elif env is not None:
                    env.close()
                if summary["demos"]["accepted"] < opts.demos:
                    opts.notes.append(
                        f"The demonstrator grasped in only {summary['demos']['accepted']} of "
                        f"{summary['demos']['attempts']} random scenes (wanted {opts.demos})."
                    )
            futures: dict[tuple[str, int | None], list[Future]] = {}
            late = [m for m, c in configs.items() if _needs_faults(c)]
            for budget in budgets:
                for method in [m for m in configs if m not in late]:
                    futures[(method, budget)] = submit(method, budget)
            summary["references"] = {} if remote else score_reference_rows(opts, first, raw, bar)
            if late:  # the faults: RL's representative run at the largest budget fails them
                top = training.wait(futures[("rl", budgets[-1])])
                summary["fault_search"], summary["clearance"] = find_and_clear_faults(
                    opts, store, _pick(top), configs[late[0]], bar, remote
                )
            for budget in budgets:
                for method in late:
                    futures[(method, budget)] = submit(method, budget)
            runs: dict[str, list[dict[str, Any]]] = {m: [] for m in configs}
            for budget in budgets:
                for method in configs:
                    runs[method] += training.wait(futures[(method, budget)])
            if remote is not None:
                summary["references"] = score_reference_rows(opts, first, raw, bar, pending)
            top_runs = {m: [r for r in rs if r["budget"] == rs[-1]["budget"]]
                        for m, rs in runs.items()}  # fmt: skip
            evals = {m: evaluate_representative(m, _pick(top_runs[m]), raw) for m in opts.methods}
            opts.notes += training.notes() if hasattr(training, "notes") else []
        summary |= _summary(opts, configs, store, runs, evals, started)
        summary["budgets"] = sorted({r["budget"] for rs in runs.values() for r in rs})
    finally:
        training.close()
        th.set_num_threads(threads)
        store.close()
    (opts.out / "experiment.json").write_text(json.dumps(summary, indent=1))
    from trainer.report import write_report

    summary["report"] = str(write_report(opts.out))
    return summary


def _pick(runs: list[dict[str, Any]]) -> dict[str, Any]:
    seed = representative({r["seed"]: r["final_success"] for r in runs})
    return next(r for r in runs if r["seed"] == seed)


def _relative(run: dict[str, Any], out: Path) -> dict[str, Any]:
    """Run paths relative to the output folder, so a moved report still finds its data."""
    rel = {k: str(Path(run[k]).relative_to(out)) for k in ("run_dir", "policy")}
    return run | rel


def _summary(
    opts: ExperimentOptions,
    configs: dict[str, TrainerConfig],
    store: DemoStore,
    runs: dict[str, list[dict[str, Any]]],
    evals: dict[str, dict[str, Any]],
    started: float,
) -> dict[str, Any]:
    methods = list(opts.methods)
    first = next(iter(configs.values()))
    options = {k: str(v) if isinstance(v, Path) else v for k, v in asdict(opts).items()}
    options.pop("notes")
    top = {m: max(r["budget"] for r in rs) for m, rs in runs.items()}
    return {
        "command": opts.command,
        "options": options,
        "started": started,
        "wall_time_s": round(time.time() - started, 1),
        "seed_ranges": SEED_RANGES,
        "env": {"id": first.env.id, "kwargs": first.env.kwargs},
        "methods": methods,
        "runs": {m: [_relative(r, opts.out) for r in rs] for m, rs in runs.items()},
        "representative": {
            m: _pick([r for r in rs if r["budget"] == top[m]])["seed"] for m, rs in runs.items()
        },
        "evaluation": {
            m: {k: v for k, v in e.items() if k != "episodes"} for m, e in evals.items()
        },
        "p_values": {
            f"{a} vs {b}": fisher_p_value(
                evals[a]["successes"],
                evals[a]["n_episodes"],
                evals[b]["successes"],
                evals[b]["n_episodes"],
            )
            for i, a in enumerate(methods)
            for b in methods[i + 1 :]
        },
        "store": {
            "accepted_vr": store.count(mode="vr", status="accepted"),
            "accepted_av": store.count(mode="av", status="accepted"),
            "rollouts": store.count(mode="rollout"),
            "faults": len(store.faults.list()),
            "resolved_faults": len(store.faults.list(status="resolved")),
        },
        "configs": {
            m: f"raw/configs/{m}.yaml"
            if len(set(opts.budgets)) < 2
            else f"raw/configs/{m}@{top[m]}.yaml"
            for m in configs
        },
        "notes": list(opts.notes),
    }
