"""SAC-path speed: env steps/s and time per 1e5 env steps of plain SB3 SAC and RLPD variants.

Every variant uses `configs/rlpd.yaml`'s network (2 × 128, ReLU), batch (256), one env and the
same seed on the same env (default twin v2); the RLPD ones sample half of each batch from a
demo set the size of the REF selection (≈ 35k rows from random-action rollouts: the cost does
not depend on what the demos contain). Variants: stock SB3 SAC (2 critics), SB3 SAC with 10
separate critics (`n_critics=10`: what an ensemble costs without batching), and RLPD with
update-to-data (UTD) 1 and 2 and ensembles of 2 and 10 (batched, LayerNorm, 2-of-N target,
actor once per env step). Each run first fills `learning_starts` steps, then `--steps` env
steps are timed; runs alternate and each figure is the median over `--repeats`.

Rates from the process's CPU time (one torch thread, DummyVecEnv: the run is one thread, so CPU
time is what it costs even on a shared machine) and from the wall clock.

    python bench/rlpd.py [--steps N] [--env ID] [--repeats R] [--json]
"""

from __future__ import annotations

import argparse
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

from stable_baselines3 import SAC

from trainer.config import load_config
from trainer.train import algorithm_kwargs, build_vec_env

VARIANTS = {  # name: (UTD, critics, rlpd?)
    "sb3_sac": (1, 2, False),
    "sb3_sac_10_critics": (1, 10, False),
    "rlpd_utd1_n2": (1, 2, True),
    "rlpd_utd1_n10": (1, 10, True),
    "rlpd_utd2_n2": (2, 2, True),
    "rlpd_utd2_n10": (2, 10, True),
}


def random_demos(venv, n: int, seed: int) -> SimpleNamespace:
    """`n` transitions of random-action rollouts, with the fields RLPD samples."""
    rng = np.random.default_rng(seed)
    low, high = venv.action_space.low, venv.action_space.high
    rows: dict[str, list] = {k: [] for k in ("obs", "actions", "next_obs", "rewards", "dones")}
    obs = venv.reset()
    while len(rows["obs"]) < n:
        action = rng.uniform(low, high, (1, *low.shape)).astype(np.float32)
        next_obs, reward, done, _ = venv.step(action)
        for key, value in zip(rows, (obs, action, next_obs, reward, done), strict=True):
            rows[key].append(value[0])
        obs = next_obs
    m = len(rows["obs"])
    return SimpleNamespace(
        **{k: np.asarray(v, bool if k == "dones" else np.float32) for k, v in rows.items()},
        labels=np.full(m, -1, np.int8),
        weights=np.ones(m, np.float32),
    )


def build(name: str, config, venv, demos):
    """The variant's model on `venv` with the config's SAC hyperparameters."""
    utd, critics, rlpd = VARIANTS[name]
    changes = {"hyperparameters.gradient_steps": utd, "rlpd.n_critics": critics}
    cls, kwargs = algorithm_kwargs(config.with_overrides(**changes))
    kwargs["gradient_steps"] = utd
    if rlpd:
        return cls("MlpPolicy", venv, demos=demos, device="cpu", **kwargs)
    kwargs.pop("rlpd")
    policy_kwargs = dict(kwargs.pop("policy_kwargs"))
    policy_kwargs.pop("layer_norm")
    policy_kwargs["n_critics"] = critics
    return SAC("MlpPolicy", venv, policy_kwargs=policy_kwargs, device="cpu", **kwargs)


def measure(name: str, config, env_id: str, demos, steps: int) -> dict[str, float]:
    venv = build_vec_env(env_id, 1, config.seed, env_kwargs=dict(config.env.kwargs))
    model = build(name, config, venv, demos)
    model.learn(config.hyperparameters.learning_starts + 1)  # buffer filled, learning on
    cpu, wall = time.process_time(), time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
    venv.close()
    return {"cpu_steps_per_s": steps / cpu, "wall_steps_per_s": steps / wall}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="configs/rlpd.yaml")
    parser.add_argument("--env", default="avstudio/BinPicking-v2")
    parser.add_argument("--steps", type=int, default=2000, help="timed env steps per run")
    parser.add_argument("--demo-steps", type=int, default=35_000)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--variants", default=",".join(VARIANTS))
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    th.set_num_threads(1)
    config = load_config(args.config).with_overrides(**{"env.id": args.env})
    venv = build_vec_env(args.env, 1, 123, env_kwargs=dict(config.env.kwargs))
    demos = random_demos(venv, args.demo_steps, seed=0)
    venv.close()
    names = args.variants.split(",")
    runs: dict[str, list[dict[str, float]]] = {n: [] for n in names}
    for _ in range(args.repeats):
        for name in names:
            runs[name].append(measure(name, config, args.env, demos, args.steps))
    results = {}
    for name, points in runs.items():
        cpu = statistics.median(p["cpu_steps_per_s"] for p in points)
        wall = statistics.median(p["wall_steps_per_s"] for p in points)
        utd, critics, rlpd = VARIANTS[name]
        results[name] = {
            "utd": utd,
            "critics": critics,
            "rlpd": rlpd,
            "cpu_steps_per_s": round(cpu, 1),
            "wall_steps_per_s": round(wall, 1),
            "cpu_s_per_1e5_steps": round(1e5 / cpu, 1),
            "wall_s_per_1e5_steps": round(1e5 / wall, 1),
        }
    out = {
        "env": args.env,
        "steps": args.steps,
        "repeats": args.repeats,
        "torch_threads": th.get_num_threads(),
        "load_avg": os.getloadavg(),
        "machine": platform.processor() or platform.machine(),
        "results": results,
    }
    if args.json:
        print(json.dumps(out))
        return
    print(f"{args.env}: {args.steps} timed env steps per run, median of {args.repeats}")
    for name, r in results.items():
        print(
            f"{name:>20}: {r['cpu_steps_per_s']:7.1f} steps/s CPU ({r['cpu_s_per_1e5_steps']:6.0f}"
            f" s / 1e5), {r['wall_steps_per_s']:7.1f} wall ({r['wall_s_per_1e5_steps']:6.0f} s)"
        )


if __name__ == "__main__":
    main()
