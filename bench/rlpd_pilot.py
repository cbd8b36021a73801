"""RLPD learning pilot on twin v2: demos, one training run, test scores — one step per call.

    python bench/rlpd_pilot.py demos --out DIR [--demos 100]
    python bench/rlpd_pilot.py train --out DIR --method rlpd|sac --seed S --steps N
                                     [--deadline HH:MM] [--checkpoint-every K] [--val-episodes V]
    python bench/rlpd_pilot.py score --out DIR [--episodes 200]

`demos` records accepted scripted-demonstrator demos in fresh random scenes into
`DIR/store` (as `avstudio experiment` phase 1 does, shaping off: stored rewards are sparse).
`train` runs `configs/rlpd.yaml` (method `rlpd`, its demo selection's random-scene part) or the
same config without the `rlpd` section and without demos (method `sac`: plain SB3 SAC through
HybridSAC) on v2 into `DIR/<method>-s<S>`; `--deadline` (UTC) ends learning early, cleanly
(the run still validates and deploys). `score` plays every run's deployed and final policy and
the reference controllers on the same first `--episodes` test scenes and writes
`DIR/scores.json`. A pilot, not the experiment: few seeds, small budgets.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import sys
from pathlib import Path

import torch as th
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from stable_baselines3.common.callbacks import BaseCallback

from trainer.config import validate_config
from trainer.demos import from_store

ENV_ID = "avstudio/BinPicking-v2"
CONFIG = Path(__file__).resolve().parents[1] / "configs" / "rlpd.yaml"


class StopAt(BaseCallback):
    """Ends `learn` at a wall-clock moment (SB3 stops when a callback returns False)."""

    def __init__(self, deadline: dt.datetime | None) -> None:
        super().__init__()
        self.deadline = deadline

    def _on_step(self) -> bool:
        return self.deadline is None or dt.datetime.now(dt.UTC) < self.deadline


def pilot_config(method: str, seed: int, steps: int, every: int, episodes: int, **rlpd: int):
    """configs/rlpd.yaml on v2 with the pilot's budget; `rlpd`: utd / critics overrides."""
    data = yaml.safe_load(CONFIG.read_text())
    if rlpd.get("utd"):
        data["hyperparameters"]["gradient_steps"] = rlpd["utd"]
    if rlpd.get("critics"):
        data["rlpd"]["n_critics"] = rlpd["critics"]
    data |= {"max_steps": steps, "seed": seed, "env": {**data["env"], "id": ENV_ID}}
    data["validation"] = {"checkpoint_every": every, "episodes": episodes}
    # no RL faults to clear here: the random-scene part, as many demos as the store holds
    data["demos"] = [d | {"limit": None} for d in data["demos"] if not d.get("fault")]
    if method == "sac":
        data |= {"method": "sac", "description": "plain SAC (RLPD off, no demos)", "demos": []}
        data.pop("rlpd")
    return validate_config(data, source=f"pilot {method}")


def cmd_demos(args: argparse.Namespace) -> None:
    from demos_store import DemoStore
    from trainer.collect import record_random_demos
    from trainer.train import make_env

    env = make_env(ENV_ID, {})
    env.unwrapped.set_dense_reward(False)
    store = DemoStore(args.out / "store")
    try:
        print(json.dumps(record_random_demos(store, env, args.demos)))
    finally:
        store.close()
        env.close()


def cmd_train(args: argparse.Namespace) -> None:
    from trainer.train import train

    config = pilot_config(args.method, args.seed, args.steps, args.checkpoint_every,
                          args.val_episodes, utd=args.utd, critics=args.critics)  # fmt: skip
    demos = from_store(args.out / "store", config.demos) if config.uses_demos else None
    deadline = None
    if args.deadline:
        hour, minute = map(int, args.deadline.split(":"))
        deadline = dt.datetime.now(dt.UTC).replace(hour=hour, minute=minute, second=0)
    name = f"{args.method}-s{args.seed}" + (f"-utd{args.utd}" if args.utd else "")
    result = train(config, out_dir=args.out / name, demos=demos,
                   progress_bar=False, torch_threads=1, callbacks=[StopAt(deadline)])  # fmt: skip
    keys = ("method", "seed", "wall_time_s", "fps", "deployed")
    print(json.dumps({k: result.metrics.get(k) for k in keys} | {
        "steps": result.model.num_timesteps}))  # fmt: skip


def cmd_score(args: argparse.Namespace) -> None:
    from trainer.scoring import score_references, score_run

    out: dict[str, object] = {"episodes": args.episodes, "runs": {}}
    for run in sorted(p for p in args.out.iterdir() if (p / "config.yaml").is_file()):
        scored = score_run(run, ENV_ID, {}, args.episodes)
        metrics = json.loads((run / "metrics.json").read_text())
        out["runs"][run.name] = {  # type: ignore[index]
            "steps": metrics.get("curve", [{}])[-1].get("timesteps"),
            "deployed_step": metrics.get("deployed", {}).get("timesteps"),
            "validation": [(p["timesteps"], p["success_rate"]) for p in metrics["validation"]],
            **{k: {f: scored[k][f] for f in ("successes", "n_episodes", "wilson_95")}
               for k in ("deployed", "final")},
        }  # fmt: skip
    refs = score_references(ENV_ID, {}, args.episodes)
    out["references"] = {
        name: {f: getattr(e, f) for f in ("successes", "n_episodes", "wilson_95")}
        for name, e in refs.items()
    }
    (args.out / "scores.json").write_text(json.dumps(out, indent=1))
    print(json.dumps(out))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("command", choices=("demos", "train", "score"))
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--demos", type=int, default=100)
    parser.add_argument("--method", choices=("rlpd", "sac"), default="rlpd")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--utd", type=int, default=None, help="gradient_steps (rlpd)")
    parser.add_argument("--critics", type=int, default=None, help="rlpd.n_critics")
    parser.add_argument("--deadline", default=None, help="UTC HH:MM: stop learning then")
    parser.add_argument("--checkpoint-every", type=int, default=2_500)
    parser.add_argument("--val-episodes", type=int, default=50)
    parser.add_argument("--episodes", type=int, default=200, help="test scenes (score)")
    args = parser.parse_args()
    th.set_num_threads(1)
    args.out.mkdir(parents=True, exist_ok=True)
    {"demos": cmd_demos, "train": cmd_train, "score": cmd_score}[args.command](args)


if __name__ == "__main__":
    main()
