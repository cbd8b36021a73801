"""`avstudio train` (one training run of a method config) and `avstudio experiment`.

The root CLI (`server/cli.py`) mounts `train_command` and `experiment_command` as `avstudio
train` and `avstudio experiment`; this module's own `app` also runs stand-alone:
`python -m trainer.cli train --config configs/ref.yaml ...`.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated

import typer

from demos_store import StoreError
from demos_store.cli_exit import fail

app = typer.Typer(
    help="Train bin-picking policies with weighted RL-IL (PPO/SAC + BC + GAIL).",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)


@app.callback()
def _group() -> None:
    """Training commands."""


@app.command("train")
def train_command(
    config: Annotated[
        Path, typer.Option("--config", "-c", help="Method YAML, e.g. configs/ref.yaml.")
    ],
    steps: Annotated[
        int | None, typer.Option(help="Env steps; schedules scale with it. Default: max_steps.")
    ] = None,
    seed: Annotated[
        int | None, typer.Option(help="Seed of the run (env, policy, IL). Default: the config's.")
    ] = None,
    out: Annotated[
        Path, typer.Option(help="Run directory (policy.zip, config.yaml, metrics.json).")
    ] = Path("runs/train"),
    env: Annotated[
        str | None, typer.Option(help="Gymnasium env id. Default: the config's env.id.")
    ] = None,
    n_envs: Annotated[
        int | None, typer.Option(help="Parallel envs. Default: the config's env.n_envs.")
    ] = None,
    demos: Annotated[
        Path | None,
        typer.Option(
            help="Demonstrations as .npz (obs, actions, next_obs, dones, labels, weights) "
            "instead of the config's selection from the store."
        ),
    ] = None,
    data: Annotated[
        Path,
        typer.Option(envvar="AVSTUDIO_DATA", help="Demo store directory the selection reads."),
    ] = Path("data"),
    resume: Annotated[
        bool, typer.Option(help="Continue from the newest checkpoint in OUT.")
    ] = False,
    progress: Annotated[bool, typer.Option(help="Show a progress bar with ETA.")] = True,
    threads: Annotated[int | None, typer.Option(help="Torch CPU threads.")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
) -> None:
    """Train one method (rl, rl_il, ref, ...): writes OUT/policy.zip, config.yaml, metrics.json.

    Methods with BC / GAIL read their demonstrations from the store in --data by the config's
    `demos` selection (e.g. 100 accepted VR + 250 accepted AV fault demos), or from --demos.
    """
    from trainer.config import ConfigError, load_config
    from trainer.demos import from_store, load_npz
    from trainer.train import train

    try:
        cfg = load_config(config, steps=steps, seed=seed)
        if n_envs is not None:
            cfg = cfg.with_overrides(**{"env.n_envs": n_envs})
    except ConfigError as exc:
        fail(exc)
    arrays = None
    if demos is not None:
        if not demos.is_file():
            fail(f"--demos {demos}: no such file")
        try:
            arrays = load_npz(demos)
        except (OSError, ValueError) as exc:
            fail(f"--demos {demos}: {exc}")
    elif cfg.uses_demos:
        selection = [d.model_dump(exclude_none=True) for d in cfg.demos]
        if not data.is_dir():
            fail(
                f"{config} selects demos {selection} but the store {data} does not exist: "
                "pass --data DIR (or AVSTUDIO_DATA), or --demos FILE.npz"
            )
        try:
            arrays = from_store(data, cfg.demos, method=cfg.method)
        except (StoreError, ValueError, OSError) as exc:  # SelectionError...: the store's words
            fail(f"{config}: demos {selection} from {data}: {exc}")
    result = train(
        cfg,
        env=env,
        out_dir=out,
        demos=arrays,
        resume=resume,
        progress_bar=progress and not as_json,
        torch_threads=threads,
    )
    curve = result.metrics["curve"]
    summary = {
        "method": cfg.method,
        "out_dir": str(result.out_dir),
        "policy": str(result.policy_path),
        "num_timesteps": result.metrics["num_timesteps"],
        "wall_time_s": result.metrics.get("wall_time_s"),
        "fps": result.metrics.get("fps"),
        "final": curve[-1] if curve else None,
        "deployed": result.metrics.get("deployed"),
    }
    if as_json:
        typer.echo(json.dumps(summary))
        return
    final = summary["final"] or {}
    typer.echo(
        f"{cfg.method}: {summary['num_timesteps']} steps in {summary['wall_time_s']} s "
        f"({summary['fps']} steps/s); last rollout reward "
        f"{final.get('reward_mean', float('nan')):.3f}, "
        f"success {final.get('success_rate', float('nan')):.1%}; policy {summary['policy']}"
    )
    deployed = summary["deployed"] or {}
    if deployed.get("selected") == "validated":
        typer.echo(
            f"deployed: the checkpoint at step {deployed['timesteps']} "
            f"({deployed['validation_success']:.1%} of {deployed['validation_episodes']} "
            "validation episodes); the final policy is in final/"
        )


def parse_budgets(text: str | None) -> tuple[int, ...]:
    """``"2e5,1e6"`` → ``(200000, 1000000)``; ValueError for anything but whole counts ≥ 1
    (``inf``, ``nan``, ``1.5``, ``0`` and ``-5`` would crash the run or shrink it silently)."""
    counts = []
    for part in (text or "").split(","):
        if not part.strip():
            continue
        try:
            value = float(part)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and value >= 1 and value == int(value)):
            raise ValueError(
                f"{part.strip()!r} is no env step count: give whole counts such as 2e5,1e6"
            )
        counts.append(int(value))
    return tuple(counts)


@app.command("experiment")
def experiment_command(
    methods: Annotated[
        str, typer.Option(help="Comma-separated methods, each a CONFIG_DIR/<method>.yaml.")
    ] = "rl,rl_il,ref",
    seeds: Annotated[int, typer.Option(help="Training runs per method (seeds 0..K-1).")] = 10,
    steps: Annotated[
        int | None, typer.Option(help="Env steps per run. Default: each config's max_steps.")
    ] = None,
    workers: Annotated[
        int, typer.Option(help="Parallel training processes (one torch thread each).")
    ] = 1,
    out: Annotated[
        Path, typer.Option(help="Output folder: report.md, plots, experiment.json, raw/.")
    ] = Path("reports/experiment"),
    config_dir: Annotated[Path, typer.Option(help="Folder of the method YAMLs.")] = Path("configs"),
    n_envs: Annotated[int | None, typer.Option(help="Override every config's env.n_envs.")] = None,
    demos: Annotated[int, typer.Option(help="Accepted random-scene demos to record.")] = 350,
    faults: Annotated[int, typer.Option(help="Faults to take from failed RL grasps.")] = 25,
    demos_per_fault: Annotated[int, typer.Option(help="Clearance demos per fault.")] = 10,
    eval_episodes: Annotated[
        int,
        typer.Option(
            help="Fresh-fill test episodes per run (its deployed and its final policy), the "
            "same scenes for every run and reference controller."
        ),
    ] = 200,
    val_episodes: Annotated[
        int | None,
        typer.Option(help="Validation episodes per checkpoint. Default: the configs' (100)."),
    ] = None,
    checkpoint_every: Annotated[
        int | None,
        typer.Option(help="Env steps between validated checkpoints. Default: the configs'."),
    ] = None,
    budgets: Annotated[
        str | None,
        typer.Option(
            help="Comma-separated env steps per run, one set of runs each, e.g. 2e5,1e6 "
            "(instead of --steps)."
        ),
    ] = None,
    env: Annotated[
        str | None,
        typer.Option(help="v1, v2, v3 or a Gymnasium id for every method. Default: the configs'."),
    ] = None,
    references: Annotated[
        bool, typer.Option(help="Score the reference controllers on the test scenes.")
    ] = True,
    fault_search_episodes: Annotated[
        int, typer.Option(help="Budget of RL episodes in which to find the faults.")
    ] = 1000,
    demo_grasp: Annotated[
        str,
        typer.Option(
            help="The scripted demonstrator's grasp: held (one the lift check holds, maybe not "
            "the pose the observation shows) or observed (the observed grasp pose)."
        ),
    ] = "held",
    progress: Annotated[bool, typer.Option(help="Show progress bars.")] = True,
    backend: Annotated[
        str,
        typer.Option(
            help="local: spawned worker processes on this machine; ray: every run a Ray task "
            "(docs/scale-out.md)."
        ),
    ] = "local",
    ray_address: Annotated[
        str | None,
        typer.Option(
            help="With --backend ray: a cluster to join (auto, or HOST:PORT of the head). "
            "Default: start a local Ray instance of --workers CPUs."
        ),
    ] = None,
    storage: Annotated[
        str | None,
        typer.Option(
            help="With --backend ray: where runs and checkpoints are kept, a directory or a "
            "pyarrow filesystem URI (s3://...). Default: OUT/raw/runs."
        ),
    ] = None,
    ray_cpus: Annotated[
        float, typer.Option(help="With --backend ray: CPUs each run's task asks for.")
    ] = 1.0,
    ray_gpus: Annotated[
        float,
        typer.Option(
            help="With --backend ray: GPUs each run's task asks for (> 0: it trains on cuda, "
            "on nodes that have them)."
        ),
    ] = 0.0,
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
) -> None:
    """Reproduce the paper's RL vs RL-IL vs REF procedure end to end, into OUT.

    Records random-scene demos with the scripted demonstrator, trains K runs per method (per
    budget), takes faults from failed grasps of RL's representative policy and clears each
    with demonstrator runs from its snapshot, trains REF, scores every run's deployed
    (validated) and final policy and the reference controllers on the same test scenes, and
    writes OUT/report.md with plots. Rerunning with the same OUT reuses the demos, faults and
    finished runs.
    """
    import shlex
    import sys

    from trainer.config import ConfigError
    from trainer.experiment import ExperimentError, ExperimentOptions, run_experiment

    try:
        budget_steps = parse_budgets(budgets)
    except ValueError as exc:
        fail(f"--budgets {budgets!r}: {exc}")
    options = ExperimentOptions(
        out=out,
        methods=tuple(m.strip() for m in methods.split(",") if m.strip()),
        seeds=seeds,
        steps=steps,
        workers=workers,
        config_dir=config_dir,
        n_envs=n_envs,
        demos=demos,
        faults=faults,
        demos_per_fault=demos_per_fault,
        eval_episodes=eval_episodes,
        val_episodes=val_episodes,
        checkpoint_every=checkpoint_every,
        budgets=budget_steps,
        env=env,
        references=references,
        fault_search_episodes=fault_search_episodes,
        demo_grasp=demo_grasp,
        progress=progress and not as_json,
        backend=backend,
        ray_address=ray_address,
        storage=storage,
        ray_cpus=ray_cpus,
        ray_gpus=ray_gpus,
        command=shlex.join(["avstudio", *sys.argv[1:]]),
    )
    try:
        summary = run_experiment(options)
    except (ConfigError, ExperimentError) as exc:
        fail(str(exc))
    if as_json:
        typer.echo(json.dumps(summary))
        return
    for method, ev in summary["evaluation"].items():
        lo, hi = ev["wilson_95"]
        typer.echo(
            f"{method}: success {ev['success_rate']:.1%} [{lo:.1%}, {hi:.1%}] over "
            f"{ev['n_episodes']} held-out episodes, mean length {ev['mean_length']:.1f}"
        )
    for pair, p in summary["p_values"].items():
        typer.echo(f"{pair}: p = {p:.4f}")
    from trainer.report_deployed import pooled_rows

    for line in pooled_rows(summary):
        typer.echo(line)
    typer.echo(f"report: {summary['report']}")


if __name__ == "__main__":
    app()
