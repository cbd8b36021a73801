"""`avstudio train`: one training run of a method config, with a progress bar and ETA.

The root CLI (`server/cli.py`) mounts `train_command` as `avstudio train`; this module's own
`app` also runs stand-alone: `python -m trainer.cli train --config configs/ref.yaml ...`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, NoReturn

import typer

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
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    arrays = None
    if demos is not None:
        if not demos.is_file():
            _fail(f"--demos {demos}: no such file")
        try:
            arrays = load_npz(demos)
        except (OSError, ValueError) as exc:
            _fail(f"--demos {demos}: {exc}")
    elif cfg.uses_demos:
        selection = [d.model_dump(exclude_none=True) for d in cfg.demos]
        if not data.is_dir():
            _fail(
                f"{config} selects demos {selection} but the store {data} does not exist: "
                "pass --data DIR (or AVSTUDIO_DATA), or --demos FILE.npz"
            )
        try:
            arrays = from_store(data, cfg.demos)
        except Exception as exc:  # SelectionError, StoreError: the store's own messages
            _fail(f"{config}: demos {selection} from {data}: {exc}")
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


def _fail(message: str) -> NoReturn:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(2)


if __name__ == "__main__":
    app()
