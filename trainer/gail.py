"""GAIL: a discriminator between demo and policy steps whose confusion becomes a reward.

As in ML-Agents (which the paper used): a 2×128 Swish MLP on the observation (and, with
`use_actions`, the action), trained with binary cross-entropy plus a gradient penalty
(`gradient_penalty` × (‖∇D‖ − 1)² on random interpolations of expert and policy inputs); with
`use_vail` a variational information bottleneck (VAIL) whose β adapts to keep the KL at
`vail_mutual_information`. The reward is `strength × −log(1 − D(s, a))`, always ≥ 0 (so keep
the strength low against a sparse extrinsic reward: a positive reward per step favours long
episodes). The algorithms add it to the extrinsic reward before advantages / TD targets, and run
one discriminator step per RL minibatch through `update`.

Actions fed to the discriminator are in the env's action space for both demos and policy (the
algorithms clip or unscale their stored actions first). Per-sample weights scale the expert
term of the loss.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch as th
import torch.nn.functional as F
from torch import nn

EPSILON = 1e-7  # ML-Agents' bound on D inside the log


@dataclass(frozen=True)
class GAILSettings:
    """Discriminator and reward hyperparameters (ML-Agents names and defaults).

    :param strength: factor of the GAIL reward added to the extrinsic reward
    :param use_actions: discriminate (obs, action) pairs instead of observations alone
    :param use_vail: variational bottleneck on the discriminator's encoding
    :param learning_rate: Adam learning rate of the discriminator
    :param hidden_units: width of each hidden layer
    :param num_layers: number of hidden layers
    :param gradient_penalty: weight of the gradient penalty
    :param batch_size: policy (and expert) samples per discriminator step; None = the RL
        algorithm's minibatch, as in ML-Agents. Smaller is cheaper: the step count stays one
        per RL minibatch, each looks at a random part of it.
    :param num_epoch: passes over the rollout per update; None = the RL algorithm's epochs,
        i.e. one discriminator step per RL minibatch (ML-Agents). The discriminator's steps
        are the main IL cost (a gradient penalty needs a double backward), so fewer passes
        than PPO's 10 epochs keep the overhead down; PPO-only.
    :param vail_z_size: size of the VAIL encoding
    :param vail_mutual_information: KL target of the bottleneck
    :param vail_beta_lr: step size of the adaptive β
    """

    strength: float = 0.1
    use_actions: bool = False
    use_vail: bool = False
    learning_rate: float = 3e-4
    hidden_units: int = 128
    num_layers: int = 2
    gradient_penalty: float = 10.0
    batch_size: int | None = None
    num_epoch: int | None = None
    vail_z_size: int = 128
    vail_mutual_information: float = 0.5
    vail_beta_lr: float = 1e-4


class Discriminator(nn.Module):
    """MLP with Swish (SiLU) returning a logit, plus the VAIL encoding mean when enabled."""

    def __init__(self, in_dim: int, settings: GAILSettings) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        width = in_dim
        for _ in range(settings.num_layers):
            layers += [nn.Linear(width, settings.hidden_units), nn.SiLU()]
            width = settings.hidden_units
        self.encoder = nn.Sequential(*layers)
        self.use_vail = settings.use_vail
        if self.use_vail:
            self.z_mu = nn.Linear(width, settings.vail_z_size)
            self.z_log_sigma = nn.Parameter(th.zeros(settings.vail_z_size))
            width = settings.vail_z_size
        self.head = nn.Linear(width, 1)

    def forward(
        self, x: th.Tensor, noise: th.Tensor | None = None
    ) -> tuple[th.Tensor, th.Tensor | None]:
        """Logit of D(x) (and the VAIL mean); `noise` samples the bottleneck, None uses its mean."""
        hidden = self.encoder(x)
        if not self.use_vail:
            return self.head(hidden).squeeze(-1), None
        mu = self.z_mu(hidden)
        z = mu if noise is None else mu + noise * self.z_log_sigma.exp()
        return self.head(z).squeeze(-1), mu


class GAIL:
    """The discriminator, its optimizer and the reward it gives.

    :param expert_obs: demo observations (N, ...) on the device
    :param expert_actions: demo actions (N, act_dim) in env space
    :param weights: per-sample weights of the demo steps (N,), mean 1
    :param settings: hyperparameters
    :param seed: seeds minibatch sampling, interpolation and VAIL noise
    """

    def __init__(
        self,
        expert_obs: th.Tensor,
        expert_actions: th.Tensor,
        weights: th.Tensor,
        settings: GAILSettings,
        seed: int,
    ) -> None:
        self.settings = settings
        self.expert_obs, self.expert_actions, self.weights = expert_obs, expert_actions, weights
        self.device = expert_obs.device
        in_dim = self._inputs(expert_obs[:1], expert_actions[:1]).shape[1]
        self.discriminator = Discriminator(in_dim, settings).to(self.device)
        self.optimizer = th.optim.Adam(self.discriminator.parameters(), lr=settings.learning_rate)
        self.generator = th.Generator().manual_seed(int(seed))
        self.beta = 0.0

    def _inputs(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        flat = obs.reshape(len(obs), -1).float()
        return th.cat([flat, actions.float()], dim=1) if self.settings.use_actions else flat

    def _noise(self, n: int) -> th.Tensor | None:
        if not self.settings.use_vail:
            return None
        return th.randn((n, self.settings.vail_z_size), generator=self.generator).to(self.device)

    @th.no_grad()
    def reward(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """strength × −log(1 − D(s, a)) per sample (the bottleneck's mean, no noise)."""
        logit, _ = self.discriminator(self._inputs(obs, actions))
        return -self.settings.strength * th.log(1.0 - th.sigmoid(logit) * (1.0 - EPSILON))

    def loss(
        self, expert_x: th.Tensor, expert_w: th.Tensor, policy_x: th.Tensor
    ) -> tuple[th.Tensor, dict[str, float]]:
        """BCE (+ VAIL) + gradient penalty on one pair of minibatches; also the accuracies."""
        n = len(expert_x)
        logits, mus = self.discriminator(
            th.cat([expert_x, policy_x]), self._noise(n + len(policy_x))
        )
        e_logit, p_logit = logits[:n], logits[n:]
        # −log D(expert) − log(1 − D(policy)), written with logits for stability
        bce = (F.softplus(-e_logit) * expert_w).mean() + F.softplus(p_logit).mean()
        loss = bce
        with th.no_grad():
            stats = {
                "gail/expert_acc": (e_logit > 0).float().mean().item(),
                "gail/policy_acc": (p_logit < 0).float().mean().item(),
                "gail/expert_estimate": th.sigmoid(e_logit).mean().item(),
                "gail/policy_estimate": th.sigmoid(p_logit).mean().item(),
            }
        if self.settings.use_vail:
            assert mus is not None
            log_sigma = self.discriminator.z_log_sigma
            mu_sq = mus.pow(2)
            kl = 0.5 * (mu_sq + (2 * log_sigma).exp() - 1.0 - 2 * log_sigma).sum(dim=1).mean()
            gap = kl - self.settings.vail_mutual_information
            loss = loss + self.beta * gap
            self.beta = max(0.0, self.beta + self.settings.vail_beta_lr * gap.item())
            stats |= {"gail/kl": kl.item(), "gail/beta": self.beta}
        if self.settings.gradient_penalty > 0:
            m = min(n, len(policy_x))
            alpha = th.rand((m, 1), generator=self.generator).to(self.device)
            mixed = (alpha * expert_x[:m] + (1 - alpha) * policy_x[:m]).requires_grad_(True)
            logit, _ = self.discriminator(mixed, self._noise(m))
            (grad,) = th.autograd.grad(th.sigmoid(logit).sum(), mixed, create_graph=True)
            penalty = ((grad.pow(2).sum(dim=1) + EPSILON).sqrt() - 1.0).pow(2).mean()
            loss = loss + self.settings.gradient_penalty * penalty
            stats["gail/grad_penalty"] = penalty.item()
        stats["gail/bce"] = bce.item()
        stats["gail/loss"] = loss.item()
        return loss, stats

    def update(
        self, policy_obs: th.Tensor, policy_actions: th.Tensor, n_steps: int, batch_size: int
    ) -> dict[str, float]:
        """`n_steps` discriminator steps, each on a policy minibatch and an expert minibatch.

        Policy minibatches walk through shuffled `policy_obs` (like the RL epochs do); expert
        minibatches of the same size are drawn uniformly from the demos. `batch_size` is the
        RL minibatch size, used unless the settings give their own.
        """
        policy_x = self._inputs(policy_obs, policy_actions)
        n_policy, n_expert = len(policy_x), len(self.expert_obs)
        batch = min(self.settings.batch_size or batch_size, n_policy)
        per_pass = n_policy // batch
        order = th.empty(0, dtype=th.long)
        history: list[dict[str, float]] = []
        for step in range(n_steps):
            if step % per_pass == 0:
                order = th.randperm(n_policy, generator=self.generator)
            p_idx = order[(step % per_pass) * batch : (step % per_pass + 1) * batch].to(self.device)
            e_idx = th.randint(n_expert, (batch,), generator=self.generator).to(self.device)
            expert_x = self._inputs(self.expert_obs[e_idx], self.expert_actions[e_idx])
            loss, stats = self.loss(expert_x, self.weights[e_idx], policy_x[p_idx])
            self.optimizer.zero_grad()
            loss.backward()
            self.optimizer.step()
            history.append(stats)
        if not history:
            return {}
        return {k: float(np.mean([h[k] for h in history])) for k in history[0]}

    def state_dict(self) -> dict[str, Any]:
        """Discriminator, optimizer, β and RNG, for checkpoints."""
        return {
            "discriminator": self.discriminator.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "beta": self.beta,
            "generator": self.generator.get_state(),
        }

    def load_state_dict(self, state: dict[str, Any], strict: bool = True) -> None:
        """Restore `state_dict()` output (SB3's `set_parameters` calls this)."""
        self.discriminator.load_state_dict(state["discriminator"], strict=strict)
        self.optimizer.load_state_dict(state["optimizer"])
        self.beta = float(state["beta"])
        self.generator.set_state(state["generator"])
