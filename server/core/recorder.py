"""The session's recorder: env steps in, one `demos_store.Episode` out.

Row t of ``observations`` is the observation action t was taken in; the last row is the one
after the final step (the pairing rule of the store and the trainer). ``mj_state[t]`` is the
replay state (TCP position + quaternion) before action t. Each step also keeps who gave the
action (``source``: keyboard, mouse, webxr, api, policy...) and its provenance ``label`` (demo
-1, robot 0, intervention 1, pre-intervention -10), so a policy run with a human takeover
records as one episode with per-step labels.
"""

from __future__ import annotations

import time
import uuid
from collections import Counter
from collections.abc import Callable
from typing import Any

import numpy as np

from demos_store import LABELS, Episode


class Recorder:
    """One recording; `id` is its episode's id, the same however often storing it is tried."""

    def __init__(self, first_observation: np.ndarray, replay_state: np.ndarray) -> None:
        self.id = uuid.uuid4().hex
        self.started_at = time.time()
        self._obs = [np.asarray(first_observation, dtype=np.float32).copy()]
        self._state = np.asarray(replay_state, dtype=np.float64).copy()
        self._actions: list[np.ndarray] = []
        self._rewards: list[float] = []
        self._states: list[np.ndarray] = []
        self._walls: list[float] = []
        self._latency: list[float] = []
        self._labels: list[int] = []
        self._sources: list[str] = []
        self._takeovers: list[dict[str, int]] = []
        self._terminated = self._truncated = False
        self.success = False
        self.collision: str | None = None

    @property
    def steps(self) -> int:
        return len(self._actions)

    @property
    def returns(self) -> float:
        return float(sum(self._rewards))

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
        label: int,
        source: str,
    ) -> None:
        """One env step: the action taken in the previous observation and what followed."""
        self._states.append(self._state)
        self._state = np.asarray(replay_state, dtype=np.float64).copy()
        self._actions.append(np.asarray(action, dtype=np.float32).copy())
        self._obs.append(np.asarray(observation, dtype=np.float32).copy())
        self._rewards.append(float(reward))
        self._walls.append(time.time())
        self._latency.append(max(0.0, float(latency)))
        self._labels.append(int(label))
        self._sources.append(source)
        self._terminated, self._truncated = bool(terminated), bool(truncated)
        self.success = bool(info.get("is_success", False))
        self.collision = info.get("collision")

    def relabel_tail(self, n: int, old: int, new: int) -> int:
        """A takeover: the last ≤ `n` steps labelled `old` (contiguous, newest first) become
        `new`; returns how many. Stops at the first step with another label."""
        count = 0
        for i in range(len(self._labels) - 1, max(-1, len(self._labels) - 1 - n), -1):
            if self._labels[i] != old:
                break
            self._labels[i] = new
            count += 1
        self._takeovers.append({"step": len(self._labels), "relabelled": count})
        return count

    def takeover_extra(self) -> dict[str, Any]:
        """What a recording with takeovers adds to its episode's `extra`."""
        return {"takeovers": list(self._takeovers)} if self._takeovers else {}

    def sources(self) -> Counter:
        return Counter(self._sources)

    def episode(
        self,
        *,
        mode: str,
        operator: str,
        input_device: str,
        scene_id: str | None,
        fault_id: str | None,
        control_dt: float,
        policy_version: str | None = None,
        extra: dict[str, Any] | None = None,
    ) -> Episode:
        """The recording as a pending episode (needs at least one step)."""
        n = self.steps
        terms = np.zeros(n, dtype=bool)
        truncs = np.zeros(n, dtype=bool)
        terms[-1], truncs[-1] = self._terminated, self._truncated
        info = {
            "collision": self.collision,
            "control_dt": float(control_dt),
            "input_sources": dict(self.sources()),
            "step_sources": list(self._sources),
        }
        return Episode(
            id=self.id,
            observations=np.asarray(self._obs, dtype=np.float32),
            actions=np.asarray(self._actions, dtype=np.float32),
            rewards=np.asarray(self._rewards, dtype=np.float32),
            terminations=terms,
            truncations=truncs,
            labels=np.asarray(self._labels, dtype=np.int8),
            wall_time=np.asarray(self._walls, dtype=np.float64),
            input_latency=np.asarray(self._latency, dtype=np.float32),
            mj_state=np.asarray(self._states, dtype=np.float64),
            mode=mode,
            operator=operator,
            input_device=input_device,
            scene_id=scene_id,
            fault_id=fault_id,
            policy_version=policy_version,
            success=self.success,
            status="pending",
            extra={**info, **(extra or {})},
        )


def record_policy_episode(
    env, act: Callable[[np.ndarray], np.ndarray], *, seed: int, options=None, stop=None
) -> tuple[Any, Recorder] | None:
    """Reset `env` with `seed`, let `act` drive until the episode ends, record robot steps.

    Returns the start-of-episode snapshot (what a fault keeps) and the recorder, or None when
    `stop()` turned true first (an unfinished episode is neither a fault nor a statistic).
    """
    base = env.unwrapped
    obs, _ = env.reset(seed=int(seed), options=options)
    start = base.snapshot()
    recorder = Recorder(obs, base.replay_state())
    while True:
        t0 = time.perf_counter()
        action = act(obs)
        latency = time.perf_counter() - t0
        obs, reward, terminated, truncated, info = env.step(action)
        recorder.add(
            action, obs, reward, terminated, truncated, info, base.replay_state(),
            latency=latency, label=LABELS["robot"], source="policy",
        )  # fmt: skip
        if terminated or truncated:
            return start, recorder
        if stop is not None and stop():
            return None
