"""Run one episode with any actor and keep the arrays a demonstration store needs.

One place turns env steps into a :class:`Rollout`: :class:`RolloutBuilder` (a step at a time:
the studio's interactive session records through it) and :func:`record` (a whole episode of
one actor: scripted demos, evaluations, the studio's inference runner) which runs on it. The
pairing rule holds for every caller: row t of ``observations`` and ``mj_state[t]`` are the
observation and replay state action t was taken in; the last observation row is the one after
the final step. ``demos_store.rollouts.episode_from_rollout`` turns a Rollout into a store
episode (twin imports nothing of ours, so it duck-types the other way).
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass
class Rollout:
    """One episode. ``observations`` has one row more than ``actions``: the last observation.

    ``mj_state[t]`` is the replay state (TCP position + quaternion) in which ``actions[t]`` was
    taken, so that every (observation, action) pair is the action taken *in* that observation.
    ``labels`` and ``sources`` (who acted, per step) are kept when the recorder was given them.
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
    labels: np.ndarray | None = None  # (T,) int8 provenance labels, when recorded
    sources: list[str] | None = None  # (T,) input source of each step, when recorded
    stopped: bool = False  # record()'s stop() ended it before the episode did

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


class RolloutBuilder:
    """Env steps in, one :class:`Rollout` out; the step → record logic of every recorder."""

    def __init__(self, first_observation: np.ndarray, replay_state: np.ndarray) -> None:
        self._obs = [np.asarray(first_observation, dtype=np.float32).copy()]
        self._state = np.asarray(replay_state, dtype=np.float64).copy()
        self._actions: list[np.ndarray] = []
        self._rewards: list[float] = []
        self._terms: list[bool] = []
        self._truncs: list[bool] = []
        self._states: list[np.ndarray] = []
        self._walls: list[float] = []
        self._latency: list[float] = []
        self.labels: list[int] = []  # per step, when given (a takeover relabels in place)
        self._sources: list[str] = []
        self._outcomes: list[tuple[bool, str | None]] = []  # (success, collision) per step
        self.success = False
        self.collision: str | None = None

    @property
    def steps(self) -> int:
        return len(self._actions)

    @property
    def returns(self) -> float:
        return float(sum(self._rewards))

    def sources(self) -> Counter:
        return Counter(self._sources)

    def add(
        self,
        action: np.ndarray,
        observation: np.ndarray,
        reward: float,
        terminated: bool,
        truncated: bool,
        info: dict[str, Any],
        replay_state: np.ndarray,
        *,
        latency: float,
        label: int | None = None,
        source: str | None = None,
        wall_time: float | None = None,
    ) -> None:
        """One env step: the action taken in the previous observation and what followed."""
        self._states.append(self._state)
        self._state = np.asarray(replay_state, dtype=np.float64).copy()
        self._actions.append(np.asarray(action, dtype=np.float32).copy())
        self._obs.append(np.asarray(observation, dtype=np.float32).copy())
        self._rewards.append(float(reward))
        self._terms.append(bool(terminated))
        self._truncs.append(bool(truncated))
        self._walls.append(time.time() if wall_time is None else wall_time)
        self._latency.append(max(0.0, float(latency)))
        if label is not None:
            self.labels.append(int(label))
        if source is not None:
            self._sources.append(source)
        self.success = bool(info.get("is_success", False))
        self.collision = info.get("collision")
        self._outcomes.append((self.success, self.collision))

    def truncate(self, steps: int) -> None:
        """Keep the first `steps` steps, as if the later ones had never been added (an undo).

        The replay state the next step is taken in becomes the one the first dropped step was
        taken in; success and collision are the kept last step's.
        """
        if not 0 <= steps <= self.steps:
            raise ValueError(f"can keep 0..{self.steps} steps, not {steps}")
        if steps == self.steps:
            return
        self._state = self._states[steps]
        del self._obs[steps + 1 :]
        for kept in (
            self._states, self._actions, self._rewards, self._terms, self._truncs,
            self._walls, self._latency, self.labels, self._sources, self._outcomes,
        ):  # fmt: skip
            del kept[steps:]
        self.success, self.collision = self._outcomes[-1] if self._outcomes else (False, None)

    def rollout(self, control_dt: float, *, stopped: bool = False) -> Rollout:
        """The steps so far as a Rollout (labels and sources when every step had one)."""
        n = self.steps
        return Rollout(
            observations=np.asarray(self._obs, dtype=np.float32),
            actions=np.asarray(self._actions, dtype=np.float32),
            rewards=np.asarray(self._rewards, dtype=np.float32),
            terminations=np.asarray(self._terms, dtype=bool),
            truncations=np.asarray(self._truncs, dtype=bool),
            mj_state=np.asarray(self._states, dtype=np.float64),
            wall_time=np.asarray(self._walls, dtype=np.float64),
            input_latency=np.asarray(self._latency, dtype=np.float32),
            success=self.success,
            collision=self.collision,
            control_dt=float(control_dt),
            labels=np.asarray(self.labels, dtype=np.int8) if len(self.labels) == n else None,
            sources=list(self._sources) if len(self._sources) == n else None,
            stopped=stopped,
        )


def record(
    env,
    act: Callable[[np.ndarray], Any],
    *,
    seed: int | None = None,
    options: dict[str, Any] | None = None,
    on_reset: Callable[[], Any] | None = None,
    stop: Callable[[], bool] | None = None,
    label: int | None = None,
    source: str | None = None,
) -> Rollout:
    """Reset ``env`` and step it with ``act(observation)`` until the episode ends.

    ``on_reset()`` runs right after the reset (a snapshot of the start goes there); ``stop()``,
    asked after every step, ends the recording early (``Rollout.stopped``); ``label`` and
    ``source`` are recorded for every step when given.
    """
    base = env.unwrapped
    obs, _ = env.reset(seed=seed, options=options)
    if on_reset is not None:
        on_reset()
    builder = RolloutBuilder(obs, base.replay_state())
    while True:
        t0 = time.perf_counter()
        action = np.asarray(act(obs), dtype=np.float32)
        latency = time.perf_counter() - t0
        wall = time.time()
        obs, reward, terminated, truncated, info = env.step(action)
        builder.add(
            action, obs, reward, terminated, truncated, info, base.replay_state(),
            latency=latency, label=label, source=source, wall_time=wall,
        )  # fmt: skip
        if terminated or truncated:
            return builder.rollout(base.control_dt)
        if stop is not None and stop():
            return builder.rollout(base.control_dt, stopped=True)
