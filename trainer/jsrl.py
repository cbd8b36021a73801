"""JSRL roll-ins (Uchendu et al. 2023): a guide policy plays the first h steps of an episode.

The guide (a frozen BC policy, `trainer.guide`) drives the first `h` steps of every training
episode; the learner takes over from the state the guide reached. On the PPO path the roll-in
is part of the environment (`JSRLRollIn` plays it inside `reset`), so every step in PPO's
buffer is the learner's own, sampled from π with its log-probability: no off-policy steps in an
on-policy update. An episode that ends during the roll-in (the guide grasped or collided) is
not the learner's: the wrapper starts another one.

Curriculum (`JSRLCurriculum`): `h` starts at `horizon` and steps down through `stages` equal
steps to 0 whenever the learner's success over the last `window` episodes of the current
stage reaches `success_threshold`. Validation and test scenes never see the guide (they are
played by `trainer.validation` / `trainer.scoring` in envs of their own).

Who acted is recorded: every learner step's `info` carries `jsrl_guide_steps` (how many steps
the guide played in this episode) and `actor: "policy"`; `JSRLRollIn.episodes` lists, per
episode, the guide's and the learner's step counts.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

Actor = Callable[[np.ndarray], np.ndarray]
MAX_EPISODE_LOG = 1000


@dataclass(frozen=True)
class JSRLSettings:
    """:param horizon: guide steps at the start of the curriculum
    :param stages: how many equal steps h takes down to 0
    :param success_threshold: learner success (over `window` episodes) that moves h down
    :param window: episodes of the current stage the threshold is judged on
    :param pretrain_steps: Adam steps of the guide's BC fit
    """

    horizon: int = 40
    stages: int = 4
    success_threshold: float = 0.5
    window: int = 50
    pretrain_steps: int = 2000

    def horizon_at(self, stage: int) -> int:
        """h of curriculum stage `stage` (0 = `horizon`, `stages` = 0 guide steps)."""
        stage = min(max(stage, 0), self.stages)
        return round(self.horizon * (1.0 - stage / self.stages)) if self.stages else 0


class JSRLRollIn(gym.Wrapper):
    """Plays `guide_steps` guide actions inside `reset`; see the module docstring."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.guide: Actor | None = None
        self.guide_steps = 0
        self.episodes: deque[dict[str, int]] = deque(maxlen=MAX_EPISODE_LOG)
        self._played = 0
        self._learner_steps = 0

    def set_guide(self, guide: Actor | None, guide_steps: int) -> None:
        self.guide, self.guide_steps = guide, int(guide_steps)

    def set_guide_steps(self, guide_steps: int) -> None:
        """The roll-in length from the next episode on (the curriculum calls this)."""
        self.guide_steps = int(guide_steps)

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        for _ in range(100):  # a roll-in that keeps ending the episode: the guide is broken
            obs, info = self.env.reset(**kwargs)
            kwargs.pop("seed", None)  # seed once; later tries continue the env's stream
            played, ended = 0, False
            while self.guide is not None and played < self.guide_steps:
                obs, _, terminated, truncated, info = self.env.step(self.guide(obs))
                played += 1
                if terminated or truncated:
                    ended = True
                    break
            if not ended:
                self._played, self._learner_steps = played, 0
                return obs, info | {"jsrl_guide_steps": played}
        raise RuntimeError(f"the JSRL guide ended 100 episodes in a row within {played} steps")

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._learner_steps += 1
        info = info | {"jsrl_guide_steps": self._played, "actor": "policy"}
        if terminated or truncated:
            self.episodes.append(
                {"guide_steps": self._played, "learner_steps": self._learner_steps}
            )
        return obs, reward, terminated, truncated, info


class JSRLCurriculum(BaseCallback):
    """Moves every env's roll-in down a stage when the learner succeeds often enough.

    `history` lists `{timesteps, stage, horizon}` at the start and at each change (kept in
    the run's `metrics.json` as `jsrl`)."""

    def __init__(self, settings: JSRLSettings, stage: int = 0) -> None:
        super().__init__()
        self.settings, self.stage = settings, stage
        self.results: deque[bool] = deque(maxlen=settings.window)
        self.history: list[dict[str, int]] = []

    @property
    def horizon(self) -> int:
        return self.settings.horizon_at(self.stage)

    def _on_training_start(self) -> None:
        self.training_env.env_method("set_guide_steps", self.horizon)
        self.history.append(
            {"timesteps": int(self.num_timesteps), "stage": self.stage, "horizon": self.horizon}
        )

    def _on_step(self) -> bool:
        for done, info in zip(self.locals["dones"], self.locals["infos"], strict=True):
            if done and info.get("jsrl_guide_steps") == self.horizon:
                self.results.append(bool(info.get("is_success", False)))
        return True

    def _on_rollout_end(self) -> None:
        s = self.settings
        full = len(self.results) >= s.window
        if self.stage < s.stages and full and np.mean(self.results) >= s.success_threshold:
            self.stage += 1
            self.results.clear()
            self.training_env.env_method("set_guide_steps", self.horizon)
            self.history.append(
                {"timesteps": int(self.num_timesteps), "stage": self.stage, "horizon": self.horizon}
            )
        self.logger.record("jsrl/horizon", self.horizon)
        self.logger.record("jsrl/stage", self.stage)
