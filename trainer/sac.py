"""HybridSAC: stable-baselines3's SAC plus a GAIL reward and a behavioral-cloning step."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize
from stable_baselines3.sac.policies import SACPolicy

from trainer.bc import BCSettings
from trainer.gail import GAILSettings
from trainer.hybrid import HybridMixin

RewardFn = Callable[[th.Tensor, th.Tensor, th.Tensor], th.Tensor]


class HybridReplayBuffer(ReplayBuffer):
    """A ReplayBuffer that adds a reward term to every sampled batch (GAIL at sampling time).

    `reward_fn(obs, actions, dones)` gets SB3's sampled `dones`, which are terminations only
    (`handle_timeout_termination`: a time-out is not done, its next state is bootstrapped)."""

    reward_fn: RewardFn | None = None

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> ReplayBufferSamples:
        samples = super().sample(batch_size, env=env)
        if self.reward_fn is None:
            return samples
        extra = self.reward_fn(samples.observations, samples.actions, samples.dones).reshape(-1, 1)
        return samples._replace(rewards=samples.rewards + extra)

    def sample_unshaped(
        self, batch_size: int, env: VecNormalize | None = None
    ) -> ReplayBufferSamples:
        """A batch with the stored (extrinsic) rewards only."""
        return super().sample(batch_size, env=env)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["reward_fn"] = None  # a bound method of the algorithm: never pickle it along
        return state


class HybridSAC(HybridMixin, SAC):
    """SAC plus two imitation terms on demonstrations, each switchable and weighted.

    - **GAIL** (`gail`): `strength × −log(1 − D(s, a))` is added to the reward of every batch
      the critic samples, using the *current* discriminator (so old transitions never carry a
      stale reward); a terminal transition (done, not a time-out) also earns
      `gail.terminal_bonus()` (absorbing states, DAC). Each `train` call then takes one
      discriminator step per gradient step on fresh replay samples, their terminal ones
      adding absorbing samples.
    - **Behavioral cloning** (`behavioral_cloning`): after SAC's gradient steps, a separate Adam
      on the actor (its log σ head left out) takes one BC minibatch of `batch_size` demo steps
      per gradient step: `train` runs every `train_freq` env steps, so whole epochs there would
      be ~100 Adam steps per env step. The actor's tanh-squashed mean is compared with the demo
      action scaled to [-1, 1] (`policy.scale_action`), the space SAC's actor acts in.

    Every other argument is SAC's. Without both terms this is exactly SAC.

    :param demos: demonstration arrays (fields of `demos_store.datasets.TrainingArrays`)
    :param behavioral_cloning: BC settings (absolute env steps), None or strength 0 = off
    :param gail: GAIL settings, None or strength 0 = off
    :param label_weights: per provenance label IL weights; None weighs demo steps equally
    """

    def __init__(
        self,
        policy: str | type[SACPolicy],
        env: Any,
        *,
        demos: Any = None,
        behavioral_cloning: BCSettings | None = None,
        gail: GAILSettings | None = None,
        label_weights: Mapping[int, float] | None = None,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        self._init_imitation(demos, behavioral_cloning, gail, label_weights)
        if kwargs.get("replay_buffer_class") is None and kwargs.get("n_steps", 1) == 1:
            kwargs["replay_buffer_class"] = HybridReplayBuffer
        super().__init__(policy, env, _init_setup_model=False, **kwargs)
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        super()._setup_model()
        self._gail_rewards: list[float] = []
        bc_params = [p for n, p in self.actor.named_parameters() if not n.startswith("log_std")]
        self._setup_imitation(bc_params, self._bc_sample, self._bc_log_prob)
        if self.gail_settings is not None and not isinstance(
            self.replay_buffer, HybridReplayBuffer
        ):
            raise ValueError("GAIL needs a HybridReplayBuffer (replay_buffer_class, n_steps=1)")
        if isinstance(self.replay_buffer, HybridReplayBuffer):
            self.replay_buffer.reward_fn = self._gail_reward if self.gail is not None else None

    def _bc_sample(self, obs: th.Tensor) -> th.Tensor:
        """The squashed mean action (BC fits the mean; SAC's entropy term owns the noise)."""
        return self.actor(obs, deterministic=True)

    def _bc_log_prob(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        mean, log_std, kwargs = self.actor.get_action_dist_params(obs)
        return self.actor.action_dist.proba_distribution(mean, log_std, **kwargs).log_prob(actions)

    def _gail_reward(self, obs: th.Tensor, actions: th.Tensor, dones: th.Tensor) -> th.Tensor:
        assert self.gail is not None
        reward = self.gail.reward(obs, self._env_actions(actions, squashed=True))
        reward = reward + dones.reshape(-1).float() * self.gail.terminal_bonus()
        self._gail_rewards.append(reward.mean().item())
        return reward

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        """SAC's gradient steps (GAIL-shaped batches), then discriminator steps, then BC."""
        self._check_imitation_attached()
        super().train(gradient_steps, batch_size)
        if self.gail is not None:
            assert isinstance(self.replay_buffer, HybridReplayBuffer)
            data = self.replay_buffer.sample_unshaped(
                gradient_steps * batch_size, env=self._vec_normalize_env
            )
            actions = self._env_actions(data.actions, squashed=True)
            self._record(
                self.gail.update(
                    data.observations,
                    actions,
                    n_steps=gradient_steps,
                    batch_size=batch_size,
                    terminals=data.dones.reshape(-1) > 0.5,
                )
            )
            self.logger.record("reward/extrinsic", data.rewards.mean().item())
            self.logger.record("gail/reward", float(np.mean(self._gail_rewards)))
            self._gail_rewards = []
        if self.bc is not None:  # one BC minibatch per gradient step, never whole epochs
            self._record(self.bc.update(self.num_timesteps, n_steps=gradient_steps))
