"""Training callbacks: dense-reward schedule, rotating checkpoints, per-rollout metrics."""

from __future__ import annotations

import json
import re
import time
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from demos_store.atomic import SHARED, write_atomic

CHECKPOINT_RE = re.compile(r"step_(\d+)\.zip$")


class DenseRewardSchedule(BaseCallback):
    """Dense shaping on until `switch_step` env steps, then `set_dense_reward(False)` on every env.

    Calls `VecEnv.env_method("set_dense_reward", ...)`, which reaches the env through its
    wrappers (and into subprocesses). Also right at the start, so a resumed run past the switch
    starts with shaping off. `switch_step=0` means shaping is off from the first step.
    """

    def __init__(self, switch_step: int) -> None:
        super().__init__()
        self.switch_step = int(switch_step)
        self.dense: bool | None = None

    def _set(self, enabled: bool) -> None:
        if not self.training_env.has_attr("set_dense_reward"):
            if enabled:
                raise ValueError(
                    "the env has no set_dense_reward(bool): cannot schedule dense shaping"
                )
            return
        self.training_env.env_method("set_dense_reward", enabled)
        self.dense = enabled
        self.logger.record("train/dense_reward", float(enabled))

    def _on_training_start(self) -> None:
        self._set(self.num_timesteps < self.switch_step)

    def _on_step(self) -> bool:
        if self.dense and self.num_timesteps >= self.switch_step:
            self._set(False)
        return True


def list_checkpoints(directory: str | Path) -> list[tuple[int, Path]]:
    """(env steps, path) of every checkpoint in `directory`, oldest first."""
    found = []
    for path in Path(directory).glob("step_*.zip"):
        match = CHECKPOINT_RE.search(path.name)
        if match:
            found.append((int(match.group(1)), path))
    return sorted(found)


class RotatingCheckpoint(BaseCallback):
    """Save `directory/step_<N>.zip` every `interval` env steps and keep the newest `keep`.

    Saves happen when a rollout starts, i.e. right after the update that consumed the previous
    one, so a checkpoint never holds steps whose experience was not yet learnt from (SB3's
    CheckpointCallback saves mid-rollout and loses that rollout on resume); and once more at
    the end of training. SAC's replay buffer goes along (`step_<N>.replay.pkl`) only with
    `save_replay_buffer`.
    """

    def __init__(
        self, directory: str | Path, interval: int, keep: int, save_replay_buffer: bool = False
    ) -> None:
        super().__init__()
        self.directory = Path(directory)
        self.interval = int(interval)
        self.keep = int(keep)
        self.save_replay_buffer = save_replay_buffer
        self._last = 0

    def _on_training_start(self) -> None:
        self.directory.mkdir(parents=True, exist_ok=True)
        self._last = self.num_timesteps - self.num_timesteps % self.interval

    def _on_rollout_start(self) -> None:
        if self.num_timesteps - self._last >= self.interval:
            self._last = self.num_timesteps - self.num_timesteps % self.interval
            self.save()

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        self.save()

    def save(self) -> Path:
        path = self.directory / f"step_{self.num_timesteps:010d}.zip"
        self.model.save(path)
        if self.save_replay_buffer and hasattr(self.model, "save_replay_buffer"):
            self.model.save_replay_buffer(path.with_suffix(".replay.pkl"))
        for _, old in list_checkpoints(self.directory)[: -self.keep]:
            old.unlink(missing_ok=True)
            old.with_suffix(".replay.pkl").unlink(missing_ok=True)
        return path


class TrainingMetrics(BaseCallback):
    """Training reward / length / success curves, one point per rollout, written as JSON.

    Rewards are the env's (extrinsic, including dense shaping while it is on), from the
    `Monitor` episode records. `min_interval` thins the points for off-policy algorithms, whose
    "rollouts" are a few steps long. The file is rewritten at every point, so a crash keeps
    the curve; on resume, pass the earlier points as `history`.
    """

    def __init__(
        self,
        path: str | Path,
        meta: dict[str, Any],
        min_interval: int = 0,
        history: list | None = None,
    ):
        super().__init__()
        self.path = Path(path)
        self.meta = meta
        self.min_interval = int(min_interval)
        self.curve: list[dict[str, Any]] = list(history or [])
        self._rewards: list[float] = []
        self._lengths: list[int] = []
        self._successes: list[bool] = []
        self._last = 0
        self._start = time.monotonic()

    def _on_training_start(self) -> None:
        self._last = self.num_timesteps
        self._start = time.monotonic()

    def _on_step(self) -> bool:
        for info in self.locals.get("infos", []):
            episode = info.get("episode")
            if episode is not None:
                self._rewards.append(float(episode["r"]))
                self._lengths.append(int(episode["l"]))
                self._successes.append(bool(info.get("is_success", False)))
        return True

    def _on_rollout_end(self) -> None:
        if self.num_timesteps - self._last >= self.min_interval and self._rewards:
            self._last = self.num_timesteps
            self.curve.append(self._point())
            self._rewards, self._lengths, self._successes = [], [], []
            self.write()

    def _point(self) -> dict[str, Any]:
        rewards = np.asarray(self._rewards)
        return {
            "timesteps": int(self.num_timesteps),
            "episodes": len(rewards),
            "reward_mean": float(rewards.mean()),
            "reward_std": float(rewards.std()),
            "length_mean": float(np.mean(self._lengths)),
            "success_rate": float(np.mean(self._successes)),
            "wall_time_s": round(time.monotonic() - self._start, 3),
        }

    def summary(self) -> dict[str, Any]:
        """Everything `metrics.json` holds."""
        return {**self.meta, "num_timesteps": int(self.num_timesteps), "curve": self.curve}

    def write(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(self.path, json.dumps(self.summary(), indent=1), mode=SHARED)
