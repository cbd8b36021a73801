"""Speed of the bin-picking twin against raw MuJoCo doing the same work, on one core.

    python bench/twin_step.py [--steps N] [--json]

Measures env steps/s (``gymnasium.make`` env, all wrappers) with random actions and with the
scripted demonstrator's actions, resets/s from a warm fill pool, the cost of settling a fresh
fill and the amortized reset cost of a training run, and the bare-loop MuJoCo baseline: write
the gripper pose + ``mj_kinematics`` + ``mj_collision`` on the same model. Ratio = env / raw.

Twin v2 is measured in the same run, beside the same raw baseline (``v2`` in the JSON): its
steps include the swept collision test (``collision_queries_per_step``) and, at each grasp,
the close-and-lift physics check (``lift_check_ms``). ``raw_mujoco_v2_work_steps_per_s`` is
what raw MuJoCo would do doing v2's work: that many queries per step plus the lift checks.
Twin v3 steps are v2's code; ``v3`` in the JSON gives what v3 adds, its goal planning: the
one-off first pass over the 64 pool fills and the warm reset, beside v2's on the same pool.

Each steps/s figure is also given on the process's CPU clock (``cpu`` in the JSON): on a
machine that other jobs keep busy, wall-clock figures include the time this process waited
for its core, which CPU time does not; ratios are taken within one clock.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

import twin
from twin.demonstrator import ScriptedDemonstrator
from twin.fill import settle_fill


def pin_one_core() -> None:
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})


def raw_mujoco(env, steps: int) -> tuple[float, float]:
    """Steps/s (wall, CPU clock) of the bare work an env step needs, in a Python loop on the
    same model."""
    scene, m = env.unwrapped.scene, env.unwrapped.model
    d = mujoco.MjData(m)
    env.unwrapped.fill.apply(scene, d)
    adr = scene.gripper_qpos
    rng = np.random.default_rng(0)
    poses = np.column_stack(
        [
            rng.uniform(-0.1, 0.1, (steps, 2)),
            rng.uniform(0.05, 0.25, steps),
            np.tile([0.0, 1.0, 0.0, 0.0], (steps, 1)),
        ]
    )
    t0, c0 = time.perf_counter(), time.process_time()
    for pose in poses:
        d.qpos[adr : adr + 7] = pose
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        _ = d.ncon
    return steps / (time.perf_counter() - t0), steps / (time.process_time() - c0)


def env_random(env, steps: int) -> tuple[float, float, int, float]:
    """(steps/s counting only step calls, steps/s including the resets that occurred, resets,
    steps/s of step calls on the CPU clock)."""
    actions = np.random.default_rng(1).uniform(-1, 1, (steps, 6)).astype(np.float32)
    env.reset(seed=0)
    step_time = reset_time = cpu_time = 0.0
    resets = 0
    clock, cpu = time.perf_counter, time.process_time
    for a in actions:
        t0, c0 = clock(), cpu()
        _, _, terminated, truncated, _ = env.step(a)
        cpu_time += cpu() - c0
        t1 = clock()
        step_time += t1 - t0
        if terminated or truncated:
            env.reset()
            reset_time += clock() - t1
            resets += 1
    return steps / step_time, steps / (step_time + reset_time), resets, steps / cpu_time


def env_demonstrator(env, steps: int) -> tuple[float, float, float, float]:
    """(env steps/s of step calls only, whole loop steps/s, demonstrator success rate, env
    steps/s of step calls on the CPU clock)."""
    demo = ScriptedDemonstrator(env, seed=0)
    env.reset(seed=100)
    demo.reset()
    step_time, cpu_time, n, episodes, successes = 0.0, 0.0, 0, 0, 0
    t_loop = time.perf_counter()
    seed = 100
    clock, cpu = time.perf_counter, time.process_time
    while n < steps:
        a = demo.act()
        t0, c0 = clock(), cpu()
        _, _, terminated, truncated, info = env.step(a)
        cpu_time += cpu() - c0
        step_time += clock() - t0
        n += 1
        if terminated or truncated:
            episodes += 1
            successes += bool(info["is_success"])
            seed += 1
            env.reset(seed=seed)
            demo.reset()
    loop = time.perf_counter() - t_loop
    return n / step_time, n / loop, successes / max(episodes, 1), n / cpu_time


def v2_figures(steps: int, raw: float, raw_cpu: float) -> dict:
    """Twin v2 on the same core, random and demonstrator actions, with its MuJoCo work."""
    env = gym.make(twin.ENV_ID_V2, fill_cache_dir=None, pool_size=64)
    base: Any = env.unwrapped  # the twin's env class, past gymnasium's wrappers
    for i in range(base.pool.size):
        base.pool.get(i)
    out = {}
    for name, run in (("random", env_random), ("demonstrator", env_demonstrator)):
        base.counters.update(steps=0, collision_queries=0, lift_checks=0, lift_s=0.0)
        n = steps if name == "random" else steps // 2
        figures = run(env, n)
        c = dict(base.counters)
        queries = c["collision_queries"] / c["steps"]
        lift_per_step = c["lift_s"] / c["steps"]
        raw_work = 1.0 / (queries / raw + lift_per_step)
        out[name] = {
            "env_steps_per_s": figures[0],
            "ratio_env_to_raw": figures[0] / raw,
            "collision_queries_per_step": queries,
            "lift_checks": c["lift_checks"],
            "lift_check_ms": 1000 * c["lift_s"] / max(c["lift_checks"], 1),
            "raw_mujoco_v2_work_steps_per_s": raw_work,
            "ratio_env_to_raw_v2_work": figures[0] / raw_work,
            "cpu": {"env_steps_per_s": figures[3], "ratio_env_to_raw": figures[3] / raw_cpu},
        }
        if name == "demonstrator":
            out[name]["demonstrator_success_in_bench"] = figures[2]
    return out


def v3_figures(count: int) -> dict:
    """Twin v3's goal planning: its one-off cost over a warm 64-fill pool, and warm resets
    (every goal planned) beside v2's on the same pool. Steps are v2's (the same code)."""
    out: dict[str, float] = {}
    for version, env_id in (("v2", twin.ENV_ID_V2), ("v3", twin.ENV_ID_V3)):
        base: Any = gym.make(env_id, fill_cache_dir=None, pool_size=64).unwrapped
        for i in range(base.pool.size):
            base.pool.get(i)
        t0 = time.perf_counter()
        for i in range(base.pool.size):  # v3 plans every candidate's goal of each fill here
            base.reset(seed=i, options={"fill_index": i})
        out[f"{version}_first_pass_s"] = time.perf_counter() - t0
        resets(base, count)  # any part still unplanned is planned now, outside the timing
        out[f"{version}_reset_ms_warm"] = resets(base, count) * 1000
        if version == "v3":
            out["v3_goal_lift_checks"] = base.goal_lift_checks
    out["ratio_reset_v3_to_v2"] = out["v3_reset_ms_warm"] / out["v2_reset_ms_warm"]
    return out


def resets(env, count: int) -> float:
    t0 = time.perf_counter()
    for i in range(count):
        env.reset(seed=10_000 + i)
    return (time.perf_counter() - t0) / count


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100_000)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    pin_one_core()
    env = gym.make(twin.ENV_ID, fill_cache_dir=None, pool_size=64)
    base: Any = env.unwrapped  # the twin's env class, past gymnasium's wrappers
    t0 = time.perf_counter()
    for i in range(base.pool.size):  # warm the pool: every later reset draws from memory
        base.pool.get(i)
    pool_time = time.perf_counter() - t0
    fresh = [settle_fill(base.scene, 50_000 + i) for i in range(5)]
    t0 = time.perf_counter()
    for i in range(10):
        settle_fill(base.scene, 60_000 + i)
    fill_ms = (time.perf_counter() - t0) / 10 * 1000
    env.reset(seed=0)
    raw, raw_cpu = raw_mujoco(env, args.steps)
    rand_step, rand_loop, rand_resets, rand_cpu = env_random(env, args.steps)
    demo_step, demo_loop, demo_success, demo_cpu = env_demonstrator(env, args.steps // 2)
    reset_ms = resets(env, 2000) * 1000
    training_resets = 30_000  # about 1e6 steps of ~33-step episodes
    amortized_ms = (pool_time * 1000 + training_resets * reset_ms) / training_resets
    result = {
        "machine": platform.processor() or platform.machine(),
        "mujoco": mujoco.__version__,
        "raw_mujoco_steps_per_s": raw,
        "env_steps_per_s_random": rand_step,
        "env_steps_per_s_random_with_resets": rand_loop,
        "env_steps_per_s_demonstrator": demo_step,
        "demonstrator_loop_steps_per_s": demo_loop,
        "demonstrator_success_in_bench": demo_success,
        "ratio_env_to_raw_random": rand_step / raw,
        "ratio_env_to_raw_demonstrator": demo_step / raw,
        "reset_ms_warm_pool": reset_ms,
        "fill_settle_ms": fill_ms,
        "fill_in_bin_mean": float(np.mean([f.in_bin.sum() for f in fresh])),
        "pool_64_build_s": pool_time,
        "reset_ms_amortized_30k_resets": amortized_ms,
        "random_episodes": rand_resets,
        "cpu": {
            "raw_mujoco_steps_per_s": raw_cpu,
            "env_steps_per_s_random": rand_cpu,
            "env_steps_per_s_demonstrator": demo_cpu,
            "ratio_env_to_raw_random": rand_cpu / raw_cpu,
            "ratio_env_to_raw_demonstrator": demo_cpu / raw_cpu,
        },
        "load_average": os.getloadavg(),
        "v2": v2_figures(args.steps, raw, raw_cpu),
        "v3": v3_figures(2000),
    }
    if args.json:
        print(json.dumps(result))
        return
    print(f"twin step benchmark (one core, MuJoCo {mujoco.__version__})")
    print(f"  raw MuJoCo (pose + kinematics + collision): {raw:>10,.0f} steps/s")
    print(
        f"  env, random actions:                        {rand_step:>10,.0f} steps/s "
        f"({rand_step / raw:.2f} x raw); with resets {rand_loop:,.0f}/s"
    )
    print(
        f"  env, demonstrator actions:                  {demo_step:>10,.0f} steps/s "
        f"({demo_step / raw:.2f} x raw); demonstrator loop {demo_loop:,.0f}/s"
    )
    print(f"  reset from warm pool:                       {reset_ms:>10.3f} ms")
    print(f"  settle a fresh fill:                        {fill_ms:>10.1f} ms")
    print(f"  reset amortized over 30k resets (64 fills): {amortized_ms:>10.3f} ms")
    for name, v2 in result["v2"].items():
        print(
            f"  v2, {name + ' actions:':<39} {v2['env_steps_per_s']:>10,.0f} steps/s "
            f"({v2['ratio_env_to_raw']:.2f} x raw); {v2['collision_queries_per_step']:.2f} "
            f"queries/step, {v2['lift_checks']} lift checks of {v2['lift_check_ms']:.1f} ms; "
            f"raw doing v2's work {v2['raw_mujoco_v2_work_steps_per_s']:,.0f}/s; "
            f"CPU clock {v2['cpu']['env_steps_per_s']:,.0f}/s "
            f"({v2['cpu']['ratio_env_to_raw']:.2f} x)"
        )
    v3 = result["v3"]
    print(
        f"  v3 goal planning, 64 pool fills: {v3['v3_first_pass_s']:.1f} s once "
        f"({v3['v3_goal_lift_checks']} lift checks; v2's first pass {v3['v2_first_pass_s']:.1f} s);"
        f" warm reset {v3['v3_reset_ms_warm']:.3f} ms vs v2 {v3['v2_reset_ms_warm']:.3f} ms "
        f"({v3['ratio_reset_v3_to_v2']:.2f} x)"
    )


if __name__ == "__main__":
    main()
