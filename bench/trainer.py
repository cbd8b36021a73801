"""IL overhead: env steps/s of HybridPPO with BC + GAIL against plain SB3 PPO, same env, same run.

Both use the hyperparameters of `configs/ref.yaml` (n_envs, n_steps, batch size, epochs, network)
and the same seed; the hybrid runs BC at constant rate (its most expensive phase) and GAIL on a
demo set the size of the paper's (350 demos ≈ 35k steps, drawn from random-action rollouts:
the cost does not depend on what the demos contain). Runs alternate and each figure is the
median over `--repeats`. Goal: overhead = 1 − hybrid/plain ≤ 25 %.

    python bench/trainer.py [--steps N] [--env ID] [--repeats R] [--threads T] [--json]
"""

from __future__ import annotations

import argparse
import json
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
    obs_rows = []
    obs = venv.reset()
    while sum(len(o) for o in obs_rows) < n:
        obs_rows.append(obs)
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


def steps_per_second(make_model, steps: int) -> float:
    model = make_model()
    start = time.perf_counter()
    model.learn(total_timesteps=steps)
    elapsed = time.perf_counter() - start
    return model.num_timesteps / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="configs/ref.yaml")
    parser.add_argument("--env", default=None, help="env id (default: the config's, the twin)")
    parser.add_argument("--steps", type=int, default=4 * 4096, help="env steps per measured run")
    parser.add_argument("--n-envs", type=int, default=None)
    parser.add_argument("--demo-steps", type=int, default=35_000)
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()

    th.set_num_threads(args.threads)
    config = load_config(args.config)
    config = config.with_overrides(**{"env.n_envs": args.n_envs, "env.id": args.env})
    bc = config.bc_settings()
    if bc is not None:  # BC at constant rate for the whole measurement: its costliest phase
        config = config.with_overrides(**{"behavioral_cloning.steps_fraction": 0.0})  # 0 = constant
        bc = config.bc_settings()
    cls, kwargs = algorithm_kwargs(config)
    env_id, n_envs = config.env.id, config.env.n_envs
    demo_env = build_vec_env(env_id, n_envs, seed=1234)
    demos = synthetic_demos(demo_env, args.demo_steps, seed=0)
    demo_env.close()

    def run(kind: str) -> float:
        venv = build_vec_env(env_id, n_envs, seed=config.seed)
        try:
            if kind == "plain":
                return steps_per_second(
                    lambda: PPO("MlpPolicy", venv, device="cpu", **kwargs), args.steps
                )
            return steps_per_second(
                lambda: cls(
                    "MlpPolicy",
                    venv,
                    device="cpu",
                    demos=demos,
                    behavioral_cloning=bc,
                    gail=config.gail_settings(),
                    **kwargs,
                ),
                args.steps,
            )
        finally:
            venv.close()

    results: dict[str, list[float]] = {"plain": [], "hybrid": []}
    for i in range(args.repeats):
        for kind in ("plain", "hybrid") if i % 2 == 0 else ("hybrid", "plain"):
            results[kind].append(run(kind))
    plain, hybrid = statistics.median(results["plain"]), statistics.median(results["hybrid"])
    report = {
        "env": env_id,
        "n_envs": n_envs,
        "steps_per_run": args.steps,
        "repeats": args.repeats,
        "torch_threads": args.threads,
        "demo_steps": args.demo_steps,
        "bc": None
        if bc is None
        else {"num_epoch": bc.num_epoch, "samples_per_update": bc.samples_per_update},
        "gail": config.gail_settings() is not None,
        "plain_ppo_steps_per_s": round(plain, 1),
        "hybrid_ppo_steps_per_s": round(hybrid, 1),
        "ratio": round(hybrid / plain, 3),
        "overhead_pct": round(100 * (1 - hybrid / plain), 1),
        "goal_overhead_pct": 25.0,
        "machine": f"{platform.processor() or platform.machine()}, torch {th.__version__}",
    }
    if args.json:
        print(json.dumps(report))
        return
    print(f"env {env_id} × {n_envs}, {args.steps} steps per run, median of {args.repeats}")
    print(f"  plain SB3 PPO          {plain:9.1f} steps/s")
    print(f"  HybridPPO (BC + GAIL)  {hybrid:9.1f} steps/s")
    verdict = "ok" if report["overhead_pct"] <= 25 else "over the 25 % goal"
    print(f"  ratio {report['ratio']:.3f}, IL overhead {report['overhead_pct']:.1f} % ({verdict})")


if __name__ == "__main__":
    main()
