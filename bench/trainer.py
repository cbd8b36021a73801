"""IL overhead: env steps/s of HybridPPO with BC + GAIL against plain SB3 PPO, same env, same run.

All variants use the hyperparameters of `configs/ref.yaml` (n_envs, n_steps, batch size,
epochs, network, BC and GAIL settings) and the same seed, with a demo set the size of the
paper's (350 demos ≈ 35k steps, drawn from random-action rollouts: the cost does not depend on
what the demos contain). Three variants: plain SB3 PPO; HybridPPO with BC (at constant rate)
and GAIL, the first third of a run; HybridPPO with GAIL alone, the rest of it; plus the run
average weighted by the config's BC schedule. Runs alternate and each figure is the median
over `--repeats`. Goal: overhead = 1 − hybrid/plain ≤ 25 %.

Two rates per run: wall clock, and the process's CPU time (one torch thread, DummyVecEnv: the
whole run is one thread, so CPU time is what it costs, even on a machine shared with other
jobs, where wall-clock figures swing). The load average is printed alongside.

    python bench/trainer.py [--steps N] [--env ID] [--env-kwargs JSON] [--warmup N]
                            [--repeats R] [--threads T] [--json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import torch as th

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from stable_baselines3 import PPO

from trainer.config import load_config
from trainer.train import algorithm_kwargs, build_vec_env


def synthetic_demos(venv, n: int, seed: int) -> SimpleNamespace:
    """`n` (obs, random action) rows from random-action rollouts of the bench env."""
    rng = np.random.default_rng(seed)
    low, high = venv.action_space.low, venv.action_space.high
    obs_rows, count = [], 0
    obs = venv.reset()
    while count < n:
        obs_rows.append(obs)
        count += len(obs)
        obs, _, _, _ = venv.step(
            rng.uniform(low, high, (venv.num_envs, *low.shape)).astype(np.float32)
        )
    all_obs = np.concatenate(obs_rows)[:n].astype(np.float32)
    actions = rng.uniform(low, high, (n, *low.shape)).astype(np.float32)
    return SimpleNamespace(
        obs=all_obs,
        actions=actions,
        next_obs=all_obs,
        dones=np.zeros(n, bool),
        labels=np.full(n, -1, np.int8),
        weights=np.ones(n, np.float32),
    )


def steps_per_second(make_model, steps: int) -> tuple[float, float]:
    """(wall-clock, CPU-time) env steps per second of one `learn` call."""
    model = make_model()
    wall, cpu = time.perf_counter(), time.process_time()
    model.learn(total_timesteps=steps)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    return model.num_timesteps / wall, model.num_timesteps / cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="configs/ref.yaml")
    parser.add_argument("--env", default=None, help="env id (default: the config's, the twin)")
    parser.add_argument("--steps", type=int, default=4 * 4096, help="env steps per measured run")
    parser.add_argument("--n-envs", type=int, default=None)
    parser.add_argument("--demo-steps", type=int, default=35_000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    parser.add_argument(
        "--env-kwargs", type=json.loads, default=None, help='JSON, e.g. {"pool_size": 8}'
    )
    parser.add_argument("--warmup", type=int, default=0, help="random-action steps per env first")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()

    th.set_num_threads(args.threads)
    overrides = {"env.n_envs": args.n_envs, "env.id": args.env, "env.kwargs": args.env_kwargs}
    config = load_config(args.config).with_overrides(**overrides)
    if config.bc_settings() is None or config.gail_settings() is None:
        raise SystemExit(
            f"{args.config}: the bench needs a config with BC and GAIL (e.g. ref.yaml)"
        )
    bc_fraction = config.bc_settings().steps / config.max_steps  # share of a run with BC on
    bc = dataclasses.replace(config.bc_settings(), steps=0)  # constant rate while measured
    cls, kwargs = algorithm_kwargs(config)
    env_id, n_envs = config.env.id, config.env.n_envs
    # One VecEnv for every run, warmed up first (e.g. the twin's lazily filled scene pool).
    venv = build_vec_env(env_id, n_envs, seed=config.seed, env_kwargs=config.env.kwargs)
    demos = synthetic_demos(venv, args.demo_steps, seed=0)
    warm = time.perf_counter()
    if args.warmup > 0:
        synthetic_demos(venv, args.warmup * n_envs, seed=1)
    warm = time.perf_counter() - warm
    variants = {
        "plain": lambda venv: PPO("MlpPolicy", venv, device="cpu", **kwargs),
        "bc_gail": lambda venv: cls(
            "MlpPolicy",
            venv,
            device="cpu",
            demos=demos,
            behavioral_cloning=bc,
            gail=config.gail_settings(),
            **kwargs,
        ),
        "gail": lambda venv: cls(
            "MlpPolicy", venv, device="cpu", demos=demos, gail=config.gail_settings(), **kwargs
        ),
    }

    def run(kind: str) -> tuple[float, float]:
        return steps_per_second(lambda: variants[kind](venv), args.steps)

    load_before = os.getloadavg()[0]
    results: dict[str, list[tuple[float, float]]] = {kind: [] for kind in variants}
    for i in range(args.repeats):
        for kind in list(variants) if i % 2 == 0 else list(variants)[::-1]:
            results[kind].append(run(kind))
    report: dict = {
        "env": env_id,
        "n_envs": n_envs,
        "steps_per_run": args.steps,
        "repeats": args.repeats,
        "torch_threads": args.threads,
        "demo_steps": args.demo_steps,
        "bc": {
            "num_epoch": bc.num_epoch,
            "batch_size": bc.batch_size,
            "samples_per_update": bc.samples_per_update,
        },
        "gail_batch_size": config.gail_settings().batch_size,
        "bc_fraction_of_run": round(bc_fraction, 4),
        "env_kwargs": config.env.kwargs,
        "warmup_steps_per_env": args.warmup,
        "warmup_s": round(warm, 1),
        "load_average": [round(load_before, 2), round(os.getloadavg()[0], 2)],
        "goal_overhead_pct": 25.0,
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, torch {th.__version__}",
    }
    for j, clock in enumerate(("wall", "cpu")):
        rate = {kind: statistics.median(r[j] for r in results[kind]) for kind in variants}
        # a run spends bc_fraction of its steps with BC on: average the time per step
        run_avg = 1 / (bc_fraction / rate["bc_gail"] + (1 - bc_fraction) / rate["gail"])
        rate["run_average"] = run_avg
        report[clock] = {f"{k}_steps_per_s": round(v, 1) for k, v in rate.items()}
        for kind in ("bc_gail", "gail", "run_average"):
            report[clock][f"{kind}_overhead_pct"] = round(100 * (1 - rate[kind] / rate["plain"]), 1)
    if args.json:
        print(json.dumps(report))
        return
    print(
        f"env {env_id} × {n_envs}, {args.steps} steps per run, median of {args.repeats}, "
        f"load average {report['load_average']}; BC on for {bc_fraction:.0%} of a run"
    )
    names = {
        "plain": "plain SB3 PPO",
        "bc_gail": "HybridPPO BC + GAIL",
        "gail": "HybridPPO GAIL only",
    }
    names["run_average"] = "HybridPPO run average"
    for clock, title in (("wall", "wall clock"), ("cpu", "CPU time")):
        print(f"  {title}")
        for kind, name in names.items():
            line = f"    {name:24} {report[clock][f'{kind}_steps_per_s']:9.1f} steps/s"
            if kind != "plain":
                line += f"   overhead {report[clock][f'{kind}_overhead_pct']:5.1f} %"
            print(line)


if __name__ == "__main__":
    main()
