"""Key presses that drive the gripper to the goal grasp, planned on a local copy of the scene.

A browser test (or the screenshot script) drives viser the way an operator does: one keymap
key a press, each a full-scale step on one axis (`server.core.teleop.KEYMAP`). Which keys to
press is worked out here on a twin env in this process that starts exactly where the studio's
session starts (the same seed or the same stored snapshot: the env is deterministic), so the
keys reach the grasp in the studio too. The route is the scripted demonstrator's (over the
part at a safe height while turning, down to the pre-grasp pose, in along the approach axis);
each press is the key whose step comes closest to the next waypoint without a contact.
"""

from __future__ import annotations

import numpy as np

from server.core.teleop import KEYMAP, key_action
from twin.demonstrator import SAFE_HEIGHT, DemonstratorConfig, ScriptedDemonstrator
from twin.rotations import mat_to_rotvec

TURN_WEIGHT = 0.1  # m per rad: a 0.1 rad key step counts as much as a 10 mm one
WAYPOINT_TOLERANCE = 0.009  # m: one-axis 10 mm steps get within 5 mm on each axis
TURN_TOLERANCE = 0.12  # rad: within about one rotation step


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(mat_to_rotvec(b @ a.T)))


def plan_keys(env, max_presses: int = 150) -> list[str] | None:
    """The keys from ``env``'s current state to a successful grasp, or None if greedy fails.

    ``env`` is left at its starting pose, so :func:`replay_keys` can check the plan.
    """
    env = env.unwrapped if hasattr(env, "unwrapped") else env
    demo = ScriptedDemonstrator(env, DemonstratorConfig(noise=0.0, hesitation=0.0), seed=0)
    plan = demo.reset()
    start_pos, start_rot = env.tcp_pose()
    pre = plan.pregrasp
    high = max(SAFE_HEIGHT, float(start_pos[2]), float(pre[2]))
    waypoints = [np.array([pre[0], pre[1], high]), pre, plan.position]
    phase, keys = 0, []
    pos, rot = start_pos, start_rot
    try:
        while len(keys) < max_presses:
            goal = waypoints[phase]
            best: tuple[float, str, np.ndarray, np.ndarray] | None = None
            for key in KEYMAP:
                env.place_tcp(pos, rot)
                _, _, _, _, info = env.step(key_action(key))
                if info.get("is_success"):
                    return [*keys, key]
                if info.get("collision"):
                    continue
                p, r = env.tcp_pose()
                cost = float(np.linalg.norm(goal - p)) + TURN_WEIGHT * _angle(r, plan.rotation)
                if best is None or cost < best[0]:
                    best = (cost, key, p, r)
            here = float(np.linalg.norm(goal - pos)) + TURN_WEIGHT * _angle(rot, plan.rotation)
            if best is None or best[0] >= here:  # stuck: no key helps
                if phase < len(waypoints) - 1 and _near(pos, rot, goal, plan.rotation):
                    phase += 1
                    continue
                return None
            _, key, pos, rot = best
            keys.append(key)
            if phase < len(waypoints) - 1 and _near(pos, rot, goal, plan.rotation):
                phase += 1
        return None
    finally:
        env.place_tcp(start_pos, start_rot)


def _near(pos, rot, goal, goal_rot) -> bool:
    return (
        float(np.linalg.norm(goal - pos)) < WAYPOINT_TOLERANCE
        and _angle(rot, goal_rot) < TURN_TOLERANCE
    )


def replay_keys(env, keys: list[str]) -> dict:
    """Press ``keys`` in ``env`` as the session will; the last step's info (success, collision)."""
    info: dict = {}
    for i, key in enumerate(keys):
        _, _, terminated, truncated, info = env.step(key_action(key))
        if (terminated or truncated) and i < len(keys) - 1:
            return {**info, "ended_early_at": i + 1}
    return info


def seeded_key_plan(make_env, seeds=range(50)) -> tuple[int, list[str]]:
    """The first seed whose scene the keys reach a grasp in, checked by a clean replay.

    ``make_env()`` builds the env the studio's sessions use (``BinPickingEnv(**env_options)``).
    """
    for seed in seeds:
        env = make_env()
        try:
            env.reset(seed=seed)
            keys = plan_keys(env)
            if keys is None:
                continue
            env.reset(seed=seed)
            if replay_keys(env, keys).get("is_success"):
                return seed, keys
        finally:
            env.close()
    raise AssertionError(f"no seed in {seeds} gives a key route to the grasp")


def snapshot_key_plan(make_env, snapshot) -> list[str]:
    """Keys from a stored scene's start (an AV fault's snapshot) to a grasp, checked by a replay."""
    env = make_env(snapshot)
    try:
        env.reset(options={"snapshot": snapshot})
        keys = plan_keys(env)
        assert keys is not None, "no key route to the grasp from this snapshot"
        env.reset(options={"snapshot": snapshot})
        info = replay_keys(env, keys)
        assert info.get("is_success"), f"the key route does not reach the grasp: {info}"
        return keys
    finally:
        env.close()
