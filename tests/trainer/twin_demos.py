"""Scripted-demonstrator demos on a real twin, as the arrays the trainer takes (shared by tests)."""

from __future__ import annotations

from types import SimpleNamespace

import gymnasium as gym
import numpy as np

from twin.demonstrator import ScriptedDemonstrator


def demonstrator_demos(
    env_id: str, env_kwargs: dict, episodes: int, rewards: bool = False
) -> SimpleNamespace:
    """Episodes of seeds 0..episodes-1; row i is the action the demonstrator took in obs[i].
    `rewards`: also keep each step's reward (RLPD replays demos as transitions)."""
    env = gym.make(env_id, **env_kwargs)
    demonstrator = ScriptedDemonstrator(env, seed=0)
    keys = ("obs", "actions", "next_obs", "rewards", "dones")
    rows: dict[str, list] = {k: [] for k in keys}
    for episode in range(episodes):
        obs, _ = env.reset(seed=episode)
        demonstrator.reset()
        done = False
        while not done:
            action = demonstrator.act(obs)
            next_obs, reward, terminated, truncated, _ = env.step(action)
            done = terminated or truncated
            for key, value in zip(keys, (obs, action, next_obs, reward, terminated), strict=True):
                rows[key].append(value)
            obs = next_obs
    env.close()
    if not rewards:
        del rows["rewards"]
    n = len(rows["obs"])
    return SimpleNamespace(
        **{k: np.asarray(v, bool if k == "dones" else np.float32) for k, v in rows.items()},
        labels=np.full(n, -1, np.int8),
        weights=np.ones(n, np.float32),
    )
