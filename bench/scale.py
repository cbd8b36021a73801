"""Scale-out: the same 4-run experiment on the local process pool and on Ray (issue 19).

One experiment (`trainer.experiment.run_experiment`: RL, 4 seeds, `--steps` env steps each,
tiny PPO rollouts, `--eval-episodes` test episodes per run, no reference controllers) three
times, each into a fresh folder:

- `local-2`: the spawned process pool, 2 workers;
- `ray-2`: `--backend ray`, a local Ray instance of 2 CPUs (started and stopped inside the
  measured time: what a user pays);
- `ray-1`: the same with 1 CPU.

Goals: wall(ray-2) ≤ 1.1 × wall(local-2); runs/hour ray-2 ÷ ray-1 ≥ 1.8. A run validates its
checkpoints as configs/rl.yaml says (100 episodes every 50k steps): a policy that times out
plays up to 200 steps an episode there, so from 50k steps on the runs' work differs by seed and
4 runs split unevenly over 2 workers whatever the engine; `--val-episodes 0` gives every run
the same work. Also printed: each
run's training env steps/s (one torch thread, one core), the figure the cost model of
docs/scale-out.md is built on, and the load average before and after (the machine may be
shared: wall-clock figures move with it).

    OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python bench/scale.py [--steps 2048]
        [--env v1] [--eval-episodes 5] [--val-episodes N] [--json]
    OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python bench/scale.py --cost-steps 16384

The second form measures only the per-core rate: one run of configs/rl.yaml as configured
(8 envs, 10 epochs), env steps per CPU-second of this process.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from trainer.config import TrainerConfig, dump_config, load_config
from trainer.experiment import ENV_ALIASES, ExperimentOptions, run_experiment

REPO = Path(__file__).resolve().parents[1]
VARIANTS = (("local-2", "local", 2), ("ray-2", "ray", 2), ("ray-1", "ray", 1))
RUNS = 4


def small_rl(env: str, steps: int) -> TrainerConfig:
    """configs/rl.yaml shrunk to seconds per rollout: 2 envs, 256-step rollouts."""
    config = load_config(REPO / "configs" / "rl.yaml", steps=steps)
    kwargs = {"pool_size": 4, "fill_cache_dir": None} if env.startswith("avstudio/") else {}
    return config.with_overrides(**{
        "env.id": env, "env.kwargs": kwargs, "env.n_envs": 2,
        "hyperparameters.n_steps": 256, "hyperparameters.batch_size": 128,
    })  # fmt: skip


def one(name: str, backend: str, workers: int, root: Path, args: argparse.Namespace) -> dict:
    started = time.perf_counter()
    summary = run_experiment(
        ExperimentOptions(
            out=root / name, methods=("rl",), seeds=RUNS, steps=args.steps, workers=workers,
            config_dir=root / "configs", eval_episodes=args.eval_episodes, references=False,
            progress=False, backend=backend, val_episodes=args.val_episodes,
        )
    )  # fmt: skip
    wall = time.perf_counter() - started
    runs = summary["runs"]["rl"]
    return {
        "variant": name,
        "wall_s": round(wall, 1),
        "runs_per_hour": round(RUNS * 3600 / wall, 1),
        "run_fps": [r["fps"] for r in runs],
        "run_train_s": [r["wall_time_s"] for r in runs],
        "run_train_cpu_s": [r.get("cpu_time_s") for r in runs],
    }


def cpu_rate(env: str, steps: int) -> dict:
    """Env steps per CPU-second of one run of configs/rl.yaml as configured (its n_envs,
    rollout, epochs), one torch thread, in this process: the per-core rate of the cost model
    (CPU time, so the figure holds on a shared machine too)."""
    import torch as th

    from trainer.train import train

    th.set_num_threads(1)
    config = load_config(REPO / "configs" / "rl.yaml", steps=steps)
    config = config.with_overrides(**{"env.id": env})
    with tempfile.TemporaryDirectory(prefix="avstudio-cost-") as tmp:
        cpu, wall = time.process_time(), time.perf_counter()
        train(config, out_dir=Path(tmp) / "run", progress_bar=False, torch_threads=1)
        cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
    return {"config": "configs/rl.yaml", "n_envs": config.env.n_envs, "steps": steps,
            "cpu_s": round(cpu, 1), "wall_s": round(wall, 1),
            "env_steps_per_cpu_s": round(steps / cpu, 1)}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2048, help="env steps per run")
    parser.add_argument("--env", default="v1", help="v1, v2 or a Gymnasium id")
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument(
        "--val-episodes", type=int, default=None,
        help="validation episodes per checkpoint (default: configs/rl.yaml's 100 every 50k "
        "steps; 0: none, so every run does the same work)",
    )  # fmt: skip
    parser.add_argument(
        "--cost-steps", type=int, default=0,
        help="instead: env steps of one configs/rl.yaml run for the per-core CPU rate",
    )  # fmt: skip
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    env = ENV_ALIASES.get(args.env, args.env)
    if args.cost_steps:
        print(json.dumps({"env": env, "load": os.getloadavg(), **cpu_rate(env, args.cost_steps)}))
        return
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="avstudio-scale-") as tmp:
        root = Path(tmp)
        (root / "configs").mkdir()
        dump_config(small_rl(env, args.steps), root / "configs" / "rl.yaml")
        results = {name: one(name, b, w, root, args) for name, b, w in VARIANTS}
    local, ray2, ray1 = (results[n] for n, _, _ in VARIANTS)
    fps = [f for r in results.values() for f in r["run_fps"] if f]
    out = {
        "env": env,
        "runs": RUNS,
        "steps_per_run": args.steps,
        "val_episodes": args.val_episodes,
        "cpus": os.cpu_count(),
        "load_before": [round(x, 2) for x in load_before],
        "load_after": [round(x, 2) for x in os.getloadavg()],
        "variants": results,
        "ray2_over_local2_wall": round(ray2["wall_s"] / local["wall_s"], 3),
        "ray_speedup_2_vs_1": round(ray2["runs_per_hour"] / ray1["runs_per_hour"], 3),
        "median_run_env_steps_per_s": round(statistics.median(fps), 1) if fps else None,
        "goals": {"ray2_wall_le_1.1x_local2": ray2["wall_s"] <= 1.1 * local["wall_s"],
                  "ray_2_vs_1_ge_1.8x": ray2["runs_per_hour"] >= 1.8 * ray1["runs_per_hour"]},
    }  # fmt: skip
    if args.json:
        print(json.dumps(out))
        return
    for name, r in results.items():
        print(f"{name:8s} wall {r['wall_s']:7.1f} s  {r['runs_per_hour']:7.1f} runs/h  "
              f"run env steps/s {r['run_fps']}  run training wall {r['run_train_s']} s, "
              f"CPU {r['run_train_cpu_s']} s")  # fmt: skip
    print(f"ray-2 / local-2 wall: {out['ray2_over_local2_wall']}  (goal ≤ 1.1)")
    print(f"ray 2 vs 1 workers, runs/h: {out['ray_speedup_2_vs_1']}×  (goal ≥ 1.8)")
    print(f"load average before {out['load_before']}, after {out['load_after']}")


if __name__ == "__main__":
    main()
