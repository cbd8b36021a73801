"""HybridPPO: stable-baselines3's PPO plus a GAIL reward and a behavioral-cloning step."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from functools import partial
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.policies import ActorCriticPolicy

from trainer.anchor import AnchorSettings, DemoAnchor, LogStdFloor
from trainer.bc import BCSettings
from trainer.demos import sample_weights
from trainer.gail import GAILSettings
from trainer.guide import pretrain_bc_policy
from trainer.hybrid import HybridMixin, count_minibatches
from trainer.jsrl import JSRLSettings
from trainer.qfilter import SHAPING_POTENTIALS, QFilter, demo_returns, shaping_offset

PRETRAIN_LR = 1e-3  # behavioral_cloning.pretrain_steps: the BC ceiling bench's Adam rate


class HybridRolloutBuffer(RolloutBuffer):
    """A RolloutBuffer that lets its algorithm add reward terms before returns are computed,
    and knows which of its steps *terminated* an episode (`terminals`; a time-out does not)."""

    reward_hook: Callable[[RolloutBuffer], None] | None = None

    def reset(self) -> None:
        super().reset()
        self.terminals = np.zeros((self.buffer_size, self.n_envs), dtype=bool)

    def mark_terminals(self, dones: np.ndarray, infos: list[dict[str, Any]]) -> None:
        """Flag the step about to be added (at `pos`): done and not a time-out."""
        if self.pos < self.buffer_size:
            self.terminals[self.pos] = [
                bool(d) and not info.get("TimeLimit.truncated", False)
                for d, info in zip(dones, infos, strict=True)
            ]

    def compute_returns_and_advantage(self, last_values: th.Tensor, dones: np.ndarray) -> None:
        if self.reward_hook is not None:
            self.reward_hook(self)
        super().compute_returns_and_advantage(last_values, dones)


def actor_parameters(policy: ActorCriticPolicy) -> list[th.nn.Parameter]:
    """What BC may move: every policy parameter but the value function's and log σ.

    log σ is PPO's exploration noise; BC fits the mean action, and an Adam that held log σ
    would shrink it by about its learning rate per step whatever the fit (issue 14, item 3).
    """
    value_modules = [policy.value_net, policy.mlp_extractor.value_net]
    if not policy.share_features_extractor:
        value_modules.append(policy.vf_features_extractor)
    excluded = {id(p) for m in value_modules for p in m.parameters()}
    log_std = getattr(policy, "log_std", None)
    if isinstance(log_std, th.nn.Parameter):
        excluded.add(id(log_std))
    return [p for p in policy.parameters() if id(p) not in excluded]


class HybridPPO(HybridMixin, PPO):
    """PPO plus two imitation terms on demonstrations, each switchable and weighted.

    - **GAIL** (`gail`): after each rollout, `strength × −log(1 − D(s, a))` is added to the
      buffer's rewards *before* returns and advantages are computed (a single value head on the
      summed reward, equivalent to ML-Agents' one head per signal when the discounts are equal).
      With absorbing states (DAC) a step that terminated its episode also earns
      `gail.terminal_bonus()`, and the discriminator sees an absorbing sample for it; a
      time-out is bootstrapped by SB3 as before and is not terminal.
      After PPO's epochs the discriminator takes one step per PPO minibatch of
      `gail.num_epoch` passes (default PPO's `n_epochs`, as ML-Agents:
      `num_epoch × ceil(n_steps × n_envs / batch_size)` steps) on the rollout just used.
    - **Behavioral cloning** (`behavioral_cloning`): after PPO's epochs, a separate Adam on the
      actor runs `num_epoch` passes over the demos with learning rate `strength × lr` annealed
      to 0 at `steps` (see `trainer.bc`). The Gaussian's mean is compared with the demo
      action (SB3 only clips actions to the Box, so both live in the env's action space); log σ
      is not in BC's optimizer, so BC leaves the exploration noise to PPO.

    Logged each rollout: `reward/extrinsic` (mean per-step env reward before GAIL, with SB3's
    timeout bootstrap), `gail/reward`, `gail/loss`, `gail/bce`, `gail/grad_penalty`,
    `gail/expert_acc`, `gail/policy_acc`, `gail/expert_estimate`, `gail/policy_estimate`
    (+ `gail/kl`, `gail/beta` with VAIL), `bc/loss`, `bc/lr`, `bc/n_updates`.

    Every other argument is PPO's. Without `behavioral_cloning` and `gail` this is exactly PPO
    (same updates, same random stream).

    :param demos: demonstration arrays (fields of `demos_store.datasets.TrainingArrays`); required
        when an IL term is on, except when loading for inference
    :param behavioral_cloning: BC settings (absolute env steps), None or strength 0 = off
    :param gail: GAIL settings, None or strength 0 = off
    :param label_weights: IL weight per provenance label (e.g. `demos.SIRIUS_LABEL_WEIGHTS`);
        None (default) weighs every demo step equally
    :param demo_anchor: a decaying DAPG / Kickstarting term in PPO's step (`trainer.anchor`)
    :param jsrl: JSRL roll-ins; the model builds the guide (`guide`), `trainer.train` wraps
        the envs (`trainer.jsrl`)
    :param log_std_min: a floor under log σ, held after every PPO step; None = no floor
    """

    def __init__(
        self,
        policy: str | type[ActorCriticPolicy],
        env: Any,
        *,
        demos: Any = None,
        behavioral_cloning: BCSettings | None = None,
        gail: GAILSettings | None = None,
        label_weights: Mapping[int, float] | None = None,
        demo_anchor: AnchorSettings | None = None,
        jsrl: JSRLSettings | None = None,
        log_std_min: float | None = None,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        self._init_imitation(demos, behavioral_cloning, gail, label_weights)
        self.demo_anchor_settings = demo_anchor if demo_anchor and demo_anchor.weight > 0 else None
        self.jsrl_settings = jsrl
        self.log_std_min = log_std_min
        kwargs.setdefault("rollout_buffer_class", HybridRolloutBuffer)
        super().__init__(policy, env, _init_setup_model=False, **kwargs)
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        super()._setup_model()
        self._gail_batch: tuple[th.Tensor, th.Tensor, th.Tensor] | None = None
        self._setup_imitation(actor_parameters(self.policy), self._bc_sample, self._bc_log_prob)
        if self.gail_settings is not None and not isinstance(
            self.rollout_buffer, HybridRolloutBuffer
        ):
            raise ValueError(
                "GAIL needs a HybridRolloutBuffer (rollout_buffer_class) to add its reward"
            )
        if isinstance(self.rollout_buffer, HybridRolloutBuffer):
            self.rollout_buffer.reward_hook = (
                self._add_gail_reward if self.gail is not None else None
            )
        self._setup_guidance()

    @property
    def uses_demos(self) -> bool:
        return (
            super().uses_demos or self.demo_anchor_settings is not None or bool(self.jsrl_settings)
        )

    def _setup_guidance(self) -> None:
        """Q-filter on BC, the demo anchor, the JSRL guide and the σ floor (issue 14 (a)-(c))."""
        self.anchor: DemoAnchor | None = None
        self.guide = self.teacher = None
        if self.log_std_min is not None and isinstance(
            getattr(self.policy, "log_std", None), th.nn.Parameter
        ):
            floor = LogStdFloor(self.policy.log_std, self.log_std_min)
            self.policy.optimizer.register_step_post_hook(floor.post_step)
        if self.demos is None:
            return
        obs, actions, weights = self._demo_tensors()
        seed = int(self.seed or 0)
        bc_settings = self.bc_settings  # set whenever self.bc is
        if self.bc is not None and bc_settings is not None and bc_settings.q_filter is not None:
            offset = None
            env_id = self._env_id()
            if env_id in SHAPING_POTENTIALS and self.env is not None:  # an id comes from an env
                cfg = self.env.get_attr("config", [0])[0]
                offset = shaping_offset(
                    env_id,
                    float(cfg.dense_scale),
                    float(cfg.dense_angle_weight),
                    self._dense_reward_on,
                )
            returns = th.as_tensor(demo_returns(self.demos, float(self.gamma)), device=self.device)
            self.bc.q_filter = QFilter(
                bc_settings.q_filter, returns, self.policy.predict_values, offset
            )
        settings = self.demo_anchor_settings
        pretrain: dict[str, Any] = {
            "lr": self.lr_schedule(1.0),
            "batch_size": 256,
            "seed": seed + 3,
        }
        if bc_settings is not None and bc_settings.pretrain_steps > 0:
            # warm start: the learner's actor begins as the clone (its own copy is fitted,
            # then loaded back, so log σ, the critic and the optimizer's parameters stay);
            # bench/bc_ceiling.py's fit: Adam 1e-3, BC's minibatch size
            clone = pretrain_bc_policy(
                self.policy, obs, actions, weights, steps=bc_settings.pretrain_steps,
                lr=PRETRAIN_LR, batch_size=bc_settings.batch_size, seed=seed + 5,
            )  # fmt: skip
            self.policy.load_state_dict(clone.state_dict())
        if settings is not None and settings.kind == "kl":
            self.teacher = pretrain_bc_policy(
                self.policy, obs, actions, weights, steps=settings.pretrain_steps, **pretrain
            )
        if self.jsrl_settings is not None:
            self.guide = pretrain_bc_policy(
                self.policy, obs, actions, weights,
                steps=self.jsrl_settings.pretrain_steps, **pretrain,
            )  # fmt: skip
        if settings is not None:
            generator = th.Generator().manual_seed(seed + 4)
            self.anchor = DemoAnchor(
                settings, self.policy, actor_parameters(self.policy),
                partial(self._anchor_batch, obs, actions, weights, generator),
                lambda: self.num_timesteps, float(self.max_grad_norm),
            )  # fmt: skip
            self.policy.optimizer.register_step_pre_hook(self.anchor.pre_step)

    def _dense_reward_on(self) -> bool:
        """Whether the training env pays its dense shaping now (read per call: it switches off)."""
        assert self.env is not None
        return bool(self.env.get_attr("dense_reward", [0])[0])

    def _demo_returns_with_gail(self) -> th.Tensor:
        """The demos' return-to-go with the current discriminator's reward added (the critic's
        reward is extrinsic + GAIL, so the Q-filter compares like with like)."""
        assert self.gail is not None
        obs, actions, _ = self._demo_tensors()
        with th.no_grad():
            extra = self.gail.reward(obs, actions).cpu().numpy().reshape(-1)
        extra = extra + np.asarray(self.demos.dones, dtype=bool) * self.gail.terminal_bonus()
        returns = demo_returns(self.demos, float(self.gamma), extra)
        return th.as_tensor(returns, device=self.device)

    def _demo_tensors(self) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        obs = th.as_tensor(np.asarray(self.demos.obs, dtype=np.float32), device=self.device)
        actions = th.as_tensor(np.asarray(self.demos.actions, dtype=np.float32), device=self.device)
        weights = th.as_tensor(sample_weights(self.demos, self.label_weights), device=self.device)
        return obs, actions, weights

    def _anchor_batch(
        self, obs: th.Tensor, actions: th.Tensor, weights: th.Tensor, generator: th.Generator
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor] | None:
        """dapg: a demo minibatch; kl: rollout states with the teacher's mean actions."""
        assert self.anchor is not None
        size = self.anchor.settings.batch_size
        if self.teacher is None:
            idx = th.randint(len(obs), (size,), generator=generator).to(self.device)
            return obs[idx], actions[idx], weights[idx]
        if not self.rollout_buffer.full:
            return None
        states = th.as_tensor(self.rollout_buffer.observations, device=self.device)
        states = states.reshape(-1, *(self.observation_space.shape or ()))
        idx = th.randint(len(states), (size,), generator=generator).to(self.device)
        with th.no_grad():
            target = self.teacher.get_distribution(states[idx]).get_actions(deterministic=True)
        return states[idx], target, th.ones(size, device=self.device)

    def _bc_sample(self, obs: th.Tensor) -> th.Tensor:
        """The mean action (BC's "mse" fits the mean, not a noisy sample)."""
        return self.policy.get_distribution(obs).get_actions(deterministic=True)

    def _bc_log_prob(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        return self.policy.get_distribution(obs).log_prob(actions)

    def _update_info_buffer(self, infos: list[dict[str, Any]], dones: Any = None) -> None:
        """SB3's episode bookkeeping; also marks the buffer's terminal steps (before `add`)."""
        super()._update_info_buffer(infos, dones)
        if dones is not None and isinstance(self.rollout_buffer, HybridRolloutBuffer):
            self.rollout_buffer.mark_terminals(dones, infos)

    def _add_gail_reward(self, buffer: RolloutBuffer) -> None:
        """Add the GAIL reward to a full rollout; keep its (obs, action) pairs for the update."""
        assert self.gail is not None
        obs = th.as_tensor(buffer.observations, device=self.device)
        obs = obs.reshape(-1, *(self.observation_space.shape or ()))
        space = self.action_space
        assert isinstance(space, spaces.Box)  # check_demos refuses any other action space
        actions = th.as_tensor(buffer.actions, device=self.device).reshape(-1, space.shape[0])
        actions = self._env_actions(actions, squashed=self.policy.squash_output)
        gail_reward = self.gail.reward(obs, actions).cpu().numpy().reshape(buffer.rewards.shape)
        terminals = getattr(buffer, "terminals", np.zeros(buffer.rewards.shape, dtype=bool))
        gail_reward = gail_reward + terminals * self.gail.terminal_bonus()
        self.logger.record("reward/extrinsic", float(buffer.rewards.mean()))
        self.logger.record("gail/reward", float(gail_reward.mean()))
        buffer.rewards += gail_reward.astype(buffer.rewards.dtype)
        self._gail_batch = (obs, actions, th.as_tensor(terminals.reshape(-1), device=self.device))

    def train(self) -> None:
        """PPO's update, then the discriminator steps, then the BC epochs."""
        self._check_imitation_attached()
        super().train()
        if self.gail is not None and self._gail_batch is not None:
            n_samples = self.n_steps * self.n_envs
            epochs = self.gail.settings.num_epoch or self.n_epochs
            n_steps = epochs * count_minibatches(n_samples, self.batch_size)
            obs, actions, terminals = self._gail_batch
            self._record(
                self.gail.update(
                    obs, actions, n_steps=n_steps, batch_size=self.batch_size, terminals=terminals
                )
            )
            self._gail_batch = None
        if self.bc is not None:
            if self.bc.q_filter is not None and self.gail is not None:
                self.bc.q_filter.returns = self._demo_returns_with_gail()
            self._record(self.bc.update(self.num_timesteps))
        if self.anchor is not None:
            self.logger.record("anchor/weight", self.anchor.weight)
            self.logger.record("anchor/loss", self.anchor.last_loss)
        if self.log_std_min is not None and hasattr(self.policy, "log_std"):
            self.logger.record("train/log_std_min", float(self.policy.log_std.detach().min()))

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "anchor", "guide", "teacher"]
