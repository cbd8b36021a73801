"""The session's recorder: env steps in, one `demos_store.Episode` out.

The steps are kept by `twin.rollout.RolloutBuilder` (the step → record logic every recorder
shares: row t of ``observations`` and ``mj_state[t]`` are what action t was taken in, the last
row the observation after the final step) and become an episode through
`demos_store.rollouts.episode_from_rollout` (the one Rollout → Episode path). What the session
adds is its own: a stable episode id for retried stores, who gave each action (``source``:
keyboard, mouse, webxr, api, policy...) with its provenance ``label`` (demo -1, robot 0,
intervention 1, pre-intervention -10), and takeovers that relabel the robot steps before a
person took over, so a policy run with a human takeover records as one episode.
"""

from __future__ import annotations

import dataclasses
import time
import uuid
from typing import Any

import numpy as np

from demos_store import Episode
from demos_store.rollouts import episode_from_rollout
from twin.rollout import RolloutBuilder


class Recorder(RolloutBuilder):
    """One recording; `id` is its episode's id, the same however often storing it is tried.

    The steps (`add`, `steps`, `returns`, `success`, `collision`, `sources`) are
    `RolloutBuilder`'s; each step is given its `label` and `source`.
    """

    def __init__(self, first_observation: np.ndarray, replay_state: np.ndarray) -> None:
        super().__init__(first_observation, replay_state)
        self.id = uuid.uuid4().hex
        self.started_at = time.time()
        self._takeovers: list[dict[str, int]] = []

    def relabel_tail(self, n: int, old: int, new: int) -> int:
        """A takeover: the last ≤ `n` steps labelled `old` (contiguous, newest first) become
        `new`; returns how many. Stops at the first step with another label."""
        labels = self.labels
        count = 0
        for i in range(len(labels) - 1, max(-1, len(labels) - 1 - n), -1):
            if labels[i] != old:
                break
            labels[i] = new
            count += 1
        self._takeovers.append({"step": len(labels), "relabelled": count})
        return count

    def takeover_extra(self) -> dict[str, Any]:
        """What a recording with takeovers adds to its episode's `extra`."""
        return {"takeovers": list(self._takeovers)} if self._takeovers else {}

    def episode(self, *, control_dt: float, **meta: Any) -> Episode:
        """The recording as a pending episode (needs at least one step); `meta` is
        `episode_from_rollout`'s (mode, operator, input_device, scene_id, fault_id, ...).

        Its end flags are its last step's: a recording kept across an episode's end (a store
        that refused it, then a reset) is still one episode that ends where it stops.
        """
        rollout = self.rollout(control_dt)
        ends = np.zeros((2, rollout.length), dtype=bool)
        ends[:, -1] = rollout.terminations[-1], rollout.truncations[-1]
        rollout = dataclasses.replace(rollout, terminations=ends[0], truncations=ends[1])
        # human effort (demos_store.effort): record start → last step, undone steps included;
        # from the steps, not the clock, so a retried store gives the same episode
        recording_s = round(max(0.0, float(rollout.wall_time[-1]) - self.started_at), 3)
        meta["extra"] = {"recording_s": recording_s, **(meta.get("extra") or {})}
        return episode_from_rollout(rollout, episode_id=self.id, **meta)
