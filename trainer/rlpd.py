"""RLPDSAC: SAC in the RLPD recipe (Ball et al. 2023, the learner inside HIL-SERL).

What RLPD changes in SB3's SAC, each an option (`RLPDSettings`):

- **symmetric sampling**: `demo_fraction` of every batch are demo transitions
  (`trainer.rlpd_buffer`), weighted by the per-sample demo weights (Sirius labels) as
  sampling probabilities;
- **LayerNorm critics** (`layer_norm`), a **critic ensemble** of `n_critics` held as one
  batched module (`trainer.ensemble_critic`), whose TD target is the min over a random
  `target_subset` of the target members (RLPD: 2 of 10), and an actor that maximises the
  `actor_q` of the members (`mean`, RLPD; `min`, SB3);
- **update-to-data > 1**: SB3's `gradient_steps` per env step; with `actor_every_step` false
  the actor and the temperature take one step per `train` call (after the last critic step),
  the critics `gradient_steps` (RLPD's delayed actor, and the cheaper one).

With `RLPDSettings.sb3()` (2 critics, min over both, no LayerNorm, no demos, actor every
step) the update is SB3 SAC's, term for term and in the same random order: a test trains
both from one seed and compares the final weights.

The policy is `RLPDPolicy` (SB3's `SACPolicy` with the ensemble critic); `trainer.policy_model`
stores and rebuilds it like the other two classes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import torch as th
from stable_baselines3.common.utils import polyak_update
from stable_baselines3.sac.policies import SACPolicy

from trainer.demos import sample_weights
from trainer.ensemble_critic import EnsembleCritic
from trainer.rlpd_buffer import RLPDReplayBuffer
from trainer.sac import HybridSAC


@dataclass(frozen=True)
class RLPDSettings:
    """See the module docstring; the defaults are RLPD's."""

    demo_fraction: float = 0.5
    n_critics: int = 10
    target_subset: int = 2
    layer_norm: bool = True
    actor_q: str = "mean"  # "mean" (RLPD) or "min" (SB3)
    actor_every_step: bool = False

    @classmethod
    def sb3(cls) -> RLPDSettings:
        """Every RLPD option off: SB3 SAC's update."""
        return cls(0.0, 2, 2, False, "min", True)

    def __post_init__(self) -> None:
        if not 1 <= self.target_subset <= self.n_critics:
            raise ValueError(f"target_subset must be in [1, n_critics={self.n_critics}]")
        if self.actor_q not in ("mean", "min"):
            raise ValueError(f"actor_q must be 'mean' or 'min', got {self.actor_q!r}")


class RLPDPolicy(SACPolicy):
    """SB3's SACPolicy whose critic (and target) is an `EnsembleCritic`."""

    def __init__(self, *args: Any, layer_norm: bool = False, **kwargs: Any) -> None:
        self.layer_norm = layer_norm  # read by make_critic, which SACPolicy's __init__ calls
        super().__init__(*args, **kwargs)

    def make_critic(self, features_extractor: Any = None) -> EnsembleCritic:  # type: ignore[override]
        critic_kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        return EnsembleCritic(**critic_kwargs, layer_norm=self.layer_norm).to(self.device)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return super()._get_constructor_parameters() | {"layer_norm": self.layer_norm}


class RLPDSAC(HybridSAC):
    """SAC with RLPD's options (`rlpd`); BC and GAIL are not combined with it.

    :param demos: demonstration arrays (fields of `demos_store.datasets.TrainingArrays`,
        `rewards` included): the demo half of each batch
    :param rlpd: the options; None = RLPD's defaults
    :param label_weights: per provenance label sampling weights of the demo rows
    """

    policy_aliases: ClassVar[dict[str, type]] = {"MlpPolicy": RLPDPolicy}

    def __init__(
        self, policy: Any, env: Any, *, rlpd: RLPDSettings | None = None, **kwargs: Any
    ) -> None:
        if kwargs.get("behavioral_cloning") is not None or kwargs.get("gail") is not None:
            raise ValueError("RLPDSAC learns from demos by sampling them: no BC / GAIL terms")
        self.rlpd = rlpd if rlpd is not None else RLPDSettings()
        policy_kwargs = dict(kwargs.pop("policy_kwargs", None) or {})
        policy_kwargs |= {"n_critics": self.rlpd.n_critics, "layer_norm": self.rlpd.layer_norm}
        kwargs.setdefault("replay_buffer_class", RLPDReplayBuffer)
        super().__init__(policy, env, policy_kwargs=policy_kwargs, **kwargs)

    def _setup_model(self) -> None:
        super()._setup_model()
        seed = int(self.seed) if self.seed is not None else int(np.random.randint(2**31 - 1))
        self._subset_rng = th.Generator().manual_seed(seed + 3)
        self._attach_demos()

    @property
    def uses_demos(self) -> bool:
        return self.rlpd.demo_fraction > 0

    def _attach_demos(self) -> None:
        """Put the demos into the replay buffer (again after `load_replay_buffer`)."""
        self._imitation_detached = False
        if not self.uses_demos:
            return
        if self.demos is None:
            self._imitation_detached = True  # loaded for inference
            return
        if not isinstance(self.replay_buffer, RLPDReplayBuffer):
            raise ValueError("RLPD's demo sampling needs an RLPDReplayBuffer")
        if getattr(self.demos, "rewards", None) is None:
            raise ValueError("RLPD needs demo rewards (demos.rewards): use the store's dataset")
        from trainer.demos import check_demos

        check_demos(self.demos, self.observation_space, self.action_space)
        actions = self.policy.scale_action(np.asarray(self.demos.actions, dtype=np.float32))
        seed = int(self.seed) if self.seed is not None else 0
        self.replay_buffer.set_demos(
            np.asarray(self.demos.obs),
            np.clip(actions, -1.0, 1.0),
            np.asarray(self.demos.next_obs),
            np.asarray(self.demos.rewards),
            np.asarray(self.demos.dones, dtype=np.float32),
            sample_weights(self.demos, self.label_weights),
            self.rlpd.demo_fraction,
            seed + 4,
        )

    def load_replay_buffer(self, path: Any, truncate_last_traj: bool = True) -> None:
        super().load_replay_buffer(path, truncate_last_traj)
        self._attach_demos()

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_subset_rng"]

    def _target_min(self, q_next: th.Tensor) -> th.Tensor:
        """Min over a random `target_subset` of the members (all of them: no draw)."""
        if self.rlpd.target_subset < self.rlpd.n_critics:
            pick = th.randperm(self.rlpd.n_critics, generator=self._subset_rng)
            q_next = q_next[pick[: self.rlpd.target_subset].to(q_next.device)]
        return q_next.min(dim=0).values

    def _ent_coef_step(self, log_prob: th.Tensor) -> tuple[th.Tensor, float | None]:
        """SB3's temperature: the coefficient used this step, and the loss if it learns."""
        if self.ent_coef_optimizer is None or self.log_ent_coef is None:
            return self.ent_coef_tensor, None
        ent_coef = th.exp(self.log_ent_coef.detach())
        loss = -(self.log_ent_coef * (log_prob + float(self.target_entropy)).detach()).mean()
        self.ent_coef_optimizer.zero_grad()
        loss.backward()
        self.ent_coef_optimizer.step()
        return ent_coef, loss.item()

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        """`gradient_steps` critic steps; actor and temperature each step or on the last one."""
        self._check_imitation_attached()
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)
        logs: dict[str, list[float]] = {"ent_coef": [], "actor_loss": [], "critic_loss": []}
        ent_losses: list[float] = []
        assert isinstance(self.critic, EnsembleCritic)
        assert isinstance(self.critic_target, EnsembleCritic)
        for step in range(gradient_steps):
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
            discounts = data.discounts if data.discounts is not None else self.gamma
            with_actor = self.rlpd.actor_every_step or step == gradient_steps - 1
            if with_actor:
                actions_pi, log_prob = self.actor.action_log_prob(data.observations)
                log_prob = log_prob.reshape(-1, 1)
                ent_coef, ent_loss = self._ent_coef_step(log_prob)
                if ent_loss is not None:
                    ent_losses.append(ent_loss)
            elif self.log_ent_coef is not None:
                ent_coef = th.exp(self.log_ent_coef.detach())
            else:
                ent_coef = self.ent_coef_tensor
            logs["ent_coef"].append(ent_coef.item())
            with th.no_grad():
                next_actions, next_log_prob = self.actor.action_log_prob(data.next_observations)
                next_q = self._target_min(
                    self.critic_target.q_all(data.next_observations, next_actions)
                )
                next_q = next_q - ent_coef * next_log_prob.reshape(-1, 1)
                target_q = data.rewards + (1 - data.dones) * discounts * next_q
            current_q = self.critic.q_all(data.observations, data.actions)
            critic_loss = 0.5 * ((current_q - target_q.unsqueeze(0)) ** 2).mean(dim=(1, 2)).sum()
            logs["critic_loss"].append(critic_loss.item())
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            self.critic.optimizer.step()
            if with_actor:
                q_pi = self.critic.q_all(data.observations, actions_pi)
                q_pi = q_pi.mean(dim=0) if self.rlpd.actor_q == "mean" else q_pi.min(dim=0).values
                actor_loss = (ent_coef * log_prob - q_pi).mean()
                logs["actor_loss"].append(actor_loss.item())
                self.actor.optimizer.zero_grad()
                actor_loss.backward()
                self.actor.optimizer.step()
            if step % self.target_update_interval == 0:
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
                polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        for key, values in logs.items():
            self.logger.record(f"train/{key}", float(np.mean(values)))
        if ent_losses:
            self.logger.record("train/ent_coef_loss", float(np.mean(ent_losses)))
        if isinstance(self.replay_buffer, RLPDReplayBuffer):
            self.logger.record("rlpd/demo_rows", self.replay_buffer.demo_batch_size(batch_size))
