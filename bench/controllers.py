"""Success of the reference controllers on twin v1, v2 and v3, on the evaluation scenes.

    python bench/controllers.py [--episodes 200] [--versions v1,v2,v3] [--env-kwargs JSON] [--json]

Each episode is a fresh fill from the evaluation seed range (``trainer.evaluate.seeds("eval")``,
disjoint from the training pool and the demo seeds: the scenes a report tests on). The scene
is made once per seed and restored from its snapshot for every controller, so all rows meet
the same scenes, start poses and pose-estimate errors. Rows: the scripted demonstrator
(``twin.demonstrator``, sees the true scene), the lunge and the line-up controllers
(``twin.controllers``, observation only). Success with Wilson 95 % intervals; v2 also counts
drops (the grasp pose was reached, the lift check did not hold). The demonstrator's row adds
the outcome per grasp it chose in v2 (``choices``: ``goal`` the env's goal, ``other`` another
allowed grasp the lift check held, ``unheld`` a free grasp but none held, ``none`` nothing
free) and the lift checks the choice cost per episode; ``wall_s`` per row is its share of
the run (planning included).
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))  # the trainer package, not bench/trainer.py

import gymnasium as gym  # noqa: E402
from env_options import env_kwargs  # bench/, the script's own folder  # noqa: E402

import twin  # noqa: E402
from trainer.evaluate import seeds, wilson_interval  # noqa: E402
from twin.controllers import LineUpController, LungeController  # noqa: E402
from twin.demonstrator import ScriptedDemonstrator  # noqa: E402

VERSIONS = {"v1": twin.ENV_ID, "v2": twin.ENV_ID_V2, "v3": twin.ENV_ID_V3}


def run(version: str, n_episodes: int, kwargs: dict[str, Any] | None = None) -> dict[str, dict]:
    env: Any = gym.make(VERSIONS[version], fill_cache_dir=None, pool_size=1, **(kwargs or {}))
    env = env.unwrapped
    cfg = env.config
    demonstrator = ScriptedDemonstrator(env, seed=0)
    controllers: dict[str, Any] = {
        "demonstrator": demonstrator,
        "lunge": LungeController(cfg.max_translation, cfg.max_rotation),
        "line-up": LineUpController(cfg.max_translation, cfg.max_rotation),
    }
    tally: dict[str, collections.Counter[str]] = {n: collections.Counter() for n in controllers}
    steps = {name: 0 for name in controllers}
    wall = dict.fromkeys(controllers, 0.0)
    choices: collections.Counter[str] = collections.Counter()
    for seed in seeds("eval", n_episodes):
        env.reset(seed=seed, options={"fresh_fill": True})
        snapshot = env.snapshot()
        for name, controller in controllers.items():
            t0 = time.perf_counter()
            obs, _ = env.reset(options={"snapshot": snapshot})
            controller.reset()
            choice = demonstrator.chooser.choice if controller is demonstrator else ""
            done = False
            while not done:
                obs, _, terminated, truncated, info = env.step(controller.act(obs))
                steps[name] += 1
                done = terminated or truncated
            if info["is_success"]:
                outcome = "success"
            elif info.get("grasp_pose"):
                outcome = "drop"
            else:
                outcome = info["collision"] or "timeout"
            tally[name][outcome] += 1
            if choice:
                choices[f"{choice}: {outcome}"] += 1
            wall[name] += time.perf_counter() - t0
    out: dict[str, dict[str, Any]] = {}
    for name, counts in tally.items():
        k = counts["success"]
        low, high = wilson_interval(k, n_episodes)
        out[name] = {
            "success": k / n_episodes,
            "wilson95": [low, high],
            "n": n_episodes,
            "mean_steps": steps[name] / n_episodes,
            "outcomes": dict(counts),
            "wall_s": wall[name],
        }
    if choices:
        out["demonstrator"]["choices"] = dict(choices)
        out["demonstrator"]["lift_checks_per_episode"] = (
            demonstrator.chooser.lift_checks / n_episodes
        )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--versions", default="v1,v2")
    parser.add_argument(
        "--env-kwargs", default="{}", help='env options as JSON, e.g. {"pose_noise_position": 0}'
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    versions = args.versions.split(",")
    if any(v not in VERSIONS for v in versions):
        parser.error(
            f"--versions takes {', '.join(VERSIONS)} (comma-separated), got {args.versions!r}"
        )
    kwargs = env_kwargs(parser, args.env_kwargs)
    t0 = time.perf_counter()
    try:
        result: dict[str, Any] = {v: run(v, args.episodes, kwargs) for v in versions}
    except (TypeError, ValueError) as exc:  # an env option the twin refuses
        parser.error(f"--env-kwargs: {exc}")
    result["env_kwargs"] = kwargs
    result["wall_s"] = time.perf_counter() - t0
    if args.json:
        print(json.dumps(result))
        return
    print(f"{'twin':<5}{'controller':<14}{'success':>9}  {'Wilson 95 %':<15}{'steps':>7}  outcomes")
    for version, rows in result.items():
        if version in ("wall_s", "env_kwargs"):
            continue
        for name, r in rows.items():
            low, high = r["wilson95"]
            print(
                f"{version:<5}{name:<14}{r['success']:>8.1%}  "
                f"[{low:.1%}, {high:.1%}]{r['mean_steps']:>8.1f}  {r['outcomes']}"
                f"  ({r['wall_s']:.1f} s)"
            )
            if "choices" in r:
                print(
                    f"{'':<19}grasp chosen: outcome: {r['choices']}, "
                    f"{r['lift_checks_per_episode']:.2f} lift checks per episode"
                )
    print(f"({result['wall_s']:.0f} s)")


if __name__ == "__main__":
    main()
