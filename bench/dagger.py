"""Do corrections close the clone's gap? DAgger rounds on top of bench/bc_ceiling.py (issue 14).

Plain BC of the scripted demonstrator keeps 77.5 % of its 100 % on twin v3 (87.5 % with the
camera's pose error off): small errors take the clone where the demos never went. DAgger
(Ross et al. 2011) asks the expert what it would do *there*: each round the current clone
plays `--per-round` fresh scenes from the demo seed range (after the recorded demos' seeds),
every state it visits is labelled with `ScriptedDemonstrator.correction()` (the demonstrator's
noiseless action from that pose, no memory of the route), the labels join the data, and the
actor is fitted again from scratch (bc_ceiling's network, loss and schedule). Every round's
clone is scored on the same test scenes. In the studio the same labels would come from an
operator taking over a policy that goes wrong; this bench uses the scripted one.

    OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python bench/dagger.py [--demos 350] [--rounds 3]
        [--per-round 350] [--epochs 60] [--test 200] [--env v3] [--env-kwargs JSON] [--json]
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

from bc_ceiling import ENVS, fit, record, score  # bench/, the script's own folder
from env_options import env_kwargs  # bench/, the script's own folder

from trainer.evaluate import seeds
from trainer.scoring import scenes_for
from trainer.train import make_scoring_env
from twin.demonstrator import ScriptedDemonstrator


def corrections(env, net, seed_list, low, high) -> tuple[np.ndarray, np.ndarray, dict]:
    """The clone plays each seed's fresh scene; every visited state gets the expert's label."""
    base = env.unwrapped
    expert = ScriptedDemonstrator(base, seed=0)
    obs_out, labels, successes, started = [], [], 0, time.perf_counter()
    for seed in seed_list:
        obs, _ = env.reset(seed=seed, options={"fresh_fill": True})
        expert.reset()
        done = False
        while not done:
            obs_out.append(obs)
            labels.append(expert.correction())
            with th.no_grad():
                act = net(th.as_tensor(obs, dtype=th.float32)[None])[0].numpy()
            obs, _, terminated, truncated, info = env.step(np.clip(act, low, high))
            done = terminated or truncated
        successes += bool(info["is_success"])
    counts = {
        "episodes": len(seed_list),
        "clone_success_while_labelled": successes,
        "labels": len(labels),
        "label_s": round(time.perf_counter() - started, 1),
    }
    return np.asarray(obs_out, np.float32), np.asarray(labels, np.float32), counts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--demos", type=int, default=350)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--per-round", type=int, default=350, help="clone episodes per round")
    parser.add_argument("--epochs", type=int, default=60)
    parser.add_argument("--test", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--env", default="v3", choices=sorted(ENVS), help="twin version")
    parser.add_argument("--env-kwargs", default="{}", help="env options as a JSON object")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    if min(args.demos, args.per_round, args.epochs, args.test) < 1 or args.rounds < 0:
        parser.error("--demos, --per-round, --epochs and --test must be >= 1, --rounds >= 0")
    kwargs = env_kwargs(parser, args.env_kwargs)
    th.set_num_threads(1)
    env_id = ENVS[args.env]
    try:
        env = make_scoring_env(env_id, kwargs)
    except (TypeError, ValueError) as exc:  # an env option the twin refuses
        parser.error(f"--env-kwargs: {exc}")
    scenes = scenes_for(env_id, kwargs, args.test)
    low, high = env.action_space.low, env.action_space.high
    demo_obs, demo_acts, counts = record(env, True, args.demos)
    x, y = np.concatenate(demo_obs), np.concatenate(demo_acts)
    used = counts["tried"]  # demo seeds taken by the recording; corrections start after them
    out: dict = {"env": env_id, "env_kwargs": kwargs, "demos": counts, "rounds": [],
                 "load_before": [round(v, 2) for v in os.getloadavg()]}  # fmt: skip
    for k in range(args.rounds + 1):
        net, fitted = fit(x, y, args.epochs, args.seed)

        def clone(o: np.ndarray, net=net) -> np.ndarray:
            with th.no_grad():
                a = net(th.as_tensor(o, dtype=th.float32)[None])[0].numpy()
            return np.clip(a, low, high)

        row = {"round": k, "steps": len(x)} | fitted | {"clone": score(scenes, clone)}
        if k < args.rounds:
            batch = seeds("demos", args.per_round, offset=used)
            used += args.per_round
            cx, cy, labelled = corrections(env, net, batch, low, high)
            x, y = np.concatenate([x, cx]), np.concatenate([y, cy])
            row["labelled"] = labelled
        out["rounds"].append(row)
        if not args.json:
            c = row["clone"]
            print(f"round {k}: {row['steps']} steps, clone {c['rate']:.1%} {c['wilson_95']} "
                  f"{c['outcomes']}", flush=True)  # fmt: skip
    out["load_after"] = [round(v, 2) for v in os.getloadavg()]
    if args.json:
        print(json.dumps(out))


if __name__ == "__main__":
    main()
