"""Behavioral cloning as ML-Agents runs it: its own optimizer step on the actor, after RL's.

The BC term is not added to the RL loss. It is a separate Adam over the actor's parameters whose
learning rate is `strength × base_lr`, decaying linearly to 0 at `steps` env steps (`steps=0`
keeps it constant). Each `update` runs `num_epoch` passes over up to `samples_per_update`
shuffled demo steps in minibatches of `batch_size`.

Action spaces. Demo actions come in the env's action space. The loss compares them with policy
actions *in the space the policy's distribution lives in* (`policy_space_actions`):

- PPO (unsquashed Gaussian): SB3 only clips the action to the Box before `env.step`, so inside
  the Box the Gaussian's space *is* the env space and demo actions are used as they are. The MSE
  is taken on the raw (unclipped) mean, which pulls means outside the Box back in, where they
  agree with what the env executes.
- SAC (tanh-squashed): the policy acts in [-1, 1] and SB3 rescales to the Box, so demo actions
  are mapped with `policy.scale_action`. The MSE compares the squashed mean.

`loss="mse"` is the mean squared error between the policy's *mean* action and the demo action
(ML-Agents takes it on a reparameterized sample, which also shrinks the policy's σ whatever the
fit: measured σ 0.37 -> 0.039 in the twin while held-out demo MSE rose; issue 14, item 3).
`loss="nll"` is −log π(a_demo | s); for squashed policies demo actions are pulled in to
±(1 − 1e-3) so atanh stays finite. The algorithms keep log σ out of BC's optimizer either way,
so the exploration noise is the RL algorithm's alone.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import torch as th
from stable_baselines3.common.policies import BasePolicy

from trainer.qfilter import QFilter, QFilterSettings

SampleFn = Callable[[th.Tensor], th.Tensor]
LogProbFn = Callable[[th.Tensor, th.Tensor], th.Tensor]

NLL_SQUASH_LIMIT = 1.0 - 1e-3


@dataclass(frozen=True)
class BCSettings:
    """Behavioral-cloning hyperparameters, all in absolute env steps.

    :param strength: multiplier of the base learning rate (ML-Agents `strength`)
    :param steps: env step at which the BC learning rate reaches 0; 0 keeps it constant
    :param loss: "mse" on the policy's mean action, or "nll" of the demo action
    :param num_epoch: passes over the demo sample per update
    :param batch_size: demo steps per minibatch
    :param samples_per_update: demo steps drawn per epoch; 0 = every demo step
    :param q_filter: weigh each demo step by whether it beats the policy's value
        (`trainer.qfilter`); None = every demo step pulls
    :param pretrain_steps: PPO: mean-MSE Adam steps on the demos before the first rollout
        (a warm start at the clone; log σ and the critic untouched); 0 = none
    """

    strength: float = 1.0
    steps: int = 0
    loss: Literal["mse", "nll"] = "mse"
    num_epoch: int = 3
    batch_size: int = 512
    samples_per_update: int = 0
    q_filter: QFilterSettings | None = None
    pretrain_steps: int = 0


def policy_space_actions(policy: BasePolicy, env_actions: np.ndarray, loss: str) -> np.ndarray:
    """Map env-space demo actions into the space the policy's distribution samples in."""
    actions = np.asarray(env_actions, dtype=np.float32)
    if not policy.squash_output:
        return actions  # unsquashed Gaussian: env space (SB3 clips to the Box)
    scaled = policy.scale_action(actions).astype(np.float32)
    limit = NLL_SQUASH_LIMIT if loss == "nll" else 1.0
    return np.clip(scaled, -limit, limit)


class BehavioralCloning:
    """A separate Adam that pulls the actor towards demo actions, with a decaying rate.

    :param parameters: the actor's parameters (never the critic's)
    :param sample_fn: obs → the policy's mean action in policy space, differentiable (for "mse")
    :param log_prob_fn: (obs, actions) → log π(actions | obs) per sample (for "nll")
    :param obs: demo observations (N, ...) on the policy's device
    :param actions: demo actions in policy space (see `policy_space_actions`)
    :param weights: per-sample weights (N,), mean 1
    :param base_lr: the RL algorithm's initial learning rate
    :param seed: seeds the demo shuffling, independent of the global RNG
    """

    def __init__(
        self,
        parameters: Iterable[th.nn.Parameter],
        sample_fn: SampleFn,
        log_prob_fn: LogProbFn,
        obs: th.Tensor,
        actions: th.Tensor,
        weights: th.Tensor,
        settings: BCSettings,
        base_lr: float,
        seed: int,
    ) -> None:
        if settings.batch_size < 1 or settings.num_epoch < 1 or settings.samples_per_update < 0:
            raise ValueError(f"invalid BC settings: {settings}")
        self.settings = settings
        self.base_lr = float(base_lr)
        self.sample_fn = sample_fn
        self.log_prob_fn = log_prob_fn
        self.obs, self.actions, self.weights = obs, actions, weights
        self.parameters = list(parameters)
        self.optimizer = th.optim.Adam(self.parameters, lr=self.learning_rate(0))
        self.generator = th.Generator().manual_seed(int(seed))
        self.n_updates = 0
        self.q_filter: QFilter | None = None  # set by the algorithm (it owns the critic)
        self._order: th.Tensor | None = None  # the running pass of `update(n_steps=...)`
        self._cursor = 0

    def learning_rate(self, num_timesteps: int) -> float:
        """strength × base_lr, linearly down to exactly 0 at `steps` (constant if steps == 0)."""
        lr = self.settings.strength * self.base_lr
        if self.settings.steps > 0:
            lr *= max(0.0, 1.0 - num_timesteps / self.settings.steps)
        return lr

    def loss(self, obs: th.Tensor, actions: th.Tensor, weights: th.Tensor) -> th.Tensor:
        """Weighted mean BC loss of one minibatch."""
        if self.settings.loss == "mse":
            per_sample = ((self.sample_fn(obs) - actions) ** 2).mean(dim=1)
        else:
            per_sample = -self.log_prob_fn(obs, actions)
        return (per_sample * weights).mean()

    def update(self, num_timesteps: int, n_steps: int | None = None) -> dict[str, float]:
        """Run the BC epochs for this RL update (or exactly ``n_steps`` minibatches, drawn
        without replacement across calls); nothing to do once the rate is 0."""
        lr = self.learning_rate(num_timesteps)
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        if lr <= 0.0:
            return {"bc/lr": 0.0}
        n = len(self.obs)
        per_epoch = min(n, self.settings.samples_per_update or n)
        batch = min(self.settings.batch_size, per_epoch)
        if n_steps is None:
            batches = []
            for _ in range(self.settings.num_epoch):
                order = th.randperm(n, generator=self.generator).to(self.obs.device)
                batches += [order[i * batch : (i + 1) * batch] for i in range(per_epoch // batch)]
        else:
            batches = [self._next_batch(batch) for _ in range(n_steps)]
        losses, kept = [], []
        for idx in batches:
            weights = self.weights[idx]
            if self.q_filter is not None:
                weights = weights * self.q_filter.weights(idx, self.obs[idx])
                kept.append(self.q_filter.last_kept)
                if not bool((weights > 0).any()):
                    losses.append(0.0)  # nothing beats the policy here: no pull, no Adam step
                    continue
            loss = self.loss(self.obs[idx], self.actions[idx], weights)
            self.optimizer.zero_grad()
            loss.backward()
            self.optimizer.step()
            losses.append(loss.item())
        self.n_updates += 1
        stats = {"bc/loss": float(np.mean(losses)), "bc/lr": lr, "bc/n_updates": self.n_updates}
        if kept:
            stats["bc/q_kept"] = float(np.mean(kept))
        return stats

    def _next_batch(self, batch: int) -> th.Tensor:
        """The next ``batch`` demo indices of a shuffled pass, reshuffled when it runs out."""
        if self._order is None or self._cursor + batch > len(self._order):
            self._order = th.randperm(len(self.obs), generator=self.generator).to(self.obs.device)
            self._cursor = 0
        idx = self._order[self._cursor : self._cursor + batch]
        self._cursor += batch
        return idx

    def state_dict(self) -> dict[str, Any]:
        """What a checkpoint needs to resume BC exactly (optimizer moments, shuffling RNG)."""
        return {
            "optimizer": self.optimizer.state_dict(),
            "generator": self.generator.get_state(),
            "n_updates": self.n_updates,
            "order": None if self._order is None else self._order.cpu(),
            "cursor": self._cursor,
        }

    def load_state_dict(self, state: dict[str, Any], strict: bool = True) -> None:
        """Restore `state_dict()` output (SB3's `set_parameters` calls this)."""
        self.optimizer.load_state_dict(state["optimizer"])
        self.generator.set_state(state["generator"])
        self.n_updates = int(state["n_updates"])
        order = state.get("order")  # absent in checkpoints from before bounded updates
        self._order = None if order is None else order.to(self.obs.device)
        self._cursor = int(state.get("cursor", 0))
