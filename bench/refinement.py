"""One refinement round through the studio's loop (issue 7's result; outside CI).

    .venv/bin/python bench/refinement.py [--steps 300000] [--policy RUN_DIR] [--json]

1. **policy**: PPO with `configs/rl.yaml` for `--steps` (or `--policy RUN_DIR`, a finished
   `trainer.train` run: `policy.safetensors` or `policy.zip` + `config.yaml`), added to a
   studio's registry, active;
2. **faults**: the studio's inference runner (`server.core.inference`, its own thread, fault-search
   seeds from 2,000,000) runs it until `--faults` failed grasps are in the queue;
3. **clearance**: the simulated operator (the scripted demonstrator,
   `trainer.collect.clear_faults`) clears each fault `--demos-per-fault` times from its
   snapshot (AV demos, fault id set; the faults resolve), plus `--random-demos` accepted VR
   demos in random scenes (`record_random_demos`) for REF's VR part;
4. **REF**: `configs/ref.yaml` with that demo selection, **fine-tuned from the old policy** for
   `--ref-steps` more steps (its weights are the starting checkpoint; BC at constant strength,
   GAIL as configured, dense shaping off, since the old policy ended on the sparse reward).
   Control (`--no-control` to skip): the old policy fine-tuned the same number of steps with
   `configs/rl.yaml` and no demos, so "more steps" and "the fault demos" can be told apart;
5. **evaluation**: each policy on the same 51 held-out evaluation seeds (`trainer.evaluate`,
   fresh fills no training, demo or fault search saw), Wilson 95 % intervals, Fisher exact p.

Goal (issue 7): new success ≥ old. Everything lives under `--out` (default a temp folder).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from safetensors.torch import load_file  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402

from server.core.studio import Studio, StudioConfig  # noqa: E402
from trainer.collect import clear_faults, record_random_demos  # noqa: E402
from trainer.config import load_config  # noqa: E402
from trainer.demos import from_store  # noqa: E402
from trainer.evaluate import evaluate, fisher_p_value, seeds  # noqa: E402
from trainer.train import load_model, train  # noqa: E402

CONFIGS = REPO / "configs"


def log(message: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


class StartFrom(BaseCallback):
    """Load a trained policy's weights (actor, critic, log std) when training starts."""

    def __init__(self, run_dir: Path) -> None:
        super().__init__()
        weights = run_dir / "policy.safetensors"
        if weights.exists():
            self.state = load_file(weights)
        else:  # a run from before policy.safetensors: its zip is this user's own file
            self.state = load_model(run_dir / "policy.zip").policy.state_dict()

    def _on_training_start(self) -> None:
        self.model.policy.load_state_dict(self.state)

    def _on_step(self) -> bool:
        return True


def fine_tune(config, old_run: Path, extra: int, out: Path, demos=None):
    """`extra` steps of `config` (its BC / GAIL terms built fresh) from `old_run`'s weights."""
    return train(
        config,
        steps=extra,
        out_dir=out,
        demos=demos,
        progress_bar=False,
        torch_threads=1,
        callbacks=[StartFrom(old_run)],
    )


def collect_faults(studio: Studio, wanted: int, budget: int, demos: int) -> tuple[list, dict]:
    """The inference runner until `wanted` faults (at most `budget` episodes)."""
    runner = studio.inference
    run = runner.submit(
        episodes=budget, seed=seeds("fault_search", 1)[0], perception=False, required_demos=demos
    )
    while not run.finished and len(run.faults) < wanted:
        runner.wait(run.id, timeout=0.5)
    if not run.finished:
        runner.stop(run.id)
        runner.wait(run.id, timeout=120)
    faults = run.faults[:wanted]
    for extra in run.faults[wanted:]:  # a fault found while stopping: not part of this round
        studio.store.faults.discard(extra, "beyond this round's fault count")
    return faults, run.view()


def summary(evaluation) -> dict:
    return {
        "success_rate": evaluation.success_rate,
        "successes": evaluation.successes,
        "episodes": evaluation.n_episodes,
        "wilson_95": list(evaluation.wilson_95),
        "mean_length": evaluation.mean_length,
        "mean_return": evaluation.mean_return,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=300_000, help="RL steps of the old policy")
    parser.add_argument("--policy", type=Path, help="reuse a finished training run dir")
    parser.add_argument("--faults", type=int, default=10, help="faults to collect (F)")
    parser.add_argument("--demos-per-fault", type=int, default=10)
    parser.add_argument("--random-demos", type=int, default=50, help="accepted VR demos")
    parser.add_argument("--ref-steps", type=int, default=None, help="default: --steps")
    parser.add_argument("--budget", type=int, default=400, help="most inference episodes")
    parser.add_argument("--episodes", type=int, default=51, help="held-out evaluation episodes")
    parser.add_argument("--no-control", action="store_true", help="skip the RL-only control")
    parser.add_argument("--out", type=Path, help="work folder (default: a temp folder)")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = parser.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="avstudio-refinement-"))
    out.mkdir(parents=True, exist_ok=True)
    ref_steps = args.ref_steps or args.steps
    load = os.getloadavg()
    t0 = time.monotonic()
    timings: dict[str, float] = {}

    def lap(name: str, start: float) -> None:
        timings[name] = round(time.monotonic() - start, 1)

    # 1. the old policy
    start = time.monotonic()
    if args.policy is not None:
        old_run = args.policy
        old_steps = json.loads((old_run / "metrics.json").read_text()).get("num_timesteps", 0)
    else:
        log(f"training RL for {args.steps} steps")
        result = train(
            load_config(CONFIGS / "rl.yaml"),
            steps=args.steps,
            out_dir=out / "rl",
            progress_bar=False,
            torch_threads=1,
        )
        old_run, old_steps = out / "rl", result.model.num_timesteps
    lap("train_old_s", start)

    studio = Studio(StudioConfig(data_dir=out / "studio", viser_port=None, token="bench"))
    try:
        info = studio.policies.add_run(old_run)
        studio.policies.activate(info.version)
        policy = studio.policies.load()

        # 2. faults from the inference runner
        start = time.monotonic()
        log(f"inference runner: collecting {args.faults} faults of {info.version}")
        fault_ids, run = collect_faults(studio, args.faults, args.budget, args.demos_per_fault)
        lap("faults_s", start)
        log(f"{len(fault_ids)} faults in {run['done']} episodes ({run['successes']} successes)")

        # 3. the simulated operator clears each fault from its snapshot; random-scene demos
        start = time.monotonic()
        env = policy.make_env()
        cleared = clear_faults(studio.store, env, fault_ids)
        randoms = record_random_demos(studio.store, env, args.random_demos)
        env.close()
        lap("clearance_s", start)
        log(f"clearance: {cleared['demos_accepted']} AV demos, {cleared['resolved']} resolved")
    finally:
        studio.close()

    # 4. REF fine-tuned from the old policy (and the RL-only control)
    selection = [
        {"mode": "vr", "status": "accepted", "fault": False, "limit": args.random_demos},
        {
            "mode": "av",
            "status": "accepted",
            "fault": True,
            "limit": args.faults * args.demos_per_fault,
        },
    ]
    ref_config = load_config(CONFIGS / "ref.yaml").with_overrides(
        **{
            "demos": selection,
            "dense_reward.enabled": False,
            "behavioral_cloning.steps_fraction": 0.0,  # 0 steps: constant BC strength
        }
    )
    demos = from_store(out / "studio", ref_config.demos, strict=False)
    start = time.monotonic()
    log(f"REF: fine-tuning for {ref_steps} steps on {len(demos.obs)} demo steps")
    fine_tune(ref_config, old_run, ref_steps, out / "ref", demos)
    lap("train_ref_s", start)
    if not args.no_control:
        start = time.monotonic()
        log(f"control: RL fine-tuned for {ref_steps} steps, no demos")
        rl_config = load_config(CONFIGS / "rl.yaml").with_overrides(
            **{"dense_reward.enabled": False}
        )
        fine_tune(rl_config, old_run, ref_steps, out / "rl_more")
        lap("train_control_s", start)

    # 5. held-out evaluation, same seeds for every policy
    start = time.monotonic()
    runs = {"old": old_run, "ref": out / "ref"}
    if not args.no_control:
        runs["rl_more"] = out / "rl_more"
    results = {}
    for name, run_dir in runs.items():
        log(f"evaluating {name} on {args.episodes} held-out seeds")
        results[name] = evaluate(run_dir / "policy.zip", args.episodes, run_dir=run_dir)
    lap("evaluate_s", start)
    old, new = results["old"], results["ref"]
    figures = {
        "command": " ".join(["bench/refinement.py", *sys.argv[1:]]),
        "load_avg_at_start": [round(x, 2) for x in load],
        "old_policy": info.version,
        "old_steps": int(old_steps),
        "ref_steps": ref_steps,
        "ref_mode": "fine-tune from the old policy",
        "faults": len(fault_ids),
        "inference": {k: run[k] for k in ("done", "successes", "success_rate", "wilson_95")},
        "clearance": {k: cleared[k] for k in ("demos_accepted", "demos_rejected", "resolved")},
        "random_demos": randoms["accepted"],
        "demo_steps": len(demos.obs),
        "evaluation": {name: summary(e) for name, e in results.items()},
        "fisher_p_ref_vs_old": fisher_p_value(
            new.successes, new.n_episodes, old.successes, old.n_episodes
        ),
        "goal_new_ge_old": new.success_rate >= old.success_rate,
        "timings_s": {**timings, "total_s": round(time.monotonic() - t0, 1)},
        "out": str(out),
    }
    if "rl_more" in results:
        more = results["rl_more"]
        figures["fisher_p_ref_vs_control"] = fisher_p_value(
            new.successes, new.n_episodes, more.successes, more.n_episodes
        )
    if args.json:
        print(json.dumps(figures, indent=1))
    else:
        for name, e in results.items():
            low, high = e.wilson_95
            print(
                f"{name:8s} {100 * e.success_rate:5.1f} % [{100 * low:.1f}, {100 * high:.1f}] "
                f"({e.successes}/{e.n_episodes}), mean length {e.mean_length:.1f}"
            )
        print(
            f"Fisher p (REF vs old) = {figures['fisher_p_ref_vs_old']:.3f}; "
            f"goal new >= old: {figures['goal_new_ge_old']}"
        )
        print(json.dumps(figures["timings_s"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
