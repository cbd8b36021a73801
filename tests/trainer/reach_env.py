"""A tiny reach task with the twin's contract, for fast trainer tests.

A point moves in the cube [-0.5, 0.5]³ towards a goal. Same shape of contract as
`avstudio/BinPicking-v1`: Box(-1, 1) actions, a float32 observation, sparse +1 on success,
−1 and termination on a "collision" (leaving the cube), optional dense shaping switched by
`set_dense_reward`, self-truncation at `max_steps`, and `is_success` / `collision` / `distance`
in `info`. A random policy almost never succeeds; `ReachExpert` always does.

| obs index | meaning |
|---|---|
| 0-2 | point position (m) |
| 3-5 | goal position (m) |
| 6-8 | goal − position (m) |
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

ENV_ID = "avstudio-test/Reach-v0"
STEP = 0.1  # metres per unit action
SUCCESS_DISTANCE = 0.08
HALF_EXTENT = 0.5


class ReachEnv(gym.Env):
    """Reach a goal in a box; see the module docstring."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(self, max_steps: int = 40, dense_reward: bool = True) -> None:
        self.action_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.observation_space = spaces.Box(-1.0, 1.0, (9,), np.float32)
        self.max_steps = max_steps
        self.dense_reward = dense_reward
        self._pos = np.zeros(3)
        self._goal = np.zeros(3)
        self._t = 0

    def set_dense_reward(self, enabled: bool) -> None:
        """Switch the approach shaping on or off (the trainer's dense schedule calls this)."""
        self.dense_reward = bool(enabled)

    def _obs(self) -> np.ndarray:
        return np.concatenate([self._pos, self._goal, self._goal - self._pos]).astype(np.float32)

    def reset(
        self, *, seed: int | None = None, options: dict | None = None
    ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        while True:
            self._pos = self.np_random.uniform(-0.4, 0.4, 3)
            self._goal = self.np_random.uniform(-0.4, 0.4, 3)
            if np.linalg.norm(self._goal - self._pos) > 0.3:
                break
        self._t = 0
        return self._obs(), {"distance": float(np.linalg.norm(self._goal - self._pos))}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        before = np.linalg.norm(self._goal - self._pos)
        self._pos = self._pos + STEP * np.clip(action, -1.0, 1.0)
        self._t += 1
        distance = float(np.linalg.norm(self._goal - self._pos))
        collision = "wall" if np.any(np.abs(self._pos) > HALF_EXTENT) else None
        success = distance < SUCCESS_DISTANCE and collision is None
        reward = 1.0 if success else (-1.0 if collision else 0.0)
        if self.dense_reward and not success and collision is None:
            reward += float(before - distance)
        terminated = success or collision is not None
        truncated = not terminated and self._t >= self.max_steps
        info = {"is_success": success, "collision": collision, "distance": distance}
        return self._obs(), reward, terminated, truncated, info


class ReachExpert:
    """Scripted demonstrator: head straight for the goal, with a little noise."""

    def __init__(self, noise: float = 0.05, seed: int = 0) -> None:
        self.noise = noise
        self.rng = np.random.default_rng(seed)

    def act(self, obs: np.ndarray) -> np.ndarray:
        action = obs[6:9] / STEP + self.rng.normal(0.0, self.noise, 3)
        return np.clip(action, -1.0, 1.0).astype(np.float32)


def record_demos(n_episodes: int, seed: int = 0, label: int = -1) -> SimpleNamespace:
    """Expert episodes as TrainingArrays-like fields (obs[i] paired with the action taken in it)."""
    env, expert = ReachEnv(), ReachExpert(seed=seed)
    rows: dict[str, list] = {k: [] for k in ("obs", "actions", "next_obs", "dones")}
    for episode in range(n_episodes):
        obs, _ = env.reset(seed=seed * 100_000 + episode)
        done = False
        while not done:
            action = expert.act(obs)
            next_obs, _, terminated, truncated, _ = env.step(action)
            done = terminated or truncated
            for key, value in zip(rows, (obs, action, next_obs, done), strict=True):
                rows[key].append(value)
            obs = next_obs
    n = len(rows["obs"])
    return SimpleNamespace(
        obs=np.asarray(rows["obs"], np.float32),
        actions=np.asarray(rows["actions"], np.float32),
        next_obs=np.asarray(rows["next_obs"], np.float32),
        dones=np.asarray(rows["dones"], bool),
        labels=np.full(n, label, np.int8),
        weights=np.ones(n, np.float32),
    )


def success_rate(policy: Any, n_episodes: int = 50, seed: int = 10_000) -> float:
    """Fraction of episodes a policy (obs → action, or "random") solves."""
    env = ReachEnv()
    rng = np.random.default_rng(seed)
    wins = 0
    for episode in range(n_episodes):
        obs, _ = env.reset(seed=seed + episode)
        done, info = False, {}
        while not done:
            action = rng.uniform(-1, 1, 3) if policy == "random" else policy(obs)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        wins += bool(info["is_success"])
    return wins / n_episodes


if ENV_ID not in gym.registry:
    gym.register(ENV_ID, entry_point=ReachEnv)
