"""Run one episode with any actor and keep the arrays a demonstration store needs."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass
class Rollout:
    """One episode. ``observations`` has one row more than ``actions``: the last observation.

    ``mj_state[t]`` is the replay state (TCP position + quaternion) in which ``actions[t]`` was
    taken, so that every (observation, action) pair is the action taken *in* that observation.
    """

    observations: np.ndarray  # (T+1, obs_dim) float32
    actions: np.ndarray  # (T, 6) float32, env action space
    rewards: np.ndarray  # (T,) float32
    terminations: np.ndarray  # (T,) bool
    truncations: np.ndarray  # (T,) bool
    mj_state: np.ndarray  # (T, 7) float64
    wall_time: np.ndarray  # (T,) float64, unix seconds
    input_latency: np.ndarray  # (T,) float32, seconds the actor took
    success: bool
    collision: str | None
    control_dt: float

    @property
    def length(self) -> int:
        return len(self.actions)

    @property
    def episode_return(self) -> float:
        return float(self.rewards.sum(dtype=np.float64))

    @property
    def grasp_duration(self) -> float:
        """Robot time of the episode: steps × control period."""
        return self.length * self.control_dt


def record(
    env,
    act: Callable[[np.ndarray], Any],
    *,
    seed: int | None = None,
    options: dict[str, Any] | None = None,
    on_reset: Callable[[], Any] | None = None,
) -> Rollout:
    """Reset ``env`` and step it with ``act(observation)`` until the episode ends."""
    base = env.unwrapped
    obs, _ = env.reset(seed=seed, options=options)
    if on_reset is not None:
        on_reset()
    observations, actions, rewards, terms, truncs, states, walls, lats = ([] for _ in range(8))
    observations.append(obs)
    info: dict[str, Any] = {}
    while True:
        states.append(base.replay_state())
        t0 = time.perf_counter()
        action = np.asarray(act(obs), dtype=np.float32)
        lats.append(time.perf_counter() - t0)
        walls.append(time.time())
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs)
        actions.append(action)
        rewards.append(reward)
        terms.append(terminated)
        truncs.append(truncated)
        if terminated or truncated:
            break
    return Rollout(
        observations=np.asarray(observations, dtype=np.float32),
        actions=np.asarray(actions, dtype=np.float32),
        rewards=np.asarray(rewards, dtype=np.float32),
        terminations=np.asarray(terms, dtype=bool),
        truncations=np.asarray(truncs, dtype=bool),
        mj_state=np.asarray(states, dtype=np.float64),
        wall_time=np.asarray(walls, dtype=np.float64),
        input_latency=np.asarray(lats, dtype=np.float32),
        success=bool(info.get("is_success", False)),
        collision=info.get("collision"),
        control_dt=float(base.control_dt),
    )
