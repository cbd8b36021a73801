"""How much of the demonstrator plain behavioural cloning keeps on twin v2 or v3 (issue 14).

The RL-IL learners deploy 59–68 % on v2 while the scripted demonstrator that taught them
grasps 85–92 % of the same test scenes. This bench asks how much of that gap is imitation
alone: it records `--demos` accepted demonstrator episodes in fresh random scenes (the
experiment's demo seeds), fits the PPO actor's network (2 × 128 tanh, the policy's mean) to
them by MSE, and scores it deterministically on the first `--test` test scenes beside the
demonstrator itself. Each `--grasp` variant is one demonstrator:

- `held`: the shipped demonstrator (`choose_held=True`): it may grasp a pose the lift check
  holds that is *not* the grasp pose the observation shows the policy;
- `observed`: the same demonstrator grasping the observed pose (`choose_held=False`).

If the clone of `held` falls short of the clone of `observed`, the demonstrator's choice is
something the policy cannot see, and the demos teach it less. On twin v3 (`--env v3`) the
env's goal is a grasp that holds, so both variants grasp the observed pose.

    OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python bench/bc_ceiling.py [--demos 350,1000]
        [--epochs 60] [--test 200] [--grasp held,observed] [--seed 0] [--env v2]
        [--env-kwargs JSON] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch as th

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from env_options import env_kwargs  # bench/, the script's own folder

from trainer.collect import _random_scene
from trainer.evaluate import seeds, summarize
from trainer.scoring import scenes_for
from trainer.train import make_scoring_env
from twin.demonstrator import DemonstratorConfig, ScriptedDemonstrator

ENVS = {"v2": "avstudio/BinPicking-v2", "v3": "avstudio/BinPicking-v3"}
GRASPS = {"held": True, "observed": False}


def record(env, choose_held: bool, wanted: int) -> tuple[list[np.ndarray], list[np.ndarray], dict]:
    """Per accepted demo (in seed order) its observations and actions, and the counts."""
    demonstrator = ScriptedDemonstrator(env, DemonstratorConfig(choose_held=choose_held))
    obs, acts, tried, started = [], [], 0, time.perf_counter()
    for seed in seeds("demos", 3 * wanted):
        if len(obs) >= wanted:
            break
        tried += 1
        _, rollout = _random_scene(env, demonstrator, seed)
        if rollout.success:
            obs.append(rollout.observations[:-1])
            acts.append(rollout.actions)
    counts = {"accepted": len(obs), "tried": tried,
              "record_s": round(time.perf_counter() - started, 1)}  # fmt: skip
    return obs, acts, counts


def actor(obs_dim: int, act_dim: int) -> th.nn.Module:
    """The PPO actor's mean: configs' network_settings (2 × 128, tanh) and its action head."""
    return th.nn.Sequential(
        th.nn.Linear(obs_dim, 128), th.nn.Tanh(),
        th.nn.Linear(128, 128), th.nn.Tanh(),
        th.nn.Linear(128, act_dim),
    )  # fmt: skip


def fit(obs: np.ndarray, acts: np.ndarray, epochs: int, seed: int) -> tuple[th.nn.Module, dict]:
    """MSE on the mean, Adam 1e-3, minibatches of 512; 5 % of the steps held out."""
    th.manual_seed(seed)
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(obs))
    cut = max(1, len(obs) // 20)
    x, y = th.as_tensor(obs, dtype=th.float32), th.as_tensor(acts, dtype=th.float32)
    held, train = order[:cut], order[cut:]
    net = actor(obs.shape[1], acts.shape[1])
    opt = th.optim.Adam(net.parameters(), lr=1e-3)
    started = time.perf_counter()
    for _ in range(epochs):
        for batch in np.array_split(rng.permutation(train), max(1, len(train) // 512)):
            loss = th.nn.functional.mse_loss(net(x[batch]), y[batch])
            opt.zero_grad()
            loss.backward()
            opt.step()
    with th.no_grad():
        mse = {name: float(th.nn.functional.mse_loss(net(x[idx]), y[idx]))
               for name, idx in (("train_mse", train), ("held_out_mse", held))}  # fmt: skip
    return net, mse | {"fit_s": round(time.perf_counter() - started, 1)}


def score(scenes, act, reset=None) -> dict:
    """Success on the test scenes [Wilson 95 %] and how the other episodes ended."""
    ev = summarize("bench", scenes.play(act, reset=reset))
    outcomes: dict[str, int] = {}
    for e in ev.episodes:
        key = "success" if e.success else (e.collision or "no collision")
        outcomes[key] = outcomes.get(key, 0) + 1
    return {"successes": ev.successes, "n": ev.n_episodes, "rate": round(ev.success_rate, 4),
            "wilson_95": [round(x, 4) for x in ev.wilson_95], "outcomes": outcomes}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--demos", default="350", help="demo counts to fit on, e.g. 350,1000")
    parser.add_argument("--epochs", type=int, default=60)
    parser.add_argument("--test", type=int, default=200)
    parser.add_argument("--grasp", default="held,observed", help="held, observed or both")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--env", default="v2", choices=sorted(ENVS), help="twin version")
    parser.add_argument(
        "--env-kwargs", default="{}", help='env options as JSON, e.g. {"pose_noise_angle": 0}'
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    grasps = [g.strip() for g in args.grasp.split(",") if g.strip()]
    if not grasps or any(g not in GRASPS for g in grasps):
        parser.error(f"--grasp takes {', '.join(GRASPS)} (comma-separated), got {args.grasp!r}")
    try:
        counts_wanted = sorted({int(n) for n in args.demos.split(",") if n.strip()})
    except ValueError:
        parser.error(f"--demos takes whole counts, comma-separated, got {args.demos!r}")
    if not counts_wanted or min(*counts_wanted, args.epochs, args.test) < 1:
        parser.error("--demos, --epochs and --test must each be at least 1")
    kwargs = env_kwargs(parser, args.env_kwargs)
    th.set_num_threads(1)
    env_id = ENVS[args.env]
    try:
        env = make_scoring_env(env_id, kwargs)
    except (TypeError, ValueError) as exc:  # an env option the twin refuses
        parser.error(f"--env-kwargs: {exc}")
    scenes = scenes_for(env_id, kwargs, args.test)
    low, high = env.action_space.low, env.action_space.high
    out: dict = {"env": env_id, "env_kwargs": kwargs, "demos": counts_wanted,
                 "epochs": args.epochs, "test": args.test,
                 "load_before": [round(x, 2) for x in os.getloadavg()], "variants": {}}  # fmt: skip
    for grasp in grasps:
        obs, acts, counts = record(env, GRASPS[grasp], counts_wanted[-1])
        teacher = ScriptedDemonstrator(
            scenes.env.unwrapped, DemonstratorConfig(choose_held=GRASPS[grasp]), seed=0
        )
        variant = counts | {"demonstrator": score(scenes, teacher.act, reset=teacher.reset)}
        for n in counts_wanted:
            x, y = np.concatenate(obs[:n]), np.concatenate(acts[:n])
            net, fitted = fit(x, y, args.epochs, args.seed)

            def clone(o: np.ndarray, net=net) -> np.ndarray:
                with th.no_grad():
                    a = net(th.as_tensor(o, dtype=th.float32)[None])[0].numpy()
                return np.clip(a, low, high)

            variant[f"clone@{n}"] = (
                {"demos": min(n, len(obs)), "steps": len(x)}
                | fitted
                | {"clone": score(scenes, clone)}
            )
            if not args.json:
                c = variant[f"clone@{n}"]
                print(f"{grasp:9s} {c['demos']:5d} demos ({c['steps']} steps), held-out MSE "
                      f"{fitted['held_out_mse']:.4f}: clone {c['clone']['rate']:.1%} "
                      f"{c['clone']['outcomes']}")  # fmt: skip
        out["variants"][grasp] = variant
        if not args.json:
            print(f"{grasp:9s} demonstrator {variant['demonstrator']['rate']:.1%} "
                  f"(accepted {counts['accepted']} of {counts['tried']} scenes)")  # fmt: skip
    out["load_after"] = [round(x, 2) for x in os.getloadavg()]
    if args.json:
        print(json.dumps(out))


if __name__ == "__main__":
    main()
